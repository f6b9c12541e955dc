"""Tube MPC: closed forms with inactive constraints, active constraints, backends, softening,
fallback and the tube invariance that the method is for."""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest

from common.mpc_status import MpcStatus
from onboard.bench_control import bench_mpc, waypoint_buffer
from onboard.mpc_params import MpcParams
from onboard.nominal_model import NominalModel
from onboard.reference_layer import ReferenceLayer, ReferenceTrajectory
from onboard.sets import build_tube_sets
from onboard.tube_mpc import TubeMpc

DT = 0.5
N = 10
MODEL = NominalModel.from_dt(DT)
PARAMS = MpcParams()


@pytest.fixture(scope="module")
def mpc_direct():
    return TubeMpc(PARAMS)


@pytest.fixture(scope="module")
def mpc_cvxpy():
    return TubeMpc(PARAMS, backend="cvxpy")


def consistent_reference(x0: np.ndarray, inputs: np.ndarray) -> ReferenceTrajectory:
    states = [np.asarray(x0, dtype=float)]
    for u in inputs:
        states.append(MODEL.step(states[-1], u))
    return ReferenceTrajectory(np.array(states), np.asarray(inputs, dtype=float))


def lq_tracking_batch(sets, x0, x_ref, u_ref):
    """Unconstrained finite-horizon LQ tracking with x̂_0 = x0, by batch least squares."""
    a, b = sets.model.a, sets.model.b
    phi = np.zeros(((N + 1) * 4, 4))
    gamma = np.zeros(((N + 1) * 4, N * 2))
    power = np.eye(4)
    for j in range(N + 1):
        phi[4 * j : 4 * j + 4] = power
        for i in range(j):
            gamma[4 * j : 4 * j + 4, 2 * i : 2 * i + 2] = np.linalg.matrix_power(a, j - 1 - i) @ b
        power = a @ power
    weights = [sets.q] * N + [sets.p]
    w_x = np.zeros(((N + 1) * 4, (N + 1) * 4))
    for j, w in enumerate(weights):
        w_x[4 * j : 4 * j + 4, 4 * j : 4 * j + 4] = np.linalg.cholesky(w).T
    w_u = np.kron(np.eye(N), np.linalg.cholesky(sets.r).T)
    lhs = np.vstack([w_x @ gamma, w_u])
    rhs = np.concatenate([w_x @ (x_ref.ravel() - phi @ x0), w_u @ u_ref.ravel()])
    u, *_ = np.linalg.lstsq(lhs, rhs, rcond=None)
    return u.reshape(N, 2)


def unconstrained_sets(pin: bool):
    """Every constraint made inactive; with ``pin`` the tube (22c) is shrunk to pin x̂_t = x_t."""
    params = MpcParams(
        state_lower=(-1e6,) * 4,
        state_upper=(1e6,) * 4,
        delta_z_half_width_m=(1e5, 1e5),
    )
    sets = build_tube_sets(params)
    if pin:
        eps = dataclasses.replace(sets.epsilon, polytope=sets.epsilon.polytope.scaled(1e-10))
        sets = dataclasses.replace(sets, epsilon=eps)
    return params, sets


def test_problems_are_dpp(mpc_direct):
    assert mpc_direct.problem.is_dpp()
    assert mpc_direct.soft_problem.is_dpp()


@pytest.mark.parametrize("backend", ["direct", "cvxpy"])
def test_inactive_constraints_give_the_lq_tracking_solution(backend):
    params, sets = unconstrained_sets(pin=True)
    mpc = TubeMpc(params, backend=backend, sets=sets)
    rng = np.random.default_rng(11)
    for _ in range(5):
        x0 = rng.normal([50.0, 1.0, 50.0, -1.0], [3.0, 1.0, 3.0, 1.0])
        # An arbitrary (inconsistent) reference: the closed form does not need consistency.
        x_ref = rng.normal([50.0, 0.0, 50.0, 0.0], [5.0, 2.0, 5.0, 2.0], (N + 1, 4))
        u_ref = rng.normal(0.0, 1.0, (N, 2))
        step = mpc.step(x0, ReferenceTrajectory(x_ref, u_ref))
        assert step.status == MpcStatus.OPTIMAL
        expected = lq_tracking_batch(sets, x0, x_ref, u_ref)
        np.testing.assert_allclose(step.nominal_inputs, expected, atol=1e-6)
        np.testing.assert_allclose(step.input_ne_m_s2, expected[0], atol=1e-6)


