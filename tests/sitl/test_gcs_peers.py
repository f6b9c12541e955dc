"""A real ground-station peer on the forward port (issue 14): MAVSDK (its C++ core, through the
mavsdk Python package) connected to 14550 + offset during one SITL flight of the short mission
(x1, signing off: a peer without the key is otherwise read-only).

It finds systems 1..M, 100 and the ground station's 250 and no other, and reads each UAV as a
vehicle: on the map (lat/lon through the mission's origin, to < 0.1 m of its NED position),
armed, in the air, in a named flight mode, with a battery and every health check passed.
Through the ground station's routing it lists UAV 1's parameters, sets one, sets a message rate,
reads the autopilot version, gets a command the vehicles do not take (change speed)
answered UNSUPPORTED at once; ``action.hold()`` holds the fleet (the payload's speed under
0.1 m/s from 3 s after it until ``start_mission()``; every vehicle in Hold meanwhile), and the
mission then completes. pymavlink's ``mavloss.py`` finds every source gap-free in the tlog.
A second flight: ``action.return_to_launch()`` mid-way brings the payload back to its start
around the zones, every vehicle in Return meanwhile."""

from __future__ import annotations

import json
import math
import os
import subprocess
import sys
import time

import numpy as np
import pytest

os.environ.setdefault("MAVLINK20", "1")
from pymavlink import mavutil  # noqa: E402
from sitl_helpers import free_offset, mavloss, short_mission_file  # noqa: E402

from mavlink_fleet import contract  # noqa: E402
from slungload.mission import load_mission  # noqa: E402

pytestmark = pytest.mark.slow
DEADLINE_S = 600.0
HOLD_S = 4.0  # wall seconds between the hold and the continue (x2: 8 s of flight)


def _mavsdk():
    try:
        import mavsdk
        from mavsdk.plugins.action import Action
        from mavsdk.plugins.info import Info
        from mavsdk.plugins.mission import Mission
        from mavsdk.plugins.param import Param
        from mavsdk.plugins.telemetry import FlightMode, Telemetry
    except (ImportError, OSError) as exc:  # the package, or its bundled library
        if os.environ.get("CI") == "true":
            pytest.fail(f"CI needs MAVSDK for the peer tests: {exc}")
        pytest.skip(f"no MAVSDK: {exc} (pip install mavsdk)")
    return mavsdk, Telemetry, FlightMode, Param, Info, Action, Mission


def _state(tel, FlightMode) -> dict:
    pos, battery = tel.position(), tel.battery()
    return {"armed": tel.armed(), "in_air": tel.in_air(),
            "mode": FlightMode(tel.flight_mode()).name, "health": tel.health_all_ok(),
            "lat": pos.latitude_deg, "lon": pos.longitude_deg, "volts": battery.voltage_v,
            "remaining": battery.remaining_percent}


def _flying(state: dict) -> bool:
    return (state["armed"] and state["in_air"] and state["health"]
            and state["mode"] == "OFFBOARD"  # flown by its onboard's commands
            and math.isfinite(state["lat"]) and math.isfinite(state["volts"]))


def _peer_and_fleet(mavsdk, mission_file, out, *, speed: float):
    """MAVSDK listening on the forward port of a fleet then launched (lockstep at ``speed``,
    signing off): (the Mavsdk, the launcher's Popen)."""
    offset = free_offset()
    sdk = mavsdk.Mavsdk(mavsdk.Configuration.create_with_component_type(
        mavsdk.ComponentType.GROUND_STATION))
    assert sdk.add_any_connection(
        f"udpin://127.0.0.1:{contract.Ports.shifted(offset).gcs_forward}") \
        == mavsdk.ConnectionResult.SUCCESS
    proc = subprocess.Popen([sys.executable, "-m", "slungload.cli", "sitl", "--mission",
                             str(mission_file), "--speed", repr(speed), "--no-web",
                             "--no-signing", "--json", "--out", str(out), "--port-offset",
                             str(offset)], stdout=subprocess.PIPE, stderr=subprocess.PIPE,
                            text=True)
    return sdk, proc


def _modes(tel, FlightMode, for_s: float, *, until: str | None = None, proc=None) -> list:
    """The flight modes MAVSDK reports over ``for_s`` of wall time (or until ``until``), in
    order, each once per run of it."""
    seen: list[str] = []
    end = time.monotonic() + for_s
    while time.monotonic() < end and (proc is None or proc.poll() is None):
        mode = FlightMode(tel.flight_mode()).name
        if not seen or seen[-1] != mode:
            seen.append(mode)
        if mode == until:
            break
        time.sleep(0.1)
    return seen


