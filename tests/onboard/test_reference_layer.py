"""Reference layer: consistency with the model, zero steady error on ramps, the paper's lag."""

from __future__ import annotations

import numpy as np
import pytest

from common.mpc_status import MpcStatus
from onboard.bench_control import waypoint_buffer
from onboard.mpc_params import MpcParams
from onboard.nominal_model import NominalModel
from onboard.reference_layer import ReferenceLayer, feedforward
from onboard.tube_mpc import TubeMpc

DT = 0.5
N = 10
MODEL = NominalModel.from_dt(DT)


def ramp(t_s: float, speed_m_s: float = 2.0, start_s: float = 5.0) -> np.ndarray:
    """Hover at (5, 5) until start_s, then 2 m/s along the diagonal north-east."""
    s = speed_m_s * max(t_s - start_s, 0.0) / np.sqrt(2.0)
    return np.array([5.0 + s, 5.0 + s])


def ramp_buffer(k: int) -> np.ndarray:
    return np.array([ramp((k + j) * DT) for j in range(N)])


def run_layer(mode: str, n_steps: int, buffer=ramp_buffer):
    layer = ReferenceLayer(MpcParams(reference_layer=mode))
    layer.reset(np.array([5.0, 0.0, 5.0, 0.0]))
    trajectories, buffers = [], []
    for k in range(n_steps):
        w = buffer(k)
        trajectories.append(layer.step(w))
        buffers.append(w)
    return trajectories, buffers


@pytest.mark.parametrize("mode", ["feedforward", "paper"])
def test_reference_is_consistent_with_the_model_and_continuous(mode):
    trajectories, _ = run_layer(mode, 60)
    for traj in trajectories:
        assert traj.states.shape == (N + 1, 4) and traj.inputs.shape == (N, 2)
        predicted = traj.states[:-1] @ MODEL.a.T + traj.inputs @ MODEL.b.T
        np.testing.assert_allclose(traj.states[1:], predicted, atol=1e-10)
    # Continuous across steps: x̃_t of one call is x̃_{t+1} of the previous one.
    for prev, nxt in zip(trajectories, trajectories[1:], strict=False):
        np.testing.assert_allclose(nxt.states[0], prev.states[1], atol=1e-12)


def test_feedforward_has_no_steady_error_on_a_ramp():
    trajectories, buffers = run_layer("feedforward", 120)
    errors = [
        np.max(np.linalg.norm(t.states[:N, [0, 2]] - w, axis=1))
        for t, w in zip(trajectories, buffers, strict=True)
    ]
    settled = max(errors[60:])  # 30 s after the ramp started
    print(f"feedforward: steady error on the 2 m/s ramp {settled:.2e} m (whole horizon)")
    assert settled < 0.01
    # And the reference velocity is the way-points' velocity.
    v = trajectories[-1].states[0, [1, 3]]
    np.testing.assert_allclose(v, [np.sqrt(2.0), np.sqrt(2.0)], atol=1e-6)


def test_paper_layer_lags_the_ramp_by_a_constant_error():
    trajectories, buffers = run_layer("paper", 240)
    lag = [
        np.linalg.norm(t.states[0, [0, 2]] - w[0])
        for t, w in zip(trajectories, buffers, strict=True)
    ]
    print(f"paper layer (19)-(20): steady lag on the 2 m/s ramp {lag[-1]:.2f} m")
    assert lag[-1] > 1.0  # the documented defect (measured ≈ 11.4 m)
    assert abs(lag[-1] - lag[-40]) < 0.01  # constant: a type-1 servo on a ramp


def test_paper_layer_reset_is_bumpless():
    layer = ReferenceLayer(MpcParams(reference_layer="paper"))
    x0 = np.array([50.0, 0.0, 40.0, 0.0])
    layer.reset(x0)
    for _ in range(20):
        traj = layer.step(np.tile([50.0, 40.0], (N, 1)))
        np.testing.assert_allclose(traj.inputs, 0.0, atol=1e-9)
        np.testing.assert_allclose(traj.states, np.tile(x0, (N + 1, 1)), atol=1e-9)


