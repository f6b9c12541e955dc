"""What each simulated vehicle reports of itself as a MAVLink vehicle (its component 1, the
autopilot), so that QGroundControl and MAVSDK find it on their map and read its state, and the
rates of those messages (settable by SET_MESSAGE_INTERVAL). The ground station forwards them.

The simulated vehicles speak as PX4 does (HEARTBEAT autopilot MAV_AUTOPILOT_PX4, type
QUADROTOR; custom_mode in PX4's encoding: main mode << 16 | sub mode << 24), so that a ground
station names their mode:

    phase                              custom mode            PX4 name        system status
    hovering, waiting for the mission  AUTO (4) / LOITER (3)  Hold            STANDBY
    flown by its onboard's commands    OFFBOARD (6)           Offboard        ACTIVE
      ... the fleet held (a peer's     AUTO (4) / LOITER (3)  Hold            ACTIVE
          hold, an onboard lost)
      ... the fleet returning          AUTO (4) / RTL (5)     Return          ACTIVE
      ... the fleet landing            AUTO (4) / LAND (6)    Land            ACTIVE
          (on the ground once at the landing altitude)
    held by the physics' failsafe      AUTO (4) / LOITER (3)  Hold            CRITICAL
    landed by the physics' failsafe    AUTO (4) / LAND (6)    Land            CRITICAL

base_mode: CUSTOM_MODE_ENABLED, and SAFETY_ARMED while the rotors turn (a simulated vehicle
starts in the air: armed from the start until it is on the ground).

Default rates (Hz of wall-clock time, as a ground station's link counts them; PX4's and
ArduPilot's usual telemetry rates on a GCS link are of this order): HEARTBEAT 1 (always; not
settable), SYS_STATUS 1, GLOBAL_POSITION_INT 10, GPS_RAW_INT 5, ATTITUDE 10,
VFR_HUD 4, EXTENDED_SYS_STATE 1, HOME_POSITION 1 (at 0.5 Hz MAVSDK 4.1 let its
is_home_position_ok drop between two), GPS_GLOBAL_ORIGIN 0.2, BATTERY_STATUS 1.
LOCAL_POSITION_NED and ATTITUDE_QUATERNION go at the telemetry rate (50 Hz) as before. The
payload system (100, HEARTBEAT MAV_TYPE_GENERIC) reports GLOBAL_POSITION_INT too, at 10 Hz
(``payload_position``): on a map, the load hangs under its formation. Lat/lon
come from the mission's origin (``common.geodetic``); GPS_RAW_INT is the truth as a 3D fix
(HDOP 0.8, 12 satellites). No sockets, no I/O.
"""

from __future__ import annotations

import functools
import math
from dataclasses import dataclass

import numpy as np

from common.frames import euler_from_quat
from common.geodetic import GeodeticOrigin
from mavlink_fleet.codec import Outgoing
from mavlink_fleet.contract import mavlink

PX4_MAIN_AUTO, PX4_MAIN_OFFBOARD = 4, 6
PX4_SUB_AUTO_LOITER, PX4_SUB_AUTO_RTL, PX4_SUB_AUTO_LAND = 3, 5, 6


def px4_mode(main: int, sub: int = 0) -> int:
    return (main << 16) | (sub << 24)


MODE_HOLD = px4_mode(PX4_MAIN_AUTO, PX4_SUB_AUTO_LOITER)
MODE_OFFBOARD = px4_mode(PX4_MAIN_OFFBOARD)
MODE_LAND = px4_mode(PX4_MAIN_AUTO, PX4_SUB_AUTO_LAND)
MODE_RTL = px4_mode(PX4_MAIN_AUTO, PX4_SUB_AUTO_RTL)
FLEET_MODES = (MODE_OFFBOARD, MODE_HOLD, MODE_RTL, MODE_LAND)  # what the ground station may say the fleet does

DEFAULT_RATES_HZ = {
    "SYS_STATUS": 1.0, "GLOBAL_POSITION_INT": 10.0, "GPS_RAW_INT": 5.0,
    "ATTITUDE": 10.0, "VFR_HUD": 4.0, "EXTENDED_SYS_STATE": 1.0, "HOME_POSITION": 1.0,
    "GPS_GLOBAL_ORIGIN": 0.2, "BATTERY_STATUS": 1.0,
}
STAGGER_MIN_S = 0.5  # reports this slow or slower are staggered across a fleet (ReportRates)
MAX_RATE_HZ = 50.0  # at most the telemetry rate: the physics reports at its telemetry instants

