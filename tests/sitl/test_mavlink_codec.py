"""mavlink_fleet.codec against pymavlink: the same bytes out, the same values in, and
anything the fast path does not fully understand left to pymavlink."""

from __future__ import annotations

import math
import os

import numpy as np
from hypothesis import given, settings
from hypothesis import strategies as st

os.environ.setdefault("MAVLINK20", "1")

from mavlink_fleet import codec as mc  # noqa: E402
from mavlink_fleet import contract, transport  # noqa: E402
from mavlink_fleet.contract import mavlink  # noqa: E402

f32 = st.floats(width=32, allow_nan=True, allow_infinity=True)
u8 = st.integers(0, 255)
u16 = st.integers(0, 2**16 - 1)
i16 = st.integers(-2**15, 2**15 - 1)
i32 = st.integers(-2**31, 2**31 - 1)
u32 = st.integers(0, 2**32 - 1)
u64 = st.integers(0, 2**64 - 1)
source = st.tuples(st.integers(1, 255), st.integers(0, 255), st.integers(0, 255))
name10 = st.text(alphabet="abcdefghijklmnopqrstuvwxyz0123456789_", min_size=0, max_size=10)

# per message: a strategy for its encode arguments (pymavlink's order)
ARGS = {
    "ODOMETRY": st.tuples(u64, u8, u8, f32, f32, f32, st.lists(f32, min_size=4, max_size=4),
                          f32, f32, f32, f32, f32, f32, st.lists(f32, min_size=21, max_size=21),
                          st.lists(f32, min_size=21, max_size=21), u8, u8,
                          st.integers(-128, 127)),
    "HIL_ACTUATOR_CONTROLS": st.tuples(u64, st.lists(f32, min_size=16, max_size=16), u8, u64),
    "LOCAL_POSITION_NED": st.tuples(u32, f32, f32, f32, f32, f32, f32),
    "ATTITUDE_QUATERNION": st.tuples(u32, *[f32] * 7, st.lists(f32, min_size=4, max_size=4)),
    "NAMED_VALUE_FLOAT": st.tuples(u32, name10.map(str.encode), f32),
    "GLOBAL_POSITION_INT": st.tuples(u32, i32, i32, i32, i32, i16, i16, i16, u16),
    "ATTITUDE": st.tuples(u32, *[f32] * 6),
    "GPS_RAW_INT": st.tuples(u64, u8, i32, i32, i32, u16, u16, u16, u16, u8,
                             i32, u32, u32, u32, u32, u16),  # extensions included
    "VFR_HUD": st.tuples(f32, f32, i16, u16, f32, f32),
}


def _same(a, b) -> bool:
    """Equal values, NaN equal to NaN (the wire carries NaN covariances)."""
    if isinstance(a, list):
        return len(a) == len(b) and all(_same(x, y) for x, y in zip(a, b, strict=True))
    if isinstance(a, float) and math.isnan(a):
        return isinstance(b, float) and math.isnan(b)
    return a == b


def _pymavlink_bytes(name: str, args, src) -> bytes:
    mav = mavlink.MAVLink(None, srcSystem=src[0], srcComponent=src[1])
    mav.seq = src[2]
    return getattr(mav, f"{name.lower()}_encode")(*args).pack(mav)


@settings(max_examples=60, deadline=None)
@given(data=st.data(), src=source)
def test_every_fast_message_packs_to_pymavlinks_bytes_and_parses_to_its_values(data, src):
    for name in mc.FAST_MESSAGES:
        args = data.draw(ARGS[name], label=name)
        expected = _pymavlink_bytes(name, args, src)
        mav = mavlink.MAVLink(None, srcSystem=src[0], srcComponent=src[1])
        mav.seq = src[2]
        got = mc.Outgoing(name, *args).pack(mav)
        assert got == expected, name
        # and back: the fast parser gives what pymavlink's gives, field by field
        ours = mc.parse_datagram(got)
        theirs = mavlink.MAVLink(None).parse_buffer(expected)
        assert ours is not None and len(ours) == 1 and len(theirs) == 1
        a, b = ours[0], theirs[0]
        assert a.get_type() == b.get_type() == name
        assert (a.get_srcSystem(), a.get_srcComponent(), a.get_seq()) == (
            b.get_srcSystem(), b.get_srcComponent(), b.get_seq())
        assert bytes(a.get_msgbuf()) == bytes(b.get_msgbuf())
        for field in b.get_fieldnames():
            assert _same(getattr(a, field), getattr(b, field)), (name, field)


