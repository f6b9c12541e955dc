"""The one decoder of the fleet's incoming telemetry: ``decode(msg, n_uavs)`` turns a MAVLink
message into a typed event (a frozen dataclass), or None. The ground station, the web view and
the replay read events, never message fields.

    from        (system.component)  message                              event
    UAV i       i.1                 HEARTBEAT                            Heartbeat
                                    LOCAL_POSITION_NED                   VehiclePosition
                                    ATTITUDE_QUATERNION                  VehicleAttitude
    physics     100.1               HEARTBEAT, COMMAND_ACK               Heartbeat, CommandAck
                                    LOCAL_POSITION_NED                   PayloadPosition
                                    NAMED_VALUE_FLOAT "tens<i>"          WireTension
                                    NAMED_VALUE_FLOAT "slack<i>"         WireSlackTime
                                    NAMED_VALUE_FLOAT "turb_w20"         Turbulence
                                    NAMED_VALUE_FLOAT "late_cmds"        LateCommands
                                    PARAM_VALUE "TURB_W20"               ParamValue
    onboard i   i.191               HEARTBEAT, COMMAND_ACK               Heartbeat, CommandAck
                                    NAMED_VALUE_FLOAT "mpc_stat"         MpcStatusReport
                                    NAMED_VALUE_FLOAT "mpc_ms"           MpcSolveTime
                                    DEBUG_FLOAT_ARRAY "mpc_nom"          MpcPrediction
                                    STATUSTEXT (its autopilot's refusals OnboardText
                                    and what ended its session)
    gcs         250.190             HEARTBEAT (MAV_TYPE_GCS)             Heartbeat
                                    SET_POSITION_TARGET_LOCAL_NED        WaypointSent
                                    (way-point mask, to i.191)
                                    STATUSTEXT "mission: <state>[: why]" MissionStatus

Anything else is None: another message type, a source the contract does not name for that
message (a system outside 1..n_uavs, another component), a name that is not the contract's
("tensX", "tens0", "tens5" with 4 UAVs), a number that is not finite (NaN, inf) or out of its
range (a negative W20, count or solve time; a slack time beyond its stamp's time since t = 0;
an integer outside its MAVLink type), a quaternion off unit norm, an MPC status code that is
none. ``decode`` never raises, whatever the fields of the message object hold (bytes or str
names, huge integers, None): the guards are here and nowhere else. No sockets, no I/O. Vectors
are tuples of floats (values, hashable).
"""

from __future__ import annotations

import math
import numbers
import operator
from collections.abc import Callable
from dataclasses import dataclass

from common.mpc_status import MpcStatus
from mavlink_fleet import contract
from mavlink_fleet.contract import mavlink

Vector3 = tuple[float, float, float]
_READY = (mavlink.MAV_STATE_STANDBY, mavlink.MAV_STATE_ACTIVE)
MISSION_STATUS_PREFIX = "mission:"  # the ground station's STATUSTEXT "mission: <state>[: why]"


# -- events ------------------------------------------------------------------------------------
@dataclass(frozen=True, slots=True)
class Heartbeat:
    """A fleet process's HEARTBEAT: onboard i (i.191), UAV i's autopilot (i.1), the physics
    (100.1) or the ground station (250.190). ``system_status`` is MAV_STATE (readiness: the contract's docstring)."""

    system: int
    component: int
    mav_type: int
    base_mode: int
    system_status: int

    @property
    def ready(self) -> bool:
        """STANDBY or ACTIVE: compiled, bound, (with an autopilot) pre-flight done."""
        return self.system_status in _READY


@dataclass(frozen=True, slots=True)
class CommandAck:
    """A COMMAND_ACK of onboard i (i.191) or of the physics (100.1); MAV_CMD, MAV_RESULT."""

    system: int
    component: int
    command: int
    result: int


@dataclass(frozen=True, slots=True)
class PayloadPosition:
    """The payload's position (100.1 LOCAL_POSITION_NED); it closes a telemetry instant."""

    time_ms: int
    position_ned_m: Vector3


@dataclass(frozen=True, slots=True)
class VehiclePosition:
    """UAV ``uav``'s position (i.1 LOCAL_POSITION_NED), 1-based."""

    uav: int
    time_ms: int
    position_ned_m: Vector3


@dataclass(frozen=True, slots=True)
class VehicleAttitude:
    """UAV ``uav``'s body(FRD)-to-NED quaternion as sent (i.1 ATTITUDE_QUATERNION): finite, of
    unit norm (|q|^2 within contract.QUAT_NORM_TOL of 1; not re-normalised)."""

    uav: int
    time_ms: int
    quat_wxyz: tuple[float, float, float, float]


@dataclass(frozen=True, slots=True)
class WireTension:
    """Wire ``wire``'s tension (100.1 NAMED_VALUE_FLOAT "tens<i>"), 1-based."""

    wire: int
    time_ms: int
    tension_n: float


