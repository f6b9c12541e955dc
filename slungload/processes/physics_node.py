"""The physics process: the world as a MAVLink peer (a thin shell around ``World``).

Each UAV i appears as system i, component 1 (the vehicle, as a HIL simulator presents it); the
payload as system 100. Every inner step (Delta t_inner) it sends onboard i its ODOMETRY (truth)
and the ground station the vehicles' and the payload's telemetry; onboard i answers with
HIL_ACTUATOR_CONTROLS stamped with the time of the state it answers.

Clock modes:
- lockstep (the default): step k is integrated only when every UAV's command for step k has
  arrived, so a run is deterministic (the state is re-sent every ``resend_s`` of wall time while
  waiting, which also lets late starters join; the clock stays at 0 until every onboard has
  started). Throttled to the wall clock by ``speed`` (default 1, real time; ``inf`` as fast as
  the host allows), as PX4's lockstep SITL: step k is not integrated before wall time
  t0 + k Delta t_inner / speed, and a host too slow for ``speed`` slows the flight, never
  crashes it.
- free-running: step k is integrated at wall time t0 + k Delta t_inner / speed with the newest
  command of each UAV; a command that was not there in time counts as a missed deadline (for
  real autopilots, hardware in the loop, or to study late commands).

Ready before the clock: ``warm_up`` runs every compiled function of the per-step path on a
scratch copy of the world before the process sends anything; its HEARTBEAT (system 100) then
says MAV_STATE_STANDBY until the clock runs and MAV_STATE_ACTIVE after.
"""

from __future__ import annotations

import copy
import dataclasses
import math
import select
import sys
import time
from dataclasses import dataclass

import numpy as np

from common.failsafe_params import FailsafeParams
from common.frames import euler_from_quat, ned_to_body
from common.geodetic import GeodeticOrigin
from mavlink_fleet import (
    codec,
    contract,
    events,
    inbound,
    transport,
    vehicle_params,
    vehicle_report,
)
from mavlink_fleet.contract import mavlink
from vehicle_sim.battery import Batteries, BatteryParams
from vehicle_sim.world import World


@dataclass
class PhysicsStats:
    steps: int = 0
    missed: int = 0  # free-running: (UAV, step) pairs whose command came late
    commands: int = 0
    wall_s: float = 0.0
    flight_wall_s: float = 0.0  # from the first integrated step to the last
    longest_late_steps: int = 0  # free-running: the longest run of late commands of one UAV
    failsafe_uavs: tuple[int, ...] = ()  # UAVs (1-based) the failsafe flew at some point
    refused: int = 0  # messages refused (another sender, out of range, stamped ahead)


