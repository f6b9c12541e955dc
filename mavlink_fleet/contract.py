"""The wire contract: who sends which MAVLink 2 message to whom, at what rate, and the one place
where our dataclasses are packed into and unpacked from MAVLink.

    process      system.component   sends (to)                                       rate
    physics      i.1 (vehicle i)    ODOMETRY truth (onboard i)                       inner, 100 Hz
                 i.1                LOCAL_POSITION_NED, ATTITUDE_QUATERNION (gcs)    telemetry, 50 Hz
                 i.1                HEARTBEAT quadrotor (gcs)                        1 Hz
                 100.1 (payload)    LOCAL_POSITION_NED, NAMED_VALUE_FLOAT "tens<i>",
                                    HEARTBEAT (gcs)                              telemetry / 1 Hz
                 100.1              NAMED_VALUE_FLOAT "slack<i>", wire i's slack time
                                    since t = 0 at the physics step (gcs)            outer, 2 Hz
    onboard i    i.191              HIL_ACTUATOR_CONTROLS motors 0..1 (physics)      inner
                 i.191              HEARTBEAT onboard controller, COMMAND_ACK (gcs)   1 Hz / on command
                 i.191              NAMED_VALUE_FLOAT "mpc_stat", "mpc_ms" (gcs)     outer, 2 Hz
                 i.191              DEBUG_FLOAT_ARRAY "mpc_nom", array_id i: the MPC's
                                    nominal positions x^ north, east pairs (gcs)    outer, 2 Hz
    gcs          250.190            SET_POSITION_TARGET_LOCAL_NED way-point with its
                                    target time in time_boot_ms (onboard i)          outer, 2 Hz
                 250.190            COMMAND_LONG arm / mission start (onboard i)      at start
                 250.190            forwards every packet it receives (GCS port)     as received
                 250.190            STATUSTEXT "mission: <state>[: reason]" (GCS port) 1 Hz
                 250.190            COMMAND_LONG DO_SET_MODE, the fleet's mode (physics,
                                    target 100.1: each flying vehicle reports it)  1 Hz, on change
                 250.190            COMMAND_ACK with result_param2 = i: vehicle i's answer
                                    to a peer's fleet command, which the physics sends as i.1
                                    (so that i.1's stream stays one)             on command
    web          250.191            PARAM_SET "TURB_W20", COMMAND_LONG MAV_CMD_USER_1
                                    (gust) and DO_PAUSE_CONTINUE (physics, system 100) on demand
    physics      100.1              PARAM_VALUE, COMMAND_ACK (asker); NAMED_VALUE_FLOAT
                                    "turb_w20", free-running also "late_cmds" (gcs)  1 Hz

Readiness (HEARTBEAT system_status): a process says MAV_STATE_BOOT while it compiles (a
background beacon, 1 Hz), MAV_STATE_STANDBY once everything it runs in the loop is compiled and
its sockets are bound, MAV_STATE_ACTIVE once it flies (the physics: once its clock runs). The
ground station starts the mission (ARM, MISSION_START, the way-point stream) only when the
physics (100.1) and every onboard (i.191) say STANDBY or ACTIVE.

A step's telemetry to the GCS travels as one datagram of concatenated packets (``Link.queue``),
as do an onboard's three outer-step messages. The per-step messages are packed and parsed by
``mavlink_fleet.codec`` (pymavlink's layouts and bytes, precompiled); sequence numbers count
per (system, component, peer), so every receiver sees its stream without gaps.
The telemetry rate divides the inner rate and the outer instants (every Delta t) are telemetry
instants, so the GCS sees the payload exactly at each way-point instant.
Each wire's slack time ("slack<i>") rides in the telemetry datagram of every outer instant:
a mission ends on an outer instant, which the physics does not know in advance, so the report
stamped with the mission's last instant is the exact count there (the ground station's
metrics take the difference of two reports; ``groundstation.slack_time``).

Times: every message carries the simulation time (time_usec, or time_boot_ms), never the wall
clock, so lockstep and --speed need no code changes. In lockstep the physics integrates step k
only when every onboard has answered the state of step k with its motor command stamped with
the same time. Frames: NED positions; ODOMETRY velocities in the body frame FRD (child frame),
as the message defines them; conversion here only.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from pymavlink.dialects.v20 import common as mavlink

from common.frames import ned_to_body, odometry_to_ned
from mavlink_fleet.codec import LAYOUTS, Outgoing

SYS_GCS = 250  # away from 255, the default of QGroundControl and MAVProxy (DESIGN.md)
COMP_GCS = mavlink.MAV_COMP_ID_MISSIONPLANNER  # 190
COMP_WEB = 191  # the web view speaks as 250.191
# MAVLink 2 signing link ids (mavlink_fleet.signing: a stream is link id, system, component)
LINK_ID_PHYSICS = 0
LINK_ID_GCS = 250
LINK_ID_WEB = 251


def link_id_onboard(uav_id: int) -> int:
    return uav_id  # 1..M (M <= 249)
SYS_PAYLOAD = 100
COMP_AUTOPILOT = mavlink.MAV_COMP_ID_AUTOPILOT1  # 1
COMP_ONBOARD = mavlink.MAV_COMP_ID_ONBOARD_COMPUTER  # 191

HOST = "127.0.0.1"
PORT_PHYSICS = 14600
PORT_GCS = 14650
PORT_ONBOARD_BASE = 14700  # onboard i listens on PORT_ONBOARD_BASE + i
PORT_GCS_FORWARD = 14550  # QGroundControl / MAVProxy
PORT_WEB = 14560
PARAM_TURBULENCE = "TURB_W20"  # physics parameter (system 100): Von Karman W20, m/s
CMD_TRIGGER_GUST = mavlink.MAV_CMD_USER_1  # to system 100: params 1-3 amplitude NED m/s, 4 length m
TELEMETRY_HZ = 50.0  # vehicle and payload telemetry to the GCS (an autopilot streams 10-50 Hz)
PORT_STANDIN_BASE = 14800  # stand-in autopilot of UAV i (inside the physics process)
# The mission clock (the simulation's in SITL) on the UTC clock an autopilot's GPS keeps: mission
# time = SYSTEM_TIME.time_unix_usec - this. An onboard maps its autopilot's time_boot_ms (each
# vehicle's own, since its boot) to the mission clock by its SYSTEM_TIME; SITL's stand-ins keep
# their GPS time at this + the simulation time.
MISSION_EPOCH_UNIX_S = 1_700_000_000
# NAMED_VALUE_FLOAT names (at most 10 characters)
NAME_TENSION_PREFIX = "tens"  # physics (100.1): "tens<i>", wire i's tension, N
# physics (100.1): "slack<i>", the time wire i has been slack since the physics' t = 0, s,
# counted at the physics step (the world's count, as the in-process runner's). As float32 it is
# rounded by half a spacing at most: 0.24 ms below 8192 s, 0.49 ms below 16384 s, so the
# difference of two reports is good to a 1 ms step for 4.5 hours of physics time
NAME_SLACK_PREFIX = "slack"
NAME_TURBULENCE = "turb_w20"  # physics (100.1): the turbulence W20 it applies, m/s
NAME_LATE_COMMANDS = "late_cmds"  # physics (100.1), free-running: late motor commands so far
NAME_MPC_STATUS = "mpc_stat"  # onboard (i.191): the outer step's common.mpc_status code
NAME_MPC_SOLVE_MS = "mpc_ms"  # onboard (i.191): the outer step's solve time, ms


def tension_name(uav_id: int) -> str:
    """The NAMED_VALUE_FLOAT name of wire ``uav_id``'s tension (1-based)."""
    return f"{NAME_TENSION_PREFIX}{uav_id}"


