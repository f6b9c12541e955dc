"""Issue 17 with real processes: the onboards fly their UAVs through stand-in autopilots that
behave as the firmware does (landed, disarmed, pre-arm checks failing for 5 s), over real UDP
on 127.0.0.1; what happens between the processes (the ground station hears a refusal, holds
the fleet for a vehicle its pilot took) is measured at both ends."""

from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest
from sitl_helpers import HOP_GOAL_NE_M, events, free_offset, short_mission_file
from waiting import wait_until

os.environ.setdefault("MAVLINK20", "1")

pytestmark = pytest.mark.slow

CLI = [sys.executable, "-m", "slungload.cli"]
RUN_S = 900.0  # a whole run, launch to exit (a busy host compiles and starts slowly)
ARM = str(400)  # MAV_CMD_COMPONENT_ARM_DISARM, as the physics' stats key it


def _stats(out: Path) -> dict:
    return json.loads((out / "physics_stats.json").read_text())


def test_a_refused_arm_ends_the_preflight_with_the_autopilots_reason_at_the_gcs(tmp_path):
    """Every stand-in refuses the ARM at arm time ("Arm: Leaning", its pre-arm checks passing):
    ArduPilot FAILED, PX4 TEMPORARILY_REJECTED. Each onboard sends one ARM, stops, relays the
    autopilot's words and says it is not ready; the ground station starts nothing and ends
    the run with every reason; no ARM goes again."""
    mission = short_mission_file(tmp_path, HOP_GOAL_NE_M)
    out = tmp_path / "refused"
    proc = subprocess.run([*CLI, "sitl", "--mission", str(mission), "--lockstep", "--no-web",
                           "--json", "--out", str(out), "--port-offset", str(free_offset()),
                           "--autopilot-standin", "mixed", "--standin-arm-check", "Leaning"],
                          capture_output=True, text=True, timeout=RUN_S)
    gcs_log = (out / "logs" / "gcs.log").read_text()
    stats = _stats(out)
    print(proc.stderr[-1500:])
    assert proc.returncode != 0
    for i, ap in enumerate(stats["standin"], 1):
        result = "FAILED" if i % 2 else "TEMPORARILY_REJECTED"
        assert (f"onboard {i} cannot fly: ARM refused ({result}): Arm: Leaning") in gcs_log
        assert f"onboard {i}: autopilot: Arm: Leaning" in gcs_log  # relayed as it came
        # one ARM each, refused; no second one; never armed, never flown
        assert ap["commands"].get(ARM) == 1 and ap["arm_refusals"] == 1, ap
        assert not ap["armed"] and ap["landed"] and ap["setpoints"] >= 0
    evs = events(out)
    states = {(e["process"], e["state"]) for e in evs if e["event"] == "process_state"}
    assert {(f"onboard {i}", "stopped") for i in range(1, 5)} <= states
    over = [e for e in evs if e["event"] == "mission_over"]
    assert over and over[-1]["completed"] is False
    assert over[-1]["reason"].startswith("not started: onboard 1 cannot fly")
    assert not [e for e in evs if e["event"] == "fleet_ready"]  # nothing was started


def test_a_pilots_mode_switch_mid_flight_is_reported_within_1_s_and_the_stream_stops(
        tmp_path):
    """UAV 1's (ArduPilot) pilot switches it to LOITER 6 s after its onboard's setpoints first
    flew it (the hop's mission is under way by then): its onboard stops streaming at once and
    says so; the ground station holds the fleet (the others hold where they are) within 1 s,
    and no one takes UAV 1 back unasked."""
    mission = short_mission_file(tmp_path, HOP_GOAL_NE_M)
    out = tmp_path / "switch"
    proc = subprocess.Popen([*CLI, "sitl", "--mission", str(mission), "--lockstep", "--no-web",
                             "--out", str(out), "--port-offset", str(free_offset()),
                             "--autopilot-standin", "mixed", "--standin-rc-switch", "1@6"],
                            stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    try:
        def paused():
            assert proc.poll() is None, proc.communicate()[1][-3000:]
            return [e for e in events(out) if e["event"] == "mission_paused"]

        pause = wait_until(paused, RUN_S, "the fleet was never held")[0]
        # a window of 5 s of wall time held (what must not happen in it: UAV 1 taken back,
        # setpoints to it, the mission going on)
        held_until = pause["wall_unix_s"] + 5.0
        wait_until(lambda: proc.poll() is None and time.time() > held_until, 60.0,
                   "the fleet did not stay up for the held window")
    finally:
        proc.send_signal(signal.SIGINT)
        proc.communicate(timeout=120)
    stats = _stats(out)
    ap = stats["standin"][0]
    evs = events(out)
    started = [e for e in evs if e["event"] == "fleet_ready"]
    switch_sim, switch_wall = ap["rc_switched_at_s"], ap["rc_switched_wall_unix_s"]
    said = [e for e in evs if e["event"] == "onboard_text" and e["process"] == "onboard 1"
            and e["text"].startswith("stopped: ")]
    print(f"UAV 1 switched at t = {switch_sim:.2f} s; the ground station held the fleet at "
          f"t = {pause['sim_s']:.2f} s ({pause['sim_s'] - switch_sim:.2f} s of simulation, "
          f"{pause['wall_unix_s'] - switch_wall:.2f} s of wall time later): {pause['reason']}; "
          f"UAV 1's last setpoint at t = {ap['last_setpoint_s']:.2f} s, "
          f"{ap['setpoints_after_rc_switch']} after the switch")
    assert started and started[0]["sim_s"] < switch_sim  # mid-flight: the mission was flying
    assert ap["rc_switched"] and ap["custom_mode"] == 5  # LOITER, and still: not taken back
    assert pause["reason"].startswith("onboard 1 stopped: its mode changed to LOITER")
    assert said and said[0]["text"].startswith("stopped: its mode changed to LOITER")
    assert 0.0 <= pause["sim_s"] - switch_sim <= 1.0
    assert pause["wall_unix_s"] - switch_wall <= 1.0
    # the stream stopped: the last setpoint within 1 s of the switch, none in the held 5 s
    assert ap["last_setpoint_s"] - switch_sim <= 1.0
    assert ap["setpoints_after_rc_switch"] <= 50
    assert not [e for e in evs if e["event"] == "mission_continued"]  # held all the window
    for other in stats["standin"][1:]:  # the others held, armed, in their velocity mode
        assert other["armed"] and not other["rc_switched"]
        assert other["custom_mode"] in (4, 6 << 16)