def test_a_datagram_of_several_messages_parses_in_order():
    mav = mavlink.MAVLink(None, srcSystem=100, srcComponent=1)
    parts = [contract.local_position(mav, 0.5, np.array([1.0, 2.0, -3.0]), np.zeros(3)).pack(mav),
             contract.named_float(mav, 0.5, "tens1", 1.5).pack(mav),
             contract.named_float(mav, 0.5, "tens2", 2.5).pack(mav)]
    msgs = mc.parse_datagram(b"".join(parts))
    assert [m.get_type() for m in msgs] == ["LOCAL_POSITION_NED", "NAMED_VALUE_FLOAT",
                                            "NAMED_VALUE_FLOAT"]
    assert (msgs[0].x, msgs[0].z, msgs[1].name, msgs[2].value) == (1.0, -3.0, "tens1", 2.5)


def test_what_the_fast_path_does_not_understand_is_left_to_pymavlink():
    mav = mavlink.MAVLink(None, srcSystem=1, srcComponent=191)
    good = contract.actuators(mav, 1.0, np.full(4, 0.5)).pack(mav)
    other = mav.heartbeat_encode(6, 8, 0, 0, 4).pack(mav)  # not a per-step message
    bad_crc = good[:-1] + bytes([good[-1] ^ 0xFF])
    other_bad_crc = other[:-1] + bytes([other[-1] ^ 0xFF])
    v1 = mavlink.MAVLink(None, srcSystem=1, srcComponent=191)
    v1 = mavlink.MAVLink_heartbeat_message(6, 8, 0, 0, 4, 3).pack(v1, force_mavlink1=True)
    for data in (bad_crc, good[:-3], v1, b"", good[:5], good + other_bad_crc, other[:-2],
                 good + v1):
        if data:
            assert mc.parse_datagram(data) is None, data
    assert mc.parse_datagram(good)[0].controls[:4] == [0.5] * 4
    # a well-formed frame of another message: that frame by pymavlink, the rest here, in order
    msgs = mc.parse_datagram(good + other + good)
    assert [m.get_type() for m in msgs] == ["HIL_ACTUATOR_CONTROLS", "HEARTBEAT",
                                            "HIL_ACTUATOR_CONTROLS"]
    assert msgs[1].autopilot == 8 and msgs[1].get_msgbuf() == other
    assert mc.parse_datagram(other)[0].system_status == 4


def test_a_signing_link_gets_pymavlinks_signed_packet_not_an_unsigned_one():
    mav = mavlink.MAVLink(None, srcSystem=1, srcComponent=1)
    mav.signing.secret_key = bytes(range(32))
    mav.signing.sign_outgoing = True
    mav.signing.link_id = 0
    mav.signing.timestamp = 1
    data = contract.local_position(mav, 1.0, np.array([1.0, 2.0, 3.0]), np.zeros(3)).pack(mav)
    assert data[2] & mavlink.MAVLINK_IFLAG_SIGNED and len(data) == 10 + data[1] + 2 + 13
    assert mc.parse_datagram(data) is None  # signed: pymavlink's parser checks it
    rx = mavlink.MAVLink(None)
    rx.signing.secret_key = bytes(range(32))
    (msg,) = rx.parse_buffer(data)
    assert msg.get_type() == "LOCAL_POSITION_NED" and msg.z == 3.0 and msg._signed


