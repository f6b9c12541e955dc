"""Faults in flight, by real processes and kill -9: the ground station lost (the formation
holds, then lands), an onboard lost (the physics' failsafe flies its UAV down; restarted, it
rejoins), the physics lost (everyone exits, saying so). Lockstep, as fast as the host allows."""

from __future__ import annotations

import json
import re
import signal
import socket
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest
from sitl_helpers import alive, events, free_offset  # noqa: E402  (tests/sitl)
from waiting import wait_until  # noqa: E402

from mavlink_fleet import codec, contract
from slungload.mission import load_mission, mission_to_toml
from slungload.run_folder import load_series

CLI = [sys.executable, "-m", "slungload.cli"]
DEADLINE_S = 900.0
_PARSER = contract.mavlink.MAVLink(None)


def _messages(data: bytes) -> list:
    """The messages of a datagram: the fast codec's, or pymavlink's for the others."""
    return codec.parse_datagram(data) or _PARSER.parse_buffer(data) or []


def _mission_file(tmp_path: Path, **failsafe) -> Path:
    """paper-obstacles with some [failsafe] fields changed (shorter waits, same behaviour)."""
    text = mission_to_toml(load_mission("paper-obstacles"))
    for key, value in failsafe.items():
        text, n = re.subn(rf"^{key} = .*$", f"{key} = {value}", text, flags=re.M)
        assert n == 1, key
    path = tmp_path / "mission.in.toml"
    path.write_text(text)
    return path


class Fleet:
    """The processes of a lockstep fleet, started by hand (as scripts/sitl_by_hand.sh), with
    their logs in tmp_path/logs and the run folder tmp_path/run."""

    def __init__(self, tmp_path: Path, mission: Path) -> None:
        self.mission = str(mission)
        self.offset = free_offset()
        self.ports = contract.Ports.shifted(self.offset)
        self.logs = tmp_path / "logs"
        self.logs.mkdir()
        self.run = tmp_path / "run"
        self.procs: dict[str, subprocess.Popen] = {}
        self._files = []

    def start(self, name: str, *argv: str) -> subprocess.Popen:
        f = open(self.logs / f"{name}.log", "a")  # noqa: SIM115 - closed in stop()
        self._files.append(f)
        p = subprocess.Popen([*CLI, *argv, "--mission", self.mission,
                              "--port-offset", str(self.offset)], stdout=f,
                             stderr=subprocess.STDOUT, stdin=subprocess.DEVNULL)
        self.procs[name] = p
        return p

    def start_all(self) -> None:
        self.start("gcs", "gcs", "--out", str(self.run))
        self.start("physics", "physics", "--lockstep", "--stats",
                   str(self.logs / "physics_stats.json"))
        for i in range(1, 5):
            self.start_onboard(i)

    def start_onboard(self, i: int) -> subprocess.Popen:
        return self.start(f"onboard_{i}", "onboard", "--id", str(i))

    def log(self, name: str) -> str:
        return (self.logs / f"{name}.log").read_text(errors="replace")

    def kill(self, name: str) -> None:
        self.procs[name].send_signal(signal.SIGKILL)
        self.procs[name].wait(timeout=30)

    def wait_mission_time(self, t_s: float) -> None:
        def reached():
            return any(e["event"] == "progress" and e["t_s"] >= t_s for e in events(self.run))
        wait_until(reached, DEADLINE_S, lambda: f"mission time {t_s} s never reached: "
                   + self.log("gcs")[-2000:])

    def stop(self) -> None:
        for p in self.procs.values():
            if p.poll() is None:
                p.kill()
            p.wait()
        for f in self._files:
            f.close()


@pytest.fixture()
def fleet_factory(tmp_path):
    made = []

    def make(**failsafe) -> Fleet:
        fleet = Fleet(tmp_path, _mission_file(tmp_path, **failsafe))
        made.append(fleet)
        return fleet

    yield make
    for f in made:
        f.stop()


