"""One onboard's session with its autopilot (ArduPilot Copter or PX4): the pre-flight, the
flight, and its end, as an explicit state machine. A pure object: stepped by the onboard's
clock (``now_s``, seconds of its monotonic clock: the retries and deadlines are timers, not
reactions to telemetry) and by what the autopilot says (decoded ``Event``s); it returns what
to send (``Action``s) and says what the setpoint stream carries (``stream``). The link
(``autopilot_link``) is its shell: sockets, encoding, frames and clocks.

The pre-flight, each phase a ``Phase``:

    both       HEARTBEAT -> STREAMS (SET_MESSAGE_INTERVAL, one at a time, each re-sent until
               acknowledged; then AUTOPILOT_VERSION asked for once) -> ORIGIN (its EKF origin: GPS_GLOBAL_ORIGIN asked for until it
               comes; no local position means nothing to fly on) -> CLOCK (a SYSTEM_TIME with
               its GPS time: its time_boot_ms on the mission clock)
    ArduPilot  -> MODE (GUIDED) -> PREARM -> ARM -> TAKEOFF (NAV_TAKEOFF to the mission
               altitude, home-relative) -> CLIMB (no setpoint: any would cancel the take-off
               on the ground, ArduCopter ``ModeGuided::set_velaccel``) until EXTENDED_SYS_STATE
               says IN_AIR and the home-relative altitude has been within
               ``takeoff_tolerance_m`` of the target for ``settle_s`` (a slung load starts at
               rest) -> READY. Already in the air at TAKEOFF: no take-off.
    PX4        -> PRESTREAM (setpoints for ``prestream_s``: PX4 takes OFFBOARD only with a
               recent one) -> MODE (OFFBOARD) -> PREARM -> ARM -> CLIMB (setpoints climbing:
               PX4 takes off in OFFBOARD only on one going up) until IN_AIR and the altitude
               within the tolerance for ``settle_s`` -> READY.

PREARM waits for SYS_STATUS's pre-arm bit (MAV_SYS_STATUS_PREARM_CHECK) to say healthy, so that
ARM goes once, when the autopilot would take it; with no such bit heard it arms at once.

Refusals: FAILED, DENIED, UNSUPPORTED end the pre-flight (STOPPED), with the autopilot's last
STATUSTEXT as the reason; TEMPORARILY_REJECTED is re-sent until ``command_deadline_s``; a command
without an answer is re-sent every ``retry_s``. An ARM is never re-sent after a refusal of any
kind: the pilot, or the ground station asking (``TakeBack``), decides.

Supervision (once the mode and the arming are confirmed by a HEARTBEAT): a disarm or a mode
other than ours ends the session (STOPPED: no more setpoints, "not ready"), said to the ground
station; the vehicle is not taken back until it asks (``TakeBack``).
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from enum import Enum

from mavlink_fleet.contract import mavlink

ARDUPILOT_GUIDED = 4
PX4_MAIN_OFFBOARD = 6
TEXT_FRESH_S = 2.0  # an autopilot text this recent explains a refusal (sent just before)
TEXT_REPEAT_S = 5.0  # the same autopilot text is relayed to the GCS at most this often


# mode names for the messages (ArduCopter's Mode::Number, PX4's px4_custom_mode.h)
ARDUCOPTER_MODES = {0: "STABILIZE", 1: "ACRO", 2: "ALT_HOLD", 3: "AUTO", 4: "GUIDED",
                    5: "LOITER", 6: "RTL", 9: "LAND", 16: "POSHOLD", 17: "BRAKE",
                    21: "SMART_RTL"}
PX4_MAIN_MODES = {1: "MANUAL", 2: "ALTCTL", 3: "POSCTL", 4: "AUTO", 5: "ACRO", 6: "OFFBOARD",
                  7: "STABILIZED"}
PX4_AUTO_SUBMODES = {2: "TAKEOFF", 3: "LOITER (Hold)", 4: "MISSION", 5: "RTL", 6: "LAND"}


class Dialect(Enum):
    ARDUPILOT = "ArduPilot"
    PX4 = "PX4"


class Phase(Enum):
    HEARTBEAT = "waiting for the autopilot's HEARTBEAT"
    STREAMS = "asking for its telemetry streams"
    ORIGIN = "waiting for its EKF origin"
    CLOCK = "waiting for its clock (SYSTEM_TIME)"
    PRESTREAM = "streaming setpoints before OFFBOARD"
    MODE = "switching to its velocity mode"
    PREARM = "waiting for its pre-arm checks"
    ARM = "arming"
    TAKEOFF = "commanding the take-off"
    CLIMB = "climbing to the mission altitude"
    READY = "ready"
    STOPPED = "stopped"


class Stream(Enum):
    """What the setpoint stream carries now."""

    NONE = "nothing"  # no setpoint at all
    HOLD = "hold"  # zero velocity, zero climb
    CLIMB = "climb"  # zero horizontal velocity, the climb to the mission altitude
    FLY = "fly"  # the onboard's setpoint (the MPC's velocity, the altitude hold)


@dataclass(frozen=True)
class SessionParams:
    altitude_m: float  # the mission altitude (m up, the mission's frame)
    need_origin: bool = True  # the mission has a frame: the EKF origin is needed first
    need_clock: bool = True  # its time_boot_ms mapped to the mission clock before it flies
    streams_hz: tuple[tuple[int, float], ...] = (
        (mavlink.MAVLINK_MSG_ID_LOCAL_POSITION_NED, 50.0),
        (mavlink.MAVLINK_MSG_ID_ATTITUDE_QUATERNION, 50.0),
        (mavlink.MAVLINK_MSG_ID_HEARTBEAT, 5.0),  # a mode change seen within 0.2 s
        (mavlink.MAVLINK_MSG_ID_EXTENDED_SYS_STATE, 5.0),
        (mavlink.MAVLINK_MSG_ID_GLOBAL_POSITION_INT, 5.0),
        (mavlink.MAVLINK_MSG_ID_SYS_STATUS, 2.0),
        (mavlink.MAVLINK_MSG_ID_SYSTEM_TIME, 1.0),
        (mavlink.MAVLINK_MSG_ID_AUTOPILOT_VERSION, 0.0))  # 0 Hz: once (REQUEST_MESSAGE)
    retry_s: float = 0.5  # a command without an answer is sent again
    command_deadline_s: float = 30.0  # TEMPORARILY_REJECTED (or silence) given up after
    stream_deadline_s: float = 10.0  # a stream request unanswered this long: gone on without
    origin_retry_s: float = 1.0
    origin_say_s: float = 10.0
    prestream_s: float = 1.0  # PX4: setpoints this long before OFFBOARD
    prearm_status_wait_s: float = 3.0  # no pre-arm bit in SYS_STATUS by then: arm without it
    prearm_deadline_s: float = 120.0  # its pre-arm checks failing this long: given up
    takeoff_tolerance_m: float = 0.2
    settle_s: float = 2.0  # ... and there this long (a slung load: the formation at rest first)
    climb_deadline_s: float = 120.0


# -- what the autopilot says (decoded by the link) ----------------------------------------------
@dataclass(frozen=True)
class AutopilotHeartbeat:
    dialect: Dialect | None  # None: an autopilot this link does not fly
    armed: bool
    custom_mode: int


@dataclass(frozen=True)
class CommandAck:
    command: int
    result: int


@dataclass(frozen=True)
class StatusText:
    severity: int
    text: str


@dataclass(frozen=True)
class OriginKnown:
    """Its EKF origin arrived (the link placed its frame)."""


@dataclass(frozen=True)
class ClockKnown:
    """Its time_boot_ms is mapped to the mission clock (the link read its SYSTEM_TIME)."""


@dataclass(frozen=True)
class LandedState:
    state: int  # MAV_LANDED_STATE


@dataclass(frozen=True)
class Altitude:
    """Its altitude in the mission's frame (m up), from its local position."""

    altitude_m: float


