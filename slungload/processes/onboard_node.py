"""The onboard process of UAV i (component 191 of system i): a thin shell around the outer loop
and the inner loop, with two possible links for its commands:

- SITL: ODOMETRY in from the physics, HIL_ACTUATOR_CONTROLS (motor commands) out, inner loop here;
- a real autopilot (``slungload.processes.autopilot_link``): its own estimate in, the MPC's velocity
  reference out, the autopilot's loops replace our inner loop.

Way-points come from the ground station as SET_POSITION_TARGET_LOCAL_NED stamped with their
target time; only those addressed to (i, 191) are taken. Before the ground station's
MISSION_START the UAV holds where it is (the clock does not run in lockstep until it answers).
In lockstep, at an outer step the process waits (up to ``waypoint_wait_s`` of wall time) for
the way-point of index k + N - 1 (streamed one step ahead, so normally there) and solves in line,
so the run matches the in-process one (to the float32 precision of ODOMETRY: 7 um at
every outer instant of paper-obstacles, tests/sitl/test_sitl_fleet.py). Otherwise
(free-running, or a real autopilot) it uses what the buffer holds, answers the inner step of
the outer instant with the reference as it stands, and hands the solve to a background thread
at a lower priority
(``onboard.outer_worker``): the inner loop answers every later state while the MPC solves, and
the new input applies when the solve is done.
"""

from __future__ import annotations

import copy
import sys
import time

import numpy as np

from common.airframe import VehicleParams
from common.failsafe_params import FailsafeParams
from mavlink_fleet import codec, contract, inbound, statustext, transport
from mavlink_fleet.contract import mavlink
from mavlink_fleet.liveness import Liveness
from onboard.control_loop import ControlLoop, ControlStep
from onboard.failsafe import FlightMode, GcsLossFailsafe
from onboard.flight_controller import OuterLoop, OuterResult
from onboard.inner_loop import InnerLoopBank, InnerLoopParams
from onboard.mpc_params import MpcParams
from onboard.outer_worker import OuterWorker
from onboard.waypoint_buffer import WaypointBuffer

STATE_JUMP_S = 1.0  # a state may be this far ahead of the last one taken (sim s) ...
MAX_SPEED = 100.0  # ... plus this many sim s per wall s since (lockstep runs at 10-20x)
WAYPOINT_SLACK_S = 10.0  # a way-point at most 2 windows + this ahead of the clock