def test_mavsdk_sees_maps_and_commands_the_fleet(tmp_path):
    mavsdk, Telemetry, FlightMode, Param, Info, Action, Mission = _mavsdk()
    mission_file = short_mission_file(tmp_path)
    mission = load_mission(str(mission_file))
    m = mission.world.n_uavs
    out = tmp_path / "run"
    sdk, proc = _peer_and_fleet(mavsdk, mission_file, out, speed=2.0)
    seen: dict[int, dict] = {}  # each UAV's first state that looked flying the mission
    last: dict[int, dict] = {}
    try:
        telemetry: dict[int, object] = {}
        deadline = time.monotonic() + DEADLINE_S
        while len(seen) < m:
            assert time.monotonic() < deadline and proc.poll() is None, \
                f"not every UAV looked flying: {last}"
            for system in sdk.get_systems():
                if system.get_system_id() not in telemetry:
                    telemetry[system.get_system_id()] = (system, Telemetry(system))
            for sid, (_, tel) in telemetry.items():
                if 1 <= sid <= m and sid not in seen:
                    last[sid] = _state(tel, FlightMode)
                    if _flying(last[sid]):
                        seen[sid] = last[sid]
            time.sleep(0.2)
        systems = sorted(telemetry)
        uav1, tel1 = telemetry[1]

        param = Param(uav1)  # the parameter protocol, routed to the physics and back
        names = sorted(p.name for p in param.get_all_params().float_params)
        param.set_param_float("FS_HOLD_S", 7.0)
        hold_param = param.get_param_float("FS_HOLD_S")
        tel1.set_rate_position(2.0)  # SET_MESSAGE_INTERVAL: raises unless accepted
        version = Info(uav1).get_version()
        t0 = time.monotonic()
        with pytest.raises(Exception, match="UNSUPPORTED"):
            Action(uav1).set_current_speed(3.0)  # DO_CHANGE_SPEED: the planner sets the pace
        refused_in_s = time.monotonic() - t0

        while math.hypot(tel1.velocity_ned().north_m_s, tel1.velocity_ned().east_m_s) < 1.5:
            assert time.monotonic() < deadline and proc.poll() is None, "UAV 1 never sped up"
            time.sleep(0.1)  # under way: the hold has something to stop
        Action(uav1).hold()  # raises unless accepted
        held_modes = _modes(tel1, FlightMode, HOLD_S)  # each vehicle reports the fleet's mode
        Mission(uav1).start_mission()
        resumed_modes = _modes(tel1, FlightMode, 30.0, until="OFFBOARD", proc=proc)
        stdout, stderr = proc.communicate(timeout=DEADLINE_S)
    finally:
        if proc.poll() is None:
            proc.kill()
        sdk.destroy()
    assert proc.returncode == 0, stderr[-3000:]
    metrics = json.loads(stdout)
    print(f"MAVSDK systems {systems}; UAV 1: {seen[1]}; parameters {names}, FS_HOLD_S "
          f"{hold_param}; {version}; DO_CHANGE_SPEED answered in {refused_in_s:.2f} s")
    # the UAVs, the payload and the ground station (its MAV_TYPE_GCS heartbeat): no stray
    # system (MAVSDK's own 245 once came back through the forward)
    assert systems == [*range(1, m + 1), contract.SYS_PAYLOAD, contract.SYS_GCS]
    for state in seen.values():
        assert 0.0 < state["remaining"] <= 100.0 and 10.0 < state["volts"] < 20.0, state
    assert names == ["FS_CMD_TMO", "FS_HOLD_S", "FS_LAND_ALT", "FS_LAND_SPD"]
    assert hold_param == pytest.approx(7.0)
    assert refused_in_s < 5.0  # an answer, not MAVSDK's time-out and retries
    assert "FS_HOLD_S set to 7 (every UAV)" in (out / "logs" / "physics.log").read_text()
    assert metrics["completed"] is True, metrics["failure_reason"]
    # the fleet's mode on every vehicle: Hold from the hold to the continue, Offboard again
    print(f"UAV 1's modes: held {held_modes}, continued {resumed_modes}")
    assert held_modes[-1] == "HOLD" and held_modes[0] in ("OFFBOARD", "HOLD")
    assert resumed_modes[-1] == "OFFBOARD"

    # every source's stream gap-free in the tlog (what it received, and its own on a stream
    # of its own): the ground station, each vehicle and onboard, the payload, MAVSDK
    loss = mavloss(out / "flight.tlog")
    print(f"mavloss.py: {loss}")
    assert {(i, c) for i in range(1, m + 1) for c in (1, 191)} | {
        (contract.SYS_PAYLOAD, 1), (contract.SYS_GCS, contract.COMP_GCS)} <= set(loss)
    assert all(lost == 0 for _, lost in loss.values()), loss

    # on the map: every GLOBAL_POSITION_INT the UAVs sent, back through the origin, is their
    # LOCAL_POSITION_NED of the same instant to < 0.1 m; MAVSDK's positions are among them.
    # The hold: the payload's speed from 3 s after it until the continue.
    evs = [json.loads(ln) for ln in (out / "events.jsonl").read_text().splitlines()]
    paused = next(e["sim_s"] for e in evs if e["event"] == "mission_paused")
    continued = next(e["sim_s"] for e in evs if e["event"] == "mission_continued")
    local, glob, held_speeds, before = {}, {}, [], 0.0
    tlog = mavutil.mavlink_connection(str(out / "flight.tlog"))
    while (msg := tlog.recv_match(type=["LOCAL_POSITION_NED", "GLOBAL_POSITION_INT"])) is not None:
        key = (msg.get_srcSystem(), msg.time_boot_ms)
        t = msg.time_boot_ms * 1e-3
        if key[0] == contract.SYS_PAYLOAD and msg.get_type() == "LOCAL_POSITION_NED":
            if paused + 3.0 <= t <= continued:
                held_speeds.append(math.hypot(msg.vx, msg.vy))
            elif paused - 0.5 <= t <= paused:
                before = max(before, math.hypot(msg.vx, msg.vy))
            continue
        if msg.get_srcComponent() != contract.COMP_AUTOPILOT or not 1 <= key[0] <= m:
            continue
        if msg.get_type() == "LOCAL_POSITION_NED":
            local[key] = (msg.x, msg.y, msg.z)
        else:
            glob[key] = (msg.lat * 1e-7, msg.lon * 1e-7, msg.alt * 1e-3)
    both = sorted(set(local) & set(glob))
    assert len(both) >= 10 * m, (len(local), len(glob))
    worst = max(math.dist(mission.origin.to_ned(*glob[key]), local[key]) for key in both)
    print(f"{len(both)} GLOBAL_POSITION_INT vs LOCAL_POSITION_NED: worst {worst:.4f} m; held "
          f"at t = {paused:.2f} s at {before:.2f} m/s, continued at {continued:.2f} s: "
          f"payload speed max "
          f"{max(held_speeds):.3f} m/s over {len(held_speeds)} samples; E_max "
          f"{metrics['e_max_m']:.3f} m")
    assert worst < 0.1
    for sid, state in seen.items():
        sent = [g for (s, _), g in glob.items() if s == sid]
        assert min(math.dist((state["lat"], state["lon"]), g[:2]) for g in sent) < 1e-9
    assert before > 0.5  # it was moving when held
    assert continued - paused >= HOLD_S - 2.0 and len(held_speeds) >= 50
    assert max(held_speeds) < 0.1


