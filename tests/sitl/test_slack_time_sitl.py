"""Slack time counted the same way in SITL and in-process (issue 15): the physics reports each
wire's count at the physics step ("slack<i>", every outer instant) and the ground station's
metrics take it; the 50 Hz samples count only what no report covers, and it says so."""

from __future__ import annotations

import dataclasses
import json
import math
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
from sitl_helpers import HOP_GOAL_NE_M, free_offset

from groundstation.slack_time import REPORTED
from mavlink_fleet import contract, transport
from mavlink_fleet.contract import mavlink
from slungload.mission import load_mission, mission_to_toml
from slungload.processes.gcs_node import GroundStation
from slungload.run_folder import load_series
from slungload.runner import run_mission

M = 4
END_MS = 5000  # the mission's last instant (an outer instant)
# the physics' slack episodes (its 1 ms steps): wire 2 over (1.005, 2.503] s, wire 4 from
# 4.605 s to the end; its 50 Hz samples see wire 2 slack at 1.02 .. 2.50 s (75 samples),
# wire 4 at 4.62 .. 5.00 s (20)
EPISODES = {1: (1.005, 2.503), 3: (4.605, math.inf)}
PHYSICS_COUNT_S = [0.0, 1.498, 0.0, 0.395]  # at 5.0 s
SAMPLED_S = [0.0, 1.50, 0.0, 0.40]


def _physics_count(t_s: float) -> list[float]:
    """Each wire's slack time from t = 0 to t_s, as the physics counts it."""
    out = [0.0] * M
    for i, (a, b) in EPISODES.items():
        out[i] = max(min(t_s, b) - a, 0.0)
    return out


def _packets(t_ms: int, slack: list[float] | None) -> list[tuple[int, object]]:
    """One telemetry instant of the physics, as (source system, message): every UAV's position
    and attitude, the payload's position, the tensions, and with ``slack`` the slack times."""
    t = t_ms * 1e-3
    enc = mavlink.MAVLink(None)
    out = []
    for i in range(1, M + 1):
        p = np.array([5.0 + 4.0 * math.cos(i * math.pi / 2), 5.0 + 4.0 * math.sin(i * math.pi / 2),
                      -10.0])
        out.append((i, contract.local_position(enc, t, p, np.zeros(3))))
        out.append((i, contract.attitude_quaternion(enc, t, np.array([1.0, 0, 0, 0]),
                                                    np.zeros(3))))
    out.append((contract.SYS_PAYLOAD, contract.local_position(enc, t, np.array([5.0, 5.0, -6.0]),
                                                              np.zeros(3))))
    for i in range(M):
        a, b = EPISODES.get(i, (math.inf, math.inf))
        tension = 0.0 if a < t <= b else 2.0
        out.append((contract.SYS_PAYLOAD, contract.named_float(enc, t, contract.tension_name(i + 1),
                                                               tension)))
    for i, value in enumerate(slack or []):
        out.append((contract.SYS_PAYLOAD, contract.named_float(enc, t, contract.slack_name(i + 1),
                                                               value)))
    return out


def _fly(gs: GroundStation, report_ms: set[int], extra=()) -> None:
    """5 s of 50 Hz telemetry into the ground station, the slack times at the instants
    ``report_ms``, and ``extra`` (t_ms, name, value) from the physics after the instant t_ms's
    telemetry; the mission ends at END_MS."""
    rx, enc = mavlink.MAVLink(None), mavlink.MAVLink(None)
    sent = []
    for t_ms in range(0, END_MS + 1, 20):
        sent += _packets(t_ms, _physics_count(t_ms * 1e-3) if t_ms in report_ms else None)
        sent += [(contract.SYS_PAYLOAD, contract.named_float(enc, t * 1e-3, name, value))
                 for t, name, value in extra if t == t_ms]
    for system, msg in sent:
        tx = mavlink.MAVLink(None, srcSystem=system, srcComponent=contract.COMP_AUTOPILOT)
        gs._dispatch(rx.parse_buffer(msg.pack(tx))[0])
    gs.end_ms = END_MS


EVERY_OUTER = set(range(0, END_MS + 1, 500))
# name: (report instants, extra reports, expected slack time, how each wire was counted)
CASES = {
    "every report": (EVERY_OUTER, (), PHYSICS_COUNT_S, [REPORTED] * 4),
    "no report": (set(), (), SAMPLED_S, ["sampled: no report"] * 4),
    # the report at the end lost: the one before (4.5 s) and the samples after it; wire 4,
    # slack from 4.605 s, counted from the samples
    "the last report lost": (EVERY_OUTER - {END_MS}, (), [0.0, 1.498, 0.0, 0.40],
                             ["reported, sampled after t = 4.5 s"] * 4),
    # a value that no physics sends: refused by the decoder, the real ones stand
    "non-finite reports": (EVERY_OUTER, ((END_MS, "slack2", math.nan), (END_MS, "slack4", math.inf),
                                         (END_MS, "slack1", 1e6)), PHYSICS_COUNT_S, [REPORTED] * 4),
    # a forged count (unsigned link) up by more than the time since the report before, and
    # one that goes down (a physics restarted, counting from 0 again): that wire from the
    # samples alone
    "a forged count": (EVERY_OUTER, ((3020, "slack2", 2.9),), [0.0, 1.50, 0.0, 0.395],
                       [REPORTED, "sampled: the reports are not one physics'", REPORTED,
                        REPORTED]),
    "a count going down": (EVERY_OUTER, ((4020, "slack4", 0.0), (4020, "slack2", 0.5)),
                           [0.0, 1.50, 0.0, 0.395],
                           [REPORTED, "sampled: the reports are not one physics'", REPORTED,
                            REPORTED]),
}