@dataclass(frozen=True, slots=True)
class WireSlackTime:
    """The time wire ``wire`` (1-based) has been slack from the physics' t = 0 to ``time_ms``,
    counted at the physics step (100.1 NAMED_VALUE_FLOAT "slack<i>"); in 0 .. the stamp's time."""

    wire: int
    time_ms: int
    slack_time_s: float


@dataclass(frozen=True, slots=True)
class Turbulence:
    """The Von Karman W20 the physics applies (100.1 NAMED_VALUE_FLOAT "turb_w20"), >= 0."""

    time_ms: int
    w20_m_s: float


@dataclass(frozen=True, slots=True)
class LateCommands:
    """A free-running physics' count of late motor commands so far (100.1 "late_cmds")."""

    time_ms: int
    count: int


@dataclass(frozen=True, slots=True)
class MpcStatusReport:
    """How UAV ``uav``'s outer step went (i.191 NAMED_VALUE_FLOAT "mpc_stat")."""

    uav: int
    time_ms: int
    status: MpcStatus


@dataclass(frozen=True, slots=True)
class MpcSolveTime:
    """UAV ``uav``'s outer step's solve time (i.191 NAMED_VALUE_FLOAT "mpc_ms"), >= 0."""

    uav: int
    time_ms: int
    solve_ms: float


@dataclass(frozen=True, slots=True)
class MpcPrediction:
    """UAV ``uav``'s MPC nominal positions x^, (north, east) pairs, the NaN padding dropped
    (i.191 DEBUG_FLOAT_ARRAY "mpc_nom", array_id i)."""

    uav: int
    time_us: int
    nominal_ne_m: tuple[tuple[float, float], ...]


@dataclass(frozen=True, slots=True)
class WaypointSent:
    """A way-point the ground station sent UAV ``uav`` (250.190 SET_POSITION_TARGET_LOCAL_NED
    with the way-point type mask), for target time ``target_time_ms``."""

    uav: int
    target_time_ms: int
    ne_m: tuple[float, float]


@dataclass(frozen=True, slots=True)
class MissionStatus:
    """The ground station's mission state and its detail (the failure reason), from STATUSTEXT
    "mission: <state>[: reason]" (250.190)."""

    state: str
    detail: str


@dataclass(frozen=True, slots=True)
class OnboardText:
    """A line of onboard ``uav`` (i.191 STATUSTEXT): its autopilot's words it relays ("autopilot:
    PreArm: ..."), and why its session with the autopilot stopped ("stopped: ...")."""

    uav: int
    severity: int
    text: str  # this STATUSTEXT's: a chunk of a longer one when text_id is not 0
    text_id: int = 0  # MAVLink 2's chunks of a long text (mavlink_fleet.statustext)
    chunk_seq: int = 0


@dataclass(frozen=True, slots=True)
class ParamValue:
    """A parameter of the physics (100.1 PARAM_VALUE), one the contract names, in its range."""

    param_id: str
    value: float


Event = (Heartbeat | CommandAck | PayloadPosition | VehiclePosition | VehicleAttitude
         | WireTension | WireSlackTime | Turbulence | LateCommands | MpcStatusReport | MpcSolveTime
         | MpcPrediction | WaypointSent | MissionStatus | OnboardText | ParamValue)

# the physics' parameters the contract names: allowed range of each
_PARAM_RANGES = {contract.PARAM_TURBULENCE: (0.0, math.inf)}


def parse_mission_status(text: str) -> tuple[str, str] | None:
    """(state, detail) of a ground-station STATUSTEXT "mission: <state>[: reason]"."""
    if not text.startswith(MISSION_STATUS_PREFIX):
        return None
    state, _, detail = text[len(MISSION_STATUS_PREFIX):].strip().partition(":")
    return state.strip(), detail.strip()


# -- guards ------------------------------------------------------------------------------------
def _real(x: object) -> float | None:
    """x as a float (NaN and inf included) when it is a real number, else None."""
    if type(x) is float:
        return x
    if not isinstance(x, numbers.Real):
        return None
    try:
        return float(x)
    except (OverflowError, ValueError, TypeError):
        return None


def _finite(x: object, lo: float = -math.inf) -> float | None:
    """x as a float when it is a finite real number >= lo, else None."""
    f = _real(x)
    return f if f is not None and math.isfinite(f) and f >= lo else None


def _uint(x: object, bits: int) -> int | None:
    """x as an int when it is an integer in 0 .. 2**bits - 1 (its MAVLink type), else None."""
    if type(x) is not int:
        try:
            x = operator.index(x)
        except TypeError:
            return None
    return x if 0 <= x < 1 << bits else None


# the guards for the other receivers (mavlink_fleet.inbound): the same rules
guard_uint = _uint


