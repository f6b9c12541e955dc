"""Static wire tensions: which non-negative tensions hold a payload at rest.

At rest the payload's weight W (NED, N) is balanced by the wires: sum_i T_i Lhat_i + W = 0 with
T_i >= 0 (a wire pulls, it never pushes), Lhat_i the unit vector from the payload to UAV i.
With A = [Lhat_1 .. Lhat_M] (3, M) and b = -W that is A T = b, T >= 0: three equations in M
unknowns. ``solve_static_tensions`` returns the least-norm such T when one exists (the
least-squares solution itself whenever that is non-negative, so closed forms are kept to
rounding), else the non-negative T that leaves the least force unbalanced, with that force.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import scipy.optimize

# Net force on the payload (N) below which a state counts as a static equilibrium: far above
# the rounding of forces of a few hundred N (1e-13 N), far below anything that moves a body.
RESIDUAL_TOL_N = 1e-9

# Singular values of the wire matrix below this fraction of the largest are taken as zero: wire
# directions that differ by less than 1e-12 rad are one direction for a 1e3 N force at the
# 1e-9 N tolerance, and keeping them would make the solves ill-conditioned as (d / r)^2
# (r the UAVs' horizontal distance from the payload, d the wire length).
_RCOND = 1e-12


@dataclass(frozen=True)
class StaticTensions:
    """Tensions (M,) N, all >= 0, and the net force (3,) N NED they leave on the payload."""

    tension_n: np.ndarray
    residual_ned_n: np.ndarray

    @property
    def residual_n(self) -> float:
        """|net force| on the payload at rest, N."""
        return float(np.linalg.norm(self.residual_ned_n))

    @property
    def is_equilibrium(self) -> bool:
        return self.residual_n <= RESIDUAL_TOL_N


def solve_static_tensions(directions: np.ndarray, weight_ned_n: np.ndarray) -> StaticTensions:
    """Least-norm non-negative tensions of wires along unit ``directions`` (M, 3) (payload ->
    UAV) that hold ``weight_ned_n`` (3,); if none hold it exactly, the non-negative tensions
    that leave the least net force."""
    a = np.asarray(directions, dtype=float).T
    b = -np.asarray(weight_ned_n, dtype=float)
    if a.shape[1] == 0:
        return StaticTensions(np.zeros(0), -b)
    t_ls = least_squares_tensions(a, b)
    if np.all(t_ls >= 0.0) and _residual_n(a, t_ls, b) <= RESIDUAL_TOL_N:
        return _result(a, t_ls, b)
    t_nn, _ = scipy.optimize.nnls(a, b)  # decides whether any non-negative T balances W
    if _residual_n(a, t_nn, b) > RESIDUAL_TOL_N:
        return _result(a, t_nn, b)
    t_min = least_norm_nonnegative(a, b)
    # nnls's T is an equilibrium too, only not the least-norm one: the fallback if Newton fails
    if t_min is not None and _residual_n(a, t_min, b) <= RESIDUAL_TOL_N:
        return _result(a, t_min, b)
    return _result(a, t_nn, b)


def least_squares_tensions(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """The least-norm least-squares solution (M,) of a T = b, signs unconstrained; directions
    of a weaker than ``_RCOND`` relative are dropped (numerically the same wire direction)."""
    t, *_ = np.linalg.lstsq(a, b, rcond=_RCOND)
    return t


def least_norm_nonnegative(a: np.ndarray, b: np.ndarray, max_iter: int = 100) -> np.ndarray | None:
    """min |T|^2 s.t. a T = b, T >= 0, for a (3, M) and a feasible b (3,); None if the
    iteration does not converge.

    The constraints are first put in orthonormal form w T = c (w = V^T from the SVD a = U S V^T,
    c = S^-1 U^T b: the same feasible set, so the same solution, but no ill-conditioning from
    nearly parallel wires). The dual: T = max(0, w^T nu) with nu minimising the convex, once
    differentiable theta(nu) = |max(0, w^T nu)|^2 / 2 - c.nu, whose gradient is w T - c.
    Semi-smooth Newton on that gradient (Jacobian w_S w_S^T over the wires S with w^T nu > 0)
    with a backtracking line search; once S is right the last step is exact, and T is then
    polished to the least-norm solution of a_S T_S = b (in N, not in the scaled form, whose
    rounding is amplified by 1/S) so that the residual is at rounding.
    """
    u, sig, vt = np.linalg.svd(a, full_matrices=False)
    keep = sig > _RCOND * sig[0]
    w, c = vt[keep], (u[:, keep].T @ b) / sig[keep]
    nu = c  # w^T c: the least-squares T
    # the gradient's rounding floor is ~1e-16 of the tensions' sum: 1e-12 of |c| is well above
    scale = max(1.0, float(np.linalg.norm(c)))
    for _ in range(max_iter):
        grad = w @ np.maximum(0.0, w.T @ nu) - c
        if np.linalg.norm(grad) <= 1e-12 * scale:
            break
        nxt = _line_search(w, c, nu, grad, _newton_direction(w, nu, grad))
        # no progress left in floating point (the set of pulling wires found, the gradient at
        # its rounding floor: in the scaled form that floor is 1/S larger, e.g. two wires all
        # but antiparallel under near-vertical others): the caller judges the residual in N
        if np.linalg.norm(nxt - nu) <= 1e-14 * max(1.0, float(np.linalg.norm(nu))):
            break
        nu = nxt
    else:
        return None
    return _polished(a, b, np.maximum(0.0, w.T @ nu))


def _newton_direction(a: np.ndarray, nu: np.ndarray, grad: np.ndarray) -> np.ndarray:
    """The semi-smooth Newton step (3,); steepest descent where that is no descent direction
    (an empty or rank-deficient set of pulling wires)."""
    s = a.T @ nu > 0.0
    jac = a[:, s] @ a[:, s].T
    step = -np.linalg.lstsq(jac, grad, rcond=_RCOND)[0]
    return step if float(grad @ step) < 0.0 else -grad


def _line_search(a: np.ndarray, b: np.ndarray, nu: np.ndarray, grad: np.ndarray,
                 step: np.ndarray) -> np.ndarray:
    """nu + s step with s = 1, 1/2, ... the first that decreases theta enough (Armijo)."""
    theta0 = _dual_objective(a, b, nu)
    slope = float(grad @ step)
    s = 1.0
    for _ in range(60):
        trial = nu + s * step
        if _dual_objective(a, b, trial) <= theta0 + 1e-4 * s * slope:
            return trial
        s *= 0.5
    return nu + s * step


def _dual_objective(a: np.ndarray, b: np.ndarray, nu: np.ndarray) -> float:
    t = np.maximum(0.0, a.T @ nu)
    return 0.5 * float(t @ t) - float(b @ nu)


def _polished(a: np.ndarray, b: np.ndarray, t: np.ndarray) -> np.ndarray:
    """The least-norm solution of a_S T_S = b on the pulling wires S of t, if non-negative
    and no worse than t (it is the same point up to the Newton tolerance)."""
    s = t > 0.0
    if not np.any(s):
        return t
    out = np.zeros_like(t)
    out[s] = least_squares_tensions(a[:, s], b)
    if np.all(out >= 0.0) and _residual_n(a, out, b) <= _residual_n(a, t, b):
        return out
    return t


def _residual_n(a: np.ndarray, t: np.ndarray, b: np.ndarray) -> float:
    return float(np.linalg.norm(a @ t - b))


def _result(a: np.ndarray, t: np.ndarray, b: np.ndarray) -> StaticTensions:
    return StaticTensions(tension_n=t, residual_ned_n=a @ t - b)
