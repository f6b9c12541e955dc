"""Issue 10: a slow host slows the flight, never crashes it.

- the default clock (lockstep throttled to the wall clock) flies the mission from a cold numba
  cache with two CPU burners alongside, and matches the in-process run;
- the ground station starts nothing before every process has said it is ready;
- the terminal tells the story; bad clock flags are refused before anything starts.
"""

from __future__ import annotations

import dataclasses
import json
import os
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

os.environ.setdefault("MAVLINK20", "1")
from pymavlink import mavutil  # noqa: E402
from sitl_helpers import HOP_GOAL_NE_M, free_offset, short_mission_file  # noqa: E402  (tests/sitl, on the test path)
from waiting import wait_until  # noqa: E402

from mavlink_fleet import contract  # noqa: E402
from slungload.cli import outcome_lines  # noqa: E402
from slungload.event_log import EventLog, EventTail, names_text  # noqa: E402
from slungload.mission import load_mission, mission_to_toml  # noqa: E402
from slungload.run_folder import load_series  # noqa: E402
from slungload.runner import run_mission  # noqa: E402
from slungload.sitl import StoryTeller  # noqa: E402

CLI = [sys.executable, "-m", "slungload.cli"]
BURN = "while True: pass"


@pytest.fixture
def two_cpu_burners():
    """Two busy processes at normal priority for the length of the test (a loaded host)."""
    procs = [subprocess.Popen([sys.executable, "-c", BURN]) for _ in range(2)]
    yield procs
    for p in procs:
        p.kill()
        p.wait()


