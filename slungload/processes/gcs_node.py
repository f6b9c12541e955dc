"""The ground-station process: the planner and the fleet manager as a MAVLink peer.

It discovers the fleet by the onboards' HEARTBEATs (i.191), preloads each buffer with the first
N way-points, arms and starts every UAV (COMMAND_LONG, answered by COMMAND_ACK), then every
Delta t of simulation time (read off the payload's telemetry) streams each UAV the way-point of
index k + N with its target time: the paper's k + N - 1, one outer step ahead of need, so that
with a running clock an onboard's window is never short of its last way-point (the planner does
not use the measurements, so the way-points are the same). It records the telemetry, computes
the metrics, writes the run folder (with a .tlog of every packet sent and received) and forwards
every packet it receives to the GCS ports (QGroundControl, MAVProxy, the web view).
"""

from __future__ import annotations

import sys
import time

import numpy as np

from common.mpc_status import MpcStatus
from groundstation.metrics import RunMetrics, Zone, evaluate
from groundstation.run_series import OuterRecorder, RunSeries
from mavlink_fleet import contract, events, transport
from mavlink_fleet.contract import mavlink
from slungload.event_log import EventLog, names_text
from slungload.mission import Mission
from slungload.mission_end import MissionJudge
from slungload.runner import make_source

PROGRESS_EVERY_S = 10.0  # a progress line every this much mission time
PHYSICS = "physics"
STATE_NAMES = {mavlink.MAV_STATE_BOOT: "boot", mavlink.MAV_STATE_STANDBY: "standby",
               mavlink.MAV_STATE_ACTIVE: "active"}


class FleetRecorder:
    """Inner-rate telemetry keyed by simulation time (ms), assembled into a RunSeries at the
    end."""

    def __init__(self, m: int) -> None:
        self.m = m
        self.pos: dict[int, np.ndarray] = {}
        self.quat: dict[int, np.ndarray] = {}
        self.load: dict[int, np.ndarray] = {}
        self.tension: dict[int, np.ndarray] = {}

    def _row(self, store: dict, t_ms: int, shape: tuple[int, ...]) -> np.ndarray:
        row = store.get(t_ms)
        if row is None:
            row = store[t_ms] = np.full(shape, np.nan)
        return row

    def vehicle_position(self, i: int, t_ms: int, p: np.ndarray) -> None:
        self._row(self.pos, t_ms, (self.m, 3))[i] = p

    def vehicle_attitude(self, i: int, t_ms: int, q: np.ndarray) -> None:
        self._row(self.quat, t_ms, (self.m, 4))[i] = q

    def payload(self, t_ms: int, p: np.ndarray) -> None:
        self.load[t_ms] = p

    def wire_tension(self, i: int, t_ms: int, value: float) -> None:
        self._row(self.tension, t_ms, (self.m,))[i] = value

    def series(self, t0_s: float = 0.0, outer: OuterRecorder | None = None) -> RunSeries:
        """The RunSeries from mission time 0 (simulation time t0_s) on, times relative to it,
        with the outer instants of ``outer`` (none without it)."""
        t0 = int(round(t0_s * 1e3))
        # the instants at which everything arrived (UDP on loopback loses nothing in practice)
        times = sorted(t for t in self.load if t >= t0 and t in self.pos and t in self.quat
                       and t in self.tension and not np.isnan(self.pos[t]).any()
                       and not np.isnan(self.quat[t]).any())
        return RunSeries(
            time_s=(np.array(times) - t0) * 1e-3,
            uav_position_ned_m=np.array([self.pos[t] for t in times]).reshape(-1, self.m, 3),
            uav_quat_wxyz=np.array([self.quat[t] for t in times]).reshape(-1, self.m, 4),
            payload_position_ned_m=np.array([self.load[t] for t in times]).reshape(-1, 3),
            wire_tension_n=np.nan_to_num(np.array([self.tension[t] for t in times]))
            .reshape(-1, self.m),
            **(outer if outer is not None else OuterRecorder(self.m)).fields(),
        )