def _listen_as_gcs(fleet: Fleet, until, timeout_s: float = DEADLINE_S):
    """With the GCS dead, bind its port and read the physics' telemetry: returns the UAVs'
    positions {uav: [(t_s, ned)]} until ``until(positions)`` is true."""
    sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    sock.bind((contract.HOST, fleet.ports.gcs))
    sock.settimeout(1.0)
    positions: dict[int, list] = {i: [] for i in range(1, 5)}
    deadline = time.monotonic() + timeout_s
    try:
        while not until(positions):
            assert time.monotonic() < deadline, "the telemetry never showed what was awaited"
            try:
                data = sock.recv(65536)
            except TimeoutError:
                continue
            for msg in _messages(data):
                if (msg.get_type() == "LOCAL_POSITION_NED" and 1 <= msg.get_srcSystem() <= 4):
                    positions[msg.get_srcSystem()].append(
                        (msg.time_boot_ms * 1e-3, np.array([msg.x, msg.y, msg.z])))
    finally:
        sock.close()
    return positions


def _hold_points(fleet: Fleet) -> dict[int, tuple[float, np.ndarray]]:
    """From each onboard's log: when it declared the GCS lost and where it holds."""
    out = {}
    for i in range(1, 5):
        m = re.search(r"failsafe: holding at north (\S+) m, east (\S+) m \(t = (\S+) s\)",
                      fleet.log(f"onboard_{i}"))
        if m:
            out[i] = (float(m.group(3)), np.array([float(m.group(1)), float(m.group(2))]))
    return out


@pytest.mark.slow
def test_gcs_killed_the_formation_holds_its_slots_then_lands_together(fleet_factory):
    fleet = fleet_factory(gcs_loss_land_s=40.0)
    fleet.start_all()
    fleet.wait_mission_time(20.0)
    fleet.kill("gcs")
    hold_s, land_s = 30.0, 40.0
    landed_alt = load_mission("paper-obstacles").failsafe.land_altitude_m

    def enough(positions):
        holds = _hold_points(fleet)
        if len(holds) < 4:
            return False
        t_end = max(t for t, _ in holds.values()) + land_s + 20.0
        return all(p and p[-1][0] >= t_end for p in positions.values())

    positions = _listen_as_gcs(fleet, enough)
    holds = _hold_points(fleet)
    worst_hold, worst_settled, lowest_end = 0.0, 0.0, []
    for i, (t_decl, hold) in holds.items():
        samples = [(t, p) for t, p in positions[i] if t_decl <= t <= t_decl + hold_s]
        assert samples, f"UAV {i}: no telemetry during its hold"
        worst_hold = max(worst_hold, max(np.linalg.norm(p[:2] - hold) for _, p in samples))
        # once braked from cruise speed (the MPC's acceleration bound: ~1 m of stopping)
        worst_settled = max(worst_settled, max(np.linalg.norm(p[:2] - hold)
                                               for t, p in samples if t >= t_decl + 5.0))
        end = [p for t, p in positions[i] if t >= t_decl + land_s + 15.0]
        lowest_end.append(-end[-1][2])
        # landing: every UAV comes down to the landing altitude, still over its slot
        assert abs(-end[-1][2] - landed_alt) < 0.5, f"UAV {i} at {-end[-1][2]:.2f} m"
        assert np.linalg.norm(end[-1][:2] - hold) < 1.0
    print(f"\nGCS killed: worst horizontal distance from the hold point over {hold_s:g} s: "
          f"{worst_hold:.3f} m ({worst_settled:.3f} m from 5 s on); altitudes after landing "
          f"{np.round(lowest_end, 2).tolist()} m")
    assert worst_hold < 2.5  # braking from cruise speed, the payload swinging on
    assert worst_settled < 1.0
    for i in range(1, 5):
        assert fleet.procs[f"onboard_{i}"].poll() is None  # still flying its failsafe