class PhysicsNode:
    def __init__(self, world: World, link: transport.Link, *, onboard_addrs: list[tuple[str, int]],
                 gcs_addr: tuple[str, int] | None, inner_dt_s: float = 0.01,
                 lockstep: bool = True, speed: float = 1.0, resend_s: float = 0.2,
                 max_time_s: float = 1e9, standin: str | None = None,
                 standin_links: list[transport.Link] | None = None, standin_loops=None,
                 standin_ekf_offsets: list[tuple[float, float, float]] | None = None,
                 standin_behaviours: list | None = None,
                 altitude_m: float = 10.0, telemetry_hz: float = contract.TELEMETRY_HZ,
                 outer_dt_s: float = 0.5, failsafe: FailsafeParams | None = None,
                 failsafe_loops=None, origin: GeodeticOrigin | None = None,
                 battery: BatteryParams | None = None) -> None:
        self.world = world
        # each vehicle as a MAVLink vehicle for a ground station (mavlink_fleet.vehicle_report):
        # where it is on the map, its mode, its battery, at rates SET_MESSAGE_INTERVAL may set
        self.origin = origin or GeodeticOrigin()
        self.batteries = Batteries(battery or BatteryParams(), world.config.n_uavs)
        self.report_rates = [vehicle_report.ReportRates(i / world.config.n_uavs)
                             for i in range(world.config.n_uavs)]
        self.payload_rates = vehicle_report.ReportRates()  # its GLOBAL_POSITION_INT only
        self._reports_due_s = -math.inf  # the earliest of their next reports (wall clock)
        home = world.uav_views()[0].copy()
        home[:, 2] = 0.0  # started in the air: home is the ground below the start
        self.home_ned_m = home
        self._make_param_tables()
        self._telemetry_every = _steps_per_sample(telemetry_hz, inner_dt_s, outer_dt_s)
        # each wire's slack time goes with the telemetry of every outer instant (contract)
        self._outer_every = round(outer_dt_s / inner_dt_s)
        self.link = link
        self.onboard = onboard_addrs
        self.gcs = gcs_addr
        self.dt = inner_dt_s
        self.lockstep = lockstep
        self.speed = speed
        self.resend_s = resend_s
        self.max_time_s = max_time_s
        self.m = world.config.n_uavs
        self.stats = PhysicsStats()
        self._all_late_run = 0
        self._late_run = np.zeros(world.config.n_uavs, dtype=int)
        self._cmd = np.zeros((self.m, 4))
        self._cmd_time = np.full(self.m, -1.0)
        self.refusals = inbound.Refusals()  # messages refused, by reason
        self._step_t = 0.0  # lockstep: the time of the step waiting for its commands
        self._answered: set[int] = set()  # the UAVs whose command for it has come
        self._k = 0
        self._last_beat = -1.0
        self.stopped = False
        self.paused = False
        self._cmd[:] = world.config.hover_motor_commands()
        # the simulated autopilot's failsafe (a UAV whose commands stopped: lockstep, dropped
        # after lockstep_wait_s of wall time; free-running, after command_timeout_s of flight)
        self.failsafe_params = failsafe or FailsafeParams()
        self.failsafe_loops = failsafe_loops  # InnerLoopBank of M, or None: no failsafe
        self.in_failsafe = np.zeros(self.m, dtype=bool)
        # what the fleet does, as the ground station says (contract.fleet_mode): every vehicle
        # its onboard flies reports it (Offboard, Hold while the mission is held, Return)
        self.fleet_mode = vehicle_report.MODE_OFFBOARD
        self._fs_alt = np.zeros(self.m)
        self._fs_since = np.zeros(self.m)  # simulation time each UAV's failsafe began
        self._fs_zero = np.zeros((self.m, 2))
        self._fs_ever: set[int] = set()
        # stand-in autopilots: their links to the onboards, their state machines, their loops
        self.standin = None
        if standin is not None:
            from slungload.processes.autopilot_standin import StandinAutopilot, standin_flavour

            offsets = standin_ekf_offsets or [(0.0, 0.0, 0.0)] * self.m
            behaviours = standin_behaviours or [None] * self.m
            start_alt = -world.uav_views()[0][:, 2]
            self.standin = [StandinAutopilot(standin_flavour(standin, i + 1), i + 1, offsets[i],
                                             behaviours[i], start_altitude_m=float(start_alt[i]),
                                             step_s=inner_dt_s)
                            for i in range(self.m)]
            from slungload.processes.standin_wire import StandinWire

            # their MAVLink (each link's mav speaks as its system, component 1)
            self._wires = [StandinWire(ap, link.mav, self.origin)
                           for ap, link in zip(self.standin, standin_links, strict=True)]
            self.standin_links = standin_links
            self.standin_loops = standin_loops
            self._standin_peer: list[tuple[str, int] | None] = [None] * self.m
            self._alt_ref = start_alt.copy()
            self._yaw_ref = np.zeros(self.m)  # the heading each stand-in's loops hold
            # the simulation time of the newest state each one sent its onboard: in lockstep a
            # UAV flown by its onboard's setpoints owes the answer to that one
            self._state_sent_t = np.full(self.m, -1.0)
            self._paced_at = 0.0  # wall clock of the last step paced at x1 (``_pace``)
            # the host's clock when each one's pilot switched its mode (--standin-rc-switch)
            self.rc_switched_wall: list[float | None] = [None] * self.m

    # -- messages ---------------------------------------------------------------------------
    def _publish(self) -> None:
        t = self.world.time_s
        link = self.link
        telemetry = self.gcs is not None and self._k % self._telemetry_every == 0
        s = self.world.state() if telemetry or self.standin is not None else None
        if self.standin is not None:
            self._publish_standin(s)
        pos, vel, quat, rate = self.world.uav_views()  # live views: encoded at once
        v_body = ned_to_body(quat, vel)
        for i in range(self.m):
            link.mav.srcSystem, link.mav.srcComponent = i + 1, contract.COMP_AUTOPILOT
            truth = contract.VehicleTruth(t, pos[i], vel[i], quat[i], rate[i])
            link.send(contract.odometry(link.mav, truth, v_body[i]), self.onboard[i])
        # the onboards have their states and are computing; now the GCS's telemetry
        if telemetry:
            for i in range(self.m):
                link.mav.srcSystem, link.mav.srcComponent = i + 1, contract.COMP_AUTOPILOT
                link.queue(contract.local_position(link.mav, t, s.uav_position_ned_m[i],
                                               s.uav_velocity_ned_m_s[i]), self.gcs)
                link.queue(contract.attitude_quaternion(link.mav, t, s.uav_quat_wxyz[i],
                                                    s.uav_rate_frd_rad_s[i]), self.gcs)
            link.mav.srcSystem, link.mav.srcComponent = contract.SYS_PAYLOAD, contract.COMP_AUTOPILOT
            link.queue(contract.local_position(link.mav, t, s.payload_position_ned_m,
                                           s.payload_velocity_ned_m_s), self.gcs)
            for i in range(self.m):
                link.queue(contract.named_float(link.mav, t, contract.tension_name(i + 1), s.wire_tension_n[i]),
                           self.gcs)
            if self._k % self._outer_every == 0:  # a mission may end here: the exact count
                for i in range(self.m):
                    link.queue(contract.named_float(link.mav, t, contract.slack_name(i + 1),
                                                    s.slack_time_s[i]), self.gcs)
            self._report_vehicles(s)
        beat = time.monotonic()
        if beat - self._last_beat >= 1.0 and self.gcs is not None:
            self._last_beat = beat
            link.mav.srcSystem, link.mav.srcComponent = contract.SYS_PAYLOAD, contract.COMP_AUTOPILOT
            link.queue(contract.named_float(link.mav, t, contract.NAME_TURBULENCE,
                                        self.world.atmosphere.config.turbulence.w20_m_s), self.gcs)
            if not self.lockstep:  # free-running: the late motor commands so far
                link.queue(contract.named_float(link.mav, t, contract.NAME_LATE_COMMANDS,
                                            float(self.stats.missed)), self.gcs)
            pos = self.world.uav_views()[0]
            for i in range(self.m):
                link.mav.srcSystem, link.mav.srcComponent = i + 1, contract.COMP_AUTOPILOT
                link.queue(vehicle_report.heartbeat(link.mav, self._phase(i, pos[i])), self.gcs)
            # the physics' own state: STANDBY (compiled, bound, waiting for the fleet), ACTIVE
            # (the clock runs)
            link.mav.srcSystem = contract.SYS_PAYLOAD
            state = mavlink.MAV_STATE_ACTIVE if self._k > 0 else mavlink.MAV_STATE_STANDBY
            link.queue(contract.heartbeat(link.mav, mavlink.MAV_TYPE_GENERIC,
                                      mavlink.MAV_AUTOPILOT_INVALID, state=state), self.gcs)
        link.flush()  # the GCS's telemetry of this step: one datagram

    def _phase(self, i: int, position_ned_m: np.ndarray) -> vehicle_report.VehiclePhase:
        """What UAV i (0-based) is doing: flown by its onboard, waiting, held or landed by the
        failsafe (vehicle_report's table of modes)."""
        vr = vehicle_report
        if self.in_failsafe[i]:
            p = self.failsafe_params
            if self.world.time_s - self._fs_since[i] < p.command_hold_s:
                return vr.VehiclePhase(True, vr.MODE_HOLD, mavlink.MAV_STATE_CRITICAL,
                                       mavlink.MAV_LANDED_STATE_IN_AIR)
            down = -position_ned_m[2] <= p.land_altitude_m + 0.05
            return vr.VehiclePhase(not down, vr.MODE_LAND, mavlink.MAV_STATE_CRITICAL,
                                   mavlink.MAV_LANDED_STATE_ON_GROUND if down
                                   else mavlink.MAV_LANDED_STATE_LANDING)
        if self._cmd_time[i] >= 0:  # flown by its onboard, in the fleet's mode (its GCS's word)
            landed = mavlink.MAV_LANDED_STATE_IN_AIR
            if self.fleet_mode == vr.MODE_LAND:  # down: at the landing altitude (no ground yet)
                down = -position_ned_m[2] <= self.failsafe_params.land_altitude_m + 0.1
                landed = (mavlink.MAV_LANDED_STATE_ON_GROUND if down
                          else mavlink.MAV_LANDED_STATE_LANDING)
            return vr.VehiclePhase(True, self.fleet_mode, mavlink.MAV_STATE_ACTIVE, landed)
        return vr.VehiclePhase(True, vr.MODE_HOLD, mavlink.MAV_STATE_STANDBY,
                               mavlink.MAV_LANDED_STATE_IN_AIR)

    # -- a ground station's requests to the vehicles (QGroundControl, MAVSDK: routed by the GCS)
    def _failsafe_param(self, field_name: str):
        """(getter, setter) of one field of the physics' failsafe parameters."""
        def get() -> float:
            return float(getattr(self.failsafe_params, field_name))

        def put(value: float) -> None:  # FailsafeParams validates (ValueError: refused)
            self.failsafe_params = dataclasses.replace(self.failsafe_params,
                                                       **{field_name: value})

        return get, put

    def _make_param_tables(self) -> None:
        """The parameters of the vehicles (i.1: the fleet's failsafe) and of the payload
        system (100.1: the turbulence), mavlink_fleet.vehicle_params' table."""
        vp = vehicle_params

        def fs(name: str, field_name: str, lo: float, hi: float) -> vp.Param:
            get, put = self._failsafe_param(field_name)
            return vp.Param(name, get, put, lo, hi)

        self._vehicle_params = vp.ParamTable([
            fs("FS_CMD_TMO", "command_timeout_s", 0.02, 10.0),
            fs("FS_HOLD_S", "command_hold_s", 0.0, 600.0),
            fs("FS_LAND_SPD", "land_speed_m_s", 0.05, 3.0),
            fs("FS_LAND_ALT", "land_altitude_m", 0.0, 300.0)])

        def set_w20(value: float) -> None:
            self.world.set_atmosphere(self.world.atmosphere.with_turbulence(value))

        self._payload_params = vp.ParamTable([vp.Param(
            contract.PARAM_TURBULENCE, lambda: float(self.world.atmosphere.config.turbulence
                                                     .w20_m_s), set_w20, 0.0, 30.0)])

    def _send_param(self, system: int, table, k: int, addr) -> None:
        link = self.link
        link.mav.srcSystem, link.mav.srcComponent = system, contract.COMP_AUTOPILOT
        p = table.params[k]
        link.send(link.mav.param_value_encode(p.name.encode(), p.get(),
                                              mavlink.MAV_PARAM_TYPE_REAL32, len(table), k), addr)

    def _serve_lists(self, msg, addr, system: int, table) -> None:
        """PARAM_REQUEST_LIST: every parameter; MISSION_REQUEST_LIST: an empty mission (the
        payload's route is the ground station's, way-point by way-point, not a vehicle's)."""
        if msg.get_type() == "PARAM_REQUEST_LIST":
            for k in range(len(table)):
                self._send_param(system, table, k, addr)
            return
        link = self.link
        link.mav.srcSystem, link.mav.srcComponent = system, contract.COMP_AUTOPILOT
        mission_type = events.guard_uint(getattr(msg, "mission_type", 0), 8) or 0
        link.send(link.mav.mission_count_encode(msg.get_srcSystem(), msg.get_srcComponent(), 0,
                                                mission_type), addr)

    def _serve_vehicle(self, msg, addr) -> None:
        """A ground station's request to vehicle i.1: parameters, its (empty) mission, and
        COMMAND_LONG, each answered (COMMAND_ACK; MAV_RESULT_UNSUPPORTED for what a simulated
        vehicle does not do). A change (PARAM_SET, a command that is no read) only from the
        ground station's link (routed by it) or the contract's controllers."""
        i = int(msg.target_system)
        kind = msg.get_type()
        trusted = addr == self.gcs or inbound.from_world_controller(msg)
        if kind in ("PARAM_REQUEST_LIST", "MISSION_REQUEST_LIST"):
            self._serve_lists(msg, addr, i, self._vehicle_params)
        elif kind == "PARAM_REQUEST_READ":
            index = events.guard_uint(getattr(msg, "param_index", None), 16)
            name = vehicle_params.param_name(getattr(msg, "param_id", None))
            found = self._vehicle_params.find(name, None if index == 0xFFFF else index)
            if found is not None:
                self._send_param(i, self._vehicle_params, found[0], addr)
        elif kind == "PARAM_SET":
            name = vehicle_params.param_name(getattr(msg, "param_id", None)) or ""
            value = events.guard_finite(getattr(msg, "param_value", None))
            done = ("not from the ground station's link" if not trusted else
                    self._vehicle_params.set(name, math.nan if value is None else value))
            if isinstance(done, str):
                self._refuse("PARAM_SET refused", done)
                found = self._vehicle_params.find(name, None)
                if found is not None:  # the unchanged value, as autopilots answer a refusal
                    self._send_param(i, self._vehicle_params, found[0], addr)
            else:
                log(f"{name} set to {self._vehicle_params.params[done[0]].get():g} "
                    f"(every UAV) by {msg.get_srcSystem()}.{msg.get_srcComponent()}")
                for uav in range(1, self.m + 1):  # one value for the fleet: each says so
                    self._send_param(uav, self._vehicle_params, done[0], addr)
        else:  # COMMAND_LONG
            command = events.guard_uint(getattr(msg, "command", None), 16)
            if command is None:
                return
            if command in READ_COMMANDS or not trusted:
                result = (self._vehicle_read_command(i - 1, command, msg, addr)
                          if command in READ_COMMANDS else mavlink.MAV_RESULT_DENIED)
            else:
                result = mavlink.MAV_RESULT_UNSUPPORTED
            link = self.link
            link.mav.srcSystem, link.mav.srcComponent = i, contract.COMP_AUTOPILOT
            link.send(link.mav.command_ack_encode(command, result, 0, 0, msg.get_srcSystem(),
                                                  msg.get_srcComponent()), addr)

    def _vehicle_read_command(self, i: int, command: int, msg, addr) -> int:
        """SET_MESSAGE_INTERVAL, REQUEST_MESSAGE, REQUEST_AUTOPILOT_CAPABILITIES,
        GET_HOME_POSITION for UAV i (0-based): the MAV_RESULT."""
        p1 = events.guard_finite(getattr(msg, "param1", None))
        p2 = events.guard_finite(getattr(msg, "param2", None))
        if p1 is None:
            return mavlink.MAV_RESULT_DENIED
        if command == mavlink.MAV_CMD_SET_MESSAGE_INTERVAL:
            self._reports_due_s = -math.inf  # the new rate's first report at once
            return self.report_rates[i].set_interval(p1, math.nan if p2 is None else p2)
        wanted = {mavlink.MAV_CMD_REQUEST_AUTOPILOT_CAPABILITIES: "AUTOPILOT_VERSION",
                  mavlink.MAV_CMD_GET_HOME_POSITION: "HOME_POSITION"}.get(command)
        if wanted is None:  # REQUEST_MESSAGE
            cls = mavlink.mavlink_map.get(int(p1)) if p1 == int(p1) else None
            wanted = None if cls is None else cls.msgname
        link = self.link
        link.mav.srcSystem, link.mav.srcComponent = i + 1, contract.COMP_AUTOPILOT
        if wanted == "AUTOPILOT_VERSION":
            link.send(vehicle_report.autopilot_version(link.mav, i + 1), addr)
        elif wanted in vehicle_report.DEFAULT_RATES_HZ:
            link.send(vehicle_report.encode(link.mav, wanted, self._sample(i, self.world.state()),
                                            self._phase(i, self.world.uav_views()[0][i]),
                                            self.origin, self.home_ned_m[i]), addr)
        else:
            return mavlink.MAV_RESULT_UNSUPPORTED
        return mavlink.MAV_RESULT_ACCEPTED

    def _sample(self, i: int, s, geodetic=None) -> vehicle_report.VehicleSample:
        b = self.batteries.reading(i)
        return vehicle_report.VehicleSample(
            s.time_s, s.uav_position_ned_m[i], s.uav_velocity_ned_m_s[i], s.uav_quat_wxyz[i],
            s.uav_rate_frd_rad_s[i], b.voltage_v, b.current_a, b.remaining_frac,
            b.consumed_mah, float(np.mean(self._cmd[i])), geodetic)

    def _report_vehicles(self, s) -> None:
        """At a telemetry instant: each vehicle's battery drawn down over the period, and the
        vehicle reports due by the wall clock queued to the GCS."""
        kf = self.world.config.vehicle.thrust_coefficient_n_s2
        self.batteries.draw(kf * s.rotor_speed_rad_s ** 2, self.dt * self._telemetry_every)
        now = time.monotonic()
        if now < self._reports_due_s:  # most telemetry instants: nothing due, nothing to do
            return
        link = self.link
        payload_due = "GLOBAL_POSITION_INT" in self.payload_rates.due(now)
        geo = None  # every vehicle's and the payload's lat/lon/alt: one conversion if needed
        if payload_due:
            geo = self._geodetic(s)
        for i in range(self.m):
            due = self.report_rates[i].due(now)
            if not due:
                continue
            if geo is None and not GEODETIC_FREE.issuperset(due):
                geo = self._geodetic(s)
            sample = self._sample(i, s, None if geo is None else tuple(geo[i]))
            phase = self._phase(i, s.uav_position_ned_m[i])
            link.mav.srcSystem, link.mav.srcComponent = i + 1, contract.COMP_AUTOPILOT
            for name in due:
                link.queue(vehicle_report.encode(link.mav, name, sample, phase, self.origin,
                                                 self.home_ned_m[i]), self.gcs)
        if payload_due:  # the load on the map (the last row of the conversion)
            link.mav.srcSystem, link.mav.srcComponent = contract.SYS_PAYLOAD, contract.COMP_AUTOPILOT
            link.queue(vehicle_report.payload_position(
                link.mav, s.time_s, s.payload_position_ned_m, s.payload_velocity_ned_m_s,
                tuple(geo[self.m])), self.gcs)
        self._reports_due_s = min(r.next_s for r in (*self.report_rates, self.payload_rates))

    def _geodetic(self, s) -> np.ndarray:
        """(M + 1, 3) lat/lon/alt of every vehicle, then the payload: one pymap3d call."""
        return self.origin.to_geodetic_many(
            np.vstack([s.uav_position_ned_m, s.payload_position_ned_m]))

    def _receive(self, timeout_s: float) -> None:
        if self.standin is not None:
            if timeout_s > 0:  # wait on every socket, not just the main one
                socks = [self.link.sock] + [ln.sock for ln in self.standin_links]
                select.select(socks, [], [], timeout_s)
                timeout_s = 0.0
            self._receive_standin()
        for msg, addr, _ in self.link.poll(timeout_s):
            kind = msg.get_type()
            if kind == "HIL_ACTUATOR_CONTROLS":
                # only onboard i's, for a state already sent, finite and in [0, 1]: one forged
                # command stamped far ahead made every real one look old (mavlink_fleet.inbound)
                cmd = inbound.motor_command(msg, self.m, self.world.time_s)
                if cmd is None:
                    self._refuse("HIL_ACTUATOR_CONTROLS not from a UAV's onboard, stamped "
                                 "ahead of the clock, or out of [0, 1]")
                    continue
                i = cmd.uav - 1
                if cmd.time_s >= self._cmd_time[i]:
                    self._cmd[i] = cmd.controls
                    self._command_came(i, cmd.time_s)
            elif (addr == self.gcs and msg.get_srcSystem() == contract.SYS_GCS
                  and msg.get_srcComponent() == contract.COMP_GCS and self._gcs_word(msg)):
                pass
            elif kind in VEHICLE_SERVICE and getattr(msg, "target_system", 0) in range(
                    1, self.m + 1) and getattr(msg, "target_component", 0) in (
                    0, contract.COMP_AUTOPILOT):
                self._serve_vehicle(msg, addr)
            elif kind in ("PARAM_REQUEST_LIST", "MISSION_REQUEST_LIST") and getattr(
                    msg, "target_system", 0) in (0, contract.SYS_PAYLOAD):
                self._serve_lists(msg, addr, contract.SYS_PAYLOAD, self._payload_params)
            elif (kind in WORLD_CONTROL
                  and getattr(msg, "target_system", 0) in (0, contract.SYS_PAYLOAD)):
                # reading W20 is anyone's (a viewer, a test); changing the world is the
                # ground station's, the web view's, or a peer's the ground station routed
                if (kind == "PARAM_REQUEST_READ" or inbound.from_world_controller(msg)
                        or addr == self.gcs):
                    self._world_control(msg, addr)
                else:
                    self._refuse(f"{kind} not from the ground station or the web view",
                                 f"from {msg.get_srcSystem()}.{msg.get_srcComponent()}")

    def _gcs_word(self, msg) -> bool:
        """The ground station's own word (from its address and ids; a peer's messages it routes
        keep their own source ids): the fleet's mode, or a vehicle's answer to a peer's fleet
        command, which goes out as that vehicle's (``contract.vehicle_answer``). Returns
        whether ``msg`` was one."""
        mode = contract.parse_fleet_mode(msg)
        if mode is not None:
            if mode in vehicle_report.FLEET_MODES:
                self.fleet_mode = mode
            return True
        answer = contract.parse_vehicle_answer(msg, self.m)
        if answer is None:
            return False
        command, result, uav, peer = answer
        link = self.link
        link.mav.srcSystem, link.mav.srcComponent = uav, contract.COMP_AUTOPILOT
        link.send(link.mav.command_ack_encode(command, result, 0, 0, *peer), self.gcs)
        return True

    def _refuse(self, why: str, detail: str = "") -> None:
        if (line := self.refusals.note(why, detail)) is not None:
            log(line)
        self.stats.refused += 1

    def _command_came(self, i: int, t: float) -> None:
        """UAV i's command (or setpoint) stamped t is the newest; in lockstep, it may be the
        answer the step waits for."""
        self._cmd_time[i] = t
        self.stats.commands += 1
        if abs(t - self._step_t) < 1e-7:
            self._answered.add(i)
        newest = self.world.time_s if self.standin is None else self._state_sent_t[i]
        if self.in_failsafe[i] and t >= newest - 1e-7:
            self.in_failsafe[i] = False  # its onboard answers the current state again
            log(f"UAV {i + 1}: commands again at t = {t:.2f} s; failsafe over")

    # -- the simulated autopilots' failsafe ------------------------------------------------------
    def _flown_by_failsafe(self) -> set[int]:
        return set(np.flatnonzero(self.in_failsafe).tolist())

    def _enter_failsafe(self, uavs: list[int], why: str) -> None:
        """UAVs (0-based) whose commands stopped: from now on the simulated autopilot flies
        them, holding their position and descending at land_speed_m_s to land_altitude_m
        (ArduPilot's and PX4's land failsafe), until their onboard answers again."""
        pos = self.world.uav_views()[0]
        for i in uavs:
            if self.in_failsafe[i]:
                continue
            self.in_failsafe[i] = True
            self._fs_ever.add(int(i) + 1)  # i may be a numpy index: the stats go to JSON
            if self.standin is not None:  # out of lockstep only: its autopilot flies it
                log(f"UAV {i + 1}: {why}; its stand-in autopilot flies it on its own (t = "
                    f"{self.world.time_s:.2f} s)")
                continue
            self._fs_alt[i] = -pos[i, 2]
            self._fs_since[i] = self.world.time_s
            self.failsafe_loops.vel_int[i] = 0.0
            self.failsafe_loops.alt_int[i] = 0.0
            self.failsafe_loops._has_prev[i] = False
            log(f"UAV {i + 1}: {why}; failsafe: holding position "
                f"{self.failsafe_params.command_hold_s:g} s, then descending at "
                f"{self.failsafe_params.land_speed_m_s:g} m/s to "
                f"{self.failsafe_params.land_altitude_m:g} m (t = {self.world.time_s:.2f} s)")
        self.stats.failsafe_uavs = tuple(sorted(self._fs_ever))

    def _failsafe_motors(self) -> None:
        """Motor commands of the UAVs in failsafe (the others keep their onboard's)."""
        if self.failsafe_loops is None or not self.in_failsafe.any() or self.standin is not None:
            return  # (stand-ins fly their own failsafes: GUID_TIMEOUT, COM_OF_LOSS_T)
        p = self.failsafe_params
        descending = self.in_failsafe & (self.world.time_s - self._fs_since >= p.command_hold_s)
        self._fs_alt[:] = np.where(descending,
                                   np.maximum(self._fs_alt - p.land_speed_m_s * self.dt,
                                              p.land_altitude_m), self._fs_alt)
        pos, vel, quat, rate = self.world.uav_views()
        cmd = self.failsafe_loops.step(pos, vel, quat, rate, self._fs_zero, self._fs_zero,
                                       self._fs_alt, np.zeros(self.m))
        self._cmd[self.in_failsafe] = cmd[self.in_failsafe]

    # -- stand-in autopilots ------------------------------------------------------------------
    def _receive_standin(self) -> None:
        """What each onboard sends its stand-in, taken and answered (``standin_wire``)."""
        t = self.world.time_s
        alt = -self.world.uav_views()[0][:, 2]
        for i, link in enumerate(self.standin_links):
            wire = self._wires[i]
            for msg, addr, _ in link.poll(0.0):
                self._standin_peer[i] = addr
                out, answered = wire.take(msg, t, float(alt[i]))
                for reply in out:
                    link.send(reply, addr)
                if answered is not None and answered >= self._cmd_time[i]:
                    self._command_came(i, answered)

    def _publish_standin(self, s) -> None:
        """Each stand-in's telemetry to its onboard (``standin_wire``: its streams' rates, its
        own clock and frame)."""
        now = time.monotonic()
        for i, link in enumerate(self.standin_links):
            peer = self._standin_peer[i]
            if peer is None:
                continue
            wire = self._wires[i]
            for msg in wire.telemetry(s.time_s, now, s.uav_position_ned_m[i],
                                      s.uav_velocity_ned_m_s[i], s.uav_quat_wxyz[i],
                                      s.uav_rate_frd_rad_s[i]):
                link.queue(msg, peer)
            link.flush()
            self._state_sent_t[i] = wire.state_sent_t

    def _standin_motors(self) -> None:
        """The stand-ins' logic and their own loops: what each flies -> motor commands."""
        t = self.world.time_s
        v_ref = np.zeros((self.m, 2))
        a_ff = np.zeros((self.m, 2))
        pos, vel, quat, rate = self.world.uav_views()
        yaw_now = euler_from_quat(quat)[:, 2]
        for i, ap in enumerate(self.standin):
            cmd = ap.step(t, self.dt, float(-pos[i, 2]), float(yaw_now[i]))
            self._yaw_ref[i] = cmd.yaw_rad
            if ap.rc_switched and self.rc_switched_wall[i] is None:
                self.rc_switched_wall[i] = time.time()
                log(f"UAV {i + 1}: its pilot switched it to mode {ap.custom_mode} at t = "
                    f"{t:.2f} s")
            v_ref[i], a_ff[i], self._alt_ref[i] = cmd.velocity_ne_m_s, cmd.accel_ne_m_s2, cmd.altitude_m
        self._cmd[:] = self.standin_loops.step(pos, vel, quat, rate, v_ref, a_ff,
                                               self._alt_ref, self._yaw_ref)

    def _owed(self) -> set[int]:
        """Lockstep: the UAVs (0-based) whose command for the step waits to be integrated. With
        stand-ins: before the first step every onboard must have been heard (the clock does not
        run while they compile); then only those flown by their onboard's setpoints owe the
        answer to the newest state they were sent (the others fly themselves)."""
        if self.standin is None:
            return set(range(self.m)) - self._answered - self._flown_by_failsafe()
        if self._k == 0 and None in self._standin_peer:
            return {i for i, peer in enumerate(self._standin_peer) if peer is None}
        t = self.world.time_s
        return {i for i, ap in enumerate(self.standin)
                if ap.flown_by_setpoints(t) and not self.in_failsafe[i]
                and self._cmd_time[i] < self._state_sent_t[i] - 1e-7}

    def _standins_fly_themselves(self) -> bool:
        t = self.world.time_s
        return self.standin is not None and not all(ap.flown_by_setpoints(t)
                                                    for ap in self.standin)

    def _pace(self) -> None:
        """Lockstep as fast as possible, a stand-in flying itself (on the ground, taking off,
        holding): no onboard holds the clock for it, and its onboard's pre-flight runs on the
        wall clock, so this step waits for the wall clock x 1 (a real autopilot's pace)."""
        due = self._paced_at + self.dt
        now = time.perf_counter()
        if now - due > CATCH_UP_S:
            due = now
        self._hold_until(due)
        self._paced_at = due

    # -- the air and the clock, changed while flying (web view, tests) ------------------------
    def _world_control(self, msg, addr) -> None:
        kind = msg.get_type()
        link = self.link
        if kind in ("PARAM_SET", "PARAM_REQUEST_READ"):
            name = vehicle_params.param_name(getattr(msg, "param_id", None))
            if name != contract.PARAM_TURBULENCE:
                return
            if kind == "PARAM_SET":  # the table's range and the atmosphere's own checks
                value = events.guard_finite(getattr(msg, "param_value", None))
                done = self._payload_params.set(name, math.nan if value is None else value)
                if isinstance(done, str):
                    log(f"refused {done}")
                else:
                    log(f"turbulence W20 set to {value:g} m/s at t = {self.world.time_s:.2f} s")
            self._send_param(contract.SYS_PAYLOAD, self._payload_params, 0, addr)
            return
        # COMMAND_LONG
        result = mavlink.MAV_RESULT_ACCEPTED
        if msg.command == contract.CMD_TRIGGER_GUST:
            from vehicle_sim.atmosphere import GustConfig

            try:
                gust = GustConfig(amplitude_ned_m_s=(msg.param1, msg.param2, msg.param3),
                                  start_s=self.world.time_s, length_m=(msg.param4 or
                                            self.world.atmosphere.config.gust.length_m),
                                  reference_ned_m=tuple(self.world.state()
                                                        .payload_position_ned_m))
                self.world.set_atmosphere(self.world.atmosphere.with_gust(gust))
                log(f"gust {gust.amplitude_ned_m_s} m/s triggered at t = {self.world.time_s:.2f}")
            except ValueError as exc:
                log(f"refused gust: {exc}")
                result = mavlink.MAV_RESULT_DENIED
        elif msg.command == mavlink.MAV_CMD_DO_PAUSE_CONTINUE:
            if self.lockstep and not math.isfinite(self.speed):
                # as fast as possible: no wall clock to stand still against
                result = mavlink.MAV_RESULT_UNSUPPORTED
            else:
                self.paused = msg.param1 < 0.5
                log("paused" if self.paused else "resumed")
        else:
            result = mavlink.MAV_RESULT_UNSUPPORTED
        link.mav.srcSystem, link.mav.srcComponent = contract.SYS_PAYLOAD, contract.COMP_AUTOPILOT
        link.send(link.mav.command_ack_encode(msg.command, result, 0, 0, msg.get_srcSystem(),
                                              msg.get_srcComponent()), addr)

    # -- ready before the clock ----------------------------------------------------------------
    def warm_up(self) -> float:
        """Run every compiled function of the per-step path once, on scratch copies, so that
        the clock never waits for a compiler; returns the seconds it took."""
        t0 = time.perf_counter()
        warm_up_step_path(self.world, self._cmd,
                          self.standin_loops if self.standin else self.failsafe_loops)
        return time.perf_counter() - t0

    # -- loops ------------------------------------------------------------------------------
    def run(self) -> PhysicsStats:
        wall0 = time.perf_counter()
        try:
            if self.lockstep:
                self._run_lockstep()
            else:
                self._run_free()
        finally:
            self.stats.wall_s = time.perf_counter() - wall0
            if self._all_late_run:
                self.stats.missed -= self._all_late_run * self.m
                self.stats.steps -= self._all_late_run
                self.stats.flight_wall_s -= self._all_late_run * self.dt / self.speed
        return self.stats

    def _run_lockstep(self) -> None:
        throttle = (ThrottleSchedule(self.dt / self.speed) if math.isfinite(self.speed)
                    else None)
        flight0 = 0.0  # wall time of step 0
        while not self.stopped and self.world.time_s < self.max_time_s:
            t = self._step_t = self._k * self.dt
            self._answered = {i for i in range(self.m) if abs(self._cmd_time[i] - t) < 1e-7}
            self._publish()
            last_send = wait0 = time.monotonic()
            said = False
            while not self.stopped and (owed := self._owed()):
                self._receive(min(0.05, self.resend_s))  # a lost state is re-sent on time
                if time.monotonic() - last_send > self.resend_s:
                    self._publish()
                    last_send = time.monotonic()
                if (not said and self._k > 0 and time.monotonic() - wait0
                        > self.failsafe_params.heartbeat_timeout_s):
                    said = True  # the clock stands: say for whom
                    log(f"lockstep: the clock waits at t = {t:.2f} s for the command of UAV(s) "
                        f"{[i + 1 for i in sorted(owed)]} ({time.monotonic() - wait0:.0f} s so "
                        f"far; dropped after {self.failsafe_params.lockstep_wait_s:g} s)")
                if (self._k > 0 and (self.failsafe_loops is not None or self.standin)
                        and time.monotonic() - wait0 > self.failsafe_params.lockstep_wait_s):
                    self._enter_failsafe(sorted(owed), f"no command for t = {t:.2f} s after "
                                         f"{self.failsafe_params.lockstep_wait_s:g} s of wall "
                                         "time: dropped from lockstep")
            if self.stopped:
                break
            if throttle is not None and self._k > 0:
                # never ahead of the wall clock x speed; a paused clock stands (the time it
                # stood is taken out of the schedule and of the flight's wall time)
                paused = self._hold_until(throttle.due(self._k, time.perf_counter()))
                throttle.stood(paused)
                flight0 += paused
            if throttle is None and self._standins_fly_themselves():
                self._pace()
            else:
                self._paced_at = time.perf_counter()
            if self.stopped:
                break
            if self.standin is not None:
                self._standin_motors()
            self._failsafe_motors()
            if self._k == 0:
                flight0 = time.perf_counter()
                if throttle is not None:
                    throttle.start(flight0)
            self.world.step(self._cmd, self.dt)
            self._k += 1
            self.stats.steps += 1
            self.stats.flight_wall_s = time.perf_counter() - flight0

    def _hold_until(self, wall_s: float) -> float:
        """Receive (world control, re-sent answers) until perf_counter() >= wall_s and the clock
        is not paused; returns how long it stood paused (s)."""
        paused_s = 0.0
        while not self.stopped:
            if self.paused:
                pause0 = time.perf_counter()
                last_send = time.monotonic()
                while self.paused and not self.stopped:
                    self._receive(0.1)
                    if time.monotonic() - last_send > 0.5:  # the state, the heartbeats:
                        # alive to the onboards (failsafe.state_timeout_s) and the viewers
                        self._publish()
                        last_send = time.monotonic()
                stood = time.perf_counter() - pause0
                paused_s += stood
                wall_s += stood
                continue
            now = time.perf_counter()
            if now >= wall_s:
                break
            self._receive(min(wall_s - now, 0.005))
        return paused_s

    def _run_free(self) -> None:
        # the clock starts when every onboard has answered the initial state
        self._publish()
        last_send = time.monotonic()
        while not self.stopped and (np.any(self._cmd_time < 0) if self.standin is None
                                    else None in self._standin_peer):
            self._receive(0.05)
            if time.monotonic() - last_send > self.resend_s:
                self._publish()
                last_send = time.monotonic()
        start = time.perf_counter()
        while not self.stopped and self.world.time_s < self.max_time_s:
            if self.paused:  # the clock stands; keep the viewers fed
                pause0 = time.perf_counter()
                while self.paused and not self.stopped:
                    self._receive(0.1)
                    self._publish()
                start += time.perf_counter() - pause0
            t = self._k * self.dt
            deadline = start + (self._k + 1) * self.dt / self.speed
            while True:
                now = time.perf_counter()
                if now >= deadline:
                    break
                self._receive(min(deadline - now, 0.005))
            late = np.abs(self._cmd_time - t) > 1e-7
            n_late = int(np.count_nonzero(late))
            self.stats.missed += n_late
            # a run of steps where every command is late is the fleet gone (mission over,
            # onboards disarmed), not missed deadlines: it is taken back when it ends the run
            self._all_late_run = self._all_late_run + 1 if n_late == self.m else 0
            if n_late < self.m:
                self._late_run = np.where(late, self._late_run + 1, 0)
                self.stats.longest_late_steps = max(self.stats.longest_late_steps,
                                                    int(self._late_run.max()))
            if self.standin is not None:
                self._standin_motors()
            if self.failsafe_loops is not None and self.standin is None:
                stale = (self._cmd_time >= 0) & (
                    t - self._cmd_time > self.failsafe_params.command_timeout_s)
                fresh = np.flatnonzero(stale & ~self.in_failsafe)
                if fresh.size:
                    self._enter_failsafe(list(fresh), f"no command for "
                                         f"{self.failsafe_params.command_timeout_s:g} s")
            self._failsafe_motors()
            self.world.step(self._cmd, self.dt)
            self._k += 1
            self.stats.steps += 1
            self.stats.flight_wall_s = time.perf_counter() - start
            self._publish()