def test_a_link_numbers_each_sources_packets_and_the_receiver_sees_no_loss():
    rx = transport.Link(0, src_system=255, src_component=190)
    tx = transport.Link(0, src_system=1, src_component=1)
    addr = ("127.0.0.1", rx.port)
    for k in range(300):  # two sources interleaved through one link, past the 8-bit wrap
        tx.mav.srcSystem = 1 + k % 2
        tx.send(contract.named_float(tx.mav, k * 0.01, "tens1", float(k)), addr)
    got = []
    for _ in range(50):
        got += rx.poll(0.05)
        if len(got) == 300:
            break
    seqs = {1: [], 2: []}
    for m, _, _ in got:
        seqs[m.get_srcSystem()].append(m.get_seq())
    for s in seqs.values():
        assert s == [k % 256 for k in range(150)]
    # pymavlink's own loss counter agrees: nothing lost, nothing counted twice
    parser = mavlink.MAVLink(None)
    for m, _, _ in got:
        parser.parse_buffer(bytes(m.get_msgbuf()))
    assert parser.total_receive_errors == 0
    tx.close()
    rx.close()


def test_the_physics_odometry_reaches_an_onboard_parser_unchanged():
    """ODOMETRY over a real socket, through Link.poll's fast path, into the VehicleTruth."""
    q = np.array([math.cos(0.2), 0.0, 0.0, math.sin(0.2)])
    truth = contract.VehicleTruth(12.34, np.array([3.0, -4.0, -10.0]), np.array([1.0, 0.5, -0.2]),
                              q, np.array([0.01, -0.02, 0.3]))
    rx = transport.Link(0, src_system=1, src_component=191)
    tx = transport.Link(0, src_system=1, src_component=1)
    tx.send(contract.odometry(tx.mav, truth), ("127.0.0.1", rx.port))
    (msg, _, _), = rx.poll(1.0)
    assert isinstance(msg, mc._Received)  # the fast path took it
    got = contract.parse_odometry(msg)
    assert got.time_s == truth.time_s
    np.testing.assert_allclose(got.position_ned_m, truth.position_ned_m, atol=1e-6)
    np.testing.assert_allclose(got.velocity_ned_m_s, truth.velocity_ned_m_s, atol=1e-6)
    np.testing.assert_allclose(got.quat_wxyz, q, atol=1e-7)
    tx.close()
    rx.close()


def test_the_layouts_are_pymavlinks():
    """The payload sizes are the MAVLink specification's (common.xml, extensions included)."""
    sizes = {name: mc.LAYOUTS[name].struct.size for name in mc.FAST_MESSAGES}
    assert sizes == {"ODOMETRY": 233, "HIL_ACTUATOR_CONTROLS": 81, "LOCAL_POSITION_NED": 28,
                     "ATTITUDE_QUATERNION": 48, "NAMED_VALUE_FLOAT": 18,
                     "GLOBAL_POSITION_INT": 28, "ATTITUDE": 28, "GPS_RAW_INT": 52, "VFR_HUD": 20}


@settings(max_examples=300, deadline=None)
@given(junk=st.binary(min_size=0, max_size=600))
def test_garbage_never_raises_and_never_costs_the_next_datagram(junk):
    """Random bytes never make the fast parser raise (it decodes only whole, checksummed frames
    of its messages), and a garbage datagram through a real socket costs nothing of the good
    datagram after it: a heartbeat (pymavlink's path) and a telemetry sample (the fast path)."""
    got = mc.parse_datagram(junk)
    if got is not None:
        assert all(m.get_type() != "BAD_DATA" for m in got)  # whole, checksummed frames
        assert sum(len(m.get_msgbuf()) for m in got) == len(junk)
    rx = transport.Link(0, src_system=255, src_component=190)
    tx = transport.Link(0, src_system=7, src_component=1)
    try:
        addr = ("127.0.0.1", rx.port)
        if junk:
            tx.send_raw(junk, addr)
        tx.send(contract.heartbeat(tx.mav, 2, 3), addr)
        tx.send(contract.named_float(tx.mav, 1.0, "tens1", 4.5), addr)
        got_msgs = []
        for _ in range(20):
            got_msgs += [m for m, _, _ in rx.poll(0.05) if m.get_srcSystem() == 7]
            if {"HEARTBEAT", "NAMED_VALUE_FLOAT"} <= {m.get_type() for m in got_msgs}:
                break
        kinds = [m.get_type() for m in got_msgs]
        assert "HEARTBEAT" in kinds and "NAMED_VALUE_FLOAT" in kinds, kinds
    finally:
        tx.close()
        rx.close()
