"""The SITL fleet with real processes and real MAVLink bytes on 127.0.0.1 (issue 5)."""

from __future__ import annotations

import json
import os
import re
import signal
import subprocess
import sys
from pathlib import Path

import pytest

os.environ.setdefault("MAVLINK20", "1")
import numpy as np  # noqa: E402
from pymavlink import mavutil  # noqa: E402
from sitl_helpers import alive, free_offset, short_mission_file, wait_flying  # noqa: E402
from waiting import wait_until  # noqa: E402

from mavlink_fleet import contract  # noqa: E402
from slungload.mission import load_mission, tube_geometry  # noqa: E402
from slungload.runner import run_mission  # noqa: E402

# every test here runs a whole SITL fleet (seconds to minutes of wall time): slow, and run by
# default all the same (``-m "not slow"`` leaves them out)
pytestmark = pytest.mark.slow

CLI = [sys.executable, "-m", "slungload.cli"]
# Deadlines. Generous: on a busy host the processes compile (warm up) for longer before they
# say ready, and a lockstep flight never skips a step, it only takes longer. A wait returns as
# soon as its condition holds.
READY_S = 600.0  # the fleet from launch to flying
STOP_S = 120.0  # the launcher notices, stops every process and exits


def _gone(pids) -> bool:
    return not any(alive(p) for p in pids)