WORLD_CONTROL = ("PARAM_SET", "PARAM_REQUEST_READ", "COMMAND_LONG")
# what a ground station asks a vehicle's autopilot (i.1): parameters, commands, its mission
VEHICLE_SERVICE = ("PARAM_REQUEST_LIST", "PARAM_REQUEST_READ", "PARAM_SET", "COMMAND_LONG",
                   "MISSION_REQUEST_LIST")
# vehicle reports that need no latitude/longitude (the rest share one conversion per pass)
GEODETIC_FREE = frozenset({"SYS_STATUS", "ATTITUDE", "EXTENDED_SYS_STATE", "GPS_GLOBAL_ORIGIN",
                           "BATTERY_STATUS", "HOME_POSITION"})
# commands to a vehicle that change nothing (rates, one message now, what it is)
READ_COMMANDS = (mavlink.MAV_CMD_SET_MESSAGE_INTERVAL, mavlink.MAV_CMD_REQUEST_MESSAGE,
                 mavlink.MAV_CMD_REQUEST_AUTOPILOT_CAPABILITIES, mavlink.MAV_CMD_GET_HOME_POSITION)
# throttled lockstep: at most this much wall time of being behind the schedule is caught up by
# running faster than the speed asked (after a longer stall the schedule moves on instead)
CATCH_UP_S = 0.1


