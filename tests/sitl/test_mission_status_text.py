"""The ground station's mission state to its viewers (STATUSTEXT "mission: <state>[: reason]"),
in process, over real UDP sockets on 127.0.0.1: the states a viewer hears are the ones the
mission went through, in order, and no other (the web view and the tlog replay show them)."""

from __future__ import annotations

import os
import socket

os.environ.setdefault("MAVLINK20", "1")
from pymavlink.dialects.v20 import common as mavlink  # noqa: E402
from waiting import wait_until  # noqa: E402

from mavlink_fleet import contract, transport  # noqa: E402
from mavlink_fleet.events import parse_mission_status  # noqa: E402
from slungload.mission import load_mission  # noqa: E402
from slungload.processes.gcs_node import GroundStation  # noqa: E402

WAIT_S = 30.0


def _viewer_hears_until(sock: socket.socket, last_state: str) -> list[str]:
    """The mission states a viewer's socket received, in order, up to ``last_state``."""
    heard: list[str] = []
    parser = mavlink.MAVLink(None)

    def read() -> bool:
        try:
            data = sock.recv(65536)
        except BlockingIOError:
            return False
        heard.extend(parsed[0] for msg in parser.parse_buffer(data) or []
                     if msg.get_type() == "STATUSTEXT"
                     and (parsed := parse_mission_status(msg.text)) is not None)
        return bool(heard) and heard[-1] == last_state

    wait_until(read, WAIT_S, lambda: f"no 'mission: {last_state}' (heard {heard})", poll_s=0.01)
    return heard


def _ground_station(viewer: socket.socket) -> GroundStation:
    link = transport.Link(0, src_system=contract.SYS_GCS, src_component=contract.COMP_GCS)
    return GroundStation(load_mission("klausen-circle"), link, forward=[viewer.getsockname()])


def _viewer() -> socket.socket:
    sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    sock.bind(("127.0.0.1", 0))
    sock.setblocking(False)
    return sock


def test_a_mission_ended_at_its_last_instant_says_no_landing_before_its_verdict():
    viewer = _viewer()
    gs = _ground_station(viewer)
    try:
        gs._status(force=True)
        gs.flying = True
        gs._status(force=True)
        # the last instant judged (``_outer_instant``): over, the verdict not yet measured;
        # the 1 Hz status falls due in this very loop turn
        gs.end_ms, gs.over = 36_000, True
        gs._status(force=True)
        gs.final_state, gs.final_reason = "failed", "UAVs came 5.4 m apart"
        gs._status(force=True)
        assert _viewer_hears_until(viewer, "failed") == ["waiting", "flying", "failed"]
    finally:
        gs.link.close()
        viewer.close()


def test_a_landing_fleet_says_landing_until_its_verdict():
    viewer = _viewer()
    gs = _ground_station(viewer)
    try:
        gs.flying = True
        gs._status(force=True)
        gs._land("a peer's NAV_LAND")
        gs._status(force=True)
        gs.over = True  # every UAV down (``_landing``)
        gs._status(force=True)
        gs.final_state, gs.final_reason = "failed", "landed"
        gs._status(force=True)
        assert _viewer_hears_until(viewer, "failed") == ["flying", "landing", "landing",
                                                          "failed"]
    finally:
        gs.link.close()
        viewer.close()