def guard_finite(x: object) -> float | None:
    """x as a float when it is a finite real number, else None."""
    return _finite(x)


def _text(x: object) -> str | None:
    """A char field as str (up to its first NUL; bytes decoded as ASCII, bad bytes replaced),
    or None when it is neither str nor bytes."""
    if isinstance(x, str):
        return x.split("\x00", 1)[0]
    if isinstance(x, bytes | bytearray):
        return bytes(x).split(b"\x00", 1)[0].decode("ascii", "replace")
    return None


def _vector(msg, names: tuple[str, ...]) -> tuple[float, ...] | None:
    values = tuple(_finite(getattr(msg, n, None)) for n in names)
    return None if None in values else values


def _is_physics(system: int, component: int) -> bool:
    return system == contract.SYS_PAYLOAD and component == contract.COMP_AUTOPILOT


def _uav(system: int, component: int, want_component: int, n_uavs: int) -> int | None:
    """The 1-based UAV of a source i.<want_component>, i in 1..n_uavs, else None."""
    ok = (component == want_component and 1 <= system <= n_uavs
          and system != contract.SYS_PAYLOAD)
    return system if ok else None


def _is_gcs(system: int, component: int) -> bool:
    return system == contract.SYS_GCS and component == contract.COMP_GCS


# -- one function per message type: (msg, system, component, n_uavs) -> Event | None ---------
def _heartbeat(msg, system: int, component: int, n_uavs: int) -> Heartbeat | None:
    if not (_is_physics(system, component)
            or _uav(system, component, contract.COMP_ONBOARD, n_uavs)
            or _uav(system, component, contract.COMP_AUTOPILOT, n_uavs)
            or (system == contract.SYS_GCS and component == contract.COMP_GCS)):
        return None
    mav_type = _uint(getattr(msg, "type", None), 8)
    base_mode = _uint(getattr(msg, "base_mode", None), 8)
    status = _uint(getattr(msg, "system_status", None), 8)
    if mav_type is None or base_mode is None or status is None:
        return None
    if system == contract.SYS_GCS and mav_type != mavlink.MAV_TYPE_GCS:
        return None
    return Heartbeat(system, component, mav_type, base_mode, status)


def _command_ack(msg, system: int, component: int, n_uavs: int) -> CommandAck | None:
    if not (_is_physics(system, component)
            or _uav(system, component, contract.COMP_ONBOARD, n_uavs)):
        return None
    command = _uint(getattr(msg, "command", None), 16)
    result = _uint(getattr(msg, "result", None), 8)
    if command is None or result is None:
        return None
    return CommandAck(system, component, command, result)


def _local_position(msg, system: int, component: int, n_uavs: int):
    t_ms = _uint(getattr(msg, "time_boot_ms", None), 32)
    p = _vector(msg, ("x", "y", "z"))
    if t_ms is None or p is None:
        return None
    if _is_physics(system, component):
        return PayloadPosition(t_ms, p)
    uav = _uav(system, component, contract.COMP_AUTOPILOT, n_uavs)
    return None if uav is None else VehiclePosition(uav, t_ms, p)


def _attitude_quaternion(msg, system: int, component: int, n_uavs: int):
    uav = _uav(system, component, contract.COMP_AUTOPILOT, n_uavs)
    t_ms = _uint(getattr(msg, "time_boot_ms", None), 32)
    q = _vector(msg, ("q1", "q2", "q3", "q4"))
    if uav is None or t_ms is None or q is None:
        return None
    # a unit quaternion, as ODOMETRY's (contract.QUAT_NORM_TOL on |q|^2): a value that is no
    # rotation would be taken for one (a fuzzed (0.001, 5, 0, 0) read as a 180 deg tilt)
    norm2 = math.fsum(x * x for x in q)
    if not (math.isfinite(norm2) and abs(norm2 - 1.0) <= contract.QUAT_NORM_TOL):
        return None
    return VehicleAttitude(uav, t_ms, q)


def _named_value_float(msg, system: int, component: int, n_uavs: int):
    name = _text(getattr(msg, "name", None))
    t_ms = _uint(getattr(msg, "time_boot_ms", None), 32)
    value = _finite(getattr(msg, "value", None))
    if name is None or t_ms is None or value is None:
        return None
    if _is_physics(system, component):
        wire = contract.tension_wire(name, n_uavs)
        if wire is not None:
            return WireTension(wire, t_ms, value)
        wire = contract.slack_wire(name, n_uavs)
        if wire is not None:  # never more than the time since t = 0 (float32: to its spacing)
            ok = 0.0 <= value <= t_ms * 1e-3 * (1.0 + 2.0**-23) + 1e-6
            return WireSlackTime(wire, t_ms, value) if ok else None
        if name == contract.NAME_TURBULENCE and value >= 0.0:
            return Turbulence(t_ms, value)
        if name == contract.NAME_LATE_COMMANDS and value >= 0.0:
            return LateCommands(t_ms, int(value))
        return None
    uav = _uav(system, component, contract.COMP_ONBOARD, n_uavs)
    if uav is None:
        return None
    if name == contract.NAME_MPC_STATUS:
        status = MpcStatus.from_code(value)
        return None if status is None else MpcStatusReport(uav, t_ms, status)
    if name == contract.NAME_MPC_SOLVE_MS and value >= 0.0:
        return MpcSolveTime(uav, t_ms, value)
    return None


