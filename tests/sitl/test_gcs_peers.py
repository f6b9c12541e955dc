"""A real ground-station peer on the forward port (issue 14): MAVSDK (its C++ core, through the
mavsdk Python package) connected to 14550 + offset during a SITL flight of the short mission
finds systems 1..M, 100 and the ground station's 250 and no other, and reads each UAV as a vehicle: on the map (lat/lon
through the mission's origin, to < 0.1 m of its NED position), armed, in the air, in a named
flight mode, with a battery and every health check passed."""

from __future__ import annotations

import math
import os
import subprocess
import sys
import time

import pytest

os.environ.setdefault("MAVLINK20", "1")
from pymavlink import mavutil  # noqa: E402
from sitl_helpers import free_offset, short_mission_file  # noqa: E402

from mavlink_fleet import contract  # noqa: E402
from slungload.mission import load_mission  # noqa: E402

pytestmark = pytest.mark.slow
DEADLINE_S = 600.0


def _mavsdk():
    try:
        import mavsdk
        from mavsdk.plugins.telemetry import FlightMode, Telemetry
    except (ImportError, OSError) as exc:  # the package, or its bundled library
        if os.environ.get("CI") == "true":
            pytest.fail(f"CI needs MAVSDK for the peer tests: {exc}")
        pytest.skip(f"no MAVSDK: {exc} (pip install mavsdk)")
    return mavsdk, Telemetry, FlightMode