@dataclass(frozen=True)
class HomeAltitude:
    """Its altitude above its home (m), GLOBAL_POSITION_INT.relative_alt."""

    above_home_m: float


@dataclass(frozen=True)
class PrearmStatus:
    """SYS_STATUS's MAV_SYS_STATUS_PREARM_CHECK: enabled (its verdict means something), healthy."""

    enabled: bool
    healthy: bool


@dataclass(frozen=True)
class TakeBack:
    """The ground station asks the onboard to take its vehicle again after a stop."""


Event = (AutopilotHeartbeat | CommandAck | StatusText | OriginKnown | ClockKnown | LandedState
         | Altitude
         | HomeAltitude | PrearmStatus | TakeBack)


# -- what to do ---------------------------------------------------------------------------------
@dataclass(frozen=True)
class SendCommand:
    command: int
    params: tuple[float, ...]  # param1 .. param7


@dataclass(frozen=True)
class Tell:
    """A line for the ground station (STATUSTEXT from the onboard) and the onboard's log."""

    severity: int
    text: str


Action = SendCommand | Tell


def result_name(result: int) -> str:
    entry = mavlink.enums["MAV_RESULT"].get(result)
    return entry.name.removeprefix("MAV_RESULT_") if entry is not None else f"result {result}"


def message_name(msg_id: int) -> str:
    cls = mavlink.mavlink_map.get(int(msg_id))
    return cls.msgname if cls is not None else f"message {msg_id}"