def test_inactive_constraints_and_consistent_reference_give_the_lq_law(mpc_direct):
    """With P of (25) the finite horizon is the infinite one: u_t = ũ_t + K (x_t - x̃_t)."""
    params, sets = unconstrained_sets(pin=True)
    mpc = TubeMpc(params, sets=sets)
    rng = np.random.default_rng(12)
    for _ in range(5):
        x0 = rng.normal([50.0, 0.0, 50.0, 0.0], [3.0, 1.0, 3.0, 1.0])
        ref = consistent_reference([50.0, 1.0, 50.0, 0.5], rng.normal(0.0, 0.5, (N, 2)))
        step = mpc.step(x0, ref)
        expected = ref.inputs[0] + sets.k @ (x0 - ref.states[0])
        np.testing.assert_allclose(step.input_ne_m_s2, expected, atol=1e-6)


def test_unpinned_tube_start_uses_the_tube():
    """With the real ε and a state inside x̃_t ⊕ ε, x̂ = x̃ is optimal (zero cost): the applied
    input is the LQ tube law around the reference."""
    params, sets = unconstrained_sets(pin=False)
    mpc = TubeMpc(params, sets=sets)
    ref = consistent_reference([50.0, 1.0, 50.0, 0.5], np.full((N, 2), 0.2))
    x0 = ref.states[0] + 0.5 * np.array([0.4, 0.09, -0.4, -0.09]) * 0.5
    assert sets.epsilon.contains(x0 - ref.states[0])
    step = mpc.step(x0, ref)
    np.testing.assert_allclose(step.nominal_states, ref.states, atol=1e-6)
    np.testing.assert_allclose(
        step.input_ne_m_s2, ref.inputs[0] + sets.k @ (x0 - ref.states[0]), atol=1e-6
    )


def test_velocity_constraint_holds_and_is_active():
    params = MpcParams(delta_z_half_width_m=(1e3, 1e3))
    mpc = TubeMpc(params)
    v_max = mpc.sets.x_hat.h[1]  # upper bound of north velocity in X̂
    ref = consistent_reference([20.0, 6.0, 50.0, 0.0], np.zeros((N, 2)))  # 6 m/s > 5 m/s
    step = mpc.step(ref.states[0], ref)
    assert step.status == MpcStatus.OPTIMAL
    v = step.nominal_states[1 : N - 1, 1]
    assert np.all(v <= v_max + 1e-7)
    assert np.max(v) == pytest.approx(v_max, abs=1e-5)
    assert v_max == pytest.approx(5.0 - mpc.sets.epsilon.half_widths()[1])


def test_position_constraint_holds_and_is_active():
    params = MpcParams(delta_z_half_width_m=(1e3, 1e3))
    mpc = TubeMpc(params)
    p_min = -mpc.sets.x_hat.h[4]  # lower bound of north position in X̂
    ref = consistent_reference([-1.0, 0.0, 50.0, 0.0], np.zeros((N, 2)))  # outside X
    step = mpc.step(np.array([1.0, 0.0, 50.0, 0.0]), ref)
    assert step.status == MpcStatus.OPTIMAL
    p = step.nominal_states[1 : N - 1, 0]
    assert np.all(p >= p_min - 1e-7)
    assert np.min(p) == pytest.approx(p_min, abs=1e-5)


def test_delta_z_constraint_holds_and_is_active(mpc_direct):
    ref = consistent_reference([50.0, 1.0, 50.0, 0.0], np.zeros((N, 2)))
    x0 = ref.states[0] + np.array([0.8, 0.1, -0.6, 0.0])  # outside x̃_t ⊕ ε
    step = mpc_direct.step(x0, ref)
    assert step.status == MpcStatus.OPTIMAL
    dev = np.abs(step.nominal_states[1 : N - 1, [0, 2]] - ref.states[1 : N - 1, [0, 2]])
    assert np.all(dev <= 1e-3 + 1e-7)
    assert np.max(dev) == pytest.approx(1e-3, abs=1e-6)
    assert mpc_direct.sets.epsilon.contains(x0 - step.nominal_states[0], tol=1e-7)