@pytest.mark.slow
def test_default_clock_from_a_cold_cache_on_a_busy_host(tmp_path: Path, two_cpu_burners):
    """`slungload sitl` with no clock flag, every compiled function compiled in this run
    (fresh NUMBA_CACHE_DIR), two CPU burners: the mission completes as in-process. (A 14 m hop
    of paper-obstacles: the default clock is real time, and the compile is what is tested; the
    whole mission from a cold cache is README's first command, tried before each resolve.)"""
    out = tmp_path / "run"
    mission = short_mission_file(tmp_path, HOP_GOAL_NE_M)
    env = dict(os.environ, NUMBA_CACHE_DIR=str(tmp_path / "numba-cache"))
    proc = subprocess.run([*CLI, "sitl", "--mission", str(mission), "--no-web", "--json",
                           "--out", str(out), "--port-offset", str(free_offset())],
                          capture_output=True, text=True, env=env, timeout=1500)
    assert proc.returncode == 0, proc.stderr[-4000:]
    sitl = json.loads(proc.stdout)  # --json: stdout is one JSON object, nothing else
    ref = run_mission(load_mission(str(mission))).metrics
    stats = json.loads((out / "physics_stats.json").read_text())
    print(f"\ncold cache + 2 burners, default clock: E_mean {sitl['e_mean_m']:.5f} m "
          f"(in-process {ref.e_mean_m:.5f}), max tilt {sitl['max_tilt_deg']:.1f} deg, "
          f"flight {stats['flight_wall_s']:.1f} s wall for {stats['flight_sim_s']:.1f} s")
    assert sitl["completed"] is True, sitl["failure_reason"]
    assert sitl["e_mean_m"] == pytest.approx(ref.e_mean_m, rel=0.02)
    assert sitl["max_tilt_deg"] < 30.0
    # the cache really was cold: the launcher compiled, and said so
    assert "compiling the physics and the controllers" in proc.stderr
    assert any((tmp_path / "numba-cache").rglob("*.nbi"))
    # lockstep x1: never ahead of the wall clock (a busy host can only make it slower)
    assert stats["flight_wall_s"] >= 0.99 * stats["flight_sim_s"] - 0.05
    assert stats["missed"] == 0 and stats["free_running"] is False
    # the story: the ready handshake and a progress line every 10 s of mission time
    assert "fleet ready: 4/4" in proc.stderr
    progress = [ln for ln in proc.stderr.splitlines() if ln.startswith("t = ")]
    assert len(progress) >= int(sitl["sim_time_s"] // 10), proc.stderr[-3000:]


def _first_packet_time_us(tlog: Path, match) -> float | None:
    log = mavutil.mavlink_connection(str(tlog))
    while (msg := log.recv_match()) is not None:
        if match(msg):
            return msg._timestamp
    return None


@pytest.mark.slow
def test_no_waypoint_before_every_onboard_is_ready(tmp_path: Path):
    """Onboard 3 is started once the ground station waits for it alone (the physics and the
    other onboards ready: a condition, not a guess at compile times on a busy host) and says
    ready 3 s after it boots: it is heard booting, the ground station waits for it, and no
    way-point (nor ARM) goes to any UAV before it is ready. The mission starts at once
    (``flight.start_ahead_s = 0``): the lockstep clock runs on during the ARM / MISSION_START
    handshake, past instant 0, and each outer instant is still sampled at the instant."""
    spec = load_mission(str(short_mission_file(tmp_path, HOP_GOAL_NE_M)))  # the start is tested
    spec = dataclasses.replace(spec, flight=dataclasses.replace(spec.flight, start_ahead_s=0.0))
    mission = str(tmp_path / "mission.toml")
    Path(mission).write_text(mission_to_toml(spec))
    off = ["--port-offset", str(free_offset())]
    logs = tmp_path / "logs"
    logs.mkdir()
    procs = []

    def start(name, argv):
        f = open(logs / f"{name}.log", "w")  # noqa: SIM115 - closed with the process
        procs.append((subprocess.Popen([*CLI, *argv], stdout=f, stderr=subprocess.STDOUT,
                                       stdin=subprocess.DEVNULL), f))
        return procs[-1][0]

    try:
        gcs = start("gcs", ["gcs", "--mission", mission, "--out", str(tmp_path), *off])
        start("physics", ["physics", "--mission", mission, "--lockstep", *off])
        for i in (1, 2, 4):
            start(f"onboard_{i}", ["onboard", "--id", str(i), "--mission", mission, *off])

        def waiting_for_3_alone() -> bool:
            path = tmp_path / "events.jsonl"
            lines = path.read_text().splitlines() if path.is_file() else []
            return any(json.loads(ln).get("for") == ["onboard 3"] for ln in lines if ln)

        wait_until(waiting_for_3_alone, 600, lambda: "the ground station never waited for "
                   "onboard 3 alone: " + (logs / "gcs.log").read_text()[-2000:])
        start("onboard_3", ["onboard", "--id", "3", "--mission", mission, *off,
                            "--delay-ready-s", "3"])
        assert gcs.wait(timeout=900) == 0, (logs / "gcs.log").read_text()[-3000:]
    finally:
        for p, f in procs:
            if p.poll() is None:
                p.kill()
            p.wait()
            f.close()
    metrics = json.loads((tmp_path / "metrics.json").read_text())
    assert metrics["completed"] is True, metrics["failure_reason"]
    series, _ = load_series(tmp_path)
    k = np.arange(len(series.outer_time_s))
    # lockstep telemetry comes on every outer instant: each instant is sampled at itself
    assert np.allclose(series.outer_time_s, k * spec.mpc.dt_s, atol=1e-6), \
        series.outer_time_s[:5]
    tlog = tmp_path / "flight.tlog"

    def beat(i, status):
        return lambda m: (m.get_type() == "HEARTBEAT" and m.get_srcSystem() == i
                          and m.get_srcComponent() == 191 and m.system_status == status)

    booting = _first_packet_time_us(tlog, beat(3, mavutil.mavlink.MAV_STATE_BOOT))
    ready = _first_packet_time_us(tlog, beat(3, mavutil.mavlink.MAV_STATE_STANDBY))
    first_wp = _first_packet_time_us(
        tlog, lambda m: m.get_type() == "SET_POSITION_TARGET_LOCAL_NED"
        and m.get_srcSystem() == contract.SYS_GCS)
    first_cmd = _first_packet_time_us(
        tlog, lambda m: m.get_type() == "COMMAND_LONG" and m.get_srcSystem() == contract.SYS_GCS
        and m.target_component == contract.COMP_ONBOARD)  # (the fleet's mode goes to 100.1)
    assert booting is not None and ready is not None and first_wp is not None
    print(f"\nonboard 3 heard booting {ready - booting:.1f} s before it said ready; first "
          f"way-point {first_wp - ready:.2f} s after")
    assert ready - booting >= 1.0  # heard booting (beacon at 1 Hz) well before it was ready
    assert first_wp >= ready and first_cmd >= ready
    # the event log says what the start waited for, last of all onboard 3
    events = [json.loads(ln) for ln in (tmp_path / "events.jsonl").read_text().splitlines()]
    waits = [e["for"] for e in events if e["event"] == "waiting"]
    assert ["onboard 3"] in waits
    kinds = [e["event"] for e in events]
    assert kinds.index("fleet_ready") < kinds.index("first_waypoint") < kinds.index("progress")
    assert kinds[-1] == "mission_over" and events[-1]["completed"] is True


def test_event_tail_reads_whole_lines_only(tmp_path: Path):
    path = tmp_path / "events.jsonl"
    log = EventLog(path, clock=lambda: 100.0)
    tail = EventTail(path)
    assert list(tail.new()) == []
    log.write("waiting", **{"for": ["physics"]})
    with open(path, "a") as f:  # a line half written by a crashing process
        f.write('{"event": "progr')
    got = list(tail.new())
    assert got == [{"event": "waiting", "wall_unix_s": 100.0, "sim_s": None,
                    "for": ["physics"]}]
    with open(path, "a") as f:
        f.write('ess", "t_s": 1.0}\nnot json\n')
    log.write("mission_over", sim_s=float("nan"), completed=True)
    got = list(tail.new())
    assert [e["event"] for e in got] == ["progress", "mission_over"]  # "not json" skipped
    assert got[1]["sim_s"] is None  # NaN is not JSON: written as null
    log.close()


def test_names_text():
    assert names_text(["physics", "onboard 1", "onboard 2", "onboard 3", "onboard 7"]) == (
        "physics, onboards 1-3, 7")
    assert names_text(["onboard 3"]) == "onboard 3"
    assert names_text(["physics"]) == "physics"
    assert names_text([f"onboard {i}" for i in range(32, 0, -1)]) == "onboards 1-32"


def test_progress_line_says_when_the_host_cannot_keep_up():
    lines = []
    story = StoryTeller(Path("/nonexistent"), speed=1.0, free_running=False,
                        launched_unix_s=0.0, log=lines.append)
    ev = {"t_s": 20.0, "goal_distance_m": 50.0, "e_m": 0.05, "speed": 0.62}
    slow = story._progress_line(ev)
    assert "x0.62 real time" in slow and "cannot keep up" in slow and "exact" in slow
    fine = story._progress_line(dict(ev, speed=0.99))
    assert "cannot keep up" not in fine
    free = StoryTeller(Path("/nonexistent"), speed=2.0, free_running=True, launched_unix_s=0.0)
    assert "late commands are counted" in free._progress_line(dict(ev, speed=1.2))


def test_outcome_lines(tmp_path: Path):
    done = {"completed": True, "failure_reason": None, "sim_time_s": 80.5, "e_mean_m": 0.0371,
            "e_max_m": 0.163, "max_tilt_deg": 19.0}
    lines = outcome_lines(done, tmp_path)
    assert lines[0] == (f"COMPLETED in 80.5 s: E_mean 0.037 m, E_max 0.16 m, max tilt 19.0 "
                        f"deg, run folder {tmp_path}")
    assert lines[-1] == f"replay: slungload replay {tmp_path}"
    failed = dict(done, completed=False, sim_time_s=12.25,
                  failure_reason="tilt 175.0 deg over 30 deg")
    (tmp_path / "physics_stats.json").write_text(json.dumps(
        {"free_running": True, "steps": 1000, "n_uavs": 4, "missed": 40}))
    lines = outcome_lines(failed, tmp_path)
    assert lines[0].startswith("FAILED at t = 12.2 s: tilt 175.0 deg over 30 deg")
    assert lines[1] == "free-running: 40 late motor commands of 4000 (1.00 %)"


@pytest.mark.parametrize(("argv", "needle"), [
    (["sitl", "--speed", "0"], "--speed = 0 must be > 0"),
    (["sitl", "--speed", "nan"], "--speed = nan must be > 0"),
    (["sitl", "--speed", "fast"], "--speed = 'fast' must be a number"),
    (["sitl", "--lockstep", "--free-running"], "--free-running needs a finite --speed"),
    (["physics", "--speed", "-1"], "--speed = -1 must be > 0"),
])
def test_bad_clock_flags_are_refused_before_anything_starts(argv, needle, tmp_path):
    proc = subprocess.run([*CLI, *argv, "--port-offset", str(free_offset())],
                          capture_output=True, text=True,
                          timeout=120, cwd=tmp_path)
    assert proc.returncode == 2, proc.stderr
    assert needle in proc.stderr
    assert "Traceback" not in proc.stderr
    assert not (tmp_path / "runs").exists()  # nothing was started or written


def test_throttle_never_runs_ahead_and_does_not_race_after_a_stall():
    from slungload.processes.physics_node import ThrottleSchedule

    sch = ThrottleSchedule(step_s=0.01, catch_up_s=0.1)
    sch.start(100.0)
    assert sch.due(1, 100.002) == 100.01  # early: wait for the wall clock
    assert sch.due(2, 100.05) == 100.02  # 30 ms behind: caught up (runs faster for a moment)
    assert sch.due(3, 101.0) == 101.0  # stalled ~1 s: no race, the schedule moves on
    assert abs(sch.due(4, 101.0) - 101.01) < 1e-12  # and then x1 again from there
    sch.stood(5.0)  # paused 5 s
    assert abs(sch.due(5, 106.0) - 106.02) < 1e-12


def test_the_start_gives_up_naming_who_never_became_ready():
    """No physics, onboard 2 heard booting only: after its time-out the ground station says
    which processes it waited for and which it never heard, and sends no way-point."""
    from mavlink_fleet import contract, transport
    from slungload.processes.gcs_node import GroundStation

    link = transport.Link(0, src_system=contract.SYS_GCS, src_component=contract.COMP_GCS)
    peer = transport.Link(0, src_system=2, src_component=contract.COMP_ONBOARD)
    try:
        gs = GroundStation(load_mission("paper-obstacles"), link, start_timeout_s=3.0)
        with transport.BootBeacon(peer, (contract.HOST, link.port),
                                  mav_type=contract.mavlink.MAV_TYPE_ONBOARD_CONTROLLER,
                                  autopilot=contract.mavlink.MAV_AUTOPILOT_INVALID,
                                  src_system=2, src_component=contract.COMP_ONBOARD,
                                  period_s=0.2):
            with pytest.raises(TimeoutError) as info:
                gs.start()
        msg = str(info.value)
        assert "not ready after 3 s: physics, onboards 1-4" in msg
        assert "never heard: physics, onboards 1, 3-4" in msg  # onboard 2 was heard booting
        assert gs.process_state == {"onboard 2": "boot"}
        # nothing but the GCS's HEARTBEAT was sent to the onboard that was heard
        assert {m.get_type() for m, _, _ in peer.poll(0.2)} <= {"HEARTBEAT"}
        assert [e["event"] for e in gs.events.events].count("first_waypoint") == 0
    finally:
        link.close()
        peer.close()


def test_the_physics_warm_up_compiles_the_signature_the_flight_steps_with():
    """The warm-up steps a scratch copy of the world; the flight's first step must then find
    its compiled code (a copied atmosphere had writable tables, the flight's are read-only:
    numba compiled the step again at t = 0, seconds on a busy host while every onboard's state
    time-out ran, and the stand-in runs of paper-obstacles died with "physics lost"). In a
    fresh interpreter: the compiled signatures are per process."""
    script = """if True:
        from slungload.mission import load_mission
        from slungload.processes.physics_node import warm_up_step_path
        from slungload.runner import make_world
        from vehicle_sim import dynamics
        mission = load_mission("paper-obstacles")
        world = make_world(mission)
        cmd = world.config.hover_motor_commands()
        warm_up_step_path(world, cmd)
        warmed = len(dynamics.advance.signatures)
        assert world.time_s == 0.0, world.time_s  # the scratch copy stepped, not the world
        world.step(cmd, mission.inner.dt_s)
        print(warmed, len(dynamics.advance.signatures))
    """
    out = subprocess.run([sys.executable, "-c", script], capture_output=True, text=True,
                         timeout=600)
    assert out.returncode == 0, out.stderr[-2000:]
    assert out.stdout.split() == ["1", "1"], out.stdout