def tension_wire(name: str, n_uavs: int) -> int | None:
    """The 1-based wire of a tension name ("tens3" -> 3), or None for any other name, a wire
    out of 1..n_uavs included ("tensX", "tens0", "tens+1", "tens01" are not tensions)."""
    return _wire_of(NAME_TENSION_PREFIX, name, n_uavs)


def slack_name(uav_id: int) -> str:
    """The NAMED_VALUE_FLOAT name of wire ``uav_id``'s slack time (1-based)."""
    return f"{NAME_SLACK_PREFIX}{uav_id}"


def slack_wire(name: str, n_uavs: int) -> int | None:
    """The 1-based wire of a slack-time name ("slack3" -> 3), or None for any other name, a
    wire out of 1..n_uavs included ("slackX", "slack0", "slack+1", "slack01" are none)."""
    return _wire_of(NAME_SLACK_PREFIX, name, n_uavs)


def _wire_of(prefix: str, name: str, n_uavs: int) -> int | None:
    """The wire i of the name prefix + str(i), i in 1..n_uavs, written as str(i) writes it
    (ASCII digits, no sign, no leading zero), else None."""
    digits = name[len(prefix):]
    if (not name.startswith(prefix) or not (digits.isascii() and digits.isdigit())
            or len(digits) > 9):  # a name is 10 characters at most; int() never sees a long one
        return None
    i = int(digits)
    return i if 1 <= i <= n_uavs and f"{prefix}{i}" == name else None


