"""The one control loop: a bank of M runs what M single onboards run, the ramp follows the
integration rule tick by tick, the outer step runs once per instant."""

from __future__ import annotations

import threading

import numpy as np
import pytest

from common.airframe import VehicleParams
from onboard.control_loop import ControlLoop
from onboard.inner_loop import InnerLoopParams
from onboard.mpc_params import MpcParams

WAIT_S = 60.0


def _states(tick: int, n: int):
    """A made-up but smooth flight of n UAVs (NED, FRD): each drifts and tilts a little."""
    t = tick * 0.01
    i = np.arange(n)[:, None]
    pos = np.hstack([0.3 * t + i, 0.1 * np.sin(t) + 2.0 * i, np.full((n, 1), -10.0)])
    vel = np.hstack([np.full((n, 1), 0.3), 0.1 * np.cos(t) + 0 * i, np.zeros((n, 1))])
    quat = np.tile([1.0, 0.0, 0.0, 0.0], (n, 1))
    quat[:, 1] = 0.01 * np.sin(t + i[:, 0])
    quat /= np.linalg.norm(quat, axis=1, keepdims=True)
    rate = np.zeros((n, 3))
    return pos, vel, quat, rate


def _loop(n: int, first_uav: int = 0, **kw) -> ControlLoop:
    """A loop of n UAVs (first_uav, first_uav + 1, ...) with 30 s of way-points each."""
    loop = ControlLoop(MpcParams(), InnerLoopParams(), VehicleParams(), n, altitude_m=10.0, **kw)
    for i in range(n):
        u = first_uav + i
        for k in range(60):
            loop.put_waypoint(i, k * 0.5, np.array([0.5 * k + u, 2.0 * u]))
    return loop


def test_a_bank_of_two_commands_what_two_single_onboards_command_bit_for_bit():
    """The in-process runner flies M UAVs with one loop of n = M, each onboard process with
    n = 1: the same inputs give the same motor commands and the same outer steps."""
    bank, singles = _loop(2), [_loop(1, first_uav=0), _loop(1, first_uav=1)]
    outer_ticks = []
    for tick in range(160):  # 1.6 s: outer steps at 0, 0.5, 1.0, 1.5 s
        pos, vel, quat, rate = _states(tick, 2)
        out = bank.step(tick, pos, vel, quat, rate)
        if out.outer:
            outer_ticks.append(tick)
        for i, single in enumerate(singles):
            one = single.step(tick, pos[i : i + 1], vel[i : i + 1], quat[i : i + 1],
                              rate[i : i + 1])
            assert np.array_equal(one.motor_commands[0], out.motor_commands[i])
            assert np.array_equal(one.velocity_ref_ne_m_s[0], out.velocity_ref_ne_m_s[i])
            assert len(one.outer) == (1 if out.outer else 0)
            if out.outer:
                assert np.array_equal(one.outer[0].accel_ne_m_s2, out.outer[i].accel_ne_m_s2)
    assert outer_ticks == [0, 50, 100, 150]


def test_the_velocity_reference_is_the_integral_of_the_mpc_input_tick_by_tick():
    loop = _loop(1)
    pos, vel, quat, rate = _states(0, 1)
    first = loop.step(0, pos, vel, quat, rate)
    t_k, v_k, u_k = loop.outer[0].ramp
    assert t_k == 0.0 and first.outer and np.linalg.norm(u_k) > 0.01
    for tick in range(1, 50):
        out = loop.step(tick, *_states(tick, 1))
        assert not out.outer
        np.testing.assert_allclose(out.velocity_ref_ne_m_s[0], v_k + u_k * tick * 0.01,
                                   rtol=0, atol=1e-15)
        assert np.array_equal(out.accel_ne_m_s2[0], u_k)


def test_an_outer_instant_not_seen_runs_at_the_first_tick_after_it_once():
    loop = _loop(1)
    for tick in (0, 10, 49):
        loop.step(tick, *_states(tick, 1))
    late = loop.step(53, *_states(53, 1))  # ticks 50-52 never came
    assert len(late.outer) == 1 and late.outer[0].time_s == pytest.approx(0.53)
    assert not loop.step(54, *_states(54, 1)).outer


def test_a_late_background_solve_holds_the_ramp_at_its_end_not_beyond():
    """In the background, ticks are answered while the solve runs; past one outer step the old
    ramp is not extrapolated (tau clamped to Delta t)."""
    loop = _loop(1, background=True)
    try:
        loop.step(0, *_states(0, 1))
        assert loop.workers[0].wait(WAIT_S)
        _, v_k, u_k = loop.outer[0].ramp
        release = threading.Event()
        solve = loop.outer[0].outer_step

        def held(*args):
            assert release.wait(WAIT_S)
            return solve(*args)

        loop.outer[0].outer_step = held
        try:
            refs = [loop.step(tick, *_states(tick, 1)).velocity_ref_ne_m_s[0].copy()
                    for tick in (50, 60, 80)]
        finally:
            release.set()
        for r in refs:  # the solve of t = 0.5 s had not finished: tau = 0.5 s, not 0.6, 0.8
            np.testing.assert_allclose(r, v_k + u_k * 0.5, rtol=0, atol=1e-15)
        assert loop.workers[0].wait(WAIT_S)
        assert loop.outer[0].ramp[0] == pytest.approx(0.5)
        assert [r.time_s for r in loop.background_results()] == pytest.approx([0.0, 0.5])
    finally:
        loop.close()


def test_a_step_that_is_not_a_multiple_of_the_inner_step_is_refused():
    with pytest.raises(ValueError, match="mpc.dt_s = 0.505 is not a multiple of inner.dt_s"):
        ControlLoop(MpcParams(dt_s=0.505), InnerLoopParams(), VehicleParams(), altitude_m=10.0)
