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

import json
import math
import sys
import time
from collections import deque
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from common.mpc_status import MpcStatus
from groundstation.metrics import RunMetrics, Zone, evaluate
from groundstation.run_series import OuterRecorder, RunSeries
from groundstation.slack_time import REPORTED, SlackCount, count_slack
from mavlink_fleet import contract, events, inbound, statustext, transport, vehicle_report
from mavlink_fleet.contract import mavlink
from mavlink_fleet.liveness import Liveness
from slungload.event_log import EventLog, names_text
from slungload.mission import Mission
from slungload.mission_end import MissionJudge
from slungload.runner import make_source

PROGRESS_EVERY_S = 10.0  # a progress line every this much mission time
# every outer instant the newest way-point and the ones before it, this many in all: a lost
# datagram is made good by the next instant's, before the onboard needs it
WAYPOINT_REPEATS = 3
# ... and again once the simulation clock has stood this long (wall time): a lockstep clock
# stands while an onboard waits for a lost way-point, so no instant comes to carry its repeat
# (it waited 10 s, until the physics dropped the UAV from lockstep, with 20 % loss)
WAYPOINT_RESEND_S = 0.25
LANDED_M = 0.1  # a UAV this close above the landing altitude is down (the physics says so too)
LANDING_SPARE_S = 30.0  # simulated s beyond the descent's own time before it is given up
RETURN_BRAKE_S = 3.0  # simulated s the fleet holds before it returns (a hold settles in 3 s)
COMMAND_RETRY_S = 0.5  # an unacknowledged command (ARM, MISSION_START, disarm) is re-sent
TAKE_BACK_TIMEOUT_S = 10.0  # a stopped onboard asked to take its vehicle back: asked this long
DISARM_TIMEOUT_S = 5.0  # the end of the mission: disarm acknowledgements waited for this long
BEFORE_START_SAMPLES = 2000  # payload samples kept from before the start (~10 s at 200 Hz)
PHYSICS = "physics"
STATE_NAMES = {mavlink.MAV_STATE_BOOT: "boot", mavlink.MAV_STATE_STANDBY: "standby",
               mavlink.MAV_STATE_ACTIVE: "active",
               mavlink.MAV_STATE_CRITICAL: "critical",  # an onboard flying its failsafe
               # an onboard whose autopilot is not its own (a refusal in its pre-flight, a
               # disarm, a pilot's mode switch): it flies nothing until asked again
               mavlink.MAV_STATE_EMERGENCY: "stopped"}
STOPPED = "stopped"


class MissionNotStarted(RuntimeError):
    """The mission cannot start: an onboard's autopilot ended its pre-flight (the reason, as
    the onboard said it: the autopilot's own words)."""


class FleetRecorder:
    """Inner-rate telemetry keyed by simulation time (ms), assembled into a RunSeries at the
    end."""

    def __init__(self, m: int) -> None:
        self.m = m
        self.pos: dict[int, np.ndarray] = {}
        self.quat: dict[int, np.ndarray] = {}
        self.load: dict[int, np.ndarray] = {}
        self.tension: dict[int, np.ndarray] = {}
        # each wire's slack time since the physics' t = 0, as it reports it (outer instants)
        self.slack: dict[int, np.ndarray] = {}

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

    def latest_payload_ne_m(self) -> np.ndarray:
        """North, east of the newest payload sample (m)."""
        return self.load[max(self.load)][:2].copy()

    def wire_tension(self, i: int, t_ms: int, value: float) -> None:
        self._row(self.tension, t_ms, (self.m,))[i] = value

    def wire_slack_time(self, i: int, t_ms: int, value: float) -> None:
        self._row(self.slack, t_ms, (self.m,))[i] = value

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


@dataclass(frozen=True)
class FirstHalf:
    """What a resumed ground station takes over from the one before it: the mission's start
    (simulation time of way-point 0), its pauses and continues (the event log's records, in
    order) and the telemetry its tlog holds, as typed events in arrival order."""

    t0_s: float
    clock: tuple[dict, ...]
    telemetry: tuple

    @classmethod
    def read(cls, run_dir: Path, n_uavs: int) -> FirstHalf:
        """From run_dir's events.jsonl and flight.tlog; ValueError (naming the folder) where
        no mission was started there, or it is over."""
        run_dir = Path(run_dir)
        path = run_dir / "events.jsonl"
        if not path.is_file():
            raise ValueError(f"--resume: {path} does not exist (no ground station flew there)")
        evs = []
        for line in path.read_text().splitlines():
            try:
                evs.append(json.loads(line))
            except json.JSONDecodeError:  # a last line cut by the kill
                continue
        kinds = [e.get("event") for e in evs]
        if "mission_over" in kinds:
            raise ValueError(f"--resume: the mission in {run_dir} is over (events.jsonl says "
                             "mission_over): nothing to resume")
        starts = [e for e in evs if e.get("event") == "first_waypoint"]
        if not starts:
            raise ValueError(f"--resume: no mission was started in {run_dir} (no "
                             "first_waypoint in events.jsonl)")
        clock = tuple(e for e in evs if e.get("event") in ("mission_paused", "mission_continued")
                      and e.get("sim_s") is not None)
        from pymavlink import mavutil

        telemetry = []
        log_file = mavutil.mavlink_connection(str(run_dir / "flight.tlog"))
        try:
            while (msg := log_file.recv_match()) is not None:
                if msg.get_srcSystem() == contract.SYS_GCS:
                    continue  # what it sent
                ev = events.decode(msg, n_uavs)
                if isinstance(ev, (*TELEMETRY, events.MpcStatusReport)):
                    telemetry.append(ev)
        finally:
            log_file.close()
        if not any(isinstance(ev, events.PayloadPosition) for ev in telemetry):
            raise ValueError(f"--resume: {run_dir / 'flight.tlog'} holds no telemetry")
        return cls(float(starts[-1]["time_s"]), clock, tuple(telemetry))


