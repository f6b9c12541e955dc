"""One UAV in the physics under the whole onboard stack (issue 3, items 3 and 4)."""

from __future__ import annotations

import math
from collections import Counter

import numpy as np
from closed_loop import fly_solo

from common.mpc_status import MpcStatus

SIDE_M, SPEED_M_S, RAMP_S = 20.0, 2.0, 2.0
ORIGIN = np.array([20.0, 20.0])
CORNERS = np.array([(0, 0), (SIDE_M, 0), (SIDE_M, SIDE_M), (0, SIDE_M)], dtype=float)


def _arc(t: float) -> float:
    if t < RAMP_S:  # start from rest: 1-cosine speed ramp
        return 0.5 * SPEED_M_S * (t - RAMP_S / math.pi * math.sin(math.pi * t / RAMP_S))
    return 0.5 * SPEED_M_S * RAMP_S + SPEED_M_S * (t - RAMP_S)


def square(t: float) -> np.ndarray:
    s = _arc(t) % (4 * SIDE_M)
    leg, u = int(s // SIDE_M), s % SIDE_M
    a, b = CORNERS[leg], CORNERS[(leg + 1) % 4]
    return ORIGIN + a + (b - a) * u / SIDE_M


def test_square_at_2_m_s_tracked_within_0_3_m_on_the_legs():
    run = fly_solo(square, 46.0)
    err = np.linalg.norm(run.position_ne_m - run.reference_ne_m, axis=1)
    # on a straight leg: at least 2 m (1 s) past the last corner and before the next
    along = np.array([_arc(t) % SIDE_M for t in run.time_s])
    on_leg = (along > 2.0) & (along < SIDE_M - 2.0) & (run.time_s > RAMP_S)
    assert on_leg.sum() > 40
    print(f"square: max error on legs {err[on_leg].max():.3f} m, overall {err.max():.3f} m, "
          f"altitude error {np.max(np.abs(run.altitude_m - 10.0)):.4f} m")
    assert err[on_leg].max() < 0.3
    assert np.max(np.abs(run.altitude_m - 10.0)) < 0.1
    assert Counter(run.statuses) == {MpcStatus.OPTIMAL: len(run.statuses)}
    assert run.outer.mpc.soft_steps == 0 and run.outer.mpc.fallback_steps == 0


def test_infeasible_start_is_flown_out_of_with_counted_soft_steps():
    hold = np.array([50.0, 50.0])

    def shove(t: float) -> np.ndarray:  # 30 N for 0.5 s at t = 5 s: ~10 m/s, far out of the tube
        return np.array([30.0, 10.0, 0.0]) if 5.0 <= t < 5.5 else np.zeros(3)

    run = fly_solo(lambda t: hold, 35.0, push=shove)
    err = np.linalg.norm(run.position_ne_m - run.reference_ne_m, axis=1)
    counts = Counter(run.statuses)
    print(f"infeasible start: {counts}, final error {err[-1]:.3f} m")
    assert counts[MpcStatus.SOFT] >= 1
    assert run.outer.mpc.soft_steps == counts[MpcStatus.SOFT]
    assert all(s == MpcStatus.OPTIMAL for s in run.statuses[:10])  # before the shove
    # afterwards it converges and the hard problem is feasible again
    assert err[-10:].max() < 0.1
    assert all(s == MpcStatus.OPTIMAL for s in run.statuses[-10:])


def test_a_hold_at_cruise_speed_stops_within_a_metre_and_settles_on_the_point():
    """Cruising east at 2 m/s, told to hold where it is (the ground station lost): the position
    hold brakes at most HOLD_DECEL_M_S2 (0.5 s from 2 m/s: 0.5 m, plus the inner loop's lag),
    comes back and stays; its MPC solved on for the held window throughout."""
    from onboard.control_loop import HOLD_DECEL_M_S2

    start = np.array([20.0, 20.0])

    def east(t: float) -> np.ndarray:
        return start + np.array([0.0, _arc(t)])

    run = fly_solo(east, 30.0, hold_at_s=12.0)
    after = run.time_s >= 12.0
    off = np.linalg.norm(run.position_ne_m[after] - run.hold_ne_m, axis=1)
    stop_m = SPEED_M_S ** 2 / (2 * HOLD_DECEL_M_S2)
    print(f"hold from {SPEED_M_S} m/s: worst {off.max():.3f} m past the point (braking alone "
          f"{stop_m:.2f} m), {off[-1]:.4f} m after 18 s")
    assert stop_m < off.max() < 1.0
    assert off[run.time_s[after] >= 22.0].max() < 0.05
    assert np.max(np.abs(run.altitude_m - 10.0)) < 0.1
    assert len(run.statuses) == len(run.time_s)  # the MPC ran at every instant
