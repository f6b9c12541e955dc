"""An onboard's autopilot link and a stand-in autopilot, byte to byte in one process: every
message either way is packed by pymavlink (or the codec) and parsed back, as the two processes
would on a socket; one clock for both (the link's timers and the stand-in's simulation time),
stepped 10 ms at a time; a kinematic vehicle that goes where the stand-in's loops ask (its
velocity, its altitude reference). The onboard side answers each state as the onboard process
does before the mission: hold there, climbing to the mission altitude."""

from __future__ import annotations

import os

import numpy as np

os.environ.setdefault("MAVLINK20", "1")
from pymavlink.dialects.v20 import common as mavlink  # noqa: E402

from common.geodetic import GeodeticOrigin  # noqa: E402
from mavlink_fleet import contract  # noqa: E402
from slungload.processes.autopilot_link import AutopilotLink  # noqa: E402
from slungload.processes.autopilot_standin import (  # noqa: E402
    StandinAutopilot,
    StandinBehaviour,
)
from slungload.processes.standin_wire import StandinWire  # noqa: E402

MISSION = GeodeticOrigin()  # the default mission origin
DT_S = 0.01


class _Wire:
    def __init__(self) -> None:
        self.data = bytearray()

    def write(self, b: bytes) -> None:
        self.data += b


class _Conn:
    """What the link writes, as bytes (a pymavlink mavfile's ``mav``)."""

    def __init__(self, system: int) -> None:
        self.wire = _Wire()
        self.mav = mavlink.MAVLink(self.wire, srcSystem=system,
                                   srcComponent=contract.COMP_ONBOARD)

    def messages(self) -> list:
        out = mavlink.MAVLink(None).parse_buffer(bytes(self.wire.data)) or []
        self.wire.data.clear()
        return out


class AutopilotLoop:
    """UAV ``system``'s link and stand-in (``flavour``, ``behaviour``), the mission at
    ``altitude_m``; the vehicle starts at ``start_altitude_m`` (default: the stand-in's pad,
    takeoff_m below the mission altitude, or the mission altitude when it starts airborne)."""

    def __init__(self, flavour: str, behaviour: StandinBehaviour | None = None, *,
                 altitude_m: float = 10.0, system: int = 1,
                 ekf_offset_ned_m=(0.0, 0.0, 0.0), start_altitude_m: float | None = None,
                 answer_states: bool = True) -> None:
        b = behaviour or StandinBehaviour()
        if start_altitude_m is None:
            start_altitude_m = altitude_m - (b.takeoff_m if b.start_landed else 0.0)
        self.t = 0.0
        self.altitude_m = altitude_m
        self.ap = StandinAutopilot(flavour, system, ekf_offset_ned_m, b,
                                   start_altitude_m=start_altitude_m, step_s=DT_S)
        self.ap_mav = mavlink.MAVLink(None, srcSystem=system, srcComponent=contract.COMP_AUTOPILOT)
        self.wire = StandinWire(self.ap, self.ap_mav, MISSION)
        self.conn = _Conn(system)
        self.said: list[str] = []
        self.link = AutopilotLink(self.conn, system, altitude_m=altitude_m,
                                  mission_origin=MISSION, clock=lambda: self.t,
                                  log=self.said.append)
        self.p = np.array([5.0, 5.0, -start_altitude_m])
        self.v = np.zeros(3)
        self.answer_states = answer_states
        self.sent: list = []  # every message the link sent, parsed, with the time: (t, msg)
        self.received: list = []  # every message the stand-in sent, parsed: (t, msg)
        self.states = 0

    def _deliver(self, msgs) -> None:
        """The stand-in's messages to the link, as the onboard process routes them."""
        for m in msgs:
            (parsed,) = mavlink.MAVLink(None).parse_buffer(m.pack(self.ap_mav))
            self.received.append((self.t, parsed))
            if parsed.get_type() == "LOCAL_POSITION_NED":
                self.states += 1
                p = self.link.to_mission(np.array([parsed.x, parsed.y, parsed.z]))
                self.link.saw_state(parsed.time_boot_ms, p)
                if self.answer_states:  # before the mission: hold, climbing to the altitude
                    err = self.altitude_m + p[2]
                    self.link.setpoint(np.zeros(2), -float(np.clip(err, -1.0, 1.0)))
            elif parsed.get_type() != "ATTITUDE_QUATERNION":
                self.link.handle(parsed)

    def step(self) -> None:
        for msg in self.conn.messages():  # the link's bytes to the stand-in
            self.sent.append((self.t, msg))
            out, _ = self.wire.take(msg, self.t, -self.p[2])
            self._deliver(out)
        cmd = self.ap.step(self.t, DT_S, -self.p[2])
        self.v[:2] = cmd.velocity_ne_m_s
        self.v[2] = (-cmd.altitude_m - self.p[2]) / DT_S
        self.p[:2] += self.v[:2] * DT_S
        self.p[2] = -cmd.altitude_m
        self.t = round(self.t + DT_S, 9)
        self._deliver(self.wire.telemetry(self.t, self.t, self.p, self.v,
                                          np.array([1.0, 0, 0, 0]), np.zeros(3)))
        self.link.tick()

    def run_until(self, condition, timeout_s: float) -> bool:
        """Step until ``condition()`` or ``timeout_s`` more of the clock; whether it held."""
        end = self.t + timeout_s
        while self.t < end:
            if condition():
                return True
            self.step()
        return bool(condition())

    def sent_commands(self, command: int) -> list[tuple[float, object]]:
        return [(t, m) for t, m in self.sent
                if m.get_type() == "COMMAND_LONG" and m.command == command]

    def setpoints_sent(self, after_s: float = -1.0) -> list[tuple[float, object]]:
        return [(t, m) for t, m in self.sent
                if m.get_type() == "SET_POSITION_TARGET_LOCAL_NED" and t > after_s]
