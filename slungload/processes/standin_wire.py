"""A stand-in autopilot's MAVLink (``autopilot_standin.StandinAutopilot``'s logic as its onboard
sees it on the wire): the messages it takes, decoded into calls, and the messages it sends,
encoded. No sockets: the physics process queues them on the stand-in's link; tests close the
loop with an ``AutopilotLink`` in one process.

What it sends: HEARTBEAT (its interval on the wall clock, as a firmware's scheduler), and on
the simulation clock, each at its stream's rate: LOCAL_POSITION_NED in its own frame (only once
it has an EKF origin), ATTITUDE_QUATERNION, SYS_STATUS (with the pre-arm bit),
EXTENDED_SYS_STATE (landed state), GLOBAL_POSITION_INT (above its home), SYSTEM_TIME (its GPS
time, contract.MISSION_EPOCH_UNIX_S + the simulation time, 0 before its first fix, beside its
time_boot_ms); PX4 GPS_GLOBAL_ORIGIN
with each heartbeat; and its STATUSTEXTs, each before the COMMAND_ACK it explains. Every stamp
is its own time_boot_ms.
"""

from __future__ import annotations

import numpy as np

from common.geodetic import GeodeticOrigin
from mavlink_fleet import contract, vehicle_report
from mavlink_fleet.contract import mavlink
from slungload.processes.autopilot_standin import StandinAutopilot