class GroundStation:
    def __init__(self, mission: Mission, link: transport.Link, *,
                 forward: list[tuple[str, int]] = (), start_timeout_s: float = 600.0,
                 events: EventLog | None = None, onboard_port=lambda i: None) -> None:
        self.mission = mission
        self.link = link
        self.forward = list(forward)
        self.m = mission.world.n_uavs
        self.source = make_source(mission)
        self.start_timeout_s = start_timeout_s
        # each onboard's address, from its heartbeats (a restarted one: its new one); unsigned,
        # a forged heartbeat does not move a live onboard (inbound.OnboardAddresses)
        self.addresses = inbound.OnboardAddresses(
            mission.failsafe.heartbeat_timeout_s, authenticated=link.signing is not None,
            contract_port=onboard_port)
        self.onboard: dict[int, tuple[str, int]] = self.addresses.address
        self._last_addr: tuple[str, int] | None = None  # the sender of the message in hand
        self.physics_addr: tuple[str, int] | None = None  # from its heartbeats
        self.routed = 0  # peers' messages routed on to the fleet (MAVLink routing)
        self.peer_gcs: dict[tuple[int, int], tuple[str, int]] = {}  # ground stations heard
        self.user_hold = False  # a peer ground station holds the mission
        # a peer's return to launch: the payload's start, its goal from then on
        self.return_goal_ne_m: np.ndarray | None = None
        self.landing_since: float | None = None  # simulated s of a land command (or an RTL's end)
        self.landed_reason: str | None = None
        self._retargeted = False  # the reference planned to return_goal_ne_m
        self._brake_until_s = -math.inf  # the fleet holds until then (simulated s) to return
        self._mode_said: int | None = None  # the fleet mode last said to the physics
        self.vehicles: set[int] = set()
        self.started: set[int] = set()
        self.ready: set[int] = set()  # onboards whose pre-flight is done
        self.physics_ready = False  # the physics said STANDBY/ACTIVE: compiled and bound
        self.process_state: dict[str, str] = {}  # "physics", "onboard i" -> boot/standby/...
        self.events = events if events is not None else EventLog(None)
        self._progress: tuple[float, float] | None = None  # (mission s, wall s) of the last
        self.t0 = 0.0  # simulation time the mission started (the series' time origin)
        # simulation time of way-point index 0: t0, later than t0 after a pause
        self.wp_t0 = 0.0
        self.paused = False  # an onboard is lost: the others hold, the reference stands
        self._pause_acked: set[int] = set()
        self._pause_sent = -1.0
        self.rec = FleetRecorder(self.m)
        self.outer = OuterRecorder(self.m)
        self.mpc_soft = 0
        self.mpc_fallback = 0
        self.sim_time_s = 0.0
        self._next_k = 0
        self._newest_wp: int | None = None  # index of the newest way-point streamed
        self._wp_sent_at = 0.0  # wall clock (monotonic) of the last streaming
        self._wp_sent_sim_s = 0.0  # ... and the simulation time then
        self.judge = MissionJudge(mission, self.source)
        self.over = False
        self.flying = False
        self.final_reason: str | None = None
        self.final_state: str | None = None
        self._last_status = 0.0
        self._latest_uav: dict[int, np.ndarray] = {}  # each UAV's newest NED position (m)
        self._land_acked: set[int] = set()  # onboards that acknowledged NAV_LAND
        self._land_sent = -1.0  # wall clock of the last NAV_LAND round
        # payload samples heard before the start, in arrival order: the clock may pass
        # instant 0 (and more) during the ARM / MISSION_START handshake, and each instant is
        # then sampled by the first of these at or after it, as it would have been live
        self._before_start: deque[tuple[float, np.ndarray]] = deque(maxlen=BEFORE_START_SAMPLES)
        self.wall0 = time.perf_counter()
        self._replaying = False  # resume: the first ground station's tlog being read back
        self._planned = -1  # index of the newest way-point planned
        # liveness of the physics and the onboards (wall clock), and the GCS's own heartbeat
        self.liveness = Liveness(mission.failsafe.heartbeat_timeout_s,
                                 {PHYSICS: mission.failsafe.state_timeout_s})
        self._last_beat = -1.0
        self.rejoining: dict[int, float] = {}  # onboard -> wall time of the last (re)send
        # stopped onboards a peer asked to take their vehicles back: onboard -> (first, last
        # ARM sent, wall s); re-sent until it leaves "stopped" or TAKE_BACK_TIMEOUT_S
        self.taking_back: dict[int, tuple[float, float]] = {}
        self.disarmed: set[int] = set()
        self.physics_lost = False
        self.abort_reason: str | None = None  # the mission ended for want of a peer
        self.telemetry_window = inbound.StampWindow(mission.physics_time_limit_s)
        self.telemetry_gate = inbound.TelemetryGate()
        self.refusals = inbound.Refusals()  # messages refused, by reason
        self.onboard_said: dict[int, str] = {}  # why each onboard stopped (its STATUSTEXT)
        self._onboard_texts = statustext.Reassembly()
        self.end_ms: int | None = None  # simulation time (ms) of the mission's last instant
        self.slack_counted: SlackCount | None = None  # by ``metrics``

    # -- plumbing -----------------------------------------------------------------------------
    def _send(self, msg, i: int) -> None:
        self.link.send(msg, self.onboard[i])

    def _dispatch(self, msg, ev=None) -> None:
        ev = events.decode(msg, self.m) if ev is None else ev
        if isinstance(ev, TELEMETRY):
            # the fleet's clock: one telemetry stamp forged far ahead (2^32-1 ms) ended the
            # mission at once (mavlink_fleet.inbound.StampWindow)
            now, t = time.monotonic(), ev.time_ms * 1e-3
            if not self.telemetry_window.admits(t, now):
                self._refuse(f"{type(ev).__name__} stamped outside the fleet clock's window")
                return
            if not self.telemetry_gate.admits(*_stream_of(ev)):
                self._refuse(f"{type(ev).__name__} out of its stream (older than the newest "
                             "by over 1 s, or a position too far from it)")
                return
            self.telemetry_window.take(t, now)
        peer = _peer_of(ev)
        if peer is not None and peer.startswith("onboard ") and not self._from_onboard(ev):
            self._refuse("an onboard's message from an address other than the one it has "
                         "(unsigned: a forged sender)")
            return
        if peer is not None:
            self.liveness.heard(peer, time.monotonic())
        if not self._record(ev):
            self._control(ev)

    def _vehicle_system(self, system: int) -> bool:
        """A UAV's (autopilot, onboard) or the payload's system: the physics' and onboards'."""
        return 1 <= system <= self.m or system == contract.SYS_PAYLOAD

    def _fleet_system(self, system: int) -> bool:
        return 1 <= system <= self.m or system in (contract.SYS_PAYLOAD, contract.SYS_GCS)

    def _route(self, msg, raw: bytes) -> None:
        """MAVLink routing for the ground stations on the forward port: a message for a vehicle
        (i.1) or the payload system (100) goes on to the physics, one for an onboard (i.191) to
        that onboard, a broadcast (target 0) to both; each as it came (signed by its sender, or
        unsigned when the fleet is). Their answers come back here and go out to the viewers
        with the rest of the fleet's traffic. Nothing goes back to where it came from. With
        signing on only a peer that has the key gets this far (the link drops the rest): the
        forward is then read-only to everyone else."""
        target = events.guard_uint(getattr(msg, "target_system", None), 8)
        component = events.guard_uint(getattr(msg, "target_component", 0), 8) or 0
        if target is None or self._fleet_command(msg, target, component):
            return
        to = []
        if target in (0, contract.SYS_PAYLOAD) or (1 <= target <= self.m and component in (
                0, contract.COMP_AUTOPILOT)):
            to.append(self.physics_addr)
        if target == 0 or (1 <= target <= self.m and component in (0, contract.COMP_ONBOARD)):
            to += [self.onboard.get(i) for i in (range(1, self.m + 1) if target == 0
                                                 else (target,))]
        if target == contract.SYS_GCS:
            self._answer_peer(msg)
        for addr in to:
            if addr is not None and addr != self._last_addr:
                self.link.send_raw(raw, addr)
        self.routed += 1

    def _fleet_command(self, msg, target: int, component: int) -> bool:
        """A peer's hold or continue, to the ground station or to any UAV's autopilot (a UAV of a
        slung-load formation cannot hold alone: the fleet does): handled here and answered as
        the one it was sent to. Hold: the reference stands and every onboard holds where it is
        (as when an onboard is lost); continue: the mission goes on from where the payload is.
        Commands (COMMAND_LONG): DO_PAUSE_CONTINUE (0 hold, 1 continue); DO_SET_MODE to PX4's
        Hold (AUTO/LOITER, MAVSDK's ``hold()``), or to Mission (AUTO/MISSION) or Offboard
        (continue); MISSION_START (continue). An ARM to a UAV whose onboard has stopped (its
        autopilot refused, disarmed, or its pilot switched its mode) asks that onboard to take
        its vehicle back (its pre-flight again: mode, arm; then it rejoins the mission); only
        then is a stopped vehicle flown again. Taken only from a peer that has sent a ground
        station's HEARTBEAT (MAV_TYPE_GCS, as QGroundControl and MAVSDK do), else DENIED.
        Returns whether ``msg`` was one (and is answered)."""
        if msg.get_type() != "COMMAND_LONG" or not (
                target == contract.SYS_GCS
                or (1 <= target <= self.m and component in (0, contract.COMP_AUTOPILOT))):
            return False
        command = events.guard_uint(getattr(msg, "command", None), 16)
        p = [events.guard_finite(getattr(msg, f"param{k}", None)) for k in (1, 2, 3)]
        want = None
        if command == mavlink.MAV_CMD_DO_PAUSE_CONTINUE and p[0] in (0.0, 1.0):
            want = "continue" if p[0] == 1.0 else "hold"
        elif command == mavlink.MAV_CMD_MISSION_START:
            want = "continue"
        elif command == mavlink.MAV_CMD_NAV_RETURN_TO_LAUNCH:
            want = "return"
        elif command == mavlink.MAV_CMD_NAV_LAND:
            want = "land"
        elif (command == mavlink.MAV_CMD_COMPONENT_ARM_DISARM and p[0] == 1.0
              and 1 <= target <= self.m
              and self.process_state.get(f"onboard {target}") == STOPPED):
            want = "take back"
        elif command == mavlink.MAV_CMD_DO_SET_MODE and None not in p:
            main, sub = int(p[1]), int(p[2])  # PX4's custom main and sub mode
            if (main, sub) == (4, 3):
                want = "hold"
            elif (main, sub) == (4, 4) or main == 6:
                want = "continue"
            elif (main, sub) == (4, 5):
                want = "return"
            elif (main, sub) == (4, 6):
                want = "land"
        if want == "return" and not self.source.can_retarget:
            want = None  # a trajectory mission has no planner to fly another route
        if want is None:  # another command or mode: the vehicle answers it (UNSUPPORTED)
            return False
        peer = (msg.get_srcSystem(), msg.get_srcComponent())
        if self.peer_gcs.get(peer) != self._last_addr:
            result = mavlink.MAV_RESULT_DENIED
        elif not self.flying or self.over or (self.landing_since is not None
                                              and want != "land"):
            result = mavlink.MAV_RESULT_TEMPORARILY_REJECTED  # before, after, or landing
        else:
            result = mavlink.MAV_RESULT_ACCEPTED
            if want == "hold" and not self.user_hold:
                self.user_hold = True
                self._pause(f"hold from the ground station {peer[0]}.{peer[1]}")
            elif want == "continue" and self.user_hold:
                self.user_hold = False
                log(f"continue from the ground station {peer[0]}.{peer[1]}")
            elif want == "return" and self.return_goal_ne_m is None:
                self._return_to_launch(f"{peer[0]}.{peer[1]}")
            elif want == "land":
                self._land(f"the ground station {peer[0]}.{peer[1]}")
            elif want == "take back" and target not in self.taking_back:
                now = time.monotonic()
                self.taking_back[target] = (now, -1.0)
                self.events.write("take_back", sim_s=self.sim_time_s, process=f"onboard {target}",
                                  peer=f"{peer[0]}.{peer[1]}")
                log(f"the ground station {peer[0]}.{peer[1]} asks onboard {target} to take its "
                    "vehicle back")
        mav = self.link.mav
        if target == contract.SYS_GCS:
            self.link.send(mav.command_ack_encode(command, result, 0, 0, *peer), self._last_addr)
        elif self.physics_addr is not None:
            # the vehicle answers, through the physics: i.1's packets are one stream (one
            # sequence counter) on every receiver; the answer comes back to be forwarded
            self.link.send(contract.vehicle_answer(mav, command, result, target, peer),
                           self.physics_addr)
        return True  # (the new mode goes to the physics after this poll: ``_pump``)

    def _answer_peer(self, msg) -> None:
        """A command to the ground station itself: answered (it takes none of a peer's yet)."""
        command = events.guard_uint(getattr(msg, "command", None), 16)
        if msg.get_type() not in ("COMMAND_LONG", "COMMAND_INT") or command is None:
            return
        ack = self.link.mav.command_ack_encode(command, mavlink.MAV_RESULT_UNSUPPORTED, 0, 0,
                                               msg.get_srcSystem(), msg.get_srcComponent())
        self.link.send(ack, self._last_addr)

    def _from_onboard(self, ev) -> bool:
        """Whether onboard ``ev.system``'s (or ``ev.uav``'s) message came from where it is:
        its heartbeats may move it (``inbound.OnboardAddresses``), the rest must match."""
        i = ev.system if isinstance(ev, events.Heartbeat | events.CommandAck) else ev.uav
        if isinstance(ev, events.Heartbeat):
            return self.addresses.heard(i, self._last_addr, time.monotonic())
        kept = self.onboard.get(i)
        return self.addresses.authenticated or kept is None or kept == self._last_addr

    def _record(self, ev) -> bool:
        """Telemetry into the recorders (and the outer instants it carries); False for any
        other event. A resumed ground station reads its predecessor's tlog back through this."""
        if (isinstance(ev, TELEMETRY) and self.end_ms is not None
                and ev.time_ms > self.end_ms):
            return True  # after the mission's last instant (the disarm being acknowledged)
        match ev:
            case events.PayloadPosition(time_ms=t_ms, position_ned_m=p):
                p = np.array(p)
                self.rec.payload(t_ms, p)
                self._on_payload(t_ms * 1e-3, p)
            case events.VehiclePosition(uav=i, time_ms=t_ms, position_ned_m=p):
                p = np.array(p)
                self.rec.vehicle_position(i - 1, t_ms, p)
                self._latest_uav[i - 1] = p
            case events.VehicleAttitude(uav=i, time_ms=t_ms, quat_wxyz=q):
                self.rec.vehicle_attitude(i - 1, t_ms, np.array(q))
            case events.WireTension(wire=i, time_ms=t_ms, tension_n=value):
                self.rec.wire_tension(i - 1, t_ms, value)
            case events.WireSlackTime(wire=i, time_ms=t_ms, slack_time_s=value):
                self.rec.wire_slack_time(i - 1, t_ms, value)
            case events.MpcStatusReport(status=status):
                self.mpc_soft += int(status is MpcStatus.SOFT)
                self.mpc_fallback += int(status is MpcStatus.FALLBACK)
            case _:
                return False
        return True

    def _control(self, ev) -> None:
        """The fleet's heartbeats and acknowledgements."""
        match ev:
            case events.Heartbeat(component=contract.COMP_ONBOARD) as beat:
                self._process_state(f"onboard {beat.system}", beat.system_status)
                if beat.ready:
                    self.ready.add(beat.system)
                if beat.system_status == mavlink.MAV_STATE_EMERGENCY:
                    self._onboard_stopped(beat.system)
                if (self.flying and not self.over and beat.system in self.started
                        and beat.system_status in (mavlink.MAV_STATE_BOOT,
                                                   mavlink.MAV_STATE_STANDBY)):
                    # it flew and now says "ready, not started": restarted. Rejoin it
                    self.started.discard(beat.system)
                    self.rejoining.setdefault(beat.system, -1.0)
                    self.events.write("rejoining", sim_s=self.sim_time_s,
                                      process=f"onboard {beat.system}")
                    log(f"onboard {beat.system} restarted: re-sending its window, ARM and "
                        "MISSION_START")
            case events.OnboardText(uav=i) as line:
                text = self._onboard_texts.take(i, line.text_id, line.chunk_seq, line.text)
                if text is None:
                    return  # a chunk of a longer one
                log(f"onboard {i}: {text}")
                self.events.write("onboard_text", sim_s=self.sim_time_s or None,
                                  process=f"onboard {i}", text=text)
                if text.startswith("stopped: "):
                    self.onboard_said[i] = text.removeprefix("stopped: ")
            case events.Heartbeat(system=contract.SYS_PAYLOAD) as beat:
                self.physics_addr = self._last_addr  # where the vehicles' autopilots are
                self._process_state(PHYSICS, beat.system_status)
                self.physics_ready = self.physics_ready or beat.ready
            case events.Heartbeat(component=contract.COMP_AUTOPILOT) as beat:  # UAV i (i.1)
                self.vehicles.add(beat.system)
            case events.CommandAck(component=contract.COMP_ONBOARD) as ack:
                if (ack.command == mavlink.MAV_CMD_MISSION_START
                        and ack.result == mavlink.MAV_RESULT_ACCEPTED):
                    self.started.add(ack.system)
                    if self.rejoining.pop(ack.system, None) is not None:
                        # a paused fleet: it holds with the others (the pause again, to it)
                        self._pause_acked.discard(ack.system)
                        # started: it flies (its next HEARTBEAT, up to 1 s of wall time away,
                        # would say so too late for a paused mission in a fast lockstep)
                        self._process_state(f"onboard {ack.system}", mavlink.MAV_STATE_ACTIVE)
                        self.events.write("rejoined", sim_s=self.sim_time_s,
                                          process=f"onboard {ack.system}")
                        log(f"onboard {ack.system} rejoined at t = "
                            f"{self.sim_time_s - self.t0:.1f} s")
                elif ack.command == mavlink.MAV_CMD_COMPONENT_ARM_DISARM and self.over:
                    self.disarmed.add(ack.system)
                elif ack.command == mavlink.MAV_CMD_NAV_LAND and self.landing_since is not None:
                    self._land_acked.add(ack.system)
                elif (ack.command == mavlink.MAV_CMD_DO_PAUSE_CONTINUE and self.paused
                      and ack.result == mavlink.MAV_RESULT_ACCEPTED):
                    self._pause_acked.add(ack.system)

    def _onboard_stopped(self, i: int) -> None:
        """Onboard i says its autopilot is not its own any more: a flying fleet holds (the
        others hold where they are, DO_PAUSE_CONTINUE) until it is back; before the start the
        mission does not start."""
        why = self.onboard_said.get(i, "its autopilot is not under its control")
        if self.flying and not self.over and i in self.started:
            self._pause(f"onboard {i} stopped: {why}")
        self.ready.discard(i)
        # no rejoin's ARM goes to it any more: a stopped onboard would take that as the
        # ground station asking for its vehicle again (only a peer's ARM does: _fleet_command)
        self.rejoining.pop(i, None)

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
        self._heartbeat()
        forwarded = None
        for msg, addr, raw in self.link.poll(timeout_s):
            ev = events.decode(msg, self.m)
            # to the viewers, each datagram as it came (a step's telemetry is one), once one
            # of its messages is the fleet's: a stranger's datagrams go no further
            if raw is not forwarded and (_peer_of(ev) is not None or self._vehicle_system(
                    msg.get_srcSystem())):  # incl. the vehicles' answers to the peers
                forwarded = raw
                for fwd in self.forward:
                    self.link.send_raw(raw, fwd)
            self._last_addr = addr
            if not self._fleet_system(msg.get_srcSystem()) and msg.get_type() == "HEARTBEAT":
                if events.guard_uint(getattr(msg, "type", None), 8) == mavlink.MAV_TYPE_GCS:
                    self.peer_gcs[(msg.get_srcSystem(), msg.get_srcComponent())] = addr
                continue
            if (getattr(msg, "target_system", None) is not None
                    and not self._fleet_system(msg.get_srcSystem())):
                self._route(msg, raw)  # a ground station's (QGC, MAVSDK) request
                continue
            self._dispatch(msg, ev)
        # after the socket is read: a GCS that was itself held up (a busy host, a long plan)
        # must not take the datagrams waiting for it as silence
        self._supervise()
        self._say_fleet_mode()

    # -- the mission --------------------------------------------------------------------------
    def _send_waypoint(self, wp, uavs=None, *, forward: bool = True) -> None:
        """Way-point wp to the onboards ``uavs`` (1-based; None: all), and with ``forward``
        every UAV's to the viewers."""
        for i in range(1, self.m + 1):
            to_onboard = uavs is None or i in uavs
            if not (to_onboard or forward):
                continue
            msg = contract.waypoint(self.link.mav, self.wp_t0 + wp.time_s, i, wp.uav_ne_m[i - 1],
                                self.mission.flight.altitude_m)
            # viewers see the references too, each on its own stream (gap-free where it is read)
            self.link.send_all(msg, [self.onboard[i]] * to_onboard
                               + (self.forward if forward else []))
        self._status()

    def _flying_uavs(self) -> set[int]:
        """Where the stream goes: the onboards flying the mission. One restarting gets its
        window with its re-start (``_rejoin``): a newer way-point reaching it first would be
        the start of its buffer, and it would hold until that one's time."""
        return self.started - set(self.rejoining)

    def _command(self, i: int, command: int, param1: float = 0.0) -> None:
        self._send(self.link.mav.command_long_encode(i, contract.COMP_ONBOARD, command, 0,
                                                     param1, 0, 0, 0, 0, 0, 0), i)

    def _heartbeat(self) -> None:
        """HEARTBEAT as a MAV_TYPE_GCS at 1 Hz to every onboard known and the viewers: the
        onboards' failsafes watch it."""
        now = time.monotonic()
        if now - self._last_beat < 1.0:
            return
        self._last_beat = now
        msg = contract.heartbeat(self.link.mav, mavlink.MAV_TYPE_GCS,
                                 mavlink.MAV_AUTOPILOT_INVALID, state=mavlink.MAV_STATE_ACTIVE)
        self.link.send_all(msg, [*self.onboard.values(), *self.forward])
        self._say_fleet_mode(again=True)

    def fleet_mode(self) -> int:
        """What the fleet does, as a PX4 custom mode (vehicle_report's table): held (a peer's
        hold, an onboard lost), returning, or flying the mission."""
        if self.landing_since is not None:
            return vehicle_report.MODE_LAND
        if self.paused:
            return vehicle_report.MODE_HOLD
        return (vehicle_report.MODE_OFFBOARD if self.return_goal_ne_m is None
                else vehicle_report.MODE_RTL)

    def _land(self, by: str) -> None:
        """Land the fleet where it is: the way-point stream stops, every onboard descends
        holding its formation slot (NAV_LAND, re-sent until acknowledged) at land_speed_m_s
        to land_altitude_m, the payload hanging below; the mission ends once every UAV is
        down (``_landing``), not completed ("landed")."""
        if self.landing_since is not None:
            return
        self.landing_since = self.sim_time_s
        self.events.write("mission_landing", sim_s=self.sim_time_s, by=by)
        log(f"landing at t = {self.sim_time_s - self.t0:.1f} s ({by}): every UAV descends "
            f"where it is to {self.mission.failsafe.land_altitude_m:g} m")

    def _landing(self) -> None:
        """While landing: NAV_LAND to every onboard until it acknowledges; over once every UAV
        is within LANDED_M of the landing altitude, or after the time the descent takes plus
        LANDING_SPARE_S (said so)."""
        if self.landing_since is None or self.over:
            return
        now = time.monotonic()
        if now - self._land_sent >= COMMAND_RETRY_S:
            self._land_sent = now
            for i in self.started - self._land_acked:
                self._command(i, mavlink.MAV_CMD_NAV_LAND)
        fs = self.mission.failsafe
        down = all(i in self._latest_uav and -self._latest_uav[i][2] <= fs.land_altitude_m
                   + LANDED_M for i in range(self.m))
        descent_s = (self.mission.flight.altitude_m - fs.land_altitude_m) / fs.land_speed_m_s
        if down or self.sim_time_s - self.landing_since > descent_s + LANDING_SPARE_S:
            self.landed_reason = ("landed" if down else
                                  f"landing not done {descent_s + LANDING_SPARE_S:.0f} s after "
                                  "the command")
            self.end_ms = int(round(self.sim_time_s * 1e3))
            self.over = True
            log(f"{self.landed_reason} at t = {self.sim_time_s - self.t0:.1f} s")

    def _ended_by(self) -> str | None:
        """Why the mission ended short of its goal on a ground station's command, or None."""
        parts = []
        if self.return_goal_ne_m is not None:
            parts.append("returned to launch")
        if self.landed_reason is not None:
            parts.append(self.landed_reason)
        return " and ".join(parts) + " (a ground station's command)" if parts else None

    def _return_to_launch(self, by: str) -> None:
        """A ground station's return to launch: the payload's goal is its start from now on,
        planned from where it is around the same zones (as after a hold: from rest there);
        the mission then ends there, not completed ("returned to launch"). First the fleet holds
        RETURN_BRAKE_S of simulated time, as after a hold (a reference restarted at rest under
        a payload at cruise speed left it to swing 4 m on), then the same path as a continue
        (``_hold_or_continue``) restarts the reference with the new goal; a fleet held for a
        lost onboard goes once whole."""
        start = self.mission.flight.start_ne_m
        # as near the start as the formation at l_max can be (a start on the edge of Z)
        self.return_goal_ne_m = self.source.planner.nearest_plannable_ne(start)
        self.user_hold = False
        self.events.write("mission_returning", sim_s=self.sim_time_s, by=by,
                          goal_ne_m=self.return_goal_ne_m.tolist())
        log(f"return to launch from the ground station {by} at t = "
            f"{self.sim_time_s - self.t0:.1f} s: the payload goes back to its start {start} "
            f"(to {np.round(self.return_goal_ne_m, 2).tolist()}, the nearest point its "
            "formation at l_max keeps in the region)")
        self._brake_until_s = self.sim_time_s + RETURN_BRAKE_S
        self._pause("return to launch: braking first")

    def _say_fleet_mode(self, *, again: bool = False) -> None:
        """The fleet's mode to the physics, which each vehicle reports: on a change, and
        with ``again`` (each heartbeat) in case one was lost."""
        mode = self.fleet_mode()
        if self.physics_addr is None or (mode == self._mode_said and not again):
            return
        self._mode_said = mode
        self.link.send(contract.fleet_mode(self.link.mav, mode), self.physics_addr)

    def _refuse(self, why: str) -> None:
        if (line := self.refusals.note(why)) is not None:
            log(line)

    def _supervise(self) -> None:
        """Peers declared lost or heard again: logged, in the event log; the physics lost ends
        the mission (nothing flies without it)."""
        for change in self.liveness.changes(time.monotonic()):
            name = change.peer
            if change.lost:
                log(f"{name} lost: nothing heard for {change.silent_s:.1f} s")
                self.events.write("peer_lost", sim_s=self.sim_time_s or None, process=name,
                                  silent_s=round(change.silent_s, 2))
                if name.startswith("onboard") and self.flying and not self.over:
                    self._pause(f"{name} lost")
                if name == PHYSICS and self.flying and not self.over:
                    self.physics_lost = True
                    self.abort_reason = (f"physics lost: no telemetry for "
                                         f"{change.silent_s:.1f} s")
                    self.over = True
            else:
                log(f"{name} heard again")
                self.events.write("peer_back", sim_s=self.sim_time_s or None, process=name)

    # -- pause: an onboard is lost, the others hold -----------------------------------------
    def _pause(self, why: str) -> None:
        """Hold the mission: every other onboard holds where it is (DO_PAUSE_CONTINUE 0,
        re-sent until acknowledged), the reference stands; it goes on when the fleet is whole
        again (``_hold_or_continue``)."""
        if self.paused:
            return
        self.paused = True
        self._pause_acked = set()
        self._pause_sent = -1.0
        self.events.write("mission_paused", sim_s=self.sim_time_s, reason=why)
        log(f"mission paused at t = {self.sim_time_s - self.t0:.1f} s: {why}; the others hold")

    def _streamed(self, newest_index: int) -> None:
        self._newest_wp = newest_index
        self._wp_sent_at = time.monotonic()
        self._wp_sent_sim_s = self.sim_time_s

    def _repeat_before(self, newest_index: int) -> None:
        for back in range(1, WAYPOINT_REPEATS):  # again, the ones before it: loss made good
            if newest_index - back >= 0:
                self._send_waypoint(self.source.at(newest_index - back), self._flying_uavs(),
                                    forward=False)

    def _resend_newest(self) -> None:
        """The newest way-points again once the simulation clock has stood for WAYPOINT_RESEND_S
        of wall time since they were streamed (lockstep: an onboard waits for a lost one). A
        clock that moves brings the next instant and its repeats (resending on a slow host
        doubled the way-point traffic: M = 32 flew at x0.7 instead of x1.2)."""
        if (self._newest_wp is None or self.paused or self.over or self.landing_since is not None
                or time.monotonic() - self._wp_sent_at < WAYPOINT_RESEND_S):
            return
        if self.sim_time_s > self._wp_sent_sim_s + 1e-9:  # the clock moves
            self._wp_sent_at, self._wp_sent_sim_s = time.monotonic(), self.sim_time_s
            return
        self._send_waypoint(self.source.at(self._newest_wp), self._flying_uavs(), forward=False)
        self._repeat_before(self._newest_wp)
        self._streamed(self._newest_wp)

    def _hold_or_continue(self) -> None:
        if not self.paused or self.landing_since is not None:
            return
        # whole: every onboard back and holding (one that rejoined during the pause holds too
        # before the fleet goes on: the way-points of the old clock it was given are dropped
        # only by the pause, and they would block the new clock's, slot for slot)
        whole = (len(self.started) == self.m and not self.rejoining and not self.user_hold
                 and self.started <= self._pause_acked
                 and self.sim_time_s >= self._brake_until_s
                 and not any(self.liveness.is_lost(f"onboard {i}")
                             or self.process_state.get(f"onboard {i}") in ("boot", "standby",
                                                                            STOPPED)
                             for i in range(1, self.m + 1)))
        now = time.monotonic()
        if not whole:
            if now - self._pause_sent >= COMMAND_RETRY_S:
                self._pause_sent = now
                for i in self.started - self._pause_acked:
                    self._command(i, mavlink.MAV_CMD_DO_PAUSE_CONTINUE, 0.0)
            return
        # the fleet is whole: the way-point clock moves on by the pause, index k_p (where the
        # reference stood) two outer steps ahead of now (the window reaches every onboard
        # before it is due; the others hold until then); every onboard gets the window
        dt = self.mission.mpc.dt_s
        k_p = self._next_k
        self.wp_t0 = (np.floor(self.sim_time_s / dt) + 2) * dt - k_p * dt
        # the reference goes on from the payload, at rest, as at the start
        restart_ne = self.rec.latest_payload_ne_m()
        restart_l = float(self.source.at(k_p).l_m)
        self._restart_reference(k_p, restart_ne, restart_l)
        for k in range(k_p, k_p + self.mission.mpc.horizon):
            self._send_waypoint(self.source.at(k), forward=k == k_p + self.mission.mpc.horizon - 1)
        self._streamed(k_p + self.mission.mpc.horizon - 1)
        for i in range(1, self.m + 1):
            self._command(i, mavlink.MAV_CMD_DO_PAUSE_CONTINUE, 1.0)
        self.paused = False
        self.events.write("mission_continued", sim_s=self.sim_time_s,
                          first_waypoint_s=self.wp_t0 + k_p * dt, index=k_p,
                          wp_t0_s=self.wp_t0, restart_ne_m=restart_ne.tolist(),
                          restart_l_m=restart_l)
        log(f"mission continues: way-point {k_p} at t = {self.wp_t0 + k_p * dt:.1f} s")

    def _restart_reference(self, k: int, load_ne_m: np.ndarray, l_m: float) -> None:
        """Way-points k .. k + N - 2 at rest at load_ne_m, k + N - 1 planned on from there
        (``restart_at`` of the source), as the stream expects (at instant k, k + N is next)."""
        retarget = self.return_goal_ne_m is not None and not self._retargeted
        self.source.restart_at(k, load_ne_m, l_m,
                               self.return_goal_ne_m if retarget else None)
        if retarget:
            self._retargeted = True
            self.judge.retarget()
        self._planned = k + self.mission.mpc.horizon - 2
        self._plan_next()

    def _abort_for_lost_onboards(self) -> None:
        """An onboard lost for rejoin_window_s without coming back ends the mission; the
        others are not disarmed (they hold on their last way-points, then their own GCS-loss
        failsafe lands them)."""
        now = time.monotonic()
        for i in range(1, self.m + 1):
            silent = self.liveness.silent_s(f"onboard {i}", now)
            if (self.liveness.is_lost(f"onboard {i}") and silent is not None
                    and silent > self.mission.failsafe.rejoin_window_s):
                self.abort_reason = (f"onboard {i} lost for {silent:.0f} s (failsafe: the "
                                     "physics flew its UAV down)")
                self.over = True
                return

    def _rejoin(self) -> None:
        """A restarted (or taken back) onboard: its window of way-points (from the current
        instant on), ARM and MISSION_START, re-sent every COMMAND_RETRY_S until it acknowledges
        the start. The fleet paused, the window holds it where it is (the planned way-points
        ahead of the standing reference are where the fleet is not going now); the pause then
        reaches it too, and the mission goes on for all at once."""
        now = time.monotonic()
        dt, n = self.mission.mpc.dt_s, self.mission.mpc.horizon
        for i, last in list(self.rejoining.items()):
            if now - last < COMMAND_RETRY_S or i not in self.onboard:
                continue
            self.rejoining[i] = now
            here = self._latest_uav.get(i - 1)
            if self.paused and here is not None:
                t0 = math.ceil(self.sim_time_s / dt) * dt
                for j in range(n):
                    self.link.send(contract.waypoint(self.link.mav, t0 + j * dt, i, here[:2],
                                                     self.mission.flight.altitude_m),
                                   self.onboard[i])
            else:
                k_now = max(self._next_k - 1, 0)
                for k in range(k_now, self._next_k + n):
                    self._send_waypoint(self.source.at(k), [i], forward=False)
            self._command(i, mavlink.MAV_CMD_COMPONENT_ARM_DISARM, 1.0)
            self._command(i, mavlink.MAV_CMD_MISSION_START)

    def _ask_back(self) -> None:
        """ARM to each stopped onboard a peer asked to take its vehicle back, re-sent every
        COMMAND_RETRY_S until it says it is no longer stopped (its pre-flight runs: BOOT, then
        as a restarted onboard it rejoins) or TAKE_BACK_TIMEOUT_S passed."""
        now = time.monotonic()
        for i, (first, last) in list(self.taking_back.items()):
            if self.process_state.get(f"onboard {i}") != STOPPED:
                del self.taking_back[i]  # it took the request
            elif now - first > TAKE_BACK_TIMEOUT_S:
                del self.taking_back[i]
                log(f"onboard {i} did not take its vehicle back in {TAKE_BACK_TIMEOUT_S:g} s")
            elif now - last >= COMMAND_RETRY_S:
                self.taking_back[i] = (first, now)
                self._command(i, mavlink.MAV_CMD_COMPONENT_ARM_DISARM, 1.0)

    def _status(self, force: bool = False) -> None:
        """STATUSTEXT "mission: <state>[: reason]" to the viewers (1 Hz, and on changes)."""
        now = time.monotonic()
        if not force and now - self._last_status < 1.0:
            return
        self._last_status = now
        if self.final_state:
            state = self.final_state
        elif self.landing_since is not None:
            state = "landing"
        elif self.over:
            # the mission's last instant, the fleet not landing: nothing new to say until the
            # verdict, said (forced) once measured; "landing" here told the viewers, and the
            # tlog replayed from them, of a landing that never was
            return
        else:
            state = ("waiting" if not self.flying
                     else "flying" if self.return_goal_ne_m is None else "returning")
        text = f"mission: {state}"
        if self.over and self.final_reason:
            text += f": {self.final_reason}"
        msg = self.link.mav.statustext_encode(mavlink.MAV_SEVERITY_INFO, text.encode()[:50])
        self.link.send_all(msg, self.forward)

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
            stopped = [i for i in range(1, self.m + 1)
                       if self.process_state.get(f"onboard {i}") == STOPPED]
            # an autopilot refused an onboard's pre-flight: no mission without it (said once
            # every onboard is ready or stopped: the reasons of all of them)
            if stopped and all(i in self.ready or i in stopped for i in range(1, self.m + 1)):
                raise MissionNotStarted("; ".join(
                    f"onboard {i} cannot fly: {self.onboard_said.get(i, 'its pre-flight stopped')}"
                    for i in stopped))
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
        self.wp_t0 = self.t0
        log(f"mission clock: way-point 0 at t = {self.t0:.1f} s")
        self.events.write("first_waypoint", sim_s=self.sim_time_s or None, time_s=self.t0)
        # the first N-1 way-points and, one outer step ahead of need, index N-1
        initial = [*self.source.initial(), self._plan_next()]
        while len(self.started) < self.m:
            for wp in initial:
                self._send_waypoint(wp)
            self._streamed(initial[-1].index)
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
        while self._before_start:  # the clock may have stood at (or passed) instant 0
            self._on_payload(*self._before_start.popleft())

    def _plan_next(self):
        wp = self.source.next()
        self._planned = wp.index
        return wp

    # -- resume: a ground station restarted mid-flight ---------------------------------------
    def replay(self, before: FirstHalf) -> None:
        """Take over the mission of the ground station that flew before us (killed): its clock
        from its event log, its telemetry and outer instants from its tlog read back, sampled
        as it sampled them, the planner run again to the same way-points (it does not use the
        measurements). The reference then stands where it left off (paused) until
        ``start_resumed``."""
        self.t0 = self.wp_t0 = before.t0_s
        clock = list(before.clock)
        self.source.initial()
        self._plan_next()
        self.flying, self._replaying = True, True
        for ev in before.telemetry:
            while clock and isinstance(ev, TELEMETRY) and ev.time_ms * 1e-3 >= clock[0]["sim_s"]:
                self._replay_clock(clock.pop(0))
            self._record(ev)
        for change in clock:  # after its last telemetry
            self._replay_clock(change)
        self._replaying = False
        self.paused = True  # the reference stands; start_resumed moves it on
        self._resumed_from_s = self.sim_time_s
        log(f"resumed: {len(self.outer)} outer instants of the first ground station read back "
            f"(t0 = {self.t0:.1f} s; its last telemetry at t = {self.sim_time_s:.2f} s)")

    def _replay_clock(self, change: dict) -> None:
        """A pause or a continue of the first ground station, where it happened."""
        self.paused = change["event"] == "mission_paused"
        if not self.paused:
            self.wp_t0, self._next_k = change["wp_t0_s"], change["index"]
            self._restart_reference(change["index"], np.array(change["restart_ne_m"]),
                                    change["restart_l_m"])

    def start_resumed(self) -> None:
        """After ``replay``: once the physics and every onboard are heard, the onboards found
        flying (ACTIVE, or CRITICAL: in their GCS-loss failsafe) are taken as started, the
        others are re-armed and re-started as on a rejoin, and the mission goes on from the
        reference point nearest the payload (its window sent, as after a pause)."""
        t_end = time.monotonic() + self.start_timeout_s
        names = [PHYSICS, *(f"onboard {i}" for i in range(1, self.m + 1))]
        while missing := [n for n in names if n not in self.process_state]:
            self._pump(0.1)
            if time.monotonic() > t_end:
                raise TimeoutError(f"resuming: never heard {names_text(missing)} in "
                                   f"{self.start_timeout_s:g} s")
        for i in range(1, self.m + 1):
            if self.process_state[f"onboard {i}"] in ("active", "critical"):
                self.started.add(i)
            else:
                self.rejoining.setdefault(i, -1.0)
        # the reference point nearest the payload now, from where the first one left off
        # (the onboards flew their buffered way-points on before holding): the index the
        # mission goes on from, at rest at the payload (as after any pause)
        payload = self.rec.latest_payload_ne_m()
        n = self.mission.mpc.horizon
        best_k, best_d = self._next_k, math.inf
        k = self._next_k
        while k <= best_k + n - 1 and k < self._next_k + 4 * n:
            while self._planned < k:
                self._plan_next()
            d = float(np.linalg.norm(self.source.at(k).load_ne_m - payload))
            if d < best_d:
                best_k, best_d = k, d
            k += 1
        gap_s = self.sim_time_s - self._resumed_from_s
        self.events.write("gcs_resumed", sim_s=self.sim_time_s, index=best_k,
                          telemetry_gap_s=gap_s, started=sorted(self.started))
        log(f"resuming at way-point {best_k} ({best_d:.2f} m from the payload) after "
            f"{gap_s:.1f} s without a ground station; flying: {sorted(self.started)}")
        self._next_k = best_k  # the continue (``_hold_or_continue``) restarts the reference here
        self._pause_acked, self._pause_sent = set(), -1.0

    def _on_payload(self, t: float, p: np.ndarray) -> None:
        """Each outer instant t0 + k dt: sample the metrics, plan and stream index k + N (the
        onboards need it at the next instant: a step ahead, a running clock never finds a
        window short, and in lockstep no onboard waits for the planner). The first sample at or
        after the instant stands for it: in lockstep that is the sample at the instant (the
        telemetry comes in order on every outer instant); free-running, one a few ms late. Samples
        heard before the start are kept and replayed at the start by the same rule."""
        if not self.flying:
            self._before_start.append((t, p))
        self.sim_time_s = max(self.sim_time_s, t)
        dt = self.mission.mpc.dt_s
        while (self.flying and not self.over and not self.paused and self.landing_since is None
               and t >= self.wp_t0 + self._next_k * dt - 1e-4):
            self._outer_instant(t, p)

    def _outer_instant(self, t: float, p: np.ndarray) -> None:
        k = self._next_k
        self._next_k += 1
        ref = self.source.at(k)
        self.outer.record(t - self.t0, p[:2], ref,
                          np.array([self._latest_uav.get(i, np.full(3, np.nan))[:2]
                                    for i in range(self.m)]))
        if self.judge.over(k, k * self.mission.mpc.dt_s, p[:2]):
            if self.return_goal_ne_m is not None and self.judge.finished:
                self._land("back at the start")  # a return to launch ends on the ground
                return
            self.end_ms = int(round(t * 1e3))
            self.over = True
            return
        newest = self._plan_next()
        if self._replaying:  # the instants of a tlog read back: planned, recorded, not sent
            return
        self._send_waypoint(newest, self._flying_uavs())
        self._repeat_before(newest.index)
        self._streamed(newest.index)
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
            self._rejoin()
            self._ask_back()
            self._abort_for_lost_onboards()
            self._hold_or_continue()
            self._resend_newest()
            self._landing()
        if self.abort_reason is not None:
            log(f"mission aborted: {self.abort_reason}")
            return  # no disarm: the fleet's failsafes take over (hold, then land)
        # disarm: the onboards end; re-sent until each acknowledges (or is gone)
        deadline = time.monotonic() + DISARM_TIMEOUT_S
        while time.monotonic() < deadline:
            todo = [i for i in self.onboard if i not in self.disarmed
                    and not self.liveness.is_lost(f"onboard {i}")]
            if not todo:
                break
            for i in todo:
                self._command(i, mavlink.MAV_CMD_COMPONENT_ARM_DISARM, 0.0)
            wait_end = time.monotonic() + COMMAND_RETRY_S
            while time.monotonic() < wait_end and any(i not in self.disarmed for i in todo):
                self._pump(0.05)

    def slack_count(self, series: RunSeries) -> SlackCount:
        """Each wire's slack time over the mission from the physics' reports of its count
        (at the physics step, as in-process), the telemetry samples only where reports are
        missing (``groundstation.slack_time``); a wire not counted from reports alone is
        logged and in the event log."""
        t0_ms = int(round(self.t0 * 1e3))
        end_ms = (self.end_ms if self.end_ms is not None
                  else t0_ms + int(round(series.duration_s * 1e3)))
        count = count_slack(self.rec.slack, series, t0_ms=t0_ms, end_ms=end_ms)
        if not count.reported:
            for i, how in enumerate(count.how, 1):
                if how != REPORTED:
                    log(f"slack time of wire {i}: {how}")
            self.events.write("slack_time_counted", sim_s=self.sim_time_s, how=list(count.how))
        return count

    def metrics(self, *, interrupted: bool = False) -> tuple[RunMetrics, RunSeries]:
        """The run's metrics and series; the slack time's count is then ``slack_counted``."""
        series = self.rec.series(self.t0, self.outer)
        m = self.mission
        self.slack_counted = self.slack_count(series)
        metrics = evaluate(
            series, wire_length_m=m.world.wires.length_m,
            slack_time_s=self.slack_counted.slack_time_s,
            zones=[Zone(tuple(z.centre_ne_m), z.radius_m) for z in m.zones],
            uav_radius_m=m.world.vehicle.radius_m, goal_ne_m=self.source.goal_ne_m,
            criteria=m.completion, finished=self.judge.finished,
            stall_reason=self.abort_reason or self.judge.stall_reason or self._ended_by(),
            mpc_soft_steps=self.mpc_soft, mpc_fallback_steps=self.mpc_fallback,
            wall_time_s=time.perf_counter() - self.wall0, interrupted=interrupted)
        return metrics, series


