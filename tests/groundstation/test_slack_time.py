"""groundstation.slack_time: the ground station's slack time over a mission is the difference of
two of the physics' reports of its count; the samples count only what no report covers, a wire
whose reports cannot be one physics' count is counted from the samples, and float32 on the wire
is no inconsistency."""

from __future__ import annotations

import numpy as np
import pytest

from groundstation.run_series import RunSeries
from groundstation.slack_time import REPORTED, count_slack

M = 2
T0_S = 3600.0  # the mission began an hour into the physics' clock (float32 spacing 0.24 ms)


def _series(t_rel_s: np.ndarray, tension: np.ndarray) -> RunSeries:
    t = len(t_rel_s)
    return RunSeries(
        time_s=t_rel_s, uav_position_ned_m=np.zeros((t, M, 3)),
        uav_quat_wxyz=np.tile([1.0, 0, 0, 0], (t, M, 1)), payload_position_ned_m=np.zeros((t, 3)),
        wire_tension_n=tension, outer_time_s=np.zeros(0), outer_payload_ne_m=np.zeros((0, 2)),
        outer_reference_ne_m=np.zeros((0, 2)), outer_l_m=np.zeros(0),
        outer_uav_reference_ne_m=np.zeros((0, M, 2)), outer_uav_ne_m=np.zeros((0, M, 2)))


# wire 1 slack from mission time 0.2 s to 0.8 s, wire 2 never; the physics had counted 1000.25 s
# of slack on wire 1 before the mission (its count runs from its own t = 0)
BEFORE_S = np.array([1000.25, 0.0])


def _physics_count(t_rel_s: float) -> np.ndarray:
    return BEFORE_S + np.array([min(max(t_rel_s - 0.2, 0.0), 0.6), 0.0])


def _f32(x) -> np.ndarray:
    return np.asarray(x, dtype=np.float32).astype(float)  # as the wire carries it


T_REL = np.round(np.arange(0, 51) * 0.02, 10)  # 1 s of 50 Hz samples
TENSION = np.column_stack([np.where((T_REL > 0.2) & (T_REL <= 0.8), 0.0, 1.0), np.ones(51)])
SERIES = _series(T_REL, TENSION)
T0_MS, END_MS = int(T0_S * 1e3), int(T0_S * 1e3) + 1000


def _reports(at_rel_s) -> dict[int, np.ndarray]:
    return {T0_MS + int(round(t * 1e3)): _f32(_physics_count(t)) for t in at_rel_s}


def test_two_reports_give_the_physics_count_to_float32():
    got = count_slack(_reports([0.0, 0.5, 1.0]), SERIES, t0_ms=T0_MS, end_ms=END_MS)
    assert got.how == (REPORTED, REPORTED) and got.reported
    # float32 at 1000 s: 61 us spacing, half of it at each end
    np.testing.assert_allclose(got.slack_time_s, [0.6, 0.0], atol=2 * 6.2e-5)


def test_the_samples_count_only_what_no_report_covers():
    # no report at the start (the first at 0.5 s) nor at the end (the last at 0.5 s): the
    # samples count (0, 0.5] and (0.5, 1]: here all of it, 0.6 s
    got = count_slack(_reports([0.5]), SERIES, t0_ms=T0_MS, end_ms=END_MS)
    np.testing.assert_allclose(got.slack_time_s, [0.6, 0.0], atol=1e-9)
    assert got.how[0].startswith("reported, sampled from the start to t = 0.5 s")
    assert "sampled after t = 0.5 s" in got.how[0] and not got.reported
    # reports only before the mission's start, or none: the samples alone
    for reports in ({T0_MS - 500: _f32(BEFORE_S)}, {}):
        got = count_slack(reports, SERIES, t0_ms=T0_MS, end_ms=END_MS)
        np.testing.assert_allclose(got.slack_time_s, SERIES.sampled_slack_time_s(), atol=1e-12)
        assert all(h.startswith("sampled: no report") for h in got.how)


def test_a_report_missing_for_one_wire_only():
    reports = _reports([0.0, 0.5, 1.0])
    reports[END_MS] = np.array([np.nan, 0.0])  # wire 1's report at the end lost
    got = count_slack(reports, SERIES, t0_ms=T0_MS, end_ms=END_MS)
    assert got.how[1] == REPORTED and "sampled after t = 0.5 s" in got.how[0]
    np.testing.assert_allclose(got.slack_time_s, [0.6, 0.0], atol=2 * 6.2e-5)


@pytest.mark.parametrize(("t_rel_s", "value", "why"), [
    (0.52, 1000.25 + 0.6, "up 0.3 s in 20 ms"),
    (0.52, 1000.0, "down"),
    (0.52, 0.3, "down: a physics restarted from t = 0, counting again")])
def test_reports_that_are_no_one_physics_count_leave_that_wire_to_the_samples(t_rel_s, value,
                                                                              why):
    reports = _reports([0.0, 0.5, 1.0])
    reports[T0_MS + int(round(t_rel_s * 1e3))] = _f32([value, 0.0])
    got = count_slack(reports, SERIES, t0_ms=T0_MS, end_ms=END_MS)
    assert got.how[0].startswith("sampled: the reports are not one physics'"), why
    assert got.how[1] == REPORTED
    np.testing.assert_allclose(got.slack_time_s[0], SERIES.sampled_slack_time_s()[0])


def test_float32_rounding_is_no_inconsistency():
    """A count that grows by exactly the time between reports (slack throughout) and one that
    stands, at 8000 s: rounding either way by up to half a spacing (0.24 ms) is taken."""
    t0_ms = 8_000_000
    tension = np.zeros((51, M))
    tension[:, 1] = 1.0
    series = _series(T_REL, tension)
    reports = {t0_ms + k: _f32([4000.0 + k * 1e-3, 123.456]) for k in range(0, 1001, 20)}
    got = count_slack(reports, series, t0_ms=t0_ms, end_ms=t0_ms + 1000)
    assert got.reported, got.how
    np.testing.assert_allclose(got.slack_time_s, [1.0, 0.0], atol=5e-4)


def test_a_mission_from_the_physics_start_needs_no_report_at_t_0():
    """Every physics counts from 0 at its t = 0: with the report at 0 lost (or none sent yet),
    the count at the start is known."""
    reports = {int(round(t * 1e3)): _f32(_physics_count(t) - BEFORE_S) for t in (0.5, 1.0)}
    got = count_slack(reports, SERIES, t0_ms=0, end_ms=1000)
    assert got.reported
    np.testing.assert_allclose(got.slack_time_s, [0.6, 0.0], atol=1e-6)