COMMAND_NAMES = {mavlink.MAV_CMD_DO_SET_MODE: "the mode change",
                 mavlink.MAV_CMD_COMPONENT_ARM_DISARM: "ARM",
                 mavlink.MAV_CMD_NAV_TAKEOFF: "NAV_TAKEOFF",
                 mavlink.MAV_CMD_SET_MESSAGE_INTERVAL: "SET_MESSAGE_INTERVAL",
                 mavlink.MAV_CMD_REQUEST_MESSAGE: "REQUEST_MESSAGE"}
FINAL = (mavlink.MAV_RESULT_FAILED, mavlink.MAV_RESULT_DENIED, mavlink.MAV_RESULT_UNSUPPORTED)


@dataclass
class _Pending:
    """The one command in flight: when it was first and last sent."""

    command: int
    params: tuple[float, ...]
    first_s: float
    last_s: float = -math.inf


class AutopilotSession:
    """The pre-flight and supervision of one autopilot (module docstring)."""

    def __init__(self, params: SessionParams) -> None:
        self.p = params
        self.phase = Phase.HEARTBEAT
        self.dialect: Dialect | None = None
        self.armed = False
        self.custom_mode: int | None = None
        self.landed_state: int | None = None
        self.altitude_m: float | None = None
        self.above_home_m: float | None = None
        self.prearm: PrearmStatus | None = None
        self.origin_known = False
        self.clock_known = False
        self.reason: str | None = None  # why it stopped
        self.mode_confirmed = False  # a HEARTBEAT showed our mode: from then on watched
        self.arm_confirmed = False  # ... armed
        self.takeoff_target_m: float | None = None  # above home (ArduPilot)
        self._at_altitude_since: float | None = None
        self.arms_sent = 0
        self._pending: _Pending | None = None
        self._phase_at = 0.0
        self._stream_k = 0
        self._origin_asked = self._origin_said = -math.inf
        self._texts: list[tuple[float, str]] = []  # (when, text) of the autopilot, newest last
        self.prearm_text: str | None = None  # its newest "PreArm: ..." / "Preflight Fail: ..."
        self._relayed: dict[str, float] = {}
        self._out: list[Action] = []

    # -- what it says -----------------------------------------------------------------------
    @property
    def ready(self) -> bool:
        return self.phase is Phase.READY

    @property
    def stopped(self) -> bool:
        return self.phase is Phase.STOPPED

    @property
    def stream(self) -> Stream:
        if self.phase is Phase.READY:
            return Stream.FLY
        if self.dialect is Dialect.PX4 and self.phase in (Phase.PRESTREAM, Phase.MODE,
                                                          Phase.PREARM, Phase.ARM):
            return Stream.HOLD  # PX4 wants the stream before OFFBOARD and before arming in it
        if self.dialect is Dialect.PX4 and self.phase is Phase.CLIMB:
            return Stream.CLIMB
        return Stream.NONE  # ArduPilot's take-off must not see one; stopped: nothing

    # -- in -----------------------------------------------------------------------------------
    def handle(self, event: Event, now_s: float) -> list[Action]:
        """One thing the autopilot said (or the ground station asked) at now_s."""
        match event:
            case AutopilotHeartbeat():
                self._heartbeat(event, now_s)
            case CommandAck(command=command, result=result):
                self._ack(command, result, now_s)
            case StatusText(severity=severity, text=text):
                self._texts.append((now_s, text))
                del self._texts[:-20]
                if text.lower().startswith(("prearm", "preflight fail")):
                    self.prearm_text = text
                if now_s - self._relayed.get(text, -math.inf) >= TEXT_REPEAT_S:
                    self._relayed[text] = now_s
                    self._tell(severity, f"autopilot: {text}")
            case OriginKnown():
                self.origin_known = True
            case ClockKnown():
                self.clock_known = True
            case LandedState(state=state):
                self.landed_state = state
            case Altitude(altitude_m=alt):
                self.altitude_m = alt
            case HomeAltitude(above_home_m=alt):
                self.above_home_m = alt
            case PrearmStatus():
                self.prearm = event
            case TakeBack():
                if self.phase is Phase.STOPPED:
                    self._tell(mavlink.MAV_SEVERITY_NOTICE, "taking the vehicle back: the "
                               "ground station asked")
                    self.reason = None
                    self.mode_confirmed = self.arm_confirmed = False
                    self._enter(Phase.MODE, now_s)
        return self._drain(now_s)

    def tick(self, now_s: float) -> list[Action]:
        """The timers at now_s: retries, deadlines, phases that wait for something."""
        return self._drain(now_s)

    def _drain(self, now_s: float) -> list[Action]:
        self._run(now_s)
        out, self._out = self._out, []
        return out

    def _tell(self, severity: int, text: str) -> None:
        self._out.append(Tell(severity, text))

    def _last_text(self, now_s: float) -> str | None:
        fresh = [text for at, text in self._texts if now_s - at <= TEXT_FRESH_S]
        return fresh[-1] if fresh else None

    def _stop(self, why: str, now_s: float) -> None:
        if self.phase is Phase.STOPPED:
            return
        text = self._last_text(now_s)
        self.reason = why + (f": {text}" if text and text not in why else "")
        self.phase = Phase.STOPPED
        self._pending = None
        self._tell(mavlink.MAV_SEVERITY_CRITICAL, f"stopped: {self.reason}")

    def _enter(self, phase: Phase, now_s: float) -> None:
        self.phase = phase
        self._phase_at = now_s
        self._pending = None
        self._at_altitude_since = None

    def _heartbeat(self, beat: AutopilotHeartbeat, now_s: float) -> None:
        if beat.dialect is None:
            return
        if self.dialect is None:
            self.dialect = beat.dialect
            self._enter(Phase.STREAMS, now_s)
        self.armed, self.custom_mode = beat.armed, beat.custom_mode
        ours = self._is_our_mode(beat.custom_mode)
        if self.phase in (Phase.STOPPED, Phase.HEARTBEAT, Phase.STREAMS, Phase.ORIGIN,
                          Phase.CLOCK, Phase.PRESTREAM, Phase.MODE):
            return
        # supervision: once a HEARTBEAT confirmed our mode (armed), a change ends the session
        if ours:
            self.mode_confirmed = True
        elif self.mode_confirmed:
            self._stop(f"its mode changed to {self._mode_name(beat.custom_mode)} (a pilot's "
                       "switch or its own failsafe): no more setpoints", now_s)
            return
        if self.phase in (Phase.TAKEOFF, Phase.CLIMB, Phase.READY):
            if beat.armed:
                self.arm_confirmed = True
            elif self.arm_confirmed:
                self._stop("it disarmed", now_s)

    def _is_our_mode(self, custom_mode: int) -> bool:
        if self.dialect is Dialect.ARDUPILOT:
            return custom_mode == ARDUPILOT_GUIDED
        return (custom_mode >> 16) & 0xFF == PX4_MAIN_OFFBOARD

    def _mode_name(self, custom_mode: int) -> str:
        if self.dialect is Dialect.ARDUPILOT:
            return ARDUCOPTER_MODES.get(custom_mode, f"mode {custom_mode}")
        main, sub = (custom_mode >> 16) & 0xFF, (custom_mode >> 24) & 0xFF
        if main == 4:
            return "AUTO " + PX4_AUTO_SUBMODES.get(sub, f"sub mode {sub}")
        return PX4_MAIN_MODES.get(main, f"main mode {main}")

    def _ack(self, command: int, result: int, now_s: float) -> None:
        pending = self._pending
        if pending is None or command != pending.command:
            return  # an answer to nothing in flight (a repeat, the origin requests)
        if result == mavlink.MAV_RESULT_ACCEPTED:
            self._pending = None
            self._accepted(command, now_s)
            return
        what = COMMAND_NAMES.get(command, f"command {command}")
        if self.phase is Phase.STREAMS:
            msg = message_name(pending.params[0])
            if result in FINAL:
                self._tell(mavlink.MAV_SEVERITY_WARNING, f"the autopilot refused "
                           f"{msg} ({result_name(result)}): going on without it")
                self._next_stream(now_s)
            return  # TEMPORARILY_REJECTED: again after retry_s
        if ((command == mavlink.MAV_CMD_COMPONENT_ARM_DISARM
             and result != mavlink.MAV_RESULT_IN_PROGRESS) or result in FINAL):
            # never an ARM again unattended; a refusal that is final ends the pre-flight
            self._stop(f"{what} refused ({result_name(result)})", now_s)
        # TEMPORARILY_REJECTED: re-sent after retry_s until command_deadline_s

    def _accepted(self, command: int, now_s: float) -> None:
        if self.phase is Phase.STREAMS:
            self._next_stream(now_s)
        elif self.phase is Phase.MODE:
            self._enter(Phase.PREARM, now_s)
        elif self.phase is Phase.ARM:
            self._enter(Phase.TAKEOFF if self.dialect is Dialect.ARDUPILOT else Phase.CLIMB,
                        now_s)
        elif self.phase is Phase.TAKEOFF:
            self._enter(Phase.CLIMB, now_s)

    def _next_stream(self, now_s: float) -> None:
        self._stream_k += 1
        self._pending = None
        if self._stream_k >= len(self.p.streams_hz):
            self._enter(Phase.ORIGIN if self.p.need_origin else self._after_origin(), now_s)

    def _after_origin(self) -> Phase:
        if self.p.need_clock and not self.clock_known:
            return Phase.CLOCK
        return Phase.MODE if self.dialect is Dialect.ARDUPILOT else Phase.PRESTREAM

    def _command(self, command: int, params: tuple[float, ...], now_s: float) -> None:
        """Send ``command`` (re-sent every retry_s until answered; given up after the
        deadline)."""
        full = tuple(params) + (0.0,) * (7 - len(params))
        if self._pending is None or self._pending.command != command:
            self._pending = _Pending(command, full, now_s)
        pending = self._pending
        if now_s - pending.last_s >= self.p.retry_s:
            pending.last_s = now_s
            self.arms_sent += command == mavlink.MAV_CMD_COMPONENT_ARM_DISARM
            self._out.append(SendCommand(command, full))

    def _overdue(self, now_s: float, deadline_s: float) -> bool:
        return self._pending is not None and now_s - self._pending.first_s > deadline_s

    # -- the phases -----------------------------------------------------------------------
    def _run(self, now_s: float) -> None:
        p = self.p
        phase = self.phase
        if phase is Phase.STREAMS:
            if self._stream_k >= len(p.streams_hz):  # none to ask for
                self._stream_k -= 1
                self._next_stream(now_s)
                return
            msg_id, hz = p.streams_hz[self._stream_k]
            if self._overdue(now_s, p.stream_deadline_s):
                self._tell(mavlink.MAV_SEVERITY_WARNING, f"no answer to the request for "
                           f"{message_name(msg_id)} in {p.stream_deadline_s:g} s: going on")
                self._next_stream(now_s)
            elif hz > 0:
                self._command(mavlink.MAV_CMD_SET_MESSAGE_INTERVAL, (msg_id, 1e6 / hz), now_s)
            else:  # once: what it is (AUTOPILOT_VERSION)
                self._command(mavlink.MAV_CMD_REQUEST_MESSAGE, (msg_id,), now_s)
        elif phase is Phase.ORIGIN:
            if self.origin_known:
                self._enter(self._after_origin(), now_s)
                return
            if now_s - self._origin_asked >= p.origin_retry_s:
                self._origin_asked = now_s
                self._out.append(SendCommand(mavlink.MAV_CMD_REQUEST_MESSAGE, (
                    mavlink.MAVLINK_MSG_ID_GPS_GLOBAL_ORIGIN, 0, 0, 0, 0, 0, 0)))
            if now_s - self._origin_said >= p.origin_say_s:
                self._origin_said = now_s
                self._tell(mavlink.MAV_SEVERITY_INFO, "waiting for the autopilot's EKF origin "
                           "(GPS_GLOBAL_ORIGIN): its local positions cannot be placed in the "
                           "mission's frame without it")
        elif phase is Phase.CLOCK:
            if self.clock_known:
                self._enter(self._after_origin(), now_s)
            elif now_s - self._phase_at > p.command_deadline_s:
                self._stop(f"no SYSTEM_TIME with a GPS time in {p.command_deadline_s:g} s: its "
                           "clock cannot be put on the mission's", now_s)
        elif phase is Phase.PRESTREAM:
            if now_s - self._phase_at >= p.prestream_s:
                self._enter(Phase.MODE, now_s)
        elif phase is Phase.MODE:
            if self.custom_mode is not None and self._is_our_mode(self.custom_mode):
                self._enter(Phase.PREARM, now_s)
            elif self._overdue(now_s, p.command_deadline_s):
                self._stop(f"the mode change went unanswered or refused for "
                           f"{p.command_deadline_s:g} s", now_s)
            else:
                base = float(mavlink.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED)
                self._command(mavlink.MAV_CMD_DO_SET_MODE, (
                    (base, ARDUPILOT_GUIDED) if self.dialect is Dialect.ARDUPILOT
                    else (base, PX4_MAIN_OFFBOARD, 0)), now_s)
        elif phase is Phase.PREARM:
            self._prearm(now_s)
        elif phase is Phase.ARM:
            if self.armed:
                self._accepted(mavlink.MAV_CMD_COMPONENT_ARM_DISARM, now_s)
            elif self._overdue(now_s, p.command_deadline_s):
                self._stop(f"ARM went unanswered for {p.command_deadline_s:g} s", now_s)
            else:
                self._command(mavlink.MAV_CMD_COMPONENT_ARM_DISARM, (1.0,), now_s)
        elif phase is Phase.TAKEOFF:
            self._takeoff(now_s)
        elif phase is Phase.CLIMB:
            self._climb(now_s)

    def _prearm(self, now_s: float) -> None:
        p = self.p
        if self.armed:
            self._enter(Phase.ARM, now_s)
        elif self.prearm is not None and self.prearm.enabled:
            if self.prearm.healthy:
                self._enter(Phase.ARM, now_s)
            elif now_s - self._phase_at > p.prearm_deadline_s:
                self._stop(f"its pre-arm checks did not pass in {p.prearm_deadline_s:g} s"
                           + (f" ({self.prearm_text})" if self.prearm_text else ""), now_s)
        elif now_s - self._phase_at > p.prearm_status_wait_s:
            self._tell(mavlink.MAV_SEVERITY_WARNING, "no pre-arm status in its SYS_STATUS: "
                       "arming without it")
            self._enter(Phase.ARM, now_s)

    def _takeoff(self, now_s: float) -> None:
        p = self.p
        if self.landed_state == mavlink.MAV_LANDED_STATE_IN_AIR:
            self._tell(mavlink.MAV_SEVERITY_INFO, "already in the air: no take-off")
            self._enter(Phase.READY, now_s)
            return
        if self.altitude_m is None or self.above_home_m is None:
            if now_s - self._phase_at > p.command_deadline_s:
                self._stop("no altitude above home (GLOBAL_POSITION_INT) or local position to "
                           "take off by", now_s)
            return
        if self._pending is None:  # the target fixed once: where its home is now
            home_m = self.altitude_m - self.above_home_m
            self.takeoff_target_m = p.altitude_m - home_m
        if self._overdue(now_s, p.command_deadline_s):
            self._stop(f"NAV_TAKEOFF went unanswered or refused for {p.command_deadline_s:g} s",
                       now_s)
            return
        nan = math.nan
        self._command(mavlink.MAV_CMD_NAV_TAKEOFF, (0, 0, 0, nan, nan, nan,
                                                    self.takeoff_target_m), now_s)

    def _climb(self, now_s: float) -> None:
        p = self.p
        if self.dialect is Dialect.ARDUPILOT:
            alt, target = self.above_home_m, self.takeoff_target_m
        else:
            alt, target = self.altitude_m, p.altitude_m
        there = (self.landed_state == mavlink.MAV_LANDED_STATE_IN_AIR and alt is not None
                 and target is not None and abs(alt - target) <= p.takeoff_tolerance_m)
        if not there:
            self._at_altitude_since = None
        elif self._at_altitude_since is None:
            self._at_altitude_since = now_s
        if there and now_s - self._at_altitude_since >= p.settle_s:
            self._enter(Phase.READY, now_s)
        elif now_s - self._phase_at > p.climb_deadline_s:
            self._stop(f"not at the mission altitude {p.climb_deadline_s:g} s after arming",
                       now_s)