TELEMETRY = (events.PayloadPosition, events.VehiclePosition, events.VehicleAttitude,
             events.WireTension, events.WireSlackTime)


def _stream_of(ev) -> tuple[object, float, tuple[float, ...] | None]:
    """(stream, time s, position or None) of a telemetry event, for the TelemetryGate."""
    t = ev.time_ms * 1e-3
    match ev:
        case events.PayloadPosition(position_ned_m=p):
            return ("payload",), t, p
        case events.VehiclePosition(uav=i, position_ned_m=p):
            return ("uav", i), t, p
        case events.VehicleAttitude(uav=i):
            return ("attitude", i), t, None
        case events.WireTension(wire=i):
            return ("tension", i), t, None
        case events.WireSlackTime(wire=i):
            return ("slack", i), t, None
    return (type(ev).__name__,), t, None


def _peer_of(ev) -> str | None:
    """Which process an event is a sign of life of: "physics" (it speaks for the payload and
    the vehicles, i.1) or "onboard i"."""
    match ev:
        case (events.Heartbeat(component=contract.COMP_ONBOARD, system=i)
              | events.CommandAck(component=contract.COMP_ONBOARD, system=i)
              | events.MpcStatusReport(uav=i) | events.MpcSolveTime(uav=i)
              | events.MpcPrediction(uav=i)):
            return f"onboard {i}"
        case (events.Heartbeat(component=contract.COMP_AUTOPILOT) | events.PayloadPosition() | events.VehiclePosition()
              | events.VehicleAttitude() | events.WireTension() | events.WireSlackTime()
              | events.Turbulence()
              | events.LateCommands()):
            return PHYSICS
    return None


def log(text: str) -> None:
    print(f"[gcs] {text}", file=sys.stderr, flush=True)