@dataclass(frozen=True)
class Ports:
    """Every UDP port of one SITL fleet on one host; ``shifted(offset)`` moves them all, so that
    two fleets can share a host (``--port-offset``)."""

    physics: int = PORT_PHYSICS
    gcs: int = PORT_GCS
    onboard_base: int = PORT_ONBOARD_BASE
    gcs_forward: int = PORT_GCS_FORWARD  # QGroundControl / MAVProxy listen here
    web: int = PORT_WEB  # the web view listens here (the ground station forwards to it)
    standin_base: int = PORT_STANDIN_BASE

    def onboard(self, uav_id: int) -> int:
        return self.onboard_base + uav_id

    def standin(self, uav_id: int) -> int:
        """The stand-in autopilot of UAV ``uav_id`` (inside the physics process)."""
        return self.standin_base + uav_id

    def all(self, n_uavs: int) -> list[int]:
        """Every port a fleet of ``n_uavs`` binds or sends to."""
        return [self.physics, self.gcs, self.gcs_forward, self.web,
                *(self.onboard(i) for i in range(1, n_uavs + 1)),
                *(self.standin(i) for i in range(1, n_uavs + 1))]

    @classmethod
    def shifted(cls, offset: int) -> Ports:
        base = cls()
        return cls(*(getattr(base, f) + offset for f in
                     ("physics", "gcs", "onboard_base", "gcs_forward", "web", "standin_base")))


WAYPOINT_TYPE_MASK = (
    mavlink.POSITION_TARGET_TYPEMASK_VX_IGNORE | mavlink.POSITION_TARGET_TYPEMASK_VY_IGNORE
    | mavlink.POSITION_TARGET_TYPEMASK_VZ_IGNORE | mavlink.POSITION_TARGET_TYPEMASK_AX_IGNORE
    | mavlink.POSITION_TARGET_TYPEMASK_AY_IGNORE | mavlink.POSITION_TARGET_TYPEMASK_AZ_IGNORE
    | mavlink.POSITION_TARGET_TYPEMASK_YAW_IGNORE
    | mavlink.POSITION_TARGET_TYPEMASK_YAW_RATE_IGNORE
)
VELOCITY_TYPE_MASK = (
    mavlink.POSITION_TARGET_TYPEMASK_X_IGNORE | mavlink.POSITION_TARGET_TYPEMASK_Y_IGNORE
    | mavlink.POSITION_TARGET_TYPEMASK_Z_IGNORE | mavlink.POSITION_TARGET_TYPEMASK_AX_IGNORE
    | mavlink.POSITION_TARGET_TYPEMASK_AY_IGNORE | mavlink.POSITION_TARGET_TYPEMASK_AZ_IGNORE
    | mavlink.POSITION_TARGET_TYPEMASK_YAW_IGNORE
    | mavlink.POSITION_TARGET_TYPEMASK_YAW_RATE_IGNORE
)

