"""The verdict: every failure branch of ``metrics.evaluate`` and of the mission judge, each on a
constructed series that breaks exactly one criterion (a regression that marks every run
completed, or blames the wrong thing, fails here)."""

from __future__ import annotations

import dataclasses
from types import SimpleNamespace

import numpy as np
import pytest

from common.frames import quat_from_euler
from groundstation.metrics import CompletionCriteria, Zone, evaluate
from groundstation.run_series import RunSeries
from slungload.mission import load_mission
from slungload.mission_end import MissionJudge

GOAL = np.array([100.0, 100.0])
WIRE_M = 6.0
L_M = 5.0
ALT_M = 10.0


def _hover_at_goal(n: int = 501) -> dict:
    """Four UAVs at l = 5 m around the payload, hovering over the goal, every wire taut at
    1 N, level attitude; E = 0.01 m at every outer sample. ``evaluate``'s arguments."""
    t = np.arange(n) * 0.02
    angles = np.arange(1, 5) * np.pi / 2
    uav = np.zeros((n, 4, 3))
    uav[:, :, 0] = GOAL[0] + L_M * np.cos(angles)
    uav[:, :, 1] = GOAL[1] + L_M * np.sin(angles)
    uav[:, :, 2] = -ALT_M
    load = np.zeros((n, 3))
    load[:, :2] = GOAL
    load[:, 2] = -ALT_M + np.sqrt(WIRE_M**2 - L_M**2)
    k = 21
    ref = np.tile(GOAL, (k, 1))
    series = RunSeries(
        time_s=t, uav_position_ned_m=uav, uav_quat_wxyz=np.tile([1.0, 0, 0, 0], (n, 4, 1)),
        payload_position_ned_m=load, wire_tension_n=np.ones((n, 4)),
        outer_time_s=np.arange(k) * 0.5, outer_payload_ne_m=ref + [0.01, 0.0],
        outer_reference_ne_m=ref, outer_l_m=np.full(k, L_M),
        outer_uav_reference_ne_m=uav[::25, :, :2].copy(), outer_uav_ne_m=uav[::25, :, :2].copy())
    return {
        "series": series, "wire_length_m": WIRE_M, "slack_time_s": np.zeros(4),
        "zones": [Zone((40.0, 45.5), 5.0)], "uav_radius_m": 0.3,
        "goal_ne_m": GOAL, "criteria": CompletionCriteria(), "finished": True,
        "stall_reason": None, "mpc_soft_steps": 0, "mpc_fallback_steps": 0, "wall_time_s": 1.0}


def test_a_clean_hover_at_the_goal_completes():
    m = evaluate(**_hover_at_goal())
    assert m.completed and m.failure_reason is None
    assert m.e_mean_m == pytest.approx(0.01) and m.e_max_m == pytest.approx(0.01)
    assert m.max_wire_length_error_m < 1e-12 and m.max_tilt_deg < 1e-9
    assert m.min_uav_separation_m == pytest.approx(L_M * np.sqrt(2))


def _broken(kind: str) -> dict:
    s = _hover_at_goal()
    series = s["series"]  # frozen, but its arrays are the test's to break
    if kind == "tilt":  # UAV 2 rolls 35 deg for one sample
        series.uav_quat_wxyz[250, 1] = quat_from_euler(np.radians(35.0), 0.0, 0.0)
    elif kind == "separation":  # UAV 2 comes within 0.5 m of UAV 1 for one sample
        series.uav_position_ned_m[250, 1] = series.uav_position_ned_m[250, 0] + [0.5, 0.0, 0.0]
    elif kind == "zone":  # UAV 3 inside zone 1 at t = 2 s
        series.uav_position_ned_m[100, 2, :2] = (40.0, 45.5)
    elif kind == "tension":
        series.wire_tension_n[300, 3] = 31.0
    elif kind == "time limit":
        s["finished"] = False
    elif kind == "interrupted":  # stopped by a signal: not the time limit's words
        s["finished"] = False
        s["interrupted"] = True
    elif kind == "goal":  # the run ends with the payload 2 m short
        series.payload_position_ned_m[-1, :2] = GOAL - [2.0, 0.0]
    elif kind == "stall":
        s["finished"] = False
        s["stall_reason"] = "planner stalled in a local minimum at t=40.0 s, 11.8 m from the goal"
    return s