def _debug_float_array(msg, system: int, component: int, n_uavs: int):
    uav = _uav(system, component, contract.COMP_ONBOARD, n_uavs)
    if (uav is None or _text(getattr(msg, "name", None)) != contract.MPC_PREDICTION
            or _uint(getattr(msg, "array_id", None), 16) != uav):
        return None
    t_us = _uint(getattr(msg, "time_usec", None), 64)
    data = getattr(msg, "data", None)
    if t_us is None or not isinstance(data, list | tuple) or len(data) % 2:
        return None
    values = [_real(x) for x in data]  # NaN pads the unused tail
    if None in values:
        return None
    pts = tuple((n, e) for n, e in zip(values[0::2], values[1::2], strict=True)
                if math.isfinite(n) and math.isfinite(e))
    return MpcPrediction(uav, t_us, pts)


def _set_position_target(msg, system: int, component: int, n_uavs: int):
    if not _is_gcs(system, component):
        return None
    if _uint(getattr(msg, "type_mask", None), 16) != contract.WAYPOINT_TYPE_MASK:
        return None  # a velocity setpoint, not a way-point
    target = _uint(getattr(msg, "target_system", None), 8)
    # as the onboard takes it: addressed to its component, or to every component (0)
    if _uint(getattr(msg, "target_component", None), 8) not in (contract.COMP_ONBOARD, 0):
        return None
    t_ms = _uint(getattr(msg, "time_boot_ms", None), 32)
    ne = _vector(msg, ("x", "y"))
    if target is None or not 1 <= target <= n_uavs or t_ms is None or ne is None:
        return None
    return WaypointSent(target, t_ms, ne)


def _statustext(msg, system: int, component: int,
                n_uavs: int) -> MissionStatus | OnboardText | None:
    text = _text(getattr(msg, "text", None))
    if text is None:
        return None
    uav = _uav(system, component, contract.COMP_ONBOARD, n_uavs)
    if uav is not None:
        severity = _uint(getattr(msg, "severity", None), 8)
        text_id = _uint(getattr(msg, "id", 0), 16)
        seq = _uint(getattr(msg, "chunk_seq", 0), 8)
        if severity is None or severity > 7 or text_id is None or seq is None:
            return None
        return OnboardText(uav, severity, text, text_id, seq)
    if not _is_gcs(system, component):
        return None
    parsed = parse_mission_status(text)
    return None if parsed is None else MissionStatus(*parsed)


def _param_value(msg, system: int, component: int, n_uavs: int) -> ParamValue | None:
    name = _text(getattr(msg, "param_id", None))
    if not _is_physics(system, component) or name not in _PARAM_RANGES:
        return None
    lo, hi = _PARAM_RANGES[name]
    value = _finite(getattr(msg, "param_value", None), lo)
    return None if value is None or value > hi else ParamValue(name, value)


_DECODERS: dict[str, Callable] = {
    "HEARTBEAT": _heartbeat,
    "COMMAND_ACK": _command_ack,
    "LOCAL_POSITION_NED": _local_position,
    "ATTITUDE_QUATERNION": _attitude_quaternion,
    "NAMED_VALUE_FLOAT": _named_value_float,
    "DEBUG_FLOAT_ARRAY": _debug_float_array,
    "SET_POSITION_TARGET_LOCAL_NED": _set_position_target,
    "STATUSTEXT": _statustext,
    "PARAM_VALUE": _param_value,
}
MESSAGE_TYPES = tuple(_DECODERS)  # the MAVLink messages decode reads; any other gives None


def decode(msg, n_uavs: int) -> Event | None:
    """The event of a MAVLink message (pymavlink's, or mavlink_fleet.codec's) from a fleet of
    ``n_uavs`` UAVs (systems 1..n_uavs), or None when the message is not one the contract
    names, from the source it names, with valid values. Never raises."""
    kind = msg.get_type()
    decoder = _DECODERS.get(kind) if isinstance(kind, str) else None
    if decoder is None:
        return None
    system = _uint(msg.get_srcSystem(), 8)
    component = _uint(msg.get_srcComponent(), 8)
    if system is None or component is None:
        return None
    return decoder(msg, system, component, n_uavs)
