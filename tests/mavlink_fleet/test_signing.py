"""MAVLink 2 signing (mavlink_fleet.signing): pymavlink reads what we sign and we read what it
signs; a frame unsigned, signed with another key, or replayed is dropped and counted, and a
forged frame moves no timestamp."""

from __future__ import annotations

import hashlib
import os
import stat

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from mavlink_fleet import contract, signing, transport
from mavlink_fleet.contract import mavlink

KEY = bytes(range(32))
OTHER_KEY = bytes(range(1, 33))


def _frame(system=1, component=1, t_ms=1234, x=1.5) -> bytes:
    mav = mavlink.MAVLink(None, srcSystem=system, srcComponent=component)
    return mav.local_position_ned_encode(t_ms, x, 2.0, -3.0, 0.0, 0.0, 0.0).pack(mav)


def _parse(data: bytes) -> list:
    return [m for m in mavlink.MAVLink(None).parse_buffer(data) or []
            if m.get_type() != "BAD_DATA"]


def test_pymavlink_verifies_what_we_sign_and_we_verify_what_it_signs():
    ours = signing.Signing(KEY, link_id=7)
    signed = ours.sign(_frame())
    assert signed[2] & signing.IFLAG_SIGNED and len(signed) == len(_frame()) + 13
    rx = mavlink.MAVLink(None)
    rx.signing.secret_key = KEY
    got = rx.parse_buffer(signed)
    assert [m.get_type() for m in got] == ["LOCAL_POSITION_NED"] and got[0].x == 1.5
    assert rx.signing.goodsig_count == 1
    # pymavlink signing, our verifier
    tx = mavlink.MAVLink(None, srcSystem=3, srcComponent=191)
    tx.signing.secret_key, tx.signing.sign_outgoing, tx.signing.link_id = KEY, True, 2
    tx.signing.timestamp = signing._now_ts()
    theirs = tx.local_position_ned_encode(99, 4.0, 5.0, -6.0, 0, 0, 0).pack(tx)
    v = signing.Signing(KEY, link_id=1)
    plain = v.verify_all(theirs)
    assert [(m.get_srcSystem(), m.x) for m in _parse(plain)] == [(3, 4.0)]
    assert v.stats.verified == 1 and v.stats.refused == 0


def test_unsigned_wrong_key_and_replayed_frames_are_refused_and_counted():
    tx, rx = signing.Signing(KEY, link_id=1), signing.Signing(KEY, link_id=2)
    good = tx.sign(_frame(x=1.0))
    assert len(_parse(rx.verify_all(good))) == 1
    assert rx.verify_all(good) == b""  # the same frame again: replayed
    assert rx.verify_all(_frame()) == b""  # unsigned
    assert rx.verify_all(signing.Signing(OTHER_KEY).sign(_frame())) == b""
    mav1 = mavlink.MAVLink(None, srcSystem=1, srcComponent=1)
    mav1.WIRE_PROTOCOL_VERSION = "1.0"
    v1 = mavlink.MAVLink_heartbeat_message(6, 8, 0, 0, 4, 3).pack(mav1, force_mavlink1=True)
    assert v1[0] == 0xFE and rx.verify_all(v1) == b""  # MAVLink 1 is never signed
    assert (rx.stats.unsigned, rx.stats.bad_signature, rx.stats.replayed) == (2, 1, 1)
    assert len(_parse(rx.verify_all(tx.sign(_frame(x=2.0))))) == 1  # the stream goes on


def test_a_forged_future_timestamp_does_not_poison_the_stream():
    """pymavlink 2.4 stores a stream's timestamp before checking the signature: one frame with
    a bad signature stamped years ahead made every real frame after it "old"."""
    tx, rx = signing.Signing(KEY, link_id=1), signing.Signing(KEY, link_id=2)
    assert len(_parse(rx.verify_all(tx.sign(_frame(x=1.0))))) == 1
    forged = bytearray(tx.sign(_frame(x=9.0)))
    forged[-12:-6] = (2**48 - 1).to_bytes(6, "little")  # the stream's timestamp, far ahead
    assert rx.verify_all(bytes(forged)) == b"" and rx.stats.bad_signature == 1
    got = _parse(rx.verify_all(tx.sign(_frame(x=3.0))))
    assert [m.x for m in got] == [3.0]