# velocity with acceleration feed-forward (ArduPilot GUIDED from 4.1 and PX4 OFFBOARD take it;
# ArduCopter 4.0 stops on it: "input is not valid")
VELOCITY_ACCEL_TYPE_MASK = (
    mavlink.POSITION_TARGET_TYPEMASK_X_IGNORE | mavlink.POSITION_TARGET_TYPEMASK_Y_IGNORE
    | mavlink.POSITION_TARGET_TYPEMASK_Z_IGNORE | mavlink.POSITION_TARGET_TYPEMASK_YAW_IGNORE
    | mavlink.POSITION_TARGET_TYPEMASK_YAW_RATE_IGNORE
)
# ... each with the yaw commanded (a heading held): with the yaw ignored ArduPilot turns the nose
# to the direction of travel (WP_YAW_BEHAVIOR), PX4 leaves it as it is
VELOCITY_YAW_TYPE_MASK = VELOCITY_TYPE_MASK & ~mavlink.POSITION_TARGET_TYPEMASK_YAW_IGNORE
VELOCITY_ACCEL_YAW_TYPE_MASK = (VELOCITY_ACCEL_TYPE_MASK
                                & ~mavlink.POSITION_TARGET_TYPEMASK_YAW_IGNORE)
VELOCITY_MASKS = (VELOCITY_TYPE_MASK, VELOCITY_ACCEL_TYPE_MASK, VELOCITY_YAW_TYPE_MASK,
                  VELOCITY_ACCEL_YAW_TYPE_MASK)
ACCEL_MASKS = (VELOCITY_ACCEL_TYPE_MASK, VELOCITY_ACCEL_YAW_TYPE_MASK)
YAW_MASKS = (VELOCITY_YAW_TYPE_MASK, VELOCITY_ACCEL_YAW_TYPE_MASK)

NAN21 = [math.nan] * 21


def usec(time_s: float) -> int:
    return int(round(time_s * 1e6))


def msec(time_s: float) -> int:
    return int(round(time_s * 1e3))


def parse_addr(text: str) -> tuple[str, int]:
    host, _, port = text.rpartition(":")
    if not host or not port.isdigit() or not 1 <= int(port) <= 65535:
        raise ValueError(f"address {text!r} must be HOST:PORT, PORT an integer in 1-65535")
    return host, int(port)


# -- payloads ----------------------------------------------------------------------------------
@dataclass(frozen=True)
class VehicleTruth:
    """One UAV's state as the physics reports it (NED, FRD)."""

    time_s: float
    position_ned_m: np.ndarray
    velocity_ned_m_s: np.ndarray
    quat_wxyz: np.ndarray
    rate_frd_rad_s: np.ndarray


# The messages of every step (ODOMETRY, HIL_ACTUATOR_CONTROLS, the telemetry) are packed by
# mavlink_fleet.codec (pymavlink's bytes, faster); the rest by pymavlink's encoders.
def odometry(mav: mavlink.MAVLink, s: VehicleTruth,
             v_body_frd_m_s: np.ndarray | None = None) -> Outgoing:
    """ODOMETRY of the truth; ``v_body_frd_m_s`` is its velocity in FRD when already known."""
    if v_body_frd_m_s is None:
        v_body_frd_m_s = ned_to_body(np.asarray(s.quat_wxyz, dtype=float).reshape(1, 4),
                                     np.asarray(s.velocity_ned_m_s, dtype=float).reshape(1, 3))[0]
    v_body = v_body_frd_m_s
    p, q, w = s.position_ned_m, s.quat_wxyz, s.rate_frd_rad_s
    return Outgoing(
        "ODOMETRY", usec(s.time_s), mavlink.MAV_FRAME_LOCAL_NED, mavlink.MAV_FRAME_BODY_FRD,
        float(p[0]), float(p[1]), float(p[2]), [float(x) for x in q],
        float(v_body[0]), float(v_body[1]), float(v_body[2]),
        float(w[0]), float(w[1]), float(w[2]), NAN21, NAN21, 0, 0, 100)


# x, y, z, q[4], vx, vy, vz, rollspeed, pitchspeed, yawspeed: 13 numbers in a row on the wire
_ODOMETRY_STATE = LAYOUTS["ODOMETRY"].span("x", "yawspeed")


def _odometry_values(msg) -> tuple[float, ...]:
    """13 numbers as on the wire: position NED, quaternion, velocity FRD, body rates FRD."""
    values = getattr(msg, "wire_values", None)  # parsed by mavlink_fleet.codec: read the run at once
    if values is not None:
        return tuple(values[_ODOMETRY_STATE])
    return (msg.x, msg.y, msg.z, *msg.q, msg.vx, msg.vy, msg.vz,  # parsed by pymavlink
            msg.rollspeed, msg.pitchspeed, msg.yawspeed)