# the sensors a simulated vehicle has, all present, enabled and healthy (it is a simulation);
# the pre-arm check bit says "armable"
SENSORS = (mavlink.MAV_SYS_STATUS_SENSOR_3D_GYRO | mavlink.MAV_SYS_STATUS_SENSOR_3D_ACCEL
           | mavlink.MAV_SYS_STATUS_SENSOR_3D_MAG | mavlink.MAV_SYS_STATUS_SENSOR_ABSOLUTE_PRESSURE
           | mavlink.MAV_SYS_STATUS_SENSOR_GPS | mavlink.MAV_SYS_STATUS_SENSOR_MOTOR_OUTPUTS
           | mavlink.MAV_SYS_STATUS_AHRS | mavlink.MAV_SYS_STATUS_SENSOR_BATTERY
           | mavlink.MAV_SYS_STATUS_PREARM_CHECK)


@dataclass(frozen=True)
class VehiclePhase:
    """What a vehicle is doing, as the physics knows it."""

    armed: bool
    custom_mode: int
    system_status: int
    landed_state: int  # MAV_LANDED_STATE_*


@dataclass(frozen=True)
class VehicleSample:
    """One vehicle's truth at time_s, NED (m, m/s), quaternion body FRD -> NED, its battery."""

    time_s: float
    position_ned_m: np.ndarray
    velocity_ned_m_s: np.ndarray
    quat_wxyz: np.ndarray
    rate_frd_rad_s: np.ndarray
    battery_voltage_v: float
    battery_current_a: float
    battery_remaining_frac: float
    battery_consumed_mah: float
    throttle_frac: float
    # (lat deg, lon deg, alt m AMSL) of position_ned_m when the caller converted it already
    # (the physics: every vehicle in one call); None: ``encode`` converts it
    geodetic: tuple[float, float, float] | None = None


class ReportRates:
    """Per message name, the interval between reports (s; inf: off), as SET_MESSAGE_INTERVAL
    sets it (interval_us: -1 off, 0 the default, else microseconds; at most MAX_RATE_HZ)."""

    def __init__(self, phase_frac: float = 0.0) -> None:
        """``phase_frac`` in [0, 1): each slow report's grid (an interval of STAGGER_MIN_S or
        more) starts that fraction of its interval after the first call (the physics staggers
        its vehicles by i / M, so that a fleet's 1 Hz reports are not all due in one telemetry
        instant: at M = 32 such a pass took tens of ms). The fast ones stay aligned across
        the fleet: their instants share one lat/lon conversion of every vehicle (staggered,
        a conversion was due at every telemetry instant)."""
        self.interval_s = {name: 1.0 / hz for name, hz in DEFAULT_RATES_HZ.items()}
        self.phase_frac = float(phase_frac)
        # None: not started (its grid begins at the first call); -inf: due at once
        self._next_s: dict[str, float | None] = dict.fromkeys(self.interval_s, None)

    def set_interval(self, msg_id: int, interval_us: float) -> int:
        """A MAV_RESULT for SET_MESSAGE_INTERVAL(msg_id, interval_us)."""
        cls = mavlink.mavlink_map.get(int(msg_id)) if math.isfinite(msg_id) else None
        name = None if cls is None else cls.msgname
        if name not in self.interval_s or not math.isfinite(interval_us):
            return mavlink.MAV_RESULT_UNSUPPORTED if name not in self.interval_s \
                else mavlink.MAV_RESULT_DENIED
        if interval_us == -1:
            self.interval_s[name] = math.inf
        elif interval_us == 0:
            self.interval_s[name] = 1.0 / DEFAULT_RATES_HZ[name]
        elif interval_us > 0:
            self.interval_s[name] = max(interval_us * 1e-6, 1.0 / MAX_RATE_HZ)
        else:
            return mavlink.MAV_RESULT_DENIED
        self._next_s[name] = -math.inf
        return mavlink.MAV_RESULT_ACCEPTED

    @property
    def next_s(self) -> float:
        """When the next report is due (-inf: at once, or at the first call)."""
        return min((-math.inf if t is None else t for t in self._next_s.values()),
                   default=math.inf)

    def due(self, t_s: float) -> list[str]:
        """The messages due at t_s (each then not again before its interval)."""
        out = []
        for name, every in self.interval_s.items():
            if self._next_s[name] is None:  # its grid starts now, shifted by the phase
                phase = self.phase_frac * every if every >= STAGGER_MIN_S else 0.0
                self._next_s[name] = t_s + phase if math.isfinite(every) else -math.inf
            if math.isfinite(every) and t_s >= self._next_s[name]:
                out.append(name)
                # on a grid of the interval from the first report: no drift with the step
                nxt = self._next_s[name] + every
                self._next_s[name] = nxt if nxt > t_s else t_s + every - 1e-9
        return out