def test_lockstep_sitl_matches_the_in_process_run(tmp_path: Path):
    out = tmp_path / "sitl"
    proc = subprocess.run([*CLI, "sitl", "--mission", "paper-obstacles", "--lockstep",
                           "--no-web", "--json", "--out", str(out), "--port-offset",
                           str(free_offset())],
                          capture_output=True, text=True, timeout=600)
    assert proc.returncode == 0, proc.stderr[-3000:]
    sitl = json.loads(proc.stdout)
    run = run_mission(load_mission("paper-obstacles"))
    ref = run.metrics
    print(f"SITL lockstep E_mean {sitl['e_mean_m']:.6f} m vs in-process {ref.e_mean_m:.6f} m; "
          f"wall {sitl['wall_time_s']:.1f} s for {sitl['sim_time_s']:.0f} s simulated")
    assert sitl["completed"] is True and ref.completed
    # the same flight at every outer instant: the references exactly (the same planner on the
    # same samples), the payload and every UAV to 1 mm (the state travels as float32 ODOMETRY)
    got = np.load(out / "timeseries.npz")
    in_process = run.series.to_arrays()
    for key, atol in (("outer_time_s", 1e-9), ("outer_reference_ne_m", 1e-9),
                      ("outer_uav_reference_ne_m", 1e-9), ("outer_l_m", 1e-9),
                      ("outer_payload_ne_m", 1e-3), ("outer_uav_ne_m", 1e-3)):
        assert got[key].shape == in_process[key].shape, key
        worst = float(np.max(np.abs(got[key] - in_process[key])))
        print(f"  {key}: worst difference {worst:.2e}")
        assert worst <= atol, (key, worst)
    # and every metric but the wall time
    want = ref.as_dict()
    tolerances = {"e_mean_m": 1e-3, "e_max_m": 1e-3, "min_zone_clearance_m": 1e-3,
                  "min_uav_separation_m": 1e-3, "max_wire_tension_n": 0.01, "max_tilt_deg": 0.01,
                  "max_wire_length_error_m": 1e-4}
    for key, value in want.items():
        if key == "wall_time_s":
            continue
        if key in tolerances:
            assert sitl[key] == pytest.approx(value, abs=tolerances[key]), key
        elif key == "slack_time_s":  # the physics' count, reported (issue 15): to a step
            assert sitl[key] == pytest.approx(value, abs=1e-3 + 1e-6), key
        else:
            assert sitl[key] == value, key

    # the .tlog: pymavlink reads it back, every UAV's messages in both directions
    log = mavutil.mavlink_connection(str(out / "flight.tlog"))
    from_vehicle, from_onboard, to_onboard = set(), set(), set()
    uav_at: dict[tuple[int, int], np.ndarray] = {}  # (UAV, time ms) -> NE position
    predictions = []  # (UAV, time ms, first nominal NE point)
    seqs: dict[tuple[int, int], list[int]] = {}  # what the GCS received, per source
    while (msg := log.recv_match()) is not None:
        src, comp = msg.get_srcSystem(), msg.get_srcComponent()
        if src != contract.SYS_GCS:
            seqs.setdefault((src, comp), []).append(msg.get_seq())
        if msg.get_type() == "LOCAL_POSITION_NED" and comp == 1 and 1 <= src <= 4:
            uav_at[(src, msg.time_boot_ms)] = np.array([msg.x, msg.y])
        if msg.get_type() == "DEBUG_FLOAT_ARRAY" and comp == 191:
            pred = contract.parse_mpc_prediction(msg)
            assert len(pred) == 11 and msg.array_id == src  # N + 1 nominal states
            predictions.append((src, round(msg.time_usec / 1000), pred[0]))
        if msg.get_type() in ("LOCAL_POSITION_NED", "ATTITUDE_QUATERNION") and comp == 1:
            from_vehicle.add(src)
        elif msg.get_type() == "HEARTBEAT" and comp == 191:
            from_onboard.add(src)
        elif msg.get_type() == "SET_POSITION_TARGET_LOCAL_NED" and src == contract.SYS_GCS:
            to_onboard.add(msg.target_system)
    assert from_vehicle >= {1, 2, 3, 4} and {100} <= from_vehicle
    assert from_onboard == {1, 2, 3, 4}
    assert to_onboard == {1, 2, 3, 4}
    # every source numbers its stream to the GCS 1 apart (mod 256) from the first packet the GCS
    # heard on: nothing lost, and a viewer counting gaps (QGroundControl's link quality) sees none
    assert set(seqs) == {(i, c) for i in (1, 2, 3, 4) for c in (1, 191)} | {(100, 1)}
    for source, got in seqs.items():
        gaps = (np.diff(got) % 256).tolist()
        assert len(got) > 100 and set(gaps) == {1}, (source, sorted(set(gaps)))
    # lockstep onboards run as throughput work (SCHED_BATCH) where Linux offers it
    if hasattr(os, "sched_setscheduler"):
        for i in (1, 2, 3, 4):
            assert "SCHED_BATCH" in (out / "logs" / f"onboard_{i}.log").read_text()
    # the MPC predictions the viewers get start inside the tube around the measured UAV: the
    # nominal x^_0 is within the RPI set eps of the state (position part: extent 0.60 m)
    extent_m = tube_geometry(load_mission("paper-obstacles").mpc)[0]
    checked = [np.linalg.norm(first - uav_at[(i, t)]) for i, t, first in predictions
               if (i, t) in uav_at]
    assert {i for i, _, _ in predictions} == {1, 2, 3, 4}
    assert len(checked) >= 4 * 150  # every outer instant of the 80 s flight
    assert max(checked) <= extent_m + 1e-4, max(checked)


def _start_fleet(out: Path) -> subprocess.Popen:
    """paper-obstacles on the default clock (lockstep throttled to the wall clock, x1)."""
    return subprocess.Popen([*CLI, "sitl", "--mission", "paper-obstacles", "--speed", "1",
                             "--no-web", "--out", str(out), "--port-offset", str(free_offset())],
                            stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)


def test_killing_an_onboard_ends_the_fleet_naming_it(tmp_path: Path):
    out = tmp_path / "kill"
    proc = _start_fleet(out)
    pids = wait_flying(out, proc, READY_S)
    os.kill(pids["onboard 2"], signal.SIGKILL)
    _, err = proc.communicate(timeout=STOP_S)
    assert proc.returncode != 0
    assert "onboard 2" in err and "died" in err
    wait_until(lambda: _gone(pids.values()), STOP_S, "a process was left behind")


def test_ctrl_c_stops_every_process(tmp_path: Path):
    out = tmp_path / "int"
    proc = _start_fleet(out)
    pids = wait_flying(out, proc, READY_S)
    proc.send_signal(signal.SIGINT)
    proc.communicate(timeout=STOP_S)
    assert proc.returncode == 130
    wait_until(lambda: _gone(pids.values()), STOP_S, "a process was left behind")