class GroundStation:
    def __init__(self, mission: Mission, link: transport.Link, *,
                 forward: list[tuple[str, int]] = (), start_timeout_s: float = 600.0,
                 events: EventLog | None = None) -> None:
        self.mission = mission
        self.link = link
        self.forward = list(forward)
        self.m = mission.world.n_uavs
        self.source = make_source(mission)
        self.start_timeout_s = start_timeout_s
        self.onboard: dict[int, tuple[str, int]] = {}
        self.vehicles: set[int] = set()
        self.started: set[int] = set()
        self.ready: set[int] = set()  # onboards whose pre-flight is done
        self.physics_ready = False  # the physics said STANDBY/ACTIVE: compiled and bound
        self.process_state: dict[str, str] = {}  # "physics", "onboard i" -> boot/standby/...
        self.events = events if events is not None else EventLog(None)
        self._progress: tuple[float, float] | None = None  # (mission s, wall s) of the last
        self.t0 = 0.0  # simulation time of way-point index 0
        self.rec = FleetRecorder(self.m)
        self.outer = OuterRecorder(self.m)
        self.mpc_soft = 0
        self.mpc_fallback = 0
        self.sim_time_s = 0.0
        self._next_k = 0
        self.judge = MissionJudge(mission, self.source)
        self.over = False
        self.flying = False
        self.final_reason: str | None = None
        self.final_state: str | None = None
        self._last_status = 0.0
        self._latest_uav: dict[int, np.ndarray] = {}
        self._before_start: tuple[float, np.ndarray] | None = None
        self.wall0 = time.perf_counter()

    # -- plumbing -----------------------------------------------------------------------------
    def _send(self, msg, i: int) -> None:
        self.link.send(msg, self.onboard[i])

    def _dispatch(self, msg) -> None:
        match events.decode(msg, self.m):
            case events.Heartbeat(component=contract.COMP_ONBOARD) as beat:
                self.onboard.setdefault(beat.system, self._last_addr)
                self._process_state(f"onboard {beat.system}", beat.system_status)
                if beat.ready:
                    self.ready.add(beat.system)
            case events.Heartbeat(system=contract.SYS_PAYLOAD) as beat:
                self._process_state(PHYSICS, beat.system_status)
                self.physics_ready = self.physics_ready or beat.ready
            case events.Heartbeat() as beat:  # a UAV's autopilot (i.1)
                self.vehicles.add(beat.system)
            case events.CommandAck(component=contract.COMP_ONBOARD) as ack:
                if (ack.command == mavlink.MAV_CMD_MISSION_START
                        and ack.result == mavlink.MAV_RESULT_ACCEPTED):
                    self.started.add(ack.system)
            case events.PayloadPosition(time_ms=t_ms, position_ned_m=p):
                p = np.array(p)
                self.rec.payload(t_ms, p)
                self._on_payload(t_ms * 1e-3, p)
            case events.VehiclePosition(uav=i, time_ms=t_ms, position_ned_m=p):
                p = np.array(p)
                self.rec.vehicle_position(i - 1, t_ms, p)
                self._latest_uav[i - 1] = p[:2]
            case events.VehicleAttitude(uav=i, time_ms=t_ms, quat_wxyz=q):
                self.rec.vehicle_attitude(i - 1, t_ms, np.array(q))
            case events.WireTension(wire=i, time_ms=t_ms, tension_n=value):
                self.rec.wire_tension(i - 1, t_ms, value)
            case events.MpcStatusReport(status=status):
                self.mpc_soft += int(status is MpcStatus.SOFT)
                self.mpc_fallback += int(status is MpcStatus.FALLBACK)

    def _process_state(self, name: str, status: int) -> None:
        state = STATE_NAMES.get(status, f"status {status}")
        if self.process_state.get(name) != state:
            self.process_state[name] = state
            self.events.write("process_state", sim_s=self.sim_time_s or None, process=name,
                              state=state)
            log(f"{name}: {state}")

    def _not_ready(self) -> list[str]:
        """What the mission start waits for, by name ("physics", "onboard 3")."""
        out = [] if self.physics_ready else [PHYSICS]
        return out + [f"onboard {i}" for i in range(1, self.m + 1) if i not in self.ready]

    def _pump(self, timeout_s: float) -> None:
        forwarded = None
        for msg, addr, raw in self.link.poll(timeout_s):
            if raw is not forwarded:  # each datagram as it came (a step's telemetry is one)
                forwarded = raw
                for fwd in self.forward:
                    self.link.send_raw(raw, fwd, log=False)
            self._last_addr = addr
            self._dispatch(msg)

    # -- the mission --------------------------------------------------------------------------
    def _send_waypoint(self, wp) -> None:
        for i in range(1, self.m + 1):
            msg = contract.waypoint(self.link.mav, self.t0 + wp.time_s, i, wp.uav_ne_m[i - 1],
                                self.mission.flight.altitude_m)
            self._send(msg, i)
            for addr in self.forward:  # viewers see the references too
                self.link.send_raw(msg.get_msgbuf(), addr, log=False)
        self._status()

    def _status(self, force: bool = False) -> None:
        """STATUSTEXT "mission: <state>[: reason]" to the viewers (1 Hz, and on changes)."""
        now = time.monotonic()
        if not force and now - self._last_status < 1.0:
            return
        self._last_status = now
        if self.final_state:
            state = self.final_state
        elif self.over:
            state = "landing"
        else:
            state = "flying" if self.flying else "waiting"
        text = f"mission: {state}"
        if self.over and self.final_reason:
            text += f": {self.final_reason}"
        msg = self.link.mav.statustext_encode(mavlink.MAV_SEVERITY_INFO, text.encode()[:50])
        for addr in self.forward:
            self.link.send(msg, addr)

    def start(self) -> None:
        """Wait until the physics and every onboard say they are ready (compiled, bound, and
        with an autopilot its pre-flight done: HEARTBEAT STANDBY), then preload the buffers,
        arm and start every UAV. Nothing is sent to an onboard before that."""
        t_end = time.monotonic() + self.start_timeout_s
        waiting: list[str] | None = None
        while missing := self._not_ready():
            if missing != waiting:
                waiting = missing
                self.events.write("waiting", sim_s=None, **{"for": missing})
                log(f"waiting for {names_text(missing)} "
                    f"(fleet ready: {len(self.ready)}/{self.m})")
            self._pump(0.1)
            self._status()
            if time.monotonic() > t_end:
                never = [n for n in missing if n not in self.process_state]
                raise TimeoutError(
                    f"not ready after {self.start_timeout_s:g} s: {names_text(missing)}"
                    + (f" (never heard: {names_text(never)})" if never else ""))
        self.events.write("fleet_ready", sim_s=self.sim_time_s or None, n_uavs=self.m)
        log(f"fleet ready: {self.m}/{self.m}, physics ready")
        dt = self.mission.mpc.dt_s
        if self.sim_time_s > 0:  # the clock already runs: start a little ahead, on the grid
            self.t0 = (np.floor(self.sim_time_s / dt) + round(self.mission.flight.start_ahead_s / dt)) * dt
        log(f"mission clock: way-point 0 at t = {self.t0:.1f} s")
        self.events.write("first_waypoint", sim_s=self.sim_time_s or None, time_s=self.t0)
        # the first N-1 way-points and, one outer step ahead of need, index N-1
        initial = [*self.source.initial(), self.source.next()]
        while len(self.started) < self.m:
            for wp in initial:
                self._send_waypoint(wp)
            for i in range(1, self.m + 1):
                if i not in self.started:
                    self._send(self.link.mav.command_long_encode(
                        i, contract.COMP_ONBOARD, mavlink.MAV_CMD_COMPONENT_ARM_DISARM, 0,
                        1, 0, 0, 0, 0, 0, 0), i)
                    self._send(self.link.mav.command_long_encode(
                        i, contract.COMP_ONBOARD, mavlink.MAV_CMD_MISSION_START, 0,
                        0, 0, 0, 0, 0, 0, 0), i)
            deadline = time.monotonic() + 0.5
            while time.monotonic() < deadline and len(self.started) < self.m:
                self._pump(0.05)
            if time.monotonic() > t_end:
                raise TimeoutError(f"UAV(s) {sorted(set(range(1, self.m + 1)) - self.started)} "
                                   "did not accept MISSION_START")
        self.flying = True
        log(f"all {self.m} UAVs armed and started")
        if self._before_start is not None:  # the clock may have stood at instant 0
            self._on_payload(*self._before_start)

    def _on_payload(self, t: float, p: np.ndarray) -> None:
        """Each outer instant t0 + k dt: sample the metrics, plan and stream index k + N (the
        onboards need it at the next instant: a step ahead, a running clock never finds a
        window short, and in lockstep no onboard waits for the planner). The first sample at or
        after the instant stands for it: in lockstep that is the sample at the instant (the
        telemetry comes in order on every outer instant); free-running, one a few ms late. The newest
        sample before the start is kept for instant 0."""
        if not self.flying:
            self._before_start = (t, p)
        self.sim_time_s = max(self.sim_time_s, t)
        dt = self.mission.mpc.dt_s
        while (self.flying and not self.over
               and t >= self.t0 + self._next_k * dt - 1e-4):
            self._outer_instant(t, p)

    def _outer_instant(self, t: float, p: np.ndarray) -> None:
        k = self._next_k
        self._next_k += 1
        ref = self.source.at(k)
        self.outer.record(t - self.t0, p[:2], ref,
                          np.array([self._latest_uav.get(i, np.full(2, np.nan))
                                    for i in range(self.m)]))
        if self.judge.over(k, k * self.mission.mpc.dt_s, p[:2]):
            self.over = True
            return
        self._send_waypoint(self.source.next())
        every = max(1, round(PROGRESS_EVERY_S / self.mission.mpc.dt_s))
        if k % every == 0:
            self._report_progress(t - self.t0, p[:2], ref.load_ne_m)

    def _report_progress(self, t_s: float, payload_ne_m: np.ndarray,
                         reference_ne_m: np.ndarray) -> None:
        """A progress line: mission time, distance to the goal, E now (27), achieved speed
        (simulated per wall second since the last line)."""
        wall = time.perf_counter()
        d = float(np.linalg.norm(payload_ne_m - self.source.goal_ne_m))
        e = float(np.linalg.norm(payload_ne_m - np.asarray(reference_ne_m)))
        speed = None
        if self._progress is not None and wall > self._progress[1]:
            speed = (t_s - self._progress[0]) / (wall - self._progress[1])
        self._progress = (t_s, wall)
        self.events.write("progress", sim_s=self.sim_time_s, t_s=t_s, goal_distance_m=d,
                          e_m=e, speed=speed)
        log(f"t = {t_s:6.1f} s  payload {d:6.1f} m from goal  E {e:.3f} m  "
            + ("" if speed is None else f"x{speed:.2f} real time  ")
            + f"(wall {wall - self.wall0:5.1f} s)")

    def fly(self) -> None:
        while not self.over:
            self._pump(0.1)
            self._status()
        for i in range(1, self.m + 1):  # disarm: the onboards end
            self._send(self.link.mav.command_long_encode(
                i, contract.COMP_ONBOARD, mavlink.MAV_CMD_COMPONENT_ARM_DISARM, 0,
                0, 0, 0, 0, 0, 0, 0), i)

    def metrics(self, *, interrupted: bool = False) -> tuple[RunMetrics, RunSeries]:
        series = self.rec.series(self.t0, self.outer)
        m = self.mission
        metrics = evaluate(
            series, wire_length_m=m.world.wires.length_m,
            slack_time_s=series.sampled_slack_time_s(),
            zones=[Zone(tuple(z.centre_ne_m), z.radius_m) for z in m.zones],
            uav_radius_m=m.world.vehicle.radius_m, goal_ne_m=self.source.goal_ne_m,
            criteria=m.completion, finished=self.judge.finished,
            stall_reason=self.judge.stall_reason,
            mpc_soft_steps=self.mpc_soft, mpc_fallback_steps=self.mpc_fallback,
            wall_time_s=time.perf_counter() - self.wall0, interrupted=interrupted)
        return metrics, series


def log(text: str) -> None:
    print(f"[gcs] {text}", file=sys.stderr, flush=True)


