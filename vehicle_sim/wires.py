"""Wire constraint forces by the Udwadia-Kalaba equation (6)-(8), and wire-length projection.

Generalised coordinates: the M UAV positions and the payload position (NED, 3 each), masses
m_i and m_l. Wire i holds |L_i| = d_wire with L_i = p_i - p_l (6). Differentiating twice (7):

    L_i^T (a_i - a_l) = -|Ldot_i|^2       i.e.  A_uk qddot = b_uk,

with row i of A_uk equal to L_i^T on UAV i's block and -L_i^T on the payload's. The paper writes
A_uk with R_BE and b_uk with -L^T S(Omega) R_BE V_B because it integrates body-frame velocities;
our integrator carries NED velocities v_i = R_BE V_B, for which d/dt(R_BE V_B) is a_i itself and
that term is absorbed. The forces are then (8):

    tau_L = M^(1/2) (A_uk M^(-1/2))^+ (b_uk - A_uk a_free)

``udwadia_kalaba_forces`` evaluates (8) literally (pseudo-inverse). The compiled path
``solve_wire_multipliers`` uses that A_uk has full row rank whenever every |L_i| > 0 (the
M x M matrix S = A M^-1 A^T = diag(|L_i|^2/m_i) + G G^T/m_l is positive definite), so the
pseudo-inverse equals A^T S^-1 and tau_L = A^T mu with S mu = b - A a_free. S is a diagonal
plus a rank-3 term, so mu comes from a 3x3 solve (Woodbury): O(M) work for any fleet size.
The force on UAV i is mu_i L_i; the wire tension is T_i = -mu_i |L_i| (> 0 when it pulls).
Wires only pull: which of them do is the solution of a linear complementarity problem in the same
S (``wire_lcp``), at acceleration level for the forces and at velocity level for the impulses of
a wire that snaps taut.
"""

from __future__ import annotations

import numba
import numpy as np


def udwadia_kalaba_forces(
    masses_kg: np.ndarray, a_uk: np.ndarray, b_uk: np.ndarray, free_accel: np.ndarray
) -> np.ndarray:
    """Equation (8) as the paper writes it: constraint forces (n,) for coordinates with the
    given masses (n,), constraint rows A (k, n), right-hand side b (k,), free accelerations (n,)."""
    m_sqrt = np.sqrt(masses_kg)
    return m_sqrt * (np.linalg.pinv(a_uk / m_sqrt[None, :]) @ (b_uk - a_uk @ free_accel))


def wire_constraint_rows(
    uav_pos: np.ndarray, uav_vel: np.ndarray, payload_pos: np.ndarray, payload_vel: np.ndarray
) -> tuple[np.ndarray, np.ndarray]:
    """A_uk (M, 3M+3) and b_uk (M,) of (7) in NED coordinates [p_1 .. p_M, p_l]."""
    m = uav_pos.shape[0]
    lvec = uav_pos - payload_pos
    ldot = uav_vel - payload_vel
    a = np.zeros((m, 3 * m + 3))
    for i in range(m):
        a[i, 3 * i : 3 * i + 3] = lvec[i]
        a[i, 3 * m :] = -lvec[i]
    b = -np.einsum("ij,ij->i", ldot, ldot)
    return a, b


@numba.njit(cache=True)
def solve_wire_multipliers(
    lvec: np.ndarray,
    rhs: np.ndarray,
    active: np.ndarray,
    m_uav: float,
    m_load: float,
    mu: np.ndarray,
) -> None:
    """Solve S mu = rhs over the active wires (mu = 0 for the others), S = A M^-1 A^T.

    lvec (M, 3) wire vectors L_i; rhs (M,); active (M,) bool; mu (M,) written.
    Woodbury: S^-1 = D^-1 - D^-1 G (m_l I + G^T D^-1 G)^-1 G^T D^-1, D_i = |L_i|^2 / m_i.
    """
    m = lvec.shape[0]
    h00 = m_load
    h11 = m_load
    h22 = m_load
    h01 = 0.0
    h02 = 0.0
    h12 = 0.0
    c0 = 0.0
    c1 = 0.0
    c2 = 0.0
    for i in range(m):
        if not active[i]:
            mu[i] = 0.0
            continue
        lx, ly, lz = lvec[i, 0], lvec[i, 1], lvec[i, 2]
        inv_d = m_uav / (lx * lx + ly * ly + lz * lz)
        y = rhs[i] * inv_d
        mu[i] = y
        h00 += lx * lx * inv_d
        h11 += ly * ly * inv_d
        h22 += lz * lz * inv_d
        h01 += lx * ly * inv_d
        h02 += lx * lz * inv_d
        h12 += ly * lz * inv_d
        c0 += lx * y
        c1 += ly * y
        c2 += lz * y
    # s = H^-1 c by the adjugate (H is symmetric positive definite, well conditioned: >= m_l I)
    a00 = h11 * h22 - h12 * h12
    a01 = h02 * h12 - h01 * h22
    a02 = h01 * h12 - h02 * h11
    a11 = h00 * h22 - h02 * h02
    a12 = h01 * h02 - h00 * h12
    a22 = h00 * h11 - h01 * h01
    det = h00 * a00 + h01 * a01 + h02 * a02
    s0 = (a00 * c0 + a01 * c1 + a02 * c2) / det
    s1 = (a01 * c0 + a11 * c1 + a12 * c2) / det
    s2 = (a02 * c0 + a12 * c1 + a22 * c2) / det
    for i in range(m):
        if active[i]:
            lx, ly, lz = lvec[i, 0], lvec[i, 1], lvec[i, 2]
            inv_d = m_uav / (lx * lx + ly * ly + lz * lz)
            mu[i] -= (lx * s0 + ly * s1 + lz * s2) * inv_d