class StandinWire:
    """Stand-in ``ap``'s messages over ``mav`` (a pymavlink MAVLink set to its source)."""

    def __init__(self, ap: StandinAutopilot, mav, mission_origin: GeodeticOrigin) -> None:
        self.ap = ap
        self.mav = mav
        self.mission_origin = mission_origin
        self.ekf_origin = GeodeticOrigin(*mission_origin.to_geodetic(ap.ekf_offset_ned_m))
        self.state_sent_t = -1.0  # simulation time of the newest LOCAL_POSITION_NED sent
        self._beat_at = -np.inf

    def take(self, msg, t: float, altitude_m: float) -> tuple[list, float | None]:
        """One message from its onboard at simulation time t (the vehicle at altitude_m, up):
        (the messages to send back, the simulation time of the state a setpoint answers or
        None)."""
        ap = self.ap
        kind = msg.get_type()
        if kind == "HEARTBEAT" or getattr(msg, "target_system", ap.system_id) != ap.system_id:
            return [], None
        if kind == "SET_POSITION_TARGET_LOCAL_NED":
            if msg.type_mask not in contract.VELOCITY_MASKS:
                ap.counts.setpoints_ignored += 1
                return [], None
            acc = (np.array([msg.afx, msg.afy]) if msg.type_mask in contract.ACCEL_MASKS
                   else None)
            yaw = msg.yaw if msg.type_mask in contract.YAW_MASKS else None
            ap.setpoint(t, np.array([msg.vx, msg.vy]), msg.vz, acc, yaw)
            # it echoes the stand-in's time_boot_ms of the state it answers
            answered = ap.sim_time_of(msg.time_boot_ms)
            return self.texts(), answered if answered <= t + 1e-7 else None
        if kind == "SET_MODE":
            ap.set_mode(t, msg.custom_mode)
            return self.texts(), None
        if kind != "COMMAND_LONG":
            return [], None
        params = (msg.param1, msg.param2, msg.param3, msg.param4, msg.param5, msg.param6,
                  msg.param7)
        result = ap.command(t, msg.command, params, altitude_m)
        out = self.texts()  # as the firmwares do: the reason, then the answer
        out.append(self.mav.command_ack_encode(msg.command, result, 0, 0, msg.get_srcSystem(),
                                               msg.get_srcComponent()))
        if ap.origin_asked:
            ap.origin_asked = False
            out.append(self.origin(t))
        if ap.version_asked:
            ap.version_asked = False
            out.append(self.version())
        return out, None

    def version(self):
        """AUTOPILOT_VERSION: the firmware and version it is (``flight_sw_version``)."""
        caps = (mavlink.MAV_PROTOCOL_CAPABILITY_MAVLINK2
                | mavlink.MAV_PROTOCOL_CAPABILITY_SET_POSITION_TARGET_LOCAL_NED
                | mavlink.MAV_PROTOCOL_CAPABILITY_COMMAND_INT)
        return self.mav.autopilot_version_encode(caps, self.ap.flight_sw_version, 0, 0, 0,
                                                 bytes(8), bytes(8), bytes(8), 0, 0,
                                                 0x534C0000 + self.ap.system_id)

    def texts(self) -> list:
        out = [self.mav.statustext_encode(severity, text.encode())
               for severity, text in self.ap.texts]
        self.ap.texts.clear()
        return out

    def origin(self, t: float):
        return vehicle_report.gps_global_origin(self.mav, self.ekf_origin,
                                                self.ap.boot_ms(t) * 1e-3)

    def telemetry(self, t: float, wall_s: float, p: np.ndarray, v: np.ndarray, q: np.ndarray,
                  w: np.ndarray) -> list:
        """What it sends at simulation time t (wall clock wall_s): the vehicle at p, v (NED, the
        mission's frame), attitude q (wxyz), rates w (FRD)."""
        ap, mav, rates = self.ap, self.mav, self.ap.rates
        boot_s = ap.boot_ms(t) * 1e-3
        out = []
        if wall_s - self._beat_at >= rates.interval_s["HEARTBEAT"]:
            self._beat_at = wall_s
            out.append(contract.heartbeat(mav, mavlink.MAV_TYPE_QUADROTOR, ap.autopilot_type,
                                          base_mode=ap.base_mode, custom_mode=ap.custom_mode_now,
                                          state=(mavlink.MAV_STATE_ACTIVE if ap.armed
                                                 else mavlink.MAV_STATE_STANDBY)))
            if ap.streams_origin and ap.has_origin(t):
                out.append(self.origin(t))
        # a state due, or the last one again (the lockstep clock stands and re-sends: the
        # answer to it may have been lost)
        again = abs(t - self.state_sent_t) < 1e-9
        if ap.has_origin(t) and (rates.due("LOCAL_POSITION_NED", t) or again):
            # in its own local frame: from its EKF origin
            out.append(contract.local_position(mav, boot_s, p - ap.ekf_offset_ned_m, v))
            self.state_sent_t = t
        if rates.due("ATTITUDE_QUATERNION", t):
            out.append(contract.attitude_quaternion(mav, boot_s, q, w))
        if rates.due("SYS_STATUS", t):
            enabled, healthy = ap.prearm_status(t)
            pre = mavlink.MAV_SYS_STATUS_PREARM_CHECK
            sensors = vehicle_report.SENSORS & ~pre
            out.append(mav.sys_status_encode(sensors | pre, sensors | (pre if enabled else 0),
                                             sensors | (pre if healthy else 0), 0, 16000, -1,
                                             -1, 0, 0, 0, 0, 0, 0))
        if rates.due("EXTENDED_SYS_STATE", t):
            out.append(mav.extended_sys_state_encode(mavlink.MAV_VTOL_STATE_UNDEFINED,
                                                     ap.landed_state()))
        if rates.due("SYSTEM_TIME", t):  # its GPS time (none before its first fix) and its own
            gps_us = int(round((contract.MISSION_EPOCH_UNIX_S + t) * 1e6)) if ap.has_origin(t) else 0
            out.append(mav.system_time_encode(gps_us, ap.boot_ms(t)))
        if rates.due("GLOBAL_POSITION_INT", t) and ap.has_origin(t):
            lat, lon, alt = self.mission_origin.to_geodetic(p)
            out.append(mav.global_position_int_encode(
                ap.boot_ms(t), int(round(lat * 1e7)), int(round(lon * 1e7)),
                int(round(alt * 1e3)), int(round((-p[2] - ap.home_alt_m) * 1e3)),
                int(round(v[0] * 100)), int(round(v[1] * 100)), int(round(v[2] * 100)), 65535))
        return out + self.texts()