def test_feedforward_rule_is_exact_for_constant_acceleration():
    t = DT * np.arange(N)
    accel = np.array([0.8, -0.3])
    v0 = np.array([1.0, 2.0])
    p = np.array([3.0, 4.0]) + np.outer(t, v0) + 0.5 * np.outer(t * t, accel)
    p_prev = np.array([3.0, 4.0]) - DT * v0 + 0.5 * DT * DT * accel
    states, acc = feedforward(p, p_prev, DT)
    # Exact wherever the central differences use way-points only (j <= N-2; past the buffer
    # the extrapolation is at constant velocity, so the last accelerations fade to zero).
    np.testing.assert_allclose(acc[: N - 2], np.tile(accel, (N - 2, 1)), atol=1e-12)
    np.testing.assert_allclose(
        states[: N - 1, [1, 3]], v0 + np.outer(t[: N - 1], accel), atol=1e-12
    )
    np.testing.assert_allclose(states[:N, [0, 2]], p, atol=1e-12)
    np.testing.assert_allclose(acc[-1], 0.0, atol=1e-12)
    residual = states[:-1] @ MODEL.a.T + acc @ MODEL.b.T - states[1:]
    np.testing.assert_allclose(residual[: N - 2], 0.0, atol=1e-12)


def test_feedforward_does_not_ring_where_the_literal_recursion_does():
    """At the start of the ramp (a velocity step of √2 m/s per axis) the reference velocity
    rises with a small overshoot; the recursion v_{j+1} = 2 (p_{j+1} - p_j)/Δt - v_j that
    forces positions through the way-points alternates by ±√2 m/s for ever (DESIGN.md).
    Measured by the total variation of the velocity against its net change."""
    trajectories, _ = run_layer("feedforward", 40)
    v = np.array([t.states[0, 1] for t in trajectories])
    net = abs(v[-1] - v[0])
    assert np.sum(np.abs(np.diff(v))) < 1.05 * net
    assert np.max(v) < 1.01 * np.sqrt(2.0)
    p = np.array([ramp(k * DT)[0] for k in range(40)])
    v_rec = [0.0]
    for k in range(39):
        v_rec.append(2.0 * (p[k + 1] - p[k]) / DT - v_rec[-1])
    assert np.sum(np.abs(np.diff(v_rec))) > 10.0 * net


def test_feedforward_error_in_corners_is_small():
    params = MpcParams()
    trajectories, buffers = run_layer(
        "feedforward", 200, buffer=lambda k: waypoint_buffer(k * DT, N, DT)
    )
    errors = np.array(
        [
            np.linalg.norm(t.states[0, [0, 2]] - w[0])
            for t, w in zip(trajectories, buffers, strict=True)
        ]
    )
    print(
        f"feedforward on the 20 m square: corner error max {errors.max():.3f} m, mean {errors.mean():.3f} m"
    )
    assert errors.max() < 0.5 and errors.mean() < 0.1
    assert params.reference_layer == "feedforward"


def test_closed_loop_on_the_ramp_tracks_the_way_points():
    """Nominal model + MPC + feed-forward layer, no disturbance: steady error under 1 cm."""
    params = MpcParams()
    layer = ReferenceLayer(params)
    mpc = TubeMpc(params)
    x = np.array([5.0, 0.0, 5.0, 0.0])
    layer.reset(x)
    errors = []
    for k in range(100):
        w = ramp_buffer(k)
        errors.append(np.linalg.norm(x[[0, 2]] - w[0]))
        step = mpc.step(x, layer.step(w))
        assert step.status == MpcStatus.OPTIMAL
        x = MODEL.step(x, step.input_ne_m_s2)
    print(f"closed loop on the 2 m/s ramp: steady error {max(errors[60:]):.2e} m")
    assert max(errors[60:]) < 0.01


def test_layer_refuses_bad_input():
    layer = ReferenceLayer(MpcParams())
    with pytest.raises(ValueError, match="before reset"):
        layer.step(np.zeros((N, 2)))
    layer.reset(np.zeros(4))
    with pytest.raises(ValueError, match="expected \\(10, 2\\)"):
        layer.step(np.zeros((N - 1, 2)))
    with pytest.raises(ValueError, match="finite"):
        layer.step(np.full((N, 2), np.nan))