@numba.njit(cache=True)
def wire_lcp(
    lvec: np.ndarray,
    rhs: np.ndarray,
    candidate: np.ndarray,
    m_uav: float,
    m_load: float,
    mu: np.ndarray,
    pulling: np.ndarray,
    tol_e: float,
) -> None:
    """The wires' complementarity problem: over the candidate wires find mu (M,) with

        mu_i <= 0 (a wire only pulls),  e_i = (S mu - rhs)_i <= 0 (it does not stretch),
        mu_i e_i = 0,

    mu = 0 for the other wires. At acceleration level rhs is b_uk - A_uk a_free of (7) (e is
    the stretching acceleration d^2/dt^2 |L|^2/2); at velocity level rhs = -L.Ldot (e is the
    stretching rate after the impulses). S = A M^-1 A^T is symmetric positive definite, so the
    solution exists and is unique; Murty's least-index principal pivoting finds it exactly
    (K. G. Murty, "Note on a Bard-type scheme for solving the complementarity problem",
    Opsearch 11, 1974: finite for every P-matrix). It starts from "every candidate pulls", which
    is the answer in almost every step, so the usual cost is one ``solve_wire_multipliers``.

    pulling (M,) is written: the wires of the basic set (mu may be 0 there only by rounding).
    tol_e > 0 is the rounding level of rhs (the caller knows the size of the terms it summed,
    which rhs itself does not show when they cancel): e_i or (S mu)_i within it is zero.
    """
    m = lvec.shape[0]
    s_max = 0.0
    for i in range(m):
        pulling[i] = candidate[i]
        if candidate[i]:
            ll = lvec[i, 0] ** 2 + lvec[i, 1] ** 2 + lvec[i, 2] ** 2
            s_max = max(s_max, ll * (1.0 / m_uav + 1.0 / m_load))
    tol_mu = tol_e / max(s_max, 1e-300)
    # Murty's scheme visits each complementary basis at most once: 2^M bounds it; the cap is
    # only against an endless loop at rounding level (it would leave the last basis' solution)
    for _ in range(64 * (m + 1)):
        solve_wire_multipliers(lvec, rhs, pulling, m_uav, m_load, mu)
        gx = 0.0
        gy = 0.0
        gz = 0.0
        for j in range(m):
            if pulling[j]:
                gx += mu[j] * lvec[j, 0]
                gy += mu[j] * lvec[j, 1]
                gz += mu[j] * lvec[j, 2]
        flip = -1
        for i in range(m):
            if not candidate[i]:
                continue
            if pulling[i]:
                if mu[i] > tol_mu:
                    flip = i
                    break
            else:
                # (S mu)_i for a wire with mu_i = 0: only the payload's share couples it
                e_i = (lvec[i, 0] * gx + lvec[i, 1] * gy + lvec[i, 2] * gz) / m_load - rhs[i]
                if e_i > tol_e:
                    flip = i
                    break
        if flip < 0:
            break
        pulling[flip] = not pulling[flip]


# Rounding level of a sum of float64 terms, relative to the sum of their magnitudes: a few
# hundred ulps, for sums over a fleet and a Woodbury solve.
ROUNDING_REL = 1e-13


@numba.njit(cache=True)
def stretch_residual(lvec: np.ndarray, rhs: np.ndarray, mu: np.ndarray, i: int,
                     m_uav: float, m_load: float) -> float:
    """e_i = (S mu - rhs)_i of ``wire_lcp`` for wire i, all wires' mu as given."""
    gx = 0.0
    gy = 0.0
    gz = 0.0
    for j in range(lvec.shape[0]):
        gx += mu[j] * lvec[j, 0]
        gy += mu[j] * lvec[j, 1]
        gz += mu[j] * lvec[j, 2]
    ll = lvec[i, 0] ** 2 + lvec[i, 1] ** 2 + lvec[i, 2] ** 2
    return (ll * mu[i] / m_uav + (lvec[i, 0] * gx + lvec[i, 1] * gy + lvec[i, 2] * gz) / m_load
            - rhs[i])