@dataclass
class ThrottleSchedule:
    """When throttled lockstep may integrate step k (wall times in s, perf_counter's clock):
    not before origin + k step_s (step_s = Delta t_inner / speed), so the flight is never
    ahead of the wall clock x speed. A host that fell behind by at most ``catch_up_s`` catches
    up; one that stalled longer does not race through the missed time: the schedule moves on
    from now."""

    step_s: float
    catch_up_s: float = CATCH_UP_S
    origin_s: float = 0.0

    def start(self, now_s: float) -> None:
        """Step 0 is integrated now."""
        self.origin_s = now_s

    def due(self, k: int, now_s: float) -> float:
        due = self.origin_s + k * self.step_s
        if now_s - due > self.catch_up_s:
            self.origin_s += now_s - due
            due = now_s
        return due

    def stood(self, seconds: float) -> None:
        """The clock stood (paused) this long: the schedule moves by as much."""
        self.origin_s += seconds


def warm_up_step_path(world: World, motor_commands: np.ndarray, standin_loops=None) -> None:
    """Every compiled function of a physics step, run once on scratch copies (numba compiles on
    a function's first call, or loads it from its cache): the world's step, its state and
    views, the body-frame velocities, the per-step messages packed and parsed, and the
    stand-in autopilots' loops (``standin_loops``, an InnerLoopBank of M). ``world`` is not
    changed."""
    # the atmosphere shared, not copied: its tables are read-only, a copy's are writable, and
    # numba compiles the step once per such flag (a copy warmed the writable signature and the
    # flight's first step compiled the read-only one: seconds on a busy host, with every
    # onboard's state time-out running)
    world = copy.deepcopy(world, memo={id(world.atmosphere): world.atmosphere})
    world.step(motor_commands, world.config.dt_s)
    s = world.state()
    pos, vel, quat, rate = world.uav_views()
    v_body = ned_to_body(quat, vel)
    mav = mavlink.MAVLink(None, srcSystem=1, srcComponent=contract.COMP_AUTOPILOT)
    t = s.time_s
    packets = [contract.odometry(mav, contract.VehicleTruth(t, pos[0], vel[0], quat[0], rate[0]),
                             v_body[0]),
               contract.local_position(mav, t, s.uav_position_ned_m[0], s.uav_velocity_ned_m_s[0]),
               contract.attitude_quaternion(mav, t, s.uav_quat_wxyz[0], s.uav_rate_frd_rad_s[0]),
               contract.named_float(mav, t, contract.tension_name(1), s.wire_tension_n[0]),
               contract.actuators(mav, t, motor_commands[0])]
    for msg in packets:
        codec.parse_datagram(msg.pack(mav))
    if standin_loops is not None:
        m = world.config.n_uavs
        copy.deepcopy(standin_loops).step(pos, vel, quat, rate, np.zeros((m, 2)),
                                          np.zeros((m, 2)), -pos[:, 2].copy(), np.zeros(m))


def _steps_per_sample(telemetry_hz: float, inner_dt_s: float, outer_dt_s: float) -> int:
    """Inner steps per telemetry sample; the rate must divide the inner rate and give a whole
    number of samples per outer step (so every outer instant is a telemetry instant)."""
    every = 1.0 / (telemetry_hz * inner_dt_s) if telemetry_hz > 0 else math.nan
    k = round(every) if math.isfinite(every) else 0
    per_outer = outer_dt_s / (k * inner_dt_s) if k >= 1 else math.nan
    if (k < 1 or abs(every - k) > 1e-6 or not math.isfinite(per_outer)
            or abs(per_outer - round(per_outer)) > 1e-6):
        raise ValueError(
            f"telemetry_hz = {telemetry_hz:g} must divide the inner rate "
            f"{1.0 / inner_dt_s:g} Hz, with a whole number of telemetry periods in the outer "
            f"step {outer_dt_s:g} s (e.g. 100, 50, 20, 10 Hz)")
    return k


def log(text: str) -> None:
    print(f"[physics] {text}", file=sys.stderr, flush=True)
