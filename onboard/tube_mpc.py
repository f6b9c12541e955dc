"""Robust tube MPC of one UAV: problem (21)-(22), control law (26) (section 5.3).

At each outer step, with the measured state x_t and the reference (x̃, ũ) of the reference layer:

    min_{x̂_t, û_t..t+N-1}  Σ_{j=0}^{N-1} ||x̂_{t+j} - x̃_{t+j}||²_Q + ||û_{t+j} - ũ_{t+j}||²_R
                           + ||x̂_{t+N} - x̃_{t+N}||²_P                                    (21)
    s.t. x̂_{t+j+1} = A x̂_{t+j} + B û_{t+j},                  j = 0..N-1              (22a)
         x̂_{t+j} ∈ X̂ = X ⊖ ε,                                j = 1..N-2              (22b)
         x_t - x̂_t ∈ ε,                                                               (22c)
         C (x̂_{t+j} - x̃_{t+j}) ∈ Δ_z,                        j = 1..N-2              (22d)
         x̂_{t+N} - x̃_{t+N} ∈ κ ε                                                     (22e)

    u_t = û_t + K (x_t - x̂_t)                                                         (26)

The index ranges of (22b) and (22d) are the paper's, literally. There are no input
constraints (the paper has none). The applied input is an acceleration [a_north, a_east] m/s²;
turning it into the inner loop's velocity reference is not done here.

Our reading of (22e)
--------------------
As printed, (22e) constrains x_{t+N-1} - x̂_{t+N-1}, a future *actual* state, which is not a
decision variable and cannot be constrained; the paper says it implements the scheme of
Farina et al. 2014 (ref. [14]), whose problem ends with a terminal constraint on the nominal
state's deviation from the reference at the end of the horizon, x̂_{t+N} - x̃_{t+N} ∈ X_F, with
X_F positively invariant for the deviation dynamics under the auxiliary law
û = ũ + K (x̂ - x̃). We read (22e) as that constraint with X_F = κ ε: ε is RPI for A + BK, hence
(A + BK) ε ⊆ ε and every scaling κ ε is positively invariant for the nominal deviation
x̂ - x̃ under û = ũ + K (x̂ - x̃), which is what the terminal set must be (x̃ is consistent with
the model, so the deviation evolves by A + BK). The index is N (where the cost (21) puts P),
not N-1. With the paper's κ = 1e5 the set is ~41 km wide, so (22e) is inactive in practice and
stability rests on the terminal weight P of (25).

Feasibility and the softened problem
------------------------------------
With unbounded inputs the hard problem is infeasible only when the state has left the tube
(e.g. x_t far from x̃_t or moving faster than X̂ allows, because (22d) pins the nominal
positions within Δ_z of x̃). Then a softened problem is solved: every row of (22b) and (22d)
gets its own slack s >= 0 and each of (22c) and (22e) one slack shared by its rows (the rows
have unit normals, so a slack is a violation in m or m/s); the cost adds ρ Σ s
(``MpcParams.soft_penalty``). This L1 penalty is exact: when the hard problem is feasible and
ρ exceeds its multipliers (the sum of them for a shared slack), the softened problem has the
hard solution. Near the reference the multipliers are ~1e-6 (the optimum is x̂ = x̃ whenever
x_t - x̃_t ∈ ε); on feasible states up to 2 m and 4 m/s off the reference they reached 1.5e6
(pinned positions make the nominal velocity ring, with large inputs), so ρ = 1e8; at 1e10
Clarabel starts to fail on the softened problem. A test checks that soft and hard agree on
feasible states. If the softened solve fails too, or returns anything non-finite, the
fallback u = ũ_t + K (x_t - x̃_t) is applied. Both events are counted
(``soft_steps``, ``fallback_steps``); no exception escapes ``step``.

Backends
--------
The problem is modelled once in cvxpy with Parameters (x_t, x̃, ũ) and is DPP. Its Clarabel
data (P, A, cones) do not depend on the parameters, and its (q, b) are affine in them.
``backend="cvxpy"`` calls ``problem.solve`` each step. ``backend="direct"`` (default) extracts,
once, the affine maps parameters -> (q, b) from cvxpy's compiled parameter program (probing
``ParamConicProg.apply_parameters`` at the unit vectors, checked against
``Problem.get_problem_data`` at a random point), creates one Clarabel solver per problem, and
each step only evaluates the maps, calls ``solver.update(q=, b=)`` and ``solver.solve()``.
Both use the same Clarabel settings; a test checks that they agree to 1e-6.
"""