def parse_odometry(msg) -> VehicleTruth:
    """The truth in an ODOMETRY (FRD velocity into NED, the float32 quaternion re-normalised)."""
    return _truth(msg.time_usec, _odometry_values(msg))


def _truth(time_usec: int, values: tuple[float, ...]) -> VehicleTruth:
    s = odometry_to_ned(np.array(values, dtype=float))
    return VehicleTruth(time_usec * 1e-6, s[0:3], s[3:6], s[6:10], s[10:13])


QUAT_NORM_TOL = 0.02  # |q|^2 of a state worth flying on is 1 within this (float32 carries 1e-7)


def parse_plausible_odometry(msg) -> VehicleTruth | None:
    """The truth in an ODOMETRY, or None where it is not a state worth flying on: a value not
    finite, or a quaternion off unit norm (|q|^2 - 1 beyond QUAT_NORM_TOL, judged on the wire
    before it is re-normalised: a corrupt or forged state, never into the integrators)."""
    values = _odometry_values(msg)
    # in Python floats: 100 states a second per onboard (numpy's checks cost ~10 us each);
    # a sum of finite float32 values is finite, and a NaN or an infinity makes it not
    if not math.isfinite(sum(values)):
        return None
    _, _, _, w, x, y, z = values[:7]
    if abs(w * w + x * x + y * y + z * z - 1.0) > QUAT_NORM_TOL:
        return None
    return _truth(msg.time_usec, values)


_NO_CONTROLS = [0.0] * 16


def actuators(mav, time_s: float, motors: np.ndarray) -> Outgoing:
    controls = np.asarray(motors, dtype=float).tolist()
    controls += _NO_CONTROLS[len(controls):]
    return Outgoing("HIL_ACTUATOR_CONTROLS", usec(time_s), controls, 0, 0)


def waypoint(mav, time_s: float, target_system: int, ne_m: np.ndarray,
             altitude_m: float) -> mavlink.MAVLink_message:
    """A way-point for target time time_s (carried in time_boot_ms)."""
    return mav.set_position_target_local_ned_encode(
        msec(time_s), target_system, COMP_ONBOARD, mavlink.MAV_FRAME_LOCAL_NED,
        WAYPOINT_TYPE_MASK, float(ne_m[0]), float(ne_m[1]), -float(altitude_m),
        0, 0, 0, 0, 0, 0, 0, 0)


def velocity_setpoint(mav, time_s: float, target_system: int, target_component: int,
                      v_ne_m_s: np.ndarray, vz_m_s: float,
                      accel_ne_m_s2: np.ndarray | None = None,
                      yaw_rad: float | None = None) -> mavlink.MAVLink_message:
    """A velocity setpoint (NED) for a real autopilot's own velocity loop: the velocity-only
    mask, with the acceleration feed-forward when given, with a heading to hold when given."""
    if accel_ne_m_s2 is None:
        mask = VELOCITY_TYPE_MASK if yaw_rad is None else VELOCITY_YAW_TYPE_MASK
    else:
        mask = VELOCITY_ACCEL_TYPE_MASK if yaw_rad is None else VELOCITY_ACCEL_YAW_TYPE_MASK
    a = (0.0, 0.0) if accel_ne_m_s2 is None else accel_ne_m_s2
    return mav.set_position_target_local_ned_encode(
        msec(time_s), target_system, target_component, mavlink.MAV_FRAME_LOCAL_NED,
        mask, 0, 0, 0, float(v_ne_m_s[0]), float(v_ne_m_s[1]), float(vz_m_s),
        float(a[0]), float(a[1]), 0, 0.0 if yaw_rad is None else float(yaw_rad), 0)


def local_position(mav, time_s: float, p: np.ndarray, v: np.ndarray) -> Outgoing:
    return Outgoing("LOCAL_POSITION_NED", msec(time_s), float(p[0]), float(p[1]), float(p[2]),
                    float(v[0]), float(v[1]), float(v[2]))


def attitude_quaternion(mav, time_s: float, q: np.ndarray, w: np.ndarray) -> Outgoing:
    return Outgoing("ATTITUDE_QUATERNION", msec(time_s), float(q[0]), float(q[1]),
                    float(q[2]), float(q[3]), float(w[0]), float(w[1]), float(w[2]),
                    [0.0, 0.0, 0.0, 0.0])