@pytest.mark.slow
def test_gcs_killed_and_restarted_resumes_and_writes_one_run_folder(fleet_factory):
    """Killed at t = 20 s, a ground station started again at t = 40 s with --resume takes
    over: the first one's telemetry read back from the folder's tlog, the mission goes on
    from where the payload is, completes, and the one run folder holds both halves."""
    fleet = fleet_factory()
    fleet.start_all()
    fleet.wait_mission_time(20.0)
    fleet.kill("gcs")
    t0 = next(e["time_s"] for e in events(fleet.run) if e["event"] == "first_waypoint")
    _listen_as_gcs(fleet, lambda pos: bool(pos[1]) and pos[1][-1][0] >= t0 + 40.0)
    gcs = fleet.start("gcs_resumed", "gcs", "--out", str(fleet.run), "--resume")
    assert gcs.wait(timeout=DEADLINE_S) == 0, fleet.log("gcs_resumed")[-3000:]
    metrics = json.loads((fleet.run / "metrics.json").read_text())
    resumed = next(e for e in events(fleet.run) if e["event"] == "gcs_resumed")
    print(f"\nGCS killed at 20 s, resumed at {resumed['sim_s'] - t0:.1f} s (way-point "
          f"{resumed['index']}, {resumed['telemetry_gap_s']:.1f} s without a ground "
          f"station): completed {metrics['completed']}, E_mean {metrics['e_mean_m']:.3f} m, E_max "
          f"{metrics['e_max_m']:.3f} m")
    assert metrics["completed"] is True, metrics["failure_reason"]
    assert resumed["started"] == [1, 2, 3, 4]  # every onboard found flying its failsafe
    series, _ = load_series(fleet.run)
    t = series.time_s
    assert t[0] < 1.0 and (t < 20.0).sum() > 100  # the first half, read back from the tlog
    assert (t > 40.0).sum() > 100 and t[-1] > 60.0  # the second
    assert np.diff(t).max() > 15.0  # the gap with no ground station to record it
    outer = series.outer_time_s
    assert (outer < 20.0).sum() >= 38 and (outer > 40.0).sum() >= 20
    assert np.all(np.diff(outer) > 0)
    assert metrics["e_max_m"] < 1.0  # resumed from where the payload was, not from the clock


@pytest.mark.slow
def test_onboard_killed_and_restarted_rejoins_and_the_mission_completes(fleet_factory):
    """Restarted 3 s after the crash: the ground station re-arms and re-starts it and it
    rejoins (lockstep: the clock waited for it; a restart slower than the heartbeat time-out
    pauses the mission, the others holding, until the fleet is whole again)."""
    fleet = fleet_factory()
    fleet.start_all()
    fleet.wait_mission_time(20.0)
    fleet.kill("onboard_1")
    time.sleep(3.0)  # fault injection: the restart comes 3 s (wall) after the crash
    fleet.start_onboard(1)
    assert fleet.procs["gcs"].wait(timeout=DEADLINE_S) == 0, fleet.log("gcs")[-3000:]
    metrics = json.loads((fleet.run / "metrics.json").read_text())
    kinds = [e["event"] for e in events(fleet.run)]
    print(f"\nonboard 1 killed and restarted: completed {metrics['completed']}, E_mean "
          f"{metrics['e_mean_m']:.3f} m, E_max {metrics['e_max_m']:.3f} m, max tilt "
          f"{metrics['max_tilt_deg']:.1f} deg")
    assert "rejoined" in kinds
    if "mission_paused" in kinds:  # a slow restart (a busy host): paused, then on again
        assert kinds.index("mission_paused") < kinds.index("rejoined") < kinds.index(
            "mission_continued")
    assert metrics["completed"] is True, metrics["failure_reason"]