def test_mavsdk_sees_each_uav_as_a_vehicle_on_the_map(tmp_path):
    mavsdk, Telemetry, FlightMode = _mavsdk()
    mission_file = short_mission_file(tmp_path)
    mission = load_mission(str(mission_file))
    m = mission.world.n_uavs
    offset = free_offset()
    ports = contract.Ports.shifted(offset)
    sdk = mavsdk.Mavsdk(mavsdk.Configuration.create_with_component_type(
        mavsdk.ComponentType.GROUND_STATION))
    result = sdk.add_any_connection(f"udpin://127.0.0.1:{ports.gcs_forward}")
    assert result == mavsdk.ConnectionResult.SUCCESS, result
    out = tmp_path / "run"
    # x1: the flight lasts its 26.5 s of simulated time in wall time, long enough to look
    proc = subprocess.Popen([sys.executable, "-m", "slungload.cli", "sitl", "--mission",
                             str(mission_file), "--speed", "1", "--no-web", "--json", "--out",
                             str(out), "--port-offset", str(offset)],
                            stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    seen: dict[int, dict] = {}  # each UAV's first state that looked flying the mission
    last: dict[int, dict] = {}
    try:
        telemetry: dict[int, object] = {}
        deadline = time.monotonic() + DEADLINE_S
        while time.monotonic() < deadline and proc.poll() is None:
            for system in sdk.get_systems():
                sid = system.get_system_id()
                if sid not in telemetry:
                    telemetry[sid] = Telemetry(system)
            for sid, tel in telemetry.items():
                if sid in seen or not 1 <= sid <= m:
                    continue
                pos, battery = tel.position(), tel.battery()
                state = {"armed": tel.armed(), "in_air": tel.in_air(),
                         "mode": FlightMode(tel.flight_mode()).name,
                         "health": tel.health_all_ok(),
                         "lat": pos.latitude_deg, "lon": pos.longitude_deg,
                         "alt": pos.absolute_altitude_m, "volts": battery.voltage_v,
                         "remaining": battery.remaining_percent}
                last[sid] = state
                if (state["armed"] and state["in_air"] and state["health"]
                        and state["mode"] == "OFFBOARD"  # flown by its onboard's commands
                        and math.isfinite(state["lat"]) and math.isfinite(state["volts"])):
                    seen[sid] = state
            if len(seen) == m:
                break
            time.sleep(0.2)
        systems = sorted(s.get_system_id() for s in sdk.get_systems())
        stdout, stderr = proc.communicate(timeout=DEADLINE_S)
    finally:
        if proc.poll() is None:
            proc.kill()
        sdk.destroy()
    assert proc.returncode == 0, stderr[-3000:]
    print(f"MAVSDK systems {systems}; UAV 1: {seen.get(1)}")
    # the UAVs, the payload and the ground station (its MAV_TYPE_GCS heartbeat): no stray
    # system (MAVSDK's own 245 once came back through the forward)
    assert systems == [*range(1, m + 1), contract.SYS_PAYLOAD, contract.SYS_GCS]
    assert sorted(seen) == list(range(1, m + 1)), f"not every UAV looked flying: {last}"
    for state in seen.values():
        assert 0.0 < state["remaining"] <= 100.0 and 10.0 < state["volts"] < 20.0, state

    # on the map: every GLOBAL_POSITION_INT the UAVs sent, back through the origin, is their
    # LOCAL_POSITION_NED of the same instant to < 0.1 m; MAVSDK's positions are among them
    local, glob = {}, {}
    tlog = mavutil.mavlink_connection(str(out / "flight.tlog"))
    while (msg := tlog.recv_match(type=["LOCAL_POSITION_NED", "GLOBAL_POSITION_INT"])) is not None:
        key = (msg.get_srcSystem(), msg.time_boot_ms)
        if msg.get_srcComponent() != contract.COMP_AUTOPILOT or not 1 <= key[0] <= m:
            continue
        if msg.get_type() == "LOCAL_POSITION_NED":
            local[key] = (msg.x, msg.y, msg.z)
        else:
            glob[key] = (msg.lat * 1e-7, msg.lon * 1e-7, msg.alt * 1e-3)
    both = sorted(set(local) & set(glob))
    assert len(both) >= 10 * m, (len(local), len(glob))
    worst = 0.0
    for key in both:
        ned = mission.origin.to_ned(*glob[key])
        worst = max(worst, math.dist(ned, local[key]))
    print(f"{len(both)} GLOBAL_POSITION_INT vs LOCAL_POSITION_NED: worst {worst:.4f} m")
    assert worst < 0.1
    for sid, state in seen.items():
        sent = [g for (s, _), g in glob.items() if s == sid]
        assert min(math.dist((state["lat"], state["lon"]), g[:2]) for g in sent) < 1e-9


def test_mavsdk_reads_and_sets_parameters_and_every_command_is_answered(tmp_path):
    """Signing off (a peer without the key is otherwise read-only): through the ground
    station's routing MAVSDK lists UAV 1's parameters, sets one (the physics' failsafe hold,
    every UAV then says the new value), sets a message rate, reads the autopilot version, and a
    command the simulated vehicles do not take (return to launch) is answered UNSUPPORTED at
    once, not left to time out."""
    mavsdk, _, _ = _mavsdk()
    from mavsdk.plugins.action import Action
    from mavsdk.plugins.info import Info
    from mavsdk.plugins.param import Param
    from mavsdk.plugins.telemetry import Telemetry

    mission_file = short_mission_file(tmp_path)
    offset = free_offset()
    ports = contract.Ports.shifted(offset)
    sdk = mavsdk.Mavsdk(mavsdk.Configuration.create_with_component_type(
        mavsdk.ComponentType.GROUND_STATION))
    assert sdk.add_any_connection(f"udpin://127.0.0.1:{ports.gcs_forward}") \
        == mavsdk.ConnectionResult.SUCCESS
    out = tmp_path / "run"
    proc = subprocess.Popen([sys.executable, "-m", "slungload.cli", "sitl", "--mission",
                             str(mission_file), "--speed", "1", "--no-web", "--no-signing",
                             "--json", "--out", str(out), "--port-offset", str(offset)],
                            stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    try:
        deadline = time.monotonic() + DEADLINE_S
        uav1 = None
        while uav1 is None:
            assert time.monotonic() < deadline and proc.poll() is None, "UAV 1 never seen"
            uav1 = next((s for s in sdk.get_systems() if s.get_system_id() == 1), None)
            time.sleep(0.2)
        param = Param(uav1)
        names = sorted(p.name for p in param.get_all_params().float_params)
        param.set_param_float("FS_HOLD_S", 7.0)
        hold = param.get_param_float("FS_HOLD_S")
        Telemetry(uav1).set_rate_position(2.0)  # raises unless the vehicle accepts
        version = Info(uav1).get_version()
        t0 = time.monotonic()
        with pytest.raises(Exception, match="UNSUPPORTED"):
            Action(uav1).return_to_launch()
        answered_s = time.monotonic() - t0
        stdout, stderr = proc.communicate(timeout=DEADLINE_S)
    finally:
        if proc.poll() is None:
            proc.kill()
        sdk.destroy()
    print(f"UAV 1 parameters {names}; FS_HOLD_S {hold}; {version}; RTL answered in "
          f"{answered_s:.2f} s")
    assert proc.returncode == 0, stderr[-3000:]
    assert names == ["FS_CMD_TMO", "FS_HOLD_S", "FS_LAND_ALT", "FS_LAND_SPD"]
    assert hold == pytest.approx(7.0)
    assert answered_s < 5.0  # an answer, not MAVSDK's time-out and retries
    log = (out / "logs" / "physics.log").read_text()
    assert "FS_HOLD_S set to 7 (every UAV)" in log


def test_mavsdk_hold_stops_the_payload_and_the_mission_goes_on(tmp_path):
    """Signing off: MAVSDK's ``action.hold()`` on UAV 1 holds the fleet (the reference stands,
    every onboard holds): the payload's speed is under 0.1 m/s from 3 s after the hold until
    MAVSDK's ``start_mission()`` continues it, and the mission then completes."""
    import json

    mavsdk, Telemetry, FlightMode = _mavsdk()
    from mavsdk.plugins.action import Action
    from mavsdk.plugins.mission import Mission

    mission_file = short_mission_file(tmp_path)
    offset = free_offset()
    ports = contract.Ports.shifted(offset)
    sdk = mavsdk.Mavsdk(mavsdk.Configuration.create_with_component_type(
        mavsdk.ComponentType.GROUND_STATION))
    assert sdk.add_any_connection(f"udpin://127.0.0.1:{ports.gcs_forward}") \
        == mavsdk.ConnectionResult.SUCCESS
    out = tmp_path / "run"
    proc = subprocess.Popen([sys.executable, "-m", "slungload.cli", "sitl", "--mission",
                             str(mission_file), "--speed", "1", "--no-web", "--no-signing",
                             "--json", "--out", str(out), "--port-offset", str(offset)],
                            stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    try:
        deadline = time.monotonic() + DEADLINE_S
        uav1 = tel = None
        while tel is None or FlightMode(tel.flight_mode()).name != "OFFBOARD":
            assert time.monotonic() < deadline and proc.poll() is None, "UAV 1 never flew"
            uav1 = uav1 or next((s for s in sdk.get_systems() if s.get_system_id() == 1), None)
            tel = tel or (Telemetry(uav1) if uav1 is not None else None)
            time.sleep(0.2)
        time.sleep(3.0)  # under way (x1: 3 s of flight)
        Action(uav1).hold()  # raises unless accepted
        time.sleep(6.0)
        Mission(uav1).start_mission()
        stdout, stderr = proc.communicate(timeout=DEADLINE_S)
    finally:
        if proc.poll() is None:
            proc.kill()
        sdk.destroy()
    assert proc.returncode == 0, stderr[-3000:]
    metrics = json.loads(stdout)
    assert metrics["completed"] is True, metrics["failure_reason"]
    evs = [json.loads(ln) for ln in (out / "events.jsonl").read_text().splitlines()]
    paused = next(e["sim_s"] for e in evs if e["event"] == "mission_paused")
    continued = next(e["sim_s"] for e in evs if e["event"] == "mission_continued")
    tlog = mavutil.mavlink_connection(str(out / "flight.tlog"))
    speeds = []
    while (msg := tlog.recv_match(type="LOCAL_POSITION_NED")) is not None:
        t = msg.time_boot_ms * 1e-3
        if msg.get_srcSystem() == contract.SYS_PAYLOAD and paused + 3.0 <= t <= continued:
            speeds.append(math.hypot(msg.vx, msg.vy))
    print(f"held at t = {paused:.2f} s, continued at {continued:.2f} s; payload speed from 3 s "
          f"after: max {max(speeds):.3f} m/s over {len(speeds)} samples; E_max "
          f"{metrics['e_max_m']:.3f} m")
    assert continued - paused >= 4.0 and len(speeds) >= 50
    assert max(speeds) < 0.1