def _forge_to_standins(ports: contract.Ports, n_uavs: int, stop) -> dict[str, int]:
    """Until ``stop``: a disarm to each stand-in autopilot, unsigned and signed with a wrong
    key, as its onboard (i.191) would send it. Returns how many of each were sent."""
    import socket

    from mavlink_fleet.signing import Signing

    wrong = Signing(bytes(range(32)), link_id=1)
    sent = {"unsigned": 0, "wrong key": 0}
    sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    mavs = {i: mavutil.mavlink.MAVLink(None, srcSystem=i, srcComponent=contract.COMP_ONBOARD)
            for i in range(1, n_uavs + 1)}
    while not stop.is_set():
        for i, mav in mavs.items():
            frame = mav.command_long_encode(i, contract.COMP_AUTOPILOT,
                                            mavutil.mavlink.MAV_CMD_COMPONENT_ARM_DISARM, 0,
                                            0, 21196, 0, 0, 0, 0, 0).pack(mav)  # force disarm
            for kind, data in (("unsigned", frame), ("wrong key", wrong.sign(frame))):
                sock.sendto(data, ("127.0.0.1", ports.standin(i)))
                sent[kind] += 1
        stop.wait(0.02)
    sock.close()
    return sent


# EKF origins of the stand-ins (N, E, D metres from the mission's origin): 30 m apart, one
# with its altitude datum 7 m higher, as real vehicles' first GPS fixes would place them
SPREAD_ORIGINS = "0,0,0;30,0,0;0,30,-7;-21,21,3"
# ... and booted minutes apart (their time_boot_ms at the simulation's 0, s)
SPREAD_BOOTS = "0,180,600,3600"
STANDIN_MODES = {"ardupilot": 4, "px4": 6 << 16}  # GUIDED; OFFBOARD
# E_max of the short mission through the same mixed stand-ins at this branch's start (a38d52a:
# stand-ins hovering at the start, arming at once, one origin, one clock), flown on this host
TODAYS_E_MAX_M = 0.0875