def heartbeat(mav, phase: VehiclePhase):
    """The vehicle's HEARTBEAT (``mav`` set to its source), 1 Hz of wall-clock time."""
    base = mavlink.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED | (
        mavlink.MAV_MODE_FLAG_SAFETY_ARMED if phase.armed else 0)
    return mav.heartbeat_encode(mavlink.MAV_TYPE_QUADROTOR, mavlink.MAV_AUTOPILOT_PX4, base,
                                phase.custom_mode, phase.system_status)


def payload_position(mav, t_s: float, position_ned_m: np.ndarray, velocity_ned_m_s: np.ndarray,
                     geodetic: tuple[float, float, float]):
    """The payload system's (100) GLOBAL_POSITION_INT, so that a ground station's map draws
    the load under its formation: ``geodetic`` its (lat deg, lon deg, alt m AMSL), relative
    altitude above the mission's origin, heading unknown (UINT16_MAX: a point mass has none)."""
    p, v = position_ned_m, velocity_ned_m_s
    lat, lon, alt = geodetic
    return Outgoing("GLOBAL_POSITION_INT", _ms(t_s), int(round(lat * 1e7)),
                    int(round(lon * 1e7)), int(round(alt * 1e3)), int(round(-p[2] * 1e3)),
                    _cm(v[0]), _cm(v[1]), _cm(v[2]), 65535)


@functools.lru_cache(maxsize=1024)
def _home_geodetic(origin: GeodeticOrigin, home_ned_m: tuple[float, ...]):
    """A home's lat/lon/alt: it never moves, and HOME_POSITION goes at 1 Hz per vehicle
    (a pymap3d call costs ~0.1-0.3 ms)."""
    return origin.to_geodetic(home_ned_m)


def gps_global_origin(mav, origin: GeodeticOrigin, t_s: float):
    """GPS_GLOBAL_ORIGIN: where a local frame's NED (0, 0, 0) is (1e-7 deg: ~1 cm steps)."""
    return mav.gps_global_origin_encode(int(round(origin.lat_deg * 1e7)),
                                        int(round(origin.lon_deg * 1e7)),
                                        int(round(origin.alt_amsl_m * 1e3)),
                                        int(round(t_s * 1e6)))


def parse_gps_global_origin(msg) -> GeodeticOrigin | None:
    """The origin a GPS_GLOBAL_ORIGIN gives, or None where it is out of range (a bad peer's)."""
    try:
        return GeodeticOrigin(msg.latitude * 1e-7, msg.longitude * 1e-7, msg.altitude * 1e-3)
    except (ValueError, TypeError):
        return None


def autopilot_version(mav, system: int):
    """AUTOPILOT_VERSION of a simulated vehicle: MAVLink 2, float parameters, the set-point
    messages it takes, a uid per vehicle (its system id)."""
    caps = (mavlink.MAV_PROTOCOL_CAPABILITY_MAVLINK2 | mavlink.MAV_PROTOCOL_CAPABILITY_PARAM_FLOAT
            | mavlink.MAV_PROTOCOL_CAPABILITY_SET_POSITION_TARGET_LOCAL_NED
            | mavlink.MAV_PROTOCOL_CAPABILITY_MISSION_INT)
    return mav.autopilot_version_encode(caps, 0, 0, 0, 0, bytes(8), bytes(8), bytes(8), 0, 0,
                                        0x534C0000 + system)


def _ms(t_s: float) -> int:
    return int(round(t_s * 1e3)) & 0xFFFFFFFF