from __future__ import annotations

import dataclasses
import functools
import time
from dataclasses import dataclass

import clarabel
import cvxpy as cp
import numpy as np
import scipy.linalg
import scipy.sparse as sp

from common.mpc_status import MpcStatus
from onboard.mpc_params import MpcParams
from onboard.nominal_model import INPUT_DIM, STATE_DIM
from onboard.reference_layer import ReferenceTrajectory
from onboard.sets import TubeSets, build_tube_sets

BACKENDS = ("direct", "cvxpy")


@dataclass(frozen=True)
class MpcStep:
    """Result of one outer step."""

    input_ne_m_s2: np.ndarray  # (2,) applied acceleration u_t of (26)
    nominal_states: np.ndarray  # (N+1, 4) x̂_{t..t+N}
    nominal_inputs: np.ndarray  # (N, 2) û_{t..t+N-1}
    status: MpcStatus
    solve_time_s: float  # wall time of this call (parameter update, solves, control law)


@dataclass
class _Program:
    """One cvxpy problem (hard or soft) and its direct-solver counterpart."""

    problem: cp.Problem
    dx: cp.Variable  # x̂ - x̃, stacked (N+1)*4
    du: cp.Variable  # û - ũ, stacked N*2
    x_now: cp.Parameter
    x_ref: cp.Parameter
    u_ref: cp.Parameter
    # direct path
    solver: clarabel.DefaultSolver | None = None
    q0: np.ndarray | None = None
    q_map: np.ndarray | None = None
    b0: np.ndarray | None = None
    b_map: sp.csr_matrix | None = None
    x_offset: int = 0
    u_offset: int = 0
    p_upper: sp.csc_matrix | None = None
    a_mat: sp.csc_matrix | None = None
    cones: list | None = None


@functools.lru_cache(maxsize=16)
def _cached_sets(params: MpcParams) -> TubeSets:
    return build_tube_sets(params)


# Compiled direct-backend data by MpcParams: every UAV of a fleet has the same problem, so the
# cvxpy compilation and the probing of its parameter maps are done once per process.
_COMPILED: dict[MpcParams, tuple[_Program, _Program]] = {}


def _clarabel_settings(params: MpcParams) -> dict[str, object]:
    # presolve off: it could drop rows and would forbid solver.update(). Iterative refinement
    # off: it doubles the time per iteration here and changes solutions by ~1e-8.
    return {
        "max_iter": params.solver_max_iter,
        "presolve_enable": False,
        "iterative_refinement_enable": False,
        "verbose": False,
    }