def test_a_new_stream_more_than_a_minute_behind_is_refused():
    rx = signing.Signing(KEY)
    # a frame signed with the key 61 s ago (a recording replayed): built by hand, as the
    # signer's clock never goes back
    ts = signing._now_ts() - 61 * 100_000
    head = bytearray(_frame()[:-2])
    head[2] |= signing.IFLAG_SIGNED
    crc = signing._crc(bytes(head), 32)
    body = bytes(head) + crc.to_bytes(2, "little") + bytes((0,)) + ts.to_bytes(6, "little")
    frame = body + hashlib.sha256(KEY + body).digest()[:6]
    assert rx.verify_all(frame) == b"" and rx.stats.replayed == 1


def test_a_process_own_frames_sent_back_to_it_are_replays():
    """A forward (or an attacker) reflecting a process's own signed frames back to it: the
    stream is the process's own, "heard" up to its newest frame, so they are replays, not a new
    stream a minute's grace would let in; another sender's same ids on its own link id are."""
    me = signing.Signing(KEY, link_id=250)
    mine = me.sign(_frame(system=255, component=190))
    assert me.verify_all(mine) == b"" and me.stats.replayed == 1 and me.stats.verified == 0
    other = signing.Signing(KEY, link_id=1)  # the same system/component on another link id
    assert len(_parse(me.verify_all(other.sign(_frame(system=255, component=190))))) == 1


@settings(max_examples=200, deadline=None)
@given(st.binary(max_size=300))
def test_verify_never_raises_and_passes_nothing_unsigned(data):
    rx = signing.Signing(KEY)
    out = rx.verify_all(data)
    assert out == b"" or rx.stats.verified > 0


def test_keys_passphrases_and_key_files(tmp_path):
    assert signing.key_from_passphrase("correct horse") == hashlib.sha256(b"correct horse").digest()
    with pytest.raises(ValueError, match="passphrase"):
        signing.key_from_passphrase("")
    key = signing.new_key()
    path = signing.write_key(tmp_path / "k", key)
    assert stat.S_IMODE(os.stat(path).st_mode) == 0o600
    assert signing.read_key(path) == key
    (tmp_path / "bad").write_text("abc\n")
    with pytest.raises(ValueError, match="64 hex digits"):
        signing.read_key(tmp_path / "bad")
    with pytest.raises(ValueError, match="32 bytes"):
        signing.Signing(b"short")


def test_two_signed_links_talk_and_an_unsigned_one_is_not_heard():
    a = transport.Link(0, src_system=1, src_component=1, signing=signing.Signing(KEY, 1))
    b = transport.Link(0, src_system=2, src_component=1, signing=signing.Signing(KEY, 2))
    plain = transport.Link(0, src_system=3, src_component=1)
    try:
        truth = contract.VehicleTruth(0.5, np.zeros(3), np.zeros(3), np.array([1.0, 0, 0, 0]),
                                      np.zeros(3))
        plain.send(contract.odometry(plain.mav, truth), ("127.0.0.1", b.port))
        a.send(contract.odometry(a.mav, truth), ("127.0.0.1", b.port))
        got = []
        for _ in range(200):
            got += b.poll(0.05)
            if got and b.signing.stats.unsigned:
                break
        assert [(m.get_type(), m.get_srcSystem()) for m, _, _ in got] == [("ODOMETRY", 1)]
        assert b.signing.stats.unsigned == 1 and b.signing.stats.verified == 1
    finally:
        a.close()
        b.close()
        plain.close()