def _standin_flight(tmp_path: Path, name: str, origins: str | None,
                    boots: str | None = None) -> tuple[dict, dict, dict]:
    """The short mission through stand-in autopilots (odd UAVs ArduPilot, even PX4) over
    signed links, forged disarms going to every stand-in meanwhile: (metrics, physics
    stats, forgeries sent)."""
    from slungload.soak_run import communicate_while

    out = tmp_path / name
    mission = short_mission_file(tmp_path)  # the whole flight, shorter
    offset = free_offset()
    # the default clock, lockstep at real time, as a real autopilot flies: with one the onboard's
    # MPC solves in the background on the wall clock, and "as fast as possible" on a host with
    # two CPU burners and a second test fleet left it skipping instants (E_max 1.1 m, once)
    argv = [*CLI, "sitl", "--mission", str(mission), "--no-web", "--json",
            "--out", str(out), "--port-offset", str(offset), "--autopilot-standin", "mixed"]
    argv += ["--standin-ekf-origins", origins] if origins else []
    argv += ["--standin-boot-s", boots] if boots else []
    proc = subprocess.Popen(argv,
                            stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    sent = {}
    n_uavs = load_mission(mission).world.n_uavs
    stdout, stderr = communicate_while(proc, lambda stop: sent.update(_forge_to_standins(
        contract.Ports.shifted(offset), n_uavs, stop)), timeout_s=900)
    assert proc.returncode == 0, stderr[-3000:]
    metrics = json.loads(stdout)
    stats = json.loads((out / "physics_stats.json").read_text())
    print(f"{name}: E_mean {metrics['e_mean_m']:.3f} m, E_max {metrics['e_max_m']:.3f} m, "
          f"{stats['standin'][0]['setpoints']} setpoints; forged {sent}; stand-in signing "
          f"{stats['standin_signing']}")
    assert metrics["completed"] is True, metrics["failure_reason"]
    for i, ap in enumerate(stats["standin"], 1):
        # the autopilot was put in its velocity mode, armed once (after its pre-arm checks
        # passed: none refused), took off (ArduPilot by NAV_TAKEOFF, PX4 by setpoint) without
        # its take-off cancelled or an auto-disarm, and was flown by velocity setpoints
        assert ap["flavour"] == ("ardupilot" if i % 2 else "px4") and ap["armed"] is True
        assert ap["custom_mode"] == STANDIN_MODES[ap["flavour"]]
        assert ap["mode_changes"] == 1 and not ap["landed"]
        assert ap["commands"]["400"] == 1 and ap["arm_refusals"] == 0
        assert ap["takeoffs"] == (1 if i % 2 else 0) and ap["takeoffs_cancelled"] == 0
        assert ap["auto_disarms"] == 0
        # at >= 10 Hz of simulated time over the whole flight
        assert ap["setpoints"] >= 10 * metrics["sim_time_s"]
    # every setpoint the stand-ins took came signed with the run's key; the forgeries did not
    signed = stats["standin_signing"]
    assert signed["verified"] >= sum(ap["setpoints"] for ap in stats["standin"])
    assert sent["unsigned"] > 0 and sent["wrong key"] > 0
    assert signed["unsigned"] >= 1 and signed["bad_signature"] >= 1
    assert signed["unsigned"] <= sent["unsigned"]
    assert signed["bad_signature"] <= sent["wrong key"] and signed["replayed"] == 0
    logs = {}
    for i in range(1, len(stats["standin"]) + 1):  # and each onboard verified its autopilot
        logs[i] = next(out.glob(f"**/onboard_{i}.log")).read_text()
        assert re.search(r"autopilot link signing: [1-9]\d* frames signed, [1-9]\d* verified; "
                         r"refused 0 unsigned, 0 with a bad signature, 0 replayed",
                         logs[i]), logs[i][-2000:]
    return metrics, stats, logs


def test_onboards_fly_through_stand_in_autopilots_whose_ekf_origins_differ(tmp_path: Path):
    """Each onboard flies its UAV through a stand-in ArduPilot or PX4 over a signed link (the
    default key), while forged disarms (unsigned, wrong key) go to every stand-in: they are
    refused and counted, every autopilot stays armed in its velocity mode. The stand-ins as the
    firmware (issue 17): landed and disarmed, pre-arm checks failing the first 5 s, an EKF
    origin only after 1 s; each onboard's pre-flight takes off (ArduPilot NAV_TAKEOFF, PX4 by
    setpoint). Then again with the stand-ins' EKF origins 30 m apart (one 7 m higher) and their
    clocks booted 0, 3, 10 and 60 minutes before the simulation's 0: each onboard reads its
    autopilot's GPS_GLOBAL_ORIGIN (PX4 streams it, ArduPilot is asked) and SYSTEM_TIME, flies
    in the mission's frame and on its clock, and the formation flies as with one origin and one
    clock, and as at this branch's start (E_max within 0.1 m of each)."""
    same, _, _ = _standin_flight(tmp_path, "same-origin", None)
    spread, _, logs = _standin_flight(tmp_path, "spread-origins", SPREAD_ORIGINS, SPREAD_BOOTS)
    for i, ned in enumerate(SPREAD_ORIGINS.split(";"), 1):
        found = re.search(r"its local frame is at N, E, D = \[([-\d.e]+), ([-\d.e]+), "
                          r"([-\d.e]+)\] m in the mission's", logs[i])
        assert found is not None, logs[i][-2000:]
        # the origin on the wire is in 1e-7 deg and mm steps: within 1 cm
        assert np.allclose([float(g) for g in found.groups()],
                           [float(x) for x in ned.split(",")], atol=0.01), found.group(0)
    for i, boot in enumerate(SPREAD_BOOTS.split(","), 1):
        assert f"(booted {float(boot):.1f} s before the mission clock's 0)" in logs[i], logs[i]
    print(f"E_max: one origin {same['e_max_m']:.4f} m, origins 30 m apart and clocks minutes "
          f"apart {spread['e_max_m']:.4f} m; at this branch's start {TODAYS_E_MAX_M:.4f} m")
    assert abs(spread["e_max_m"] - same["e_max_m"]) < 0.1
    assert abs(same["e_max_m"] - TODAYS_E_MAX_M) < 0.1
    assert abs(spread["e_max_m"] - TODAYS_E_MAX_M) < 0.1