@pytest.mark.slow
def test_onboard_killed_for_good_the_physics_lands_its_uav_and_the_run_ends_saying_why(
        fleet_factory):
    fleet = fleet_factory(lockstep_wait_s=6.0, rejoin_window_s=20.0)
    fleet.start_all()
    fleet.wait_mission_time(20.0)
    fleet.kill("onboard_1")
    assert fleet.procs["gcs"].wait(timeout=DEADLINE_S) == 0, fleet.log("gcs")[-3000:]
    metrics = json.loads((fleet.run / "metrics.json").read_text())
    print(f"\nonboard 1 killed: {metrics['failure_reason']}")
    assert metrics["completed"] is False
    assert "onboard 1 lost" in metrics["failure_reason"]
    physics = fleet.log("physics")
    assert "UAV 1: no command for t = " in physics and "dropped from lockstep" in physics
    for i in (2, 3, 4):  # the others held (the mission paused), then their own failsafe
        assert "mission paused by the ground station" in fleet.log(f"onboard_{i}")
    assert metrics["min_uav_separation_m"] > 0.6  # UAV 1 came down beside them, not onto them
    # the physics flies UAV 1 down, upright: in the run's own telemetry (recorded until the
    # run ended, a rejoin window after the loss), its tilt after the drop stays within 30 deg
    # and it comes down to the landing altitude where that much flight was recorded
    fs = load_mission("paper-obstacles").failsafe
    drop_s = float(re.search(r"dropped from lockstep; failsafe: .*\(t = (\S+) s\)",
                             physics).group(1))
    series, _ = load_series(fleet.run)
    drop_s -= next(e["time_s"] for e in events(fleet.run) if e["event"] == "first_waypoint")
    after = series.time_s >= drop_s  # mission time
    assert after.sum() > 100, "no telemetry after the drop"
    x, y = series.uav_quat_wxyz[after, 0, 1], series.uav_quat_wxyz[after, 0, 2]
    tilt = np.degrees(np.arccos(np.clip(1 - 2 * (x * x + y * y), -1.0, 1.0)))
    alt = -series.uav_position_ned_m[after, 0, 2]
    flown_s = series.time_s[after][-1] - drop_s
    print(f"UAV 1 flown by the physics' failsafe for {flown_s:.1f} s: max tilt "
          f"{tilt.max():.1f} deg, altitude {alt[0]:.2f} -> {alt[-1]:.2f} m")
    assert tilt.max() < 30.0
    descent_s = (alt[0] - fs.land_altitude_m) / fs.land_speed_m_s
    if flown_s > fs.command_hold_s + descent_s + 3.0:  # a slow host records less of it
        assert abs(alt[-1] - fs.land_altitude_m) < 0.3
    fleet.procs["physics"].send_signal(signal.SIGTERM)  # stopped: it writes its stats
    assert fleet.procs["physics"].wait(timeout=120) == 0, fleet.log("physics")[-2000:]
    stats = json.loads((fleet.logs / "physics_stats.json").read_text())
    assert stats["failsafe_uavs"] == [1]


@pytest.mark.slow
def test_physics_killed_every_onboard_and_the_gcs_exit_saying_so(fleet_factory):
    fleet = fleet_factory()
    fleet.start_all()
    fleet.wait_mission_time(10.0)
    fleet.kill("physics")
    t_kill = time.monotonic()
    for i in range(1, 5):
        fleet.procs[f"onboard_{i}"].wait(timeout=60)
    onboards_s = time.monotonic() - t_kill
    wait_until(lambda: "physics lost" in fleet.log("gcs"), 60, "the GCS never said so")
    said_s = time.monotonic() - t_kill
    fleet.procs["gcs"].wait(timeout=300)
    print(f"\nphysics killed: the onboards exited after {onboards_s:.1f} s, the GCS said so "
          f"after {said_s:.1f} s and exited, its run folder written, after "
          f"{time.monotonic() - t_kill:.1f} s")
    for i in range(1, 5):
        assert fleet.procs[f"onboard_{i}"].returncode == 3
        assert "physics lost" in fleet.log(f"onboard_{i}")
    metrics = json.loads((fleet.run / "metrics.json").read_text())
    assert "physics lost" in metrics["failure_reason"]
    assert not any(alive(p.pid) for p in fleet.procs.values())