@pytest.mark.parametrize("case", CASES)
def test_the_ground_station_takes_the_reported_slack_time_or_says_what_it_sampled(case):
    report_ms, extra, want, how = CASES[case]
    link = transport.Link(0, src_system=contract.SYS_GCS, src_component=contract.COMP_GCS)
    try:
        gs = GroundStation(load_mission("paper-obstacles"), link)
        _fly(gs, report_ms, extra)
        metrics, series = gs.metrics()
    finally:
        link.close()
    assert series.n_samples == END_MS // 20 + 1
    # the samples alone (the old count) are 2 ms and 5 ms off the physics' count here
    np.testing.assert_allclose(series.sampled_slack_time_s(), SAMPLED_S, atol=1e-9)
    # float32 on the wire: within 1e-6 s at these times
    np.testing.assert_allclose(metrics.slack_time_s, want, atol=1e-6)
    for got, expected in zip(gs.slack_counted.how, how, strict=True):
        assert got.startswith(expected), (got, expected)
    assert gs.slack_counted.reported == (how == [REPORTED] * 4)


# -- SITL lockstep against the in-process run -------------------------------------------------
# the hop (12.5 s) with a sharp discrete gust at 3 s: up 15 m/s and north 10 m/s over 5 m.
# In-process: wire 2 goes slack at 7.44 s and stays slack to the end (5.059 s), wire 4 is
# slack for 1.476 s in three episodes, wires 1 and 3 for 2 and 3 ms (inside one 20 ms sample)
GUST = {"amplitude_ned_m_s": (10.0, 0.0, -15.0), "start_s": 3.0, "length_m": 5.0}


def gust_hop_file(directory: Path) -> Path:
    """paper-obstacles to HOP_GOAL_NE_M with GUST; a tilt limit of 45 deg keeps the verdict
    off the 30 deg the gust tilts the UAVs to (the flight does not depend on it)."""
    base = load_mission("paper-obstacles")
    mission = dataclasses.replace(
        base, name="paper-obstacles-hop-gust",
        planner=dataclasses.replace(base.planner, goal_ne_m=HOP_GOAL_NE_M),
        atmosphere=dataclasses.replace(base.atmosphere, gust=dataclasses.replace(
            base.atmosphere.gust, **GUST)),
        completion=dataclasses.replace(base.completion, max_tilt_deg=45.0))
    path = Path(directory) / f"{mission.name}.toml"
    path.write_text(mission_to_toml(mission))
    return path


@pytest.mark.slow
def test_lockstep_sitl_counts_slack_time_as_the_in_process_run(tmp_path: Path):
    """The same gusty hop in SITL lockstep and in-process: each wire's slack time equal to one
    physics step (1 ms), every wire counted from the physics' reports."""
    path = gust_hop_file(tmp_path)
    out = tmp_path / "sitl"
    proc = subprocess.run([sys.executable, "-m", "slungload.cli", "sitl", "--mission", str(path),
                           "--lockstep", "--no-web", "--json", "--out", str(out),
                           "--port-offset", str(free_offset())],
                          capture_output=True, text=True, timeout=600)
    assert proc.returncode == 0, proc.stderr[-3000:]
    sitl = json.loads(proc.stdout)
    mission = load_mission(path)
    ref = run_mission(mission).metrics
    step_s = 1.0 / mission.world.physics_rate_hz
    sampled = load_series(out)[0].sampled_slack_time_s()  # the ground station's old count
    print(f"slack time per wire: SITL {np.round(sitl['slack_time_s'], 6).tolist()} s, "
          f"in-process {np.round(ref.slack_time_s, 6).tolist()} s, 50 Hz samples "
          f"{np.round(sampled, 6).tolist()} s")
    assert sitl["completed"] and ref.completed
    assert sitl["sim_time_s"] == ref.sim_time_s  # the same last instant
    assert json.loads((out / "metrics.json").read_text())["extra"]["slack_time_counted"] == \
        [REPORTED] * mission.world.n_uavs
    np.testing.assert_allclose(sitl["slack_time_s"], ref.slack_time_s, rtol=0, atol=step_s + 1e-6)
    assert ref.slack_time_s[1] > 4.0 and ref.slack_time_s[3] > 1.0  # the slack wires
    assert sitl["slack_time_s"][1] > 4.0 and sitl["slack_time_s"][3] > 1.0
    # and the samples alone would not have said so: short slacks missed, a long one off by
    # more than a physics step
    assert np.max(np.abs(sampled - np.array(ref.slack_time_s))) > 5 * step_s
