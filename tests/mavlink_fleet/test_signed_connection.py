"""Signing on a pymavlink connection (the onboard's link to a real autopilot), over real UDP on
127.0.0.1: what it sends is signed with the key; it hands on only frames signed with the key,
new on their stream, and a forged future timestamp does not shut out the real sender."""

from __future__ import annotations

import os
import socket
import time

os.environ.setdefault("MAVLINK20", "1")
from pymavlink import mavutil  # noqa: E402

from mavlink_fleet.signed_connection import SignedConnection  # noqa: E402
from mavlink_fleet.signing import Signing  # noqa: E402

KEY = bytes(range(1, 33))
DEADLINE_S = 30.0


def _free_port() -> int:
    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def _heartbeat(mav) -> bytes:
    return mav.heartbeat_encode(2, 3, 0, 0, 4).pack(mav)


def _received(conn, n: int, deadline_s: float = DEADLINE_S) -> list:
    """Messages ``conn`` hands on until ``n`` of them (or the deadline) arrived."""
    got, end = [], time.monotonic() + deadline_s
    while len(got) < n and time.monotonic() < end:
        msg = conn.recv_msg()
        if msg is None:
            time.sleep(0.005)
        else:
            got.append(msg)
    return got


def test_the_connection_signs_out_and_takes_only_verified_frames_in():
    port = _free_port()
    rx = SignedConnection(mavutil.mavlink_connection(f"udpin:127.0.0.1:{port}"),
                          Signing(KEY, link_id=7))
    sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    try:
        autopilot = Signing(KEY, link_id=0)
        mav = mavutil.mavlink.MAVLink(None, srcSystem=1, srcComponent=1)
        wrong = Signing(bytes(32), link_id=0)
        good = autopilot.sign(_heartbeat(mav))
        forged_future = bytearray(Signing(bytes(32), link_id=0).sign(_heartbeat(mav)))
        forged_future[-12:-6] = (2**48 - 1).to_bytes(6, "little")  # the far future, bad sig
        for data in (_heartbeat(mav), wrong.sign(_heartbeat(mav)), bytes(forged_future), good,
                     good):  # unsigned, wrong key, forged future stamp, the real one, replayed
            sock.sendto(data, ("127.0.0.1", port))
        last = autopilot.sign(_heartbeat(mav))  # the real sender's next frame still gets in
        sock.sendto(last, ("127.0.0.1", port))
        got = _received(rx, 2)
        assert [bytes(m.get_msgbuf()) for m in got] == [good, last]
        assert _received(rx, 1, deadline_s=0.5) == []
        st = rx.signing.stats
        assert (st.unsigned, st.bad_signature, st.replayed, st.verified) == (1, 2, 1, 2)

        # out: what the connection sends is signed with the key, stamped with its link id
        peer = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        peer.bind(("127.0.0.1", 0))
        tx = SignedConnection(mavutil.mavlink_connection(
            f"udpout:127.0.0.1:{peer.getsockname()[1]}", source_system=3,
            source_component=191), Signing(KEY, link_id=3))
        tx.mav.heartbeat_send(18, 8, 0, 0, 4)
        tx.mav.command_long_send(3, 1, 400, 0, 1, 0, 0, 0, 0, 0, 0)
        peer.settimeout(DEADLINE_S)
        check = Signing(KEY, link_id=9)
        for _ in range(2):
            data = peer.recv(512)
            assert data[2] & 0x01 and data[-13] == 3  # signed, link id 3
            assert check.verify_all(data) != b""
        assert check.stats.verified == 2 and tx.signing.stats.signed == 2
        peer.close()
        tx.close()
    finally:
        sock.close()
        rx.close()