@pytest.mark.parametrize(("kind", "reason"), [
    ("tilt", "tilt 35.0 deg over 30 deg"),
    ("separation", "UAVs came 0.50 m apart (limit 0.60 m)"),
    ("zone", "a UAV entered a no-fly zone at t=2.0 s (clearance -5.30 m)"),
    ("tension", "wire tension 31.0 N over 30 N"),
    ("time limit", "time limit 300 s reached before the goal"),
    ("interrupted", "interrupted before the goal"),
    ("goal", "payload ended 2.00 m from the goal (limit 1 m)"),
    ("stall", "planner stalled in a local minimum at t=40.0 s, 11.8 m from the goal"),
])
def test_each_broken_criterion_fails_the_run_naming_it(kind, reason):
    m = evaluate(**_broken(kind))
    assert not m.completed
    assert m.failure_reason == reason


def test_slack_is_reported_not_a_failure():
    s = _hover_at_goal()
    s["series"].wire_tension_n[100:150, 2] = 0.0  # wire 3 slack for 1 s
    s["slack_time_s"] = np.array([0.0, 0.0, 1.0, 0.0])
    m = evaluate(**s)
    assert m.completed and m.slack_time_s == [0.0, 0.0, 1.0, 0.0]


class _Source:
    """A reference that reaches the goal at outer step ``done_k`` and stays there."""

    def __init__(self, done_k: int, stall_at: np.ndarray | None = None) -> None:
        self.done_k, self.goal_ne_m, self.stall_at = done_k, GOAL, stall_at

    def reference_done(self, k: int) -> bool:
        return k >= self.done_k

    def at(self, k: int):
        load = self.stall_at if self.stall_at is not None else GOAL * min(1.0, k / self.done_k)
        return SimpleNamespace(load_ne_m=load)


def _judge(source, **completion) -> MissionJudge:
    m = load_mission("paper-obstacles")
    return MissionJudge(dataclasses.replace(
        m, completion=dataclasses.replace(m.completion, **completion)), source)


def test_the_judge_finishes_at_the_goal():
    judge = _judge(_Source(done_k=10))
    assert not judge.over(9, 4.5, GOAL - 5.0)
    assert judge.over(10, 5.0, GOAL - [0.5, 0.0])  # reference done, payload within 1 m
    assert judge.finished and judge.stall_reason is None


def test_the_judge_waits_settle_s_for_the_payload_then_ends():
    judge = _judge(_Source(done_k=10), settle_s=2.0)
    far = GOAL - [3.0, 0.0]
    assert not judge.over(10, 5.0, far)
    assert not judge.over(13, 6.5, far)  # 1.5 s after the reference's end
    assert judge.over(14, 7.0, far) and judge.finished  # settle_s passed: the verdict decides


def test_the_judge_stops_a_stalled_reference_and_the_time_limit():
    stalled = _judge(_Source(done_k=10**6, stall_at=np.array([60.0, 40.0])), stall_window_s=5.0)
    over = [stalled.over(k, 0.5 * k, np.array([60.0, 40.0])) for k in range(40)]
    assert any(over) and not stalled.finished
    assert stalled.stall_reason.startswith("planner stalled in a local minimum")
    limited = _judge(_Source(done_k=10**6), time_limit_s=10.0)
    assert not limited.over(19, 9.5, GOAL - 50.0)
    assert limited.over(20, 10.0, GOAL - 50.0) and not limited.finished
    assert limited.stall_reason is None