class OnboardNode:
    def __init__(self, uav_id: int, link: transport.Link, *, mpc: MpcParams, inner: InnerLoopParams,
                 vehicle: VehicleParams, gravity_m_s2: float, altitude_m: float,
                 physics_addr: tuple[str, int], gcs_addr: tuple[str, int],
                 lockstep: bool = True, waypoint_wait_s: float = 20.0,
                 autopilot=None, climb_gain_1_s: float = 1.0,
                 max_climb_m_s: float = 1.0, failsafe: FailsafeParams | None = None,
                 max_time_s: float = 1e5, fence: inbound.Fence | None = None) -> None:
        self.id = uav_id
        self.link = link
        self.mpc = mpc
        self._loop_args = (mpc, inner, vehicle)
        self.altitude_m = altitude_m
        self.gravity_m_s2 = gravity_m_s2
        # not lockstep: the outer loop solves in the background, the inner loop keeps its clock
        self.lockstep = lockstep
        self.control = self._new_control()
        # MPC counters and missing way-point slots of the controls a take-back replaced
        self._earlier = (0, 0, 0)
        self.physics = physics_addr
        self.gcs = gcs_addr
        self.wait_s = waypoint_wait_s
        self.armed = False
        self.started = False
        self.done = False
        self.late_waypoints = 0
        self._last_beat = 0.0
        self._supervised_at = -1.0
        self._stepped = False
        self._last_t = -1.0
        self._last_cmd = None
        self.autopilot = autopilot  # AutopilotLink, or None for SITL motor commands
        self._ap_quat = None
        self.mission_t0 = 0.0
        self._last_setpoint = (np.zeros(2), 0.0, np.zeros(2))
        # with an autopilot: climb-rate command per metre of altitude error, and its limit
        self.alt_gain_1_s = climb_gain_1_s
        self.max_climb_m_s = max_climb_m_s
        # liveness of the ground station (its HEARTBEAT, its way-points) and of the physics
        # (the state stream), on the wall clock; the GCS-loss failsafe on the flight's clock
        self.failsafe_params = failsafe or FailsafeParams()
        # (with a real autopilot its state stream stands for the physics': "autopilot")
        self.liveness = Liveness(self.failsafe_params.heartbeat_timeout_s,
                                 {"physics": self.failsafe_params.state_timeout_s,
                                  "autopilot": self.failsafe_params.state_timeout_s})
        self.failsafe = GcsLossFailsafe(self.failsafe_params, altitude_m)
        self.physics_lost = False
        self.bad_states = 0  # states refused: not finite, or not a unit quaternion
        self._last_pos = np.array([0.0, 0.0, -altitude_m])
        # what is taken in (mavlink_fleet.inbound): the clock's window of a state, how far
        # ahead a way-point may be, where it may lie; what was refused, by reason
        self.state_window = inbound.StampWindow(max_time_s, STATE_JUMP_S, MAX_SPEED)
        self.waypoint_ahead_s = (2 * mpc.horizon + 2) * mpc.dt_s + WAYPOINT_SLACK_S
        self.fence = fence
        self.refusals = inbound.Refusals()  # messages refused, by reason
        self._stop_said = False  # the autopilot session's stop told the ground station
        self._text_id = 0  # of its last long STATUSTEXT (chunked)

    def _new_control(self) -> ControlLoop:
        mpc, inner, vehicle = self._loop_args
        return ControlLoop(mpc, inner, vehicle, 1, altitude_m=self.altitude_m,
                           gravity_m_s2=self.gravity_m_s2, background=not self.lockstep)

    def _fresh_control(self) -> None:
        """A control loop as a restarted onboard's (its vehicle was its autopilot's or its
        pilot's for a while: the MPC's nominal state and tube, the integrators and the
        way-points of the mission it left are void); its counters kept for the end."""
        old = self.control
        soft, fallback, missing = self._earlier
        self._earlier = (soft + old.outer[0].mpc.soft_steps,
                         fallback + old.outer[0].mpc.fallback_steps,
                         missing + old.buffers[0].missing)
        old.close()
        self.control = self._new_control()
        self.failsafe = GcsLossFailsafe(self.failsafe_params, self.altitude_m)
        self._stepped = False

    @property
    def soft_steps(self) -> int:
        return self._earlier[0] + self.outer.mpc.soft_steps

    @property
    def fallback_steps(self) -> int:
        return self._earlier[1] + self.outer.mpc.fallback_steps

    @property
    def missing_slots(self) -> int:
        return self._earlier[2] + self.buffer.missing

    @property
    def outer(self) -> OuterLoop:
        return self.control.outer[0]

    @property
    def buffer(self) -> WaypointBuffer:
        return self.control.buffers[0]

    @property
    def worker(self) -> OuterWorker | None:
        return None if self.control.workers is None else self.control.workers[0]

    # -- ready before the clock ------------------------------------------------------------
    def warm_up(self) -> float:
        """Run every step of the loop once on scratch copies (an outer step on a scratch
        OuterLoop: cvxpy compiles the MPC once per process; the compiled inner path), so that
        no step of the flight waits for a compiler; returns the seconds it took."""
        t0 = time.perf_counter()
        scratch = ControlLoop(*self._loop_args, 1, altitude_m=self.altitude_m,
                              gravity_m_s2=self.gravity_m_s2)
        for j in range(self.mpc.horizon):
            scratch.put_waypoint(0, j * self.mpc.dt_s, np.zeros(2))
        scratch.step(0, np.array([[0.0, 0.0, -self.altitude_m]]), np.zeros((1, 3)),
                     np.array([[1.0, 0.0, 0.0, 0.0]]), np.zeros((1, 3)))
        warm_up_inner_path(scratch.inner, self.altitude_m, self.id)
        return time.perf_counter() - t0

    # -- receiving ----------------------------------------------------------------------------
    def _handle(self, msg) -> contract.VehicleTruth | None:
        """One message in: a state worth flying on (returned), a way-point or a command of the
        ground station (acted on); anything else (another sender, a field out of range, a stamp
        outside the clock's window: ``mavlink_fleet.inbound``) changes nothing and is counted
        in ``refusals``."""
        kind = msg.get_type()
        if kind == "ODOMETRY":
            if msg.get_srcSystem() != self.id or self.autopilot is not None:
                return None  # another UAV's state (a shared socket); with an autopilot its
                # own estimate is the state (it has its own clock and frame)
            if not inbound.odometry_from(msg, self.id):
                self._refuse("ODOMETRY from a source not this UAV's autopilot")
                return None
            s = contract.parse_plausible_odometry(msg)
            if s is None:
                self.bad_states += 1  # never into the integrators
                return None
            now = time.monotonic()
            if not self.state_window.admits(s.time_s, now):
                self._refuse("ODOMETRY stamped outside the clock's window")
                return None
            self.state_window.take(s.time_s, now)
            self.liveness.heard("physics", now)
            return s
        if inbound.from_gcs(msg):
            self.liveness.heard("gcs", time.monotonic())
        tgt_sys = getattr(msg, "target_system", None)
        tgt_comp = getattr(msg, "target_component", None)
        if tgt_sys != self.id or tgt_comp not in (contract.COMP_ONBOARD, 0):
            return None  # a udpin socket fans writes out to every peer: not for us
        if kind == "SET_POSITION_TARGET_LOCAL_NED":
            wp = inbound.waypoint(msg, self.id)
            if wp is None:
                self._refuse("a way-point not from the ground station, or not finite")
            elif wp.time_s > self._clock_s() + self.waypoint_ahead_s:
                self._refuse(f"a way-point more than {self.waypoint_ahead_s:g} s ahead of the "
                             "clock", f"t = {wp.time_s:.2f} s")
            elif self.fence is not None and (why := self.fence.why_not(wp.north_m, wp.east_m)):
                self._refuse(f"a way-point {why}", f"north {wp.north_m:.1f} m, east "
                             f"{wp.east_m:.1f} m for t = {wp.time_s:.2f} s")
            else:
                self.buffer.put(wp.time_s, np.array([wp.north_m, wp.east_m]))
            return None
        if kind == "COMMAND_LONG":
            cmd = inbound.gcs_command(msg, self.id)
            if cmd is None:
                self._refuse("a command not from the ground station, or with a parameter not "
                             "finite", f"from {msg.get_srcSystem()}.{msg.get_srcComponent()}")
                return None
            result = mavlink.MAV_RESULT_ACCEPTED
            if (cmd.command == mavlink.MAV_CMD_COMPONENT_ARM_DISARM and cmd.param1 > 0.5
                    and self.autopilot is not None and self.autopilot.stopped):
                # its session ended (a refusal, a disarm, a pilot's switch): the ground station
                # asks for the vehicle again, and only then is it taken back
                log(self.id, "the ground station asks for the vehicle again: pre-flight")
                self.autopilot.take_back()
                self._heartbeat(force=True)  # no longer stopped: said at once
            elif cmd.command == mavlink.MAV_CMD_COMPONENT_ARM_DISARM:
                self.armed = cmd.param1 > 0.5
                if not self.armed:
                    self.done = True
            elif cmd.command == mavlink.MAV_CMD_MISSION_START:
                if self.armed and not self.buffer.empty and self.ready:
                    if not self.started:
                        self.mission_t0 = self.buffer.first_time_s
                    self.started = True
                else:
                    result = mavlink.MAV_RESULT_TEMPORARILY_REJECTED
            elif cmd.command == mavlink.MAV_CMD_DO_PAUSE_CONTINUE:
                # 0: hold where it is (another UAV is lost), the way-points of the old clock
                # forgotten; 1: go on, once the new way-points cover now (they resume it). Not
                # flying the mission (stopped, or not yet started) it holds nothing: not taken
                if cmd.param1 < 0.5 and not self.started:
                    result = mavlink.MAV_RESULT_TEMPORARILY_REJECTED
                elif cmd.param1 < 0.5 and self.failsafe.pause(self._last_pos[:2]):
                    self.buffer.clear()
                    self.control.hold_position(0, self.failsafe.hold_ne_m)
                    log(self.id, f"mission paused by the ground station at t = "
                        f"{self._last_t:.2f} s: holding")
            elif cmd.command == mavlink.MAV_CMD_NAV_LAND:
                # the ground station lands the fleet: down where it is, in formation
                if not self.started:
                    result = mavlink.MAV_RESULT_TEMPORARILY_REJECTED
                elif self.failsafe.land(self._last_pos[:2]):
                    self.buffer.clear()
                    self.control.hold_position(0, self.failsafe.hold_ne_m)
                    log(self.id, f"landing (the ground station's command) at t = "
                        f"{self._last_t:.2f} s: down at {self.failsafe_params.land_speed_m_s:g} "
                        f"m/s to {self.failsafe_params.land_altitude_m:g} m where it is")
            else:
                result = mavlink.MAV_RESULT_UNSUPPORTED
            self.link.send(self.link.mav.command_ack_encode(cmd.command, result, 0, 0,
                                                            msg.get_srcSystem(),
                                                            msg.get_srcComponent()), self.gcs)
        return None

    def _clock_s(self) -> float:
        """The flight's clock as this onboard knows it: the newest state heard (a restarted
        onboard hears the physics before it flies again, and its window is then far from 0)."""
        return max(self._last_t, self.state_window.newest_s, 0.0)

    def _refuse(self, why: str, detail: str = "") -> None:
        if (line := self.refusals.note(why, detail)) is not None:
            log(self.id, line)

    def _poll(self, timeout_s: float) -> contract.VehicleTruth | None:
        newest = None
        if self.autopilot is not None:
            newest = self._poll_autopilot()
            if newest is not None:
                timeout_s = 0.0
            elif timeout_s > 0:
                import select

                select.select([self.link.sock, self.autopilot.conn.fd], [], [], timeout_s)
                timeout_s = 0.0
                newest = self._poll_autopilot()
        for msg, _addr, _ in self.link.poll(timeout_s):
            s = self._handle(msg)
            if s is not None and (newest is None or s.time_s >= newest.time_s):
                newest = s
        return newest

    def _poll_autopilot(self) -> contract.VehicleTruth | None:
        """The autopilot's messages: its state (LOCAL_POSITION_NED), heartbeats and acks."""
        newest = None
        while (msg := self.autopilot.conn.recv_msg()) is not None:
            kind = msg.get_type()
            if msg.get_srcSystem() != self.id:
                continue
            if kind == "LOCAL_POSITION_NED":
                if msg.get_srcComponent() != contract.COMP_AUTOPILOT:
                    continue
                # on the mission's clock, from the autopilot's time since its boot
                t = self.autopilot.mission_time_s(msg.time_boot_ms)
                q = self._ap_quat if self._ap_quat is not None else np.array([1.0, 0, 0, 0])
                # from the autopilot's local frame (its EKF origin) into the mission's
                p_ned = self.autopilot.to_mission(np.array([msg.x, msg.y, msg.z], dtype=float))
                v_ned = np.array([msg.vx, msg.vy, msg.vz], dtype=float)
                if not (np.isfinite(p_ned).all() and np.isfinite(v_ned).all()):
                    self.bad_states += 1  # an autopilot's NaN never reaches the MPC
                    continue
                self.liveness.heard("autopilot", time.monotonic())
                self.autopilot.saw_state(msg.time_boot_ms, p_ned)
                if self.autopilot.clock_known:  # before: a time on no one else's clock
                    newest = contract.VehicleTruth(t, p_ned, v_ned, q, np.zeros(3))
            elif kind == "ATTITUDE_QUATERNION":
                q = np.array([msg.q1, msg.q2, msg.q3, msg.q4], dtype=float)
                if np.isfinite(q).all() and abs(np.dot(q, q) - 1.0) < 1e-3:
                    self._ap_quat = q
                else:
                    self.bad_states += 1
            else:
                self.autopilot.handle(msg)
        return newest

    def _autopilot_tick(self) -> None:
        """The autopilot session's timers; what it has to say goes on to the ground station
        (STATUSTEXT); the moment it stops, the onboard no longer flies the mission and says so
        at once (HEARTBEAT EMERGENCY: not ready)."""
        ap = self.autopilot
        ap.tick()
        for told in ap.told:
            self._text_id = self._text_id % 65535 + 1
            for text_id, seq, data in statustext.chunks(told.text, self._text_id):
                self.link.queue(self.link.mav.statustext_encode(told.severity, data, text_id,
                                                                seq), self.gcs)
        if ap.told:
            ap.told.clear()
            self.link.flush()
        if ap.stopped and not self._stop_said:
            self._stop_said = True
            if self.started:
                log(self.id, f"out of the mission at t = {self._last_t:.2f} s: "
                    f"{ap.session.reason}")
            self.started = False  # its vehicle is its autopilot's (or its pilot's) now
            # a take-back rejoins as a restarted onboard: a new window, a new control loop
            self._fresh_control()
            self._heartbeat(force=True)
        elif not ap.stopped:
            self._stop_said = False

    @property
    def ready(self) -> bool:
        """Ready for MISSION_START: in SITL at once; with an autopilot once its pre-flight
        (mode, arming, take-off) is done."""
        return self.autopilot is None or self.autopilot.ready

    def _heartbeat(self, *, force: bool = False) -> None:
        now = time.monotonic()
        if force or now - self._last_beat >= 1.0:
            self._last_beat = now
            if self.autopilot is not None and self.autopilot.stopped:
                state = mavlink.MAV_STATE_EMERGENCY  # cannot fly: its autopilot is not ours
            elif (self.started and self.failsafe.mode is not FlightMode.MISSION
                    and not self.failsafe.commanded):
                state = mavlink.MAV_STATE_CRITICAL  # flying its failsafe
            elif self.started:
                state = mavlink.MAV_STATE_ACTIVE
            else:
                state = mavlink.MAV_STATE_STANDBY if self.ready else mavlink.MAV_STATE_BOOT
            base = mavlink.MAV_MODE_FLAG_SAFETY_ARMED if self.armed else 0
            self.link.send(contract.heartbeat(self.link.mav, mavlink.MAV_TYPE_ONBOARD_CONTROLLER,
                                          mavlink.MAV_AUTOPILOT_INVALID, base_mode=base,
                                          state=state), self.gcs)

    # -- the loop -----------------------------------------------------------------------------
    def run(self) -> None:
        try:
            self._run()
        finally:
            self.control.close()

    def _run(self) -> None:
        pending: contract.VehicleTruth | None = None
        while not self.done:
            self._heartbeat()
            for res in self.control.background_results():
                self._publish_outer(res)
            s = self._poll(0.05 if pending is None else 0.0)
            # after the socket is read: a process that was itself held up (a busy host) must
            # not take the datagrams waiting for it as silence
            self._supervise()
            if self.autopilot is not None:
                self._autopilot_tick()
            if s is not None:
                pending = s
            if pending is None:
                continue
            if not self.started:
                if self.autopilot is not None:  # before the mission: hold at its altitude
                    self._last_t = pending.time_s
                    self._last_pos = pending.position_ned_m
                    self.autopilot.setpoint(np.zeros(2), -self._climb_m_s(pending))
                pending = None
                continue
            self._step(pending)
            pending = None

    def _step(self, s: contract.VehicleTruth) -> None:
        t = s.time_s
        if t <= self._last_t + 1e-9 and self._stepped:  # a re-sent state: repeat the answer,
            if abs(t - self._last_t) < 1e-9:  # never re-run the step
                if self.autopilot is not None:
                    self.autopilot.setpoint(*self._last_setpoint)
                elif self._last_cmd is not None:
                    self.link.send(contract.actuators(self.link.mav, t, self._last_cmd),
                                   self.physics)
            return
        self._last_t = t
        self._stepped = True
        self._last_pos = s.position_ned_m
        state = (s.position_ned_m.reshape(1, 3), s.velocity_ned_m_s.reshape(1, 3),
                 s.quat_wxyz.reshape(1, 4), s.rate_frd_rad_s.reshape(1, 3))
        if t < self.mission_t0 - 1e-9:  # started, but the mission begins at mission_t0: hold
            if self.autopilot is not None:
                self._setpoint(t, s, np.zeros(2), np.zeros(2))
            else:
                self._motors(t, self.control.zero_reference_commands(*state))
            return
        tick = self.control.tick_of(t)
        self._failsafe_step(t, tick)
        if self.lockstep and self.control.outer_due(tick) and not self.control.holding(0):
            # at its instant, exactly as the in-process runner; the window's last way-point,
            # k + N - 1, was streamed at the previous instant (one ahead): it is normally here
            # already, and waiting for it keeps the run exact
            self._await_waypoint(self.control.last_waypoint_time_s(tick))
        out = self.control.step(tick, *state, motors=self.autopilot is None)
        for res in out.outer:
            self._publish_outer(res)
        self._answer(t, s, out)

    def _publish_outer(self, res: OuterResult) -> None:
        """The outer step's status, solve time and nominal prediction to the GCS, in one
        datagram."""
        link, t = self.link, res.time_s
        link.queue(contract.named_float(link.mav, t, contract.NAME_MPC_STATUS,
                                    float(res.mpc.status)), self.gcs)
        link.queue(contract.named_float(link.mav, t, contract.NAME_MPC_SOLVE_MS,
                                        res.mpc.solve_time_s * 1e3), self.gcs)
        # for viewers: where the MPC means to fly this UAV (x^, north and east)
        link.queue(contract.mpc_prediction(link.mav, t, self.id, res.mpc.nominal_states[:, [0, 2]]),
                   self.gcs)
        link.flush()

    def _answer(self, t: float, s: contract.VehicleTruth, out: ControlStep) -> None:
        """Motor commands (SITL) or a velocity setpoint (autopilot) for the state at t."""
        if self.autopilot is not None:
            self._setpoint(t, s, out.velocity_ref_ne_m_s[0], out.accel_ne_m_s2[0])
        else:
            self._motors(t, out.motor_commands)

    def _motors(self, t: float, cmd: np.ndarray) -> None:
        self._last_cmd = cmd[0].copy()
        self.link.send(contract.actuators(self.link.mav, t, self._last_cmd), self.physics)

    def _setpoint(self, t: float, s: contract.VehicleTruth, v_ref: np.ndarray,
                  acc: np.ndarray) -> None:
        """The autopilot's loops fly the velocity reference; the climb rate holds altitude."""
        self._last_setpoint = (v_ref.copy(), -self._climb_m_s(s), acc.copy())
        self.autopilot.setpoint(*self._last_setpoint)

    def _climb_m_s(self, s: contract.VehicleTruth) -> float:
        """The climb rate (m/s, up) that holds the altitude reference (the mission's, or the
        failsafe's), within the climb limit."""
        alt_err = float(self.control.altitude_m[0]) + s.position_ned_m[2]
        return float(np.clip(self.alt_gain_1_s * alt_err, -self.max_climb_m_s,
                             self.max_climb_m_s))

    # -- failsafes ----------------------------------------------------------------------------
    def _supervise(self) -> None:
        """Act on peers declared lost or heard again (wall clock; looked at every 20 ms: the
        time-outs are seconds, the loop runs at the inner rate)."""
        now = time.monotonic()
        if now - self._supervised_at < 0.02:
            return
        self._supervised_at = now
        for change in self.liveness.changes(now):
            if change.peer in ("physics", "autopilot") and change.lost:
                log(self.id, f"{change.peer} lost: no state for {change.silent_s:.1f} s; "
                    "exiting")
                self.physics_lost = True
                self.done = True
            elif change.peer == "gcs" and change.lost:
                log(self.id, f"ground station lost: nothing heard for {change.silent_s:.1f} s")
                if self.started and self.failsafe.gcs_lost(self._last_t, self._last_pos[:2]):
                    self.control.hold_position(0, self.failsafe.hold_ne_m)
                    log(self.id, f"failsafe: holding at north {self._last_pos[0]:.2f} m, east "
                        f"{self._last_pos[1]:.2f} m (t = {self._last_t:.2f} s); landing after "
                        f"{self.failsafe_params.gcs_loss_land_s:g} s")
            elif change.peer == "gcs":
                log(self.id, "ground station heard again")

    def _failsafe_step(self, t: float, tick: int) -> None:
        """The GCS-loss failsafe at the state of time t: hold -> land, and back to the
        mission once the ground station is heard again and its way-points cover this window."""
        fs = self.failsafe
        if fs.mode is FlightMode.MISSION:
            return
        if fs.update(t):
            log(self.id, f"failsafe: landing at {self.failsafe_params.land_speed_m_s:g} m/s to "
                f"{self.failsafe_params.land_altitude_m:g} m (t = {t:.2f} s)")
        self.control.altitude_m[0] = fs.altitude_ref_m
        if self.control.outer_due(tick) and not self.liveness.is_lost("gcs"):
            k = self.buffer.step_of(t)
            if all(self.buffer.has(k + j) for j in range(self.mpc.horizon)):
                was = fs.mode
                fs.resume()
                self.control.hold_position(0, None)
                self.control.altitude_m[0] = fs.altitude_ref_m
                log(self.id, f"failsafe over ({was.value}): way-points again, mission resumed "
                    f"at t = {t:.2f} s")

    def _await_waypoint(self, target_time_s: float) -> None:
        k = self.buffer.step_of(target_time_s)
        deadline = time.monotonic() + self.wait_s
        while (not self.buffer.has(k) and time.monotonic() < deadline and not self.done
               and not self.control.holding(0)):
            self._heartbeat()
            self._poll(0.02)
            self._supervise()
        if not self.buffer.has(k):
            self.late_waypoints += 1