def named_float(mav, time_s: float, name: str, value: float) -> Outgoing:
    return Outgoing("NAMED_VALUE_FLOAT", msec(time_s), name.encode()[:10], float(value))


MPC_PREDICTION = "mpc_nom"
_ARRAY_FLOATS = 58  # DEBUG_FLOAT_ARRAY's data length: at most 29 (north, east) points


def mpc_prediction(mav, time_s: float, uav_id: int, nominal_ne_m: np.ndarray):
    """The MPC's nominal positions (K, 2) of UAV uav_id as DEBUG_FLOAT_ARRAY "mpc_nom"
    (north, east pairs, NaN-padded); a horizon longer than 29 points is sent thinned evenly,
    first and last kept."""
    pts = np.asarray(nominal_ne_m, dtype=float).reshape(-1, 2)
    if 2 * len(pts) > _ARRAY_FLOATS:
        pts = pts[np.unique(np.linspace(0, len(pts) - 1, _ARRAY_FLOATS // 2).round().astype(int))]
    data = [float(x) for x in pts.ravel()] + [math.nan] * (_ARRAY_FLOATS - 2 * len(pts))
    return mav.debug_float_array_encode(usec(time_s), MPC_PREDICTION.encode(), uav_id, data)


def parse_mpc_prediction(msg) -> np.ndarray:
    """(K, 2) north, east of a "mpc_nom" DEBUG_FLOAT_ARRAY (the NaN padding dropped)."""
    data = np.array(msg.data, dtype=float).reshape(-1, 2)
    return data[np.isfinite(data).all(axis=1)]


def heartbeat(mav, mav_type: int, autopilot: int, *, base_mode: int = 0, custom_mode: int = 0,
              state: int = mavlink.MAV_STATE_ACTIVE):
    return mav.heartbeat_encode(mav_type, autopilot, base_mode, custom_mode, state)


def fleet_mode(mav, custom_mode: int, target_system: int = SYS_PAYLOAD):
    """The ground station's word to the physics: the fleet's mode now, a PX4 custom mode
    (``vehicle_report``: Offboard while the mission flies, Hold while it is held, ...), which
    every vehicle its onboard flies reports in its HEARTBEAT. Not answered: re-sent at 1 Hz."""
    main, sub = (custom_mode >> 16) & 0xFF, (custom_mode >> 24) & 0xFF
    return mav.command_long_encode(target_system, COMP_AUTOPILOT, mavlink.MAV_CMD_DO_SET_MODE,
                                   0, mavlink.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED, main, sub,
                                   0, 0, 0, 0)


def parse_fleet_mode(msg) -> int | None:
    """The custom mode of a ``fleet_mode`` COMMAND_LONG, or None if it is not one (main and
    sub mode whole numbers in 0..255)."""
    if (msg.get_type() != "COMMAND_LONG" or msg.command != mavlink.MAV_CMD_DO_SET_MODE
            or msg.target_system != SYS_PAYLOAD):
        return None
    main, sub = msg.param2, msg.param3
    if not all(math.isfinite(x) and x == int(x) and 0 <= x <= 255 for x in (main, sub)):
        return None
    return (int(main) << 16) | (int(sub) << 24)


def vehicle_answer(mav, command: int, result: int, uav_id: int, peer: tuple[int, int]):
    """The ground station's answer to a peer's command to vehicle ``uav_id``'s autopilot (a
    fleet command: hold, continue, return, land), for the physics to send as uav_id.1: that
    vehicle's one stream of packets stays one (a peer counts its sequence numbers)."""
    return mav.command_ack_encode(command, result, 0, uav_id, *peer)


def parse_vehicle_answer(msg, n_uavs: int) -> tuple[int, int, int, tuple[int, int]] | None:
    """(command, result, uav_id, peer) of a ``vehicle_answer``, or None if it is none (the
    vehicle out of 1..n_uavs)."""
    if msg.get_type() != "COMMAND_ACK" or not 1 <= msg.result_param2 <= n_uavs:
        return None
    return msg.command, msg.result, int(msg.result_param2), (msg.target_system,
                                                              msg.target_component)