def encode(mav, name: str, s: VehicleSample, phase: VehiclePhase, origin: GeodeticOrigin,
           home_ned_m: np.ndarray):
    """The pymavlink message ``name`` of one vehicle's report (``mav`` set to its source)."""
    t_ms = _ms(s.time_s)
    p, v = s.position_ned_m, s.velocity_ned_m_s
    if name in ("GLOBAL_POSITION_INT", "GPS_RAW_INT"):
        lat, lon, alt = s.geodetic or origin.to_geodetic(p)
        speed = math.hypot(v[0], v[1])
        cog = (math.degrees(math.atan2(v[1], v[0])) % 360.0) if speed > 0.05 else 0.0
        if name == "GLOBAL_POSITION_INT":
            yaw = float(euler_from_quat(s.quat_wxyz)[2])
            return Outgoing(
                "GLOBAL_POSITION_INT",
                t_ms, int(round(lat * 1e7)), int(round(lon * 1e7)), int(round(alt * 1e3)),
                # above home: home_ned_m's down minus ours (the Earth's curvature, 1.6 mm at
                # 140 m from the origin, left out)
                int(round((home_ned_m[2] - p[2]) * 1e3)), _cm(v[0]), _cm(v[1]), _cm(v[2]),
                int(round(math.degrees(yaw) % 360.0 * 100)) % 36000)
        return Outgoing(
            "GPS_RAW_INT", int(round(s.time_s * 1e6)), mavlink.GPS_FIX_TYPE_3D_FIX,
            int(round(lat * 1e7)), int(round(lon * 1e7)), int(round(alt * 1e3)), 80, 80,
            int(round(speed * 100)), int(round(cog * 100)) % 36000, 12,
            0, 0, 0, 0, 0, 0)  # the extensions unknown (0), as pymavlink's defaults
    if name == "ATTITUDE":
        roll, pitch, yaw = (float(x) for x in euler_from_quat(s.quat_wxyz))
        w = s.rate_frd_rad_s
        return Outgoing("ATTITUDE", t_ms, roll, pitch, yaw, float(w[0]), float(w[1]),
                        float(w[2]))
    if name == "SYS_STATUS":
        return mav.sys_status_encode(SENSORS, SENSORS, SENSORS, 0, _mv(s.battery_voltage_v),
                                     int(round(s.battery_current_a * 100)),
                                     int(round(s.battery_remaining_frac * 100)), 0, 0, 0, 0, 0,
                                     0)
    if name == "BATTERY_STATUS":
        return mav.battery_status_encode(
            0, mavlink.MAV_BATTERY_FUNCTION_ALL, mavlink.MAV_BATTERY_TYPE_LIPO, 32767,
            [_mv(s.battery_voltage_v)] + [65535] * 9, int(round(s.battery_current_a * 100)),
            int(round(s.battery_consumed_mah)), -1, int(round(s.battery_remaining_frac * 100)))
    if name == "VFR_HUD":
        alt = (s.geodetic or origin.to_geodetic(p))[2]
        yaw = math.degrees(float(euler_from_quat(s.quat_wxyz)[2])) % 360.0
        ground = math.hypot(v[0], v[1])
        return Outgoing("VFR_HUD", ground, ground, int(round(yaw)) % 360,
                        int(round(100 * s.throttle_frac)), float(alt), -float(v[2]))
    if name == "EXTENDED_SYS_STATE":
        return mav.extended_sys_state_encode(mavlink.MAV_VTOL_STATE_UNDEFINED, phase.landed_state)
    if name == "HOME_POSITION":
        lat, lon, alt = _home_geodetic(origin, tuple(float(x) for x in home_ned_m))
        return mav.home_position_encode(int(round(lat * 1e7)), int(round(lon * 1e7)),
                                        int(round(alt * 1e3)), float(home_ned_m[0]),
                                        float(home_ned_m[1]), float(home_ned_m[2]),
                                        [1.0, 0.0, 0.0, 0.0], 0.0, 0.0, 0.0,
                                        int(round(s.time_s * 1e6)))
    if name == "GPS_GLOBAL_ORIGIN":
        return gps_global_origin(mav, origin, s.time_s)
    raise ValueError(f"vehicle_report: no report {name!r}")


def _cm(x: float) -> int:
    return int(np.clip(round(x * 100), -32768, 32767))


def _mv(volts: float) -> int:
    return int(np.clip(round(volts * 1000), 0, 65534))