def warm_up_inner_path(inner: InnerLoopBank, altitude_m: float, uav_id: int = 1) -> None:
    """Every compiled function of an onboard's inner step, run once on scratch copies (numba
    compiles on a function's first call, or loads it from its cache): a state packed and parsed
    as the physics sends it, the inner loop on it, the motor command packed and parsed.
    ``inner`` is not changed."""
    mav = mavlink.MAVLink(None, srcSystem=uav_id, srcComponent=contract.COMP_AUTOPILOT)
    truth = contract.VehicleTruth(0.0, np.array([0.0, 0.0, -altitude_m]), np.zeros(3),
                              np.array([1.0, 0.0, 0.0, 0.0]), np.zeros(3))
    (msg,) = codec.parse_datagram(contract.odometry(mav, truth).pack(mav))
    s = contract.parse_plausible_odometry(msg)
    assert s is not None
    cmd = copy.deepcopy(inner).step(
        s.position_ned_m.reshape(1, 3), s.velocity_ned_m_s.reshape(1, 3),
        s.quat_wxyz.reshape(1, 4), s.rate_frd_rad_s.reshape(1, 3), np.zeros((1, 2)),
        np.zeros((1, 2)), np.array([altitude_m]), np.zeros(1))
    codec.parse_datagram(contract.actuators(mav, 0.0, cmd[0]).pack(mav))


def log(uav_id: int, text: str) -> None:
    print(f"[onboard {uav_id}] {text}", file=sys.stderr, flush=True)