def _command_flight(tmp_path, command: str, until_mode: str):
    """The short mission at x2 (lockstep), MAVSDK on the forward port: once UAV 1 flies under
    way (Offboard, over 1.5 m/s, 2 s more), ``Action(uav1).<command>()``; the modes UAV 1 then
    reports (until ``until_mode``) and its landed states after, the run's metrics, events and
    series."""
    mavsdk, Telemetry, FlightMode, _, _, Action, _ = _mavsdk()
    from mavsdk.plugins.telemetry import LandedState

    out = tmp_path / "run"
    sdk, proc = _peer_and_fleet(mavsdk, short_mission_file(tmp_path), out, speed=2.0)
    landed: list[str] = []
    try:
        deadline = time.monotonic() + DEADLINE_S
        uav1 = tel1 = None
        while tel1 is None or FlightMode(tel1.flight_mode()).name != "OFFBOARD" or math.hypot(
                tel1.velocity_ned().north_m_s, tel1.velocity_ned().east_m_s) < 1.5:
            assert time.monotonic() < deadline and proc.poll() is None, "UAV 1 never flew"
            if tel1 is None:
                uav1 = next((s for s in sdk.get_systems() if s.get_system_id() == 1), None)
                tel1 = None if uav1 is None else Telemetry(uav1)
            time.sleep(0.2)
        time.sleep(2.0)  # well on its way (x2: 4 s of flight)
        getattr(Action(uav1), command)()  # raises unless accepted
        modes = _modes(tel1, FlightMode, 60.0, until=until_mode, proc=proc)
        while proc.poll() is None and time.monotonic() < deadline:
            state = LandedState(tel1.landed_state()).name
            if not landed or landed[-1] != state:
                landed.append(state)
            time.sleep(0.1)
        stdout, stderr = proc.communicate(timeout=DEADLINE_S)
    finally:
        if proc.poll() is None:
            proc.kill()
        sdk.destroy()
    assert proc.returncode == 1, stderr[-3000:]  # not completed: ended by the command
    evs = [json.loads(ln) for ln in (out / "events.jsonl").read_text().splitlines()]
    with np.load(out / "timeseries.npz") as ts:
        series = {k: ts[k] for k in ts.files}
    return json.loads(stdout), evs, series, modes, landed


