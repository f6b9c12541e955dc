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

from mavlink_fleet import contract, signing, transport
from mavlink_fleet.contract import mavlink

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


def _peer_asks_back(offset: int, key_file: Path, target: int,
                    deadline_s: float) -> tuple[int, float]:
    """As QGroundControl's Arm on vehicle ``target``: a peer ground station with the fleet's
    signing key, on the forward port (14550 + offset), says it is one (HEARTBEAT MAV_TYPE_GCS)
    and sends ARM to target.1 until that vehicle's answer comes; returns (its MAV_RESULT, the
    wall time it was first sent)."""
    peer = transport.Link(contract.PORT_GCS_FORWARD + offset, src_system=245, src_component=190,
                          signing=signing.Signing(signing.read_key(key_file), link_id=7))
    try:
        gcs = wait_until(lambda: next((addr for m, addr, _ in peer.poll(0.2)
                                       if m.get_srcSystem() == contract.SYS_GCS), None),
                         deadline_s, "nothing from the ground station on the forward port")
        peer.send(peer.mav.heartbeat_encode(mavlink.MAV_TYPE_GCS,
                                            mavlink.MAV_AUTOPILOT_INVALID, 0, 0, 4), gcs)
        first = time.time()
        sent = [0.0]

        def answered():
            if time.monotonic() - sent[0] > 1.0:
                sent[0] = time.monotonic()
                peer.send(peer.mav.command_long_encode(
                    target, contract.COMP_AUTOPILOT, mavlink.MAV_CMD_COMPONENT_ARM_DISARM, 0,
                    1, 0, 0, 0, 0, 0, 0), gcs)
            # (a list: MAV_RESULT_ACCEPTED is 0, which a wait would take for "not yet")
            return [m.result for m, _, _ in peer.poll(0.1) if m.get_type() == "COMMAND_ACK"
                    and m.target_system == 245
                    and m.command == mavlink.MAV_CMD_COMPONENT_ARM_DISARM][:1]

        return wait_until(answered, deadline_s, "the peer's ARM was never answered")[0], first
    finally:
        peer.close()


def test_a_pilots_mode_switch_mid_flight_is_reported_within_1_s_and_the_stream_stops(
        tmp_path):
    """UAV 1's (ArduPilot) pilot switches it to LOITER 6 s after its onboard's setpoints first
    flew it (the hop's mission is under way by then): its onboard stops streaming at once and
    says so; the ground station holds the fleet (the others hold where they are) within 1 s,
    and no one takes UAV 1 back unasked (5 s of wall time watched). Then a peer ground station
    asks for it (ARM to vehicle 1, as QGroundControl's Arm): its onboard takes it back (GUIDED
    again, already armed and in the air: no second ARM, no take-off), rejoins, the fleet goes
    on and the mission completes."""
    mission = short_mission_file(tmp_path, HOP_GOAL_NE_M)
    out = tmp_path / "switch"
    offset = free_offset()
    proc = subprocess.Popen([*CLI, "sitl", "--mission", str(mission), "--lockstep", "--no-web",
                             "--json", "--out", str(out), "--port-offset", str(offset),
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
        held = [e for e in events(out) if e["event"] in ("mission_continued", "rejoined")]
        result, asked_wall = _peer_asks_back(offset, out / "signing.key", 1, 120.0)
        stdout, stderr = proc.communicate(timeout=RUN_S)
    finally:
        if proc.poll() is None:
            proc.send_signal(signal.SIGINT)
            proc.communicate(timeout=120)
    print(stderr[-2000:])
    stats = _stats(out)
    ap = stats["standin"][0]
    evs = events(out)
    started = [e for e in evs if e["event"] == "fleet_ready"]
    switch_sim, switch_wall = ap["rc_switched_at_s"], ap["rc_switched_wall_unix_s"]
    said = [e for e in evs if e["event"] == "onboard_text" and e["process"] == "onboard 1"
            and e["text"].startswith("stopped: ")]
    print(f"UAV 1 switched at t = {switch_sim:.2f} s; the ground station held the fleet at "
          f"t = {pause['sim_s']:.2f} s ({pause['sim_s'] - switch_sim:.2f} s of simulation, "
          f"{pause['wall_unix_s'] - switch_wall:.2f} s of wall time later): {pause['reason']}")
    assert started and started[0]["sim_s"] < switch_sim  # mid-flight: the mission was flying
    assert ap["rc_switched"]
    assert pause["reason"].startswith("onboard 1 stopped: its mode changed to LOITER")
    assert said and said[0]["text"].startswith("stopped: its mode changed to LOITER")
    assert 0.0 <= pause["sim_s"] - switch_sim <= 1.0
    assert pause["wall_unix_s"] - switch_wall <= 1.0
    # the stream stopped: out of GUIDED, the last setpoint within 1 s of the switch (a few
    # in flight when it was noticed), none after; the fleet held all the window
    last_away = ap["last_setpoint_switched_away_s"]  # None: not one reached it out of GUIDED
    assert last_away is None or last_away - switch_sim <= 1.0
    assert ap["setpoints_switched_away"] <= 50
    assert not held
    # taken back only when asked, then flown to the end
    assert result == mavlink.MAV_RESULT_ACCEPTED
    back = [e for e in evs if e["event"] == "take_back"]
    assert len(back) == 1 and back[0]["wall_unix_s"] >= asked_wall - 1e-3
    rejoined = [e for e in evs if e["event"] == "rejoined" and e["process"] == "onboard 1"]
    continued = [e for e in evs if e["event"] == "mission_continued"]
    assert rejoined and continued and continued[0]["wall_unix_s"] >= rejoined[0]["wall_unix_s"]
    assert ap["custom_mode"] == 4 and ap["armed"]  # GUIDED again, armed all along
    assert ap["back_in_velocity_mode_s"] > pause["sim_s"]
    assert ap["commands"].get(ARM) == 1 and ap["takeoffs"] == 1  # one ARM, one take-off
    over = [e for e in evs if e["event"] == "mission_over"]
    assert proc.returncode == 0 and over and over[-1]["completed"] is True, over
    result_json = json.loads(stdout)
    print(f"completed: E_max {result_json['e_max_m']:.3f} m (the hop undisturbed: ~0.1 m)")
    # taken back it flies its slot again (a rejoin's window from the old clock flew UAV 1 3 m
    # off its slot, E_max 3.1 m, before the held fleet held it too); the stop itself swings
    # the load: E_max 0.18 m on a quiet host, 0.32 m beside two CPU burners and another test
    assert result_json["e_max_m"] < 0.5
    for other in stats["standin"][1:]:  # the others held and went on, in their velocity mode
        assert other["armed"] and not other["rc_switched"]
        assert other["custom_mode"] in (4, 6 << 16)