class TubeMpc:
    """The tube MPC of one UAV. ``step(x, reference)`` every Δt; never raises."""

    def __init__(
        self, params: MpcParams, *, backend: str = "direct", sets: TubeSets | None = None
    ) -> None:
        if backend not in BACKENDS:
            raise ValueError(f"backend = {backend!r} is not one of {BACKENDS}")
        self.params = params
        self.backend = backend
        self.sets = sets if sets is not None else _cached_sets(params)
        self.horizon = params.horizon
        self.soft_steps = 0
        self.fallback_steps = 0
        self._settings = _clarabel_settings(params)
        cached = _COMPILED.get(params) if backend == "direct" and sets is None else None
        if cached is not None:  # same parameters: reuse the model, give this UAV its own solvers
            self.hard, self.soft = (dataclasses.replace(p) for p in cached)
            for prog in (self.hard, self.soft):
                prog.solver = self._new_solver(prog)
            return
        self.hard = self._build(soft=False)
        self.soft = self._build(soft=True)
        if backend == "direct":
            for prog in (self.hard, self.soft):
                self._compile_direct(prog)
            if sets is None:
                _COMPILED[params] = (self.hard, self.soft)

    # -----------------------------------------------------------------------------------------
    # Model
    # -----------------------------------------------------------------------------------------
    @property
    def problem(self) -> cp.Problem:
        """The hard problem (21)-(22)."""
        return self.hard.problem

    @property
    def soft_problem(self) -> cp.Problem:
        return self.soft.problem

    def _build(self, *, soft: bool) -> _Program:
        st = self.sets
        n, m, N = STATE_DIM, INPUT_DIM, self.horizon
        a, b, c = st.model.a, st.model.b, st.model.c
        # Decision variables are the deviations from the reference, δx = x̂ - x̃, δu = û - ũ:
        # the cost (21) is then parameter-free and its optimal value small, so the solver's
        # tolerances act on the deviations (with x̂ itself they would be relative to |x̃|² ~ 1e4).
        dx = cp.Variable((N + 1) * n, name="dx_hat")
        du = cp.Variable(N * m, name="du_hat")
        x_now = cp.Parameter(n, name="x_now", value=np.zeros(n))
        x_ref = cp.Parameter((N + 1) * n, name="x_ref", value=np.zeros((N + 1) * n))
        u_ref = cp.Parameter(N * m, name="u_ref", value=np.zeros(N * m))

        q_bar = sp.csc_matrix(scipy.linalg.block_diag(*([st.q] * N + [st.p])))
        r_bar = sp.csc_matrix(scipy.linalg.block_diag(*([st.r] * N)))
        cost = cp.quad_form(dx, q_bar, assume_PSD=True) + cp.quad_form(du, r_bar, assume_PSD=True)

        # (22a) for x̂ = x̃ + δx, û = ũ + δu, as one sparse equality E_x x̂ + E_u û = 0 with
        # E_x x̂ = [x̂_{j+1} - A x̂_j]_j and E_u û = [-B û_j]_j. Its right-hand side is zero
        # when the reference is consistent with the model (both layers make it so).
        e_x = sp.kron(sp.eye(N, N + 1, k=1), sp.eye(n)) - sp.kron(sp.eye(N, N + 1), a)
        e_u = -sp.kron(sp.eye(N), b)
        constraints = [e_x @ dx + e_u @ du == -(e_x @ x_ref + e_u @ u_ref)]

        eps_h = st.epsilon.polytope
        inner = list(range(1, N - 1))  # j = 1..N-2
        select = sp.eye(N + 1, format="csr")[inner] if inner else None
        penalty = 0.0
        rho = self.params.soft_penalty

        def soft_rows(k: int) -> cp.Expression | float:
            nonlocal penalty
            if not soft:
                return 0.0
            s = cp.Variable(k, nonneg=True)
            penalty = penalty + rho * cp.sum(s)
            return s

        def soft_scalar() -> cp.Expression | float:
            nonlocal penalty
            if not soft:
                return 0.0
            s = cp.Variable(nonneg=True)
            penalty = penalty + rho * s
            return s

        # (22c): H_ε (x_t - x̂_t) <= h_ε.
        constraints.append(eps_h.H @ (x_now - x_ref[:n] - dx[:n]) <= eps_h.h + soft_scalar())
        if select is not None:
            # (22b): H_X̂ x̂_j <= h_X̂, j = 1..N-2.
            hb = sp.kron(select, sp.csr_matrix(st.x_hat.H))
            rhs_b = np.tile(st.x_hat.h, len(inner))
            constraints.append(hb @ (dx + x_ref) <= rhs_b + soft_rows(hb.shape[0]))
            # (22d): H_Δ C (x̂_j - x̃_j) <= h_Δ, j = 1..N-2.
            hd = sp.kron(select, sp.csr_matrix(st.delta_z.H @ c))
            rhs_d = np.tile(st.delta_z.h, len(inner))
            constraints.append(hd @ dx <= rhs_d + soft_rows(hd.shape[0]))
        # (22e), our reading: H_ε (x̂_N - x̃_N) <= κ h_ε.
        term = st.terminal
        constraints.append(term.H @ dx[N * n :] <= term.h + soft_scalar())
        problem = cp.Problem(cp.Minimize(cost + penalty), constraints)
        return _Program(problem, dx, du, x_now, x_ref, u_ref)

    def _compile_direct(self, prog: _Program) -> None:
        data, _chain, inverse = prog.problem.get_problem_data(cp.CLARABEL)
        param_prob = data["param_prob"]
        params = [prog.x_now, prog.x_ref, prog.u_ref]
        sizes = [p.size for p in params]
        total = sum(sizes)

        def evaluate(vec: np.ndarray) -> tuple[sp.spmatrix, np.ndarray, sp.spmatrix, np.ndarray]:
            values, at = {}, 0
            for p, k in zip(params, sizes, strict=True):
                values[p.id] = vec[at : at + k]
                at += k
            P, q, _d, A, b = param_prob.apply_parameters(values, quad_obj=True)
            return P, np.asarray(q, dtype=float), -A, np.asarray(b, dtype=float)

        P0, q0, A0, b0 = evaluate(np.zeros(total))
        q_cols, b_cols = [], []
        for i in range(total):
            unit = np.zeros(total)
            unit[i] = 1.0
            P_i, q_i, A_i, b_i = evaluate(unit)
            if abs(P_i - P0).max() > 0.0 or abs(A_i - A0).max() > 0.0:
                raise RuntimeError("the MPC's P or A depend on the parameters; not DPP-affine")
            q_cols.append(q_i - q0)
            b_cols.append(b_i - b0)
        q_map = np.column_stack(q_cols)
        b_map = sp.csr_matrix(np.column_stack(b_cols))
        # Check the affine maps against cvxpy's public path at a random parameter point.
        rng = np.random.default_rng(0)
        probe = rng.standard_normal(total)
        at = 0
        for p, k in zip(params, sizes, strict=True):
            p.value = probe[at : at + k]
            at += k
        check, _, _ = prog.problem.get_problem_data(cp.CLARABEL)
        if not (
            np.allclose(check["c"], q0 + q_map @ probe, rtol=1e-12, atol=1e-9)
            and np.allclose(check["b"], b0 + b_map @ probe, rtol=1e-12, atol=1e-9)
        ):
            raise RuntimeError("affine parameter maps disagree with cvxpy's compiled data")
        offsets = None
        for item in inverse:
            var_offsets = getattr(item, "var_offsets", None)
            if isinstance(var_offsets, dict) and prog.dx.id in var_offsets:
                offsets = var_offsets
        if offsets is None:
            raise RuntimeError("cannot locate the MPC variables in cvxpy's compiled data")
        dims = data["dims"]
        cones = []
        if dims.zero:
            cones.append(clarabel.ZeroConeT(dims.zero))
        if dims.nonneg:
            cones.append(clarabel.NonnegativeConeT(dims.nonneg))
        if dims.soc or dims.exp or dims.psd or dims.p3d:
            raise RuntimeError("the MPC compiled to cones other than zero and nonnegative")
        prog.p_upper = sp.triu(P0).tocsc()
        prog.a_mat = sp.csc_matrix(A0)
        prog.cones = cones
        # With deviation variables the cost is parameter-free and q_map vanishes: then only b
        # is updated each step.
        prog.q0, prog.b0, prog.b_map = q0, b0, b_map
        prog.solver = self._new_solver(prog)
        prog.q_map = q_map if np.any(q_map != 0.0) else None
        prog.x_offset = int(offsets[prog.dx.id])
        prog.u_offset = int(offsets[prog.du.id])

    def _new_solver(self, prog: _Program) -> clarabel.DefaultSolver:
        settings = clarabel.DefaultSettings()
        for key, value in self._settings.items():
            setattr(settings, key, value)
        return clarabel.DefaultSolver(prog.p_upper, prog.q0, prog.a_mat, prog.b0, prog.cones,
                                      settings)

    # -----------------------------------------------------------------------------------------
    # Solving
    # -----------------------------------------------------------------------------------------
    def _solve(
        self, prog: _Program, x: np.ndarray, x_ref: np.ndarray, u_ref: np.ndarray
    ) -> tuple[np.ndarray, np.ndarray] | None:
        """(x̂ (N+1, 4), û (N, 2)) or None when the problem is not solved."""
        N, n, m = self.horizon, STATE_DIM, INPUT_DIM
        if self.backend == "direct":
            vec = np.concatenate([x, x_ref, u_ref])
            if prog.q_map is None:
                prog.solver.update(b=prog.b0 + prog.b_map @ vec)
            else:
                prog.solver.update(q=prog.q0 + prog.q_map @ vec, b=prog.b0 + prog.b_map @ vec)
            sol = prog.solver.solve()
            if sol.status not in (clarabel.SolverStatus.Solved, clarabel.SolverStatus.AlmostSolved):
                return None
            z = np.asarray(sol.x)
            xs = z[prog.x_offset : prog.x_offset + (N + 1) * n]
            us = z[prog.u_offset : prog.u_offset + N * m]
        else:
            prog.x_now.value = x
            prog.x_ref.value = x_ref
            prog.u_ref.value = u_ref
            prog.problem.solve(solver=cp.CLARABEL, **self._settings)
            if prog.problem.status not in (cp.OPTIMAL, cp.OPTIMAL_INACCURATE):
                return None
            xs, us = prog.dx.value, prog.du.value
        if xs is None or us is None or not (np.all(np.isfinite(xs)) and np.all(np.isfinite(us))):
            return None
        return np.reshape(xs + x_ref, (N + 1, n)), np.reshape(us + u_ref, (N, m))

    def step(self, x_ne: np.ndarray, reference: ReferenceTrajectory) -> MpcStep:
        """One outer step: solve (21)-(22) (or the softened problem), apply (26)."""
        t0 = time.perf_counter()
        k = self.sets.k
        try:
            x = np.asarray(x_ne, dtype=float).reshape(STATE_DIM)
            x_ref_m = np.asarray(reference.states, dtype=float).reshape(self.horizon + 1, STATE_DIM)
            u_ref_m = np.asarray(reference.inputs, dtype=float).reshape(self.horizon, INPUT_DIM)
        except Exception:  # noqa: BLE001 - malformed input: fall back, do not raise
            self.fallback_steps += 1
            n1, n2 = self.horizon + 1, self.horizon
            return MpcStep(
                np.zeros(INPUT_DIM),
                np.zeros((n1, STATE_DIM)),
                np.zeros((n2, INPUT_DIM)),
                MpcStatus.FALLBACK,
                time.perf_counter() - t0,
            )
        finite = bool(np.all(np.isfinite(x)) and np.all(np.isfinite(x_ref_m)))
        finite = finite and bool(np.all(np.isfinite(u_ref_m)))
        if finite:
            x_ref, u_ref = x_ref_m.reshape(-1), u_ref_m.reshape(-1)
            for prog, status in ((self.hard, MpcStatus.OPTIMAL), (self.soft, MpcStatus.SOFT)):
                try:
                    result = self._solve(prog, x, x_ref, u_ref)
                except Exception:  # noqa: BLE001 - a solver error must not stop the vehicle
                    result = None
                if result is not None:
                    xs, us = result
                    u = us[0] + k @ (x - xs[0])
                    if np.all(np.isfinite(u)):
                        if status is MpcStatus.SOFT:
                            self.soft_steps += 1
                        return MpcStep(u, xs, us, status, time.perf_counter() - t0)
        # Fallback: the auxiliary law on the reference, u = ũ_t + K (x_t - x̃_t).
        self.fallback_steps += 1
        u = u_ref_m[0] + k @ (x - x_ref_m[0])
        if not np.all(np.isfinite(u)):
            u = u_ref_m[0] if np.all(np.isfinite(u_ref_m[0])) else np.zeros(INPUT_DIM)
        return MpcStep(
            np.asarray(u, dtype=float),
            x_ref_m.copy(),
            u_ref_m.copy(),
            MpcStatus.FALLBACK,
            time.perf_counter() - t0,
        )