def test_mavsdk_return_to_launch_brings_the_payload_back_to_its_start(tmp_path):
    """RTL: the fleet holds, the payload goes back to its start around the zones (Return),
    then lands there (Land), as PX4's RTL does."""
    metrics, evs, ts, modes, landed = _command_flight(tmp_path, "return_to_launch", "LAND")
    mission = load_mission(str(tmp_path / "paper-obstacles-short.toml"))
    start = mission.flight.start_ne_m
    returning = next(e for e in evs if e["event"] == "mission_returning")
    landing = next(e for e in evs if e["event"] == "mission_landing")
    t, load = ts["time_s"], ts["payload_position_ned_m"][:, :2]
    t0 = metrics_t0(evs)
    at_return = load[np.searchsorted(t, returning["sim_s"] - t0)]
    back = load[np.searchsorted(t, landing["sim_s"] - t0)]
    away = float(np.linalg.norm(at_return - start))
    print(f"RTL at {away:.2f} m from the start; modes {modes}, landed states {landed}; back "
          f"{np.linalg.norm(back - start):.2f} m from it, ended {np.linalg.norm(load[-1] - start):.2f}"
          f" m; {metrics['failure_reason']}; E_max {metrics['e_max_m']:.3f} m; clearance "
          f"{metrics['min_zone_clearance_m']}")
    assert modes[-3:] == ["HOLD", "RETURN_TO_LAUNCH", "LAND"]
    assert away > 3.0  # it had gone some way
    assert np.linalg.norm(back - start) < 1.0 and np.linalg.norm(load[-1] - start) < 1.0
    assert metrics["failure_reason"] == ("returned to launch and landed (a ground station's "
                                         "command)")
    assert metrics["min_zone_clearance_m"] is None or metrics["min_zone_clearance_m"] >= 0.0
    _landed_in_formation(mission, ts, landing["sim_s"] - t0, landed)


def _landed_in_formation(mission, ts, t_land: float, landed: list[str]) -> None:
    """From t_land on: every UAV down to the landing altitude, the formation's shape kept
    (each pair's horizontal distance within 0.5 m of its value at t_land), the payload under
    the formation on taut wires, moving less than 1.5 m; MAVSDK saw it landing."""
    t = ts["time_s"]
    k0 = np.searchsorted(t, t_land)
    uav, load = ts["uav_position_ned_m"], ts["payload_position_ned_m"]
    land_alt = mission.failsafe.land_altitude_m
    final_alt = -uav[-1, :, 2]
    assert np.all(np.abs(final_alt - land_alt) < 0.15), final_alt
    pairs = np.linalg.norm(uav[k0:, :, None, :2] - uav[k0:, None, :, :2], axis=-1)
    drift = float(np.abs(pairs - pairs[0]).max())
    moved = float(np.linalg.norm(load[k0:, :2] - load[k0, :2], axis=1).max())
    centre = uav[-1, :, :2].mean(axis=0)
    print(f"landed: UAV altitudes {np.round(final_alt, 2).tolist()}, formation drift "
          f"{drift:.3f} m, payload moved {moved:.2f} m, payload {-load[-1, 2]:.2f} m up, "
          f"{np.linalg.norm(load[-1, :2] - centre):.2f} m off the formation's centre")
    assert drift < 0.5 and moved < 1.5
    assert np.linalg.norm(load[-1, :2] - centre) < 0.5
    assert -load[-1, 2] < land_alt  # below the UAVs, on its wires
    assert (ts["wire_tension_n"][-1] > 0).all()
    assert "LANDING" in landed, landed  # MAVSDK saw it land


def metrics_t0(evs: list[dict]) -> float:
    """The simulation time the mission started (its series' time origin)."""
    return next(e["time_s"] for e in evs if e["event"] == "first_waypoint")