def closed_loop(mpc, n_steps, *, x0=None, seed=0, buffer=None, disturb=True, other=None):
    """Nominal model + disturbances in W, square way-points. Returns per-step records."""
    rng = np.random.default_rng(seed)
    layer = ReferenceLayer(mpc.params)
    start = np.array([5.0, 0.0, 5.0, 0.0])
    layer.reset(start)
    x = start.copy() if x0 is None else np.asarray(x0, dtype=float)
    half = np.asarray(mpc.params.w_half_width)
    records = []
    for k in range(n_steps):
        w_buf = waypoint_buffer(k * DT, N, DT) if buffer is None else buffer(k)
        ref = layer.step(w_buf)
        step = mpc.step(x, ref)
        other_step = other.step(x, ref) if other is not None else None
        w = rng.uniform(-half, half) if disturb else np.zeros(4)
        if disturb and rng.random() < 0.2:
            w = half * rng.choice([-1.0, 1.0], 4)  # vertices of W
        x_next = MODEL.step(x, step.input_ne_m_s2, w)
        records.append((x, ref, step, other_step, w_buf, x_next))
        x = x_next
    return records


def test_direct_and_cvxpy_backends_agree(mpc_direct, mpc_cvxpy):
    records = closed_loop(mpc_direct, 200, other=mpc_cvxpy, seed=3)
    # Start off the tube as well, so the softened problem is compared too.
    records += closed_loop(mpc_direct, 10, x0=[5.0, 4.0, 8.0, 0.0], other=mpc_cvxpy, seed=4)
    statuses = set()
    for _, _, a, b, _, _ in records:
        assert a.status == b.status
        statuses.add(a.status)
        np.testing.assert_allclose(a.input_ne_m_s2, b.input_ne_m_s2, atol=1e-6)
        np.testing.assert_allclose(a.nominal_states, b.nominal_states, atol=1e-6)
    assert statuses == {MpcStatus.OPTIMAL, MpcStatus.SOFT}


@pytest.mark.parametrize(
    "x0",
    [[5.0, 8.0, 5.0, 0.0], [8.0, 0.0, 5.0, 0.0], [5.0, -3.0, 7.0, 3.0]],
    ids=["8 m/s", "3 m", "mixed"],
)
def test_infeasible_start_is_flown_out_of_with_soft_steps(x0):
    mpc = TubeMpc(PARAMS)
    records = closed_loop(mpc, 60, x0=x0, seed=5)
    statuses = [r[2].status for r in records]
    assert statuses[0] == MpcStatus.SOFT
    assert mpc.soft_steps == statuses.count(MpcStatus.SOFT) >= 1
    assert mpc.fallback_steps == 0
    first_optimal = statuses.index(MpcStatus.OPTIMAL)
    assert all(s == MpcStatus.OPTIMAL for s in statuses[first_optimal:])
    # Converged: back inside the tube around the reference, and near the way-points.
    for x, _ref, step, _, w_buf, _ in records[-20:]:
        assert mpc.sets.epsilon.contains(x - step.nominal_states[0], tol=1e-7)
        assert np.linalg.norm(x[[0, 2]] - w_buf[0]) < 0.65
    print(f"start {x0}: {mpc.soft_steps} soft step(s), then optimal")


def mpc_cost(sets, xs, us, ref):
    dx, du = xs - ref.states, us - ref.inputs
    stage = np.einsum("ji,ik,jk->", dx[:N], sets.q, dx[:N]) + np.einsum(
        "ji,ik,jk->", du, sets.r, du
    )
    return float(stage + dx[N] @ sets.p @ dx[N])


def hard_violation(sets, x, xs, ref):
    inner = slice(1, N - 1)
    v_c = np.max(sets.epsilon.polytope.H @ (x - xs[0]) - sets.epsilon.polytope.h)
    v_b = np.max(xs[inner] @ sets.x_hat.H.T - sets.x_hat.h)
    v_d = np.max(np.abs(xs[inner][:, [0, 2]] - ref.states[inner][:, [0, 2]])) - 1e-3
    v_e = np.max(sets.terminal.H @ (xs[N] - ref.states[N]) - sets.terminal.h)
    return max(v_c, v_b, v_d, v_e)


