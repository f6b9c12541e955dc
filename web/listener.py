"""The MAVLink listener thread: one UDP socket (``transport.Link``) on the web's port.

It receives what the ground station forwards (every packet) and feeds it to a LiveState; it also
sends the view's controls to the physics process (system 100, component 1), whose answers
(PARAM_VALUE, COMMAND_ACK) come back to the same socket. Controls are queued by the GUI
callbacks and sent from this thread only, so one thread owns the socket. Nothing here waits on
the fleet: the fleet never waits on the view.

    to physics   PARAM_SET "TURB_W20" = W20 (m/s)                  on the slider
                 COMMAND_LONG CMD_TRIGGER_GUST p1-3 NED (m/s), p4 length (m)   on the button
                 COMMAND_LONG MAV_CMD_DO_PAUSE_CONTINUE p1 0 pause / 1 continue
"""

from __future__ import annotations

import queue
import sys
import threading

from mavlink_fleet import contract, transport
from mavlink_fleet.contract import mavlink
from mavlink_fleet.link_shaper import LinkShaper
from mavlink_fleet.signing import Signing
from web.state import LiveState

COMP_WEB = contract.COMP_WEB  # the view speaks as 250.191 (the ground station is 250.190)


class Listener:
    def __init__(self, state: LiveState, listen: tuple[str, int],
                 physics: tuple[str, int] | None, *,
                 shaper: LinkShaper | None = None, signing: Signing | None = None) -> None:
        self.state = state
        self.shaper = shaper  # loss and delay on the controls it sends (the link shaper)
        self.signing = signing  # MAVLink 2 signing of the fleet (None: unsigned)
        self.listen = listen
        self.physics = physics
        self._link: transport.Link | None = None
        self._controls: queue.Queue = queue.Queue()
        self._stop = threading.Event()
        self._thread: threading.Thread | None = None

    @property
    def port(self) -> int:
        if self._link is None:
            raise RuntimeError("Listener.connect() has not been called")
        return self._link.port

    def connect(self) -> None:
        """Bind the socket (separate from the constructor: no network I/O there)."""
        host, port = self.listen
        self._link = transport.Link(port, src_system=contract.SYS_GCS, src_component=COMP_WEB,
                                    host=host, shaper=self.shaper, signing=self.signing)

    def start(self) -> None:
        if self._link is None:
            self.connect()
        self._thread = threading.Thread(target=self._run, name="mavlink-listener", daemon=True)
        self._thread.start()

    def stop(self) -> None:
        self._stop.set()
        if self._thread is not None:
            self._thread.join(timeout=2.0)
        if self._link is not None:
            self._link.close()

    # -- controls (any thread) --------------------------------------------------------------
    def set_turbulence(self, w20_m_s: float) -> None:
        self._controls.put(("turbulence", float(w20_m_s)))

    def trigger_gust(self, amplitude_ned_m_s: tuple[float, float, float], length_m: float) -> None:
        self._controls.put(("gust", tuple(float(x) for x in amplitude_ned_m_s), float(length_m)))

    def set_paused(self, paused: bool) -> None:
        self.state.note_pause_request(bool(paused))
        self._controls.put(("pause", bool(paused)))

    def request_turbulence(self) -> None:
        self._controls.put(("read",))

    # -- the thread -------------------------------------------------------------------------
    def _send_controls(self) -> None:
        link = self._link
        while True:
            try:
                item = self._controls.get_nowait()
            except queue.Empty:
                return
            if self.physics is None:
                print("[web] no --physics address: control ignored", file=sys.stderr)
                continue
            mav = link.mav
            if item[0] == "turbulence":
                msg = mav.param_set_encode(contract.SYS_PAYLOAD, contract.COMP_AUTOPILOT,
                                           contract.PARAM_TURBULENCE.encode(), item[1],
                                           mavlink.MAV_PARAM_TYPE_REAL32)
            elif item[0] == "read":
                msg = mav.param_request_read_encode(contract.SYS_PAYLOAD, contract.COMP_AUTOPILOT,
                                                    contract.PARAM_TURBULENCE.encode(), -1)
            elif item[0] == "gust":
                (gn, ge, gd), length = item[1], item[2]
                msg = mav.command_long_encode(contract.SYS_PAYLOAD, contract.COMP_AUTOPILOT,
                                              contract.CMD_TRIGGER_GUST, 0, gn, ge, gd, length,
                                              0, 0, 0)
            else:
                msg = mav.command_long_encode(contract.SYS_PAYLOAD, contract.COMP_AUTOPILOT,
                                              mavlink.MAV_CMD_DO_PAUSE_CONTINUE, 0,
                                              0.0 if item[1] else 1.0, 0, 0, 0, 0, 0, 0)
            link.send(msg, self.physics)

    def _run(self) -> None:
        link = self._link
        feed = self.state.feed
        while not self._stop.is_set():
            self._send_controls()
            for msg, _addr, _raw in link.poll(0.02):
                feed(msg)