def test_softened_problem_is_exact_on_feasible_states(mpc_direct):
    """Exact penalty: where the hard problem is feasible, the softened problem's solution
    satisfies the hard constraints and attains the hard optimum; a too small ρ does not."""
    sets = mpc_direct.sets
    rng = np.random.default_rng(8)
    ref = consistent_reference([50.0, 1.5, 50.0, -0.5], rng.normal(0.0, 0.3, (N, 2)))
    xr, ur = ref.states.ravel(), ref.inputs.ravel()
    weak = TubeMpc(MpcParams(soft_penalty=10.0))
    compared, worst_weak = 0, 0.0
    for _ in range(40):
        x = ref.states[0] + rng.uniform(-1.0, 1.0, 4) * [0.6, 0.3, 0.6, 0.3]
        hard = mpc_direct._solve(mpc_direct.hard, x, xr, ur)
        if hard is None:
            continue
        soft = mpc_direct._solve(mpc_direct.soft, x, xr, ur)
        compared += 1
        assert hard_violation(sets, x, soft[0], ref) < 1e-6
        c_hard, c_soft = mpc_cost(sets, *hard, ref), mpc_cost(sets, *soft, ref)
        assert c_soft == pytest.approx(c_hard, rel=1e-6, abs=1e-7)
        np.testing.assert_allclose(soft[1][0], hard[1][0], atol=1e-4)
        soft_weak = weak._solve(weak.soft, x, xr, ur)
        worst_weak = max(worst_weak, hard_violation(sets, x, soft_weak[0], ref))
    assert compared >= 30
    assert worst_weak > 1e-3  # ρ = 10 is below the multipliers: constraints are given up


def test_fallback_when_the_solver_fails():
    mpc = TubeMpc(MpcParams(solver_max_iter=5))  # too few iterations for either problem
    ref = consistent_reference([50.0, 1.0, 50.0, 0.0], np.full((N, 2), 0.1))
    x = ref.states[0] + np.array([0.3, 0.05, -0.2, 0.0])
    step = mpc.step(x, ref)
    assert step.status == MpcStatus.FALLBACK and mpc.fallback_steps == 1
    np.testing.assert_allclose(step.input_ne_m_s2, ref.inputs[0] + mpc.sets.k @ (x - ref.states[0]))
    # Garbage in: no exception, a finite input, counted.
    bad = mpc.step(np.array([np.nan, 0.0, 0.0, 0.0]), ref)
    assert bad.status == MpcStatus.FALLBACK and np.all(np.isfinite(bad.input_ne_m_s2))
    wrong = mpc.step(np.zeros(3), ref)
    assert wrong.status == MpcStatus.FALLBACK and np.all(np.isfinite(wrong.input_ne_m_s2))
    assert mpc.fallback_steps == 3


@pytest.mark.parametrize("facets", [48, 0], ids=["polygon-48", "exact"])
def test_tube_invariance_in_closed_loop(facets):
    """Nominal model + disturbances in W: x_t ∈ x̂_t ⊕ ε at every step, and the next state lies
    in the tube around the predicted nominal state, x_{t+1} ∈ x̂_{t+1|t} ⊕ ε (this one is not a
    constraint of the solver: it is (26) and the RPI property at work)."""
    mpc = TubeMpc(MpcParams(rpi_facets_per_axis=facets))
    eps = mpc.sets.epsilon
    records = closed_loop(mpc, 300, seed=9)
    errors = []
    for x, _, step, _, w_buf, x_next in records:
        assert step.status == MpcStatus.OPTIMAL
        assert eps.contains(x - step.nominal_states[0], tol=1e-7)
        assert eps.contains(x_next - step.nominal_states[1], tol=1e-7)
        errors.append(np.linalg.norm(x[[0, 2]] - w_buf[0]))
    print(
        f"square at 2 m/s with w in W: error vs way-points mean {np.mean(errors):.3f} m, max {np.max(errors):.3f} m"
    )
    assert np.max(errors) < 0.45 + 0.36  # tube radius (position) + the reference's corner error


def test_bench_reports_the_contract():
    result = bench_mpc(30)
    assert set(result) == {"mpc_step_ms", "reference_step_ms"}
    for key in result:
        assert set(result[key]) == {"median", "p99"}
        assert 0.0 < result[key]["median"] <= result[key]["p99"]
