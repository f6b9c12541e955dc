"""The wire contract's socket layer: batched datagrams, the .tlog, the telemetry rate."""

from __future__ import annotations

import os
import socket
from pathlib import Path

import numpy as np
import pytest

os.environ.setdefault("MAVLINK20", "1")
from pymavlink import mavutil  # noqa: E402

from mavlink_fleet import contract, transport  # noqa: E402
from slungload.mission import load_mission  # noqa: E402
from slungload.processes.physics_node import PhysicsNode  # noqa: E402
from slungload.runner import make_world  # noqa: E402


def _sink() -> socket.socket:
    s = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    s.bind(("127.0.0.1", 0))
    s.settimeout(60.0)  # a deadline for what was sent: recv returns as soon as it is there
    return s


def test_queued_messages_travel_as_one_datagram_and_parse_back_in_order(tmp_path: Path):
    sink = _sink()
    tlog = transport.TlogWriter(str(tmp_path / "tx.tlog"))
    link = transport.Link(0, src_system=100, src_component=1, tlog=tlog)
    for i in range(1, 9):  # source ids change between messages, as the physics does
        link.mav.srcSystem = i
        link.queue(contract.local_position(link.mav, 1.25, np.array([i, -i, -10.0]), np.zeros(3)),
                   sink.getsockname())
    link.flush()
    data = sink.recv(65536)
    rx = contract.mavlink.MAVLink(None)
    msgs = rx.parse_buffer(data)
    assert [m.get_srcSystem() for m in msgs] == list(range(1, 9))
    assert [m.x for m in msgs] == [float(i) for i in range(1, 9)]
    sink.settimeout(0.2)  # (a busy host can only make this pass, never fail)
    with pytest.raises(TimeoutError):  # nothing else was sent: one datagram in all
        sink.recv(65536)
    link.close()
    # the .tlog holds one record per packet, as pymavlink's reader expects
    log = mavutil.mavlink_connection(str(tmp_path / "tx.tlog"))
    got = []
    while (m := log.recv_match(type="LOCAL_POSITION_NED")) is not None:
        got.append(m.get_srcSystem())
    assert got == list(range(1, 9))


def test_a_batch_larger_than_a_frame_is_split_without_losing_a_message():
    sink = _sink()
    link = transport.Link(0, src_system=1, src_component=1)
    n = 200  # ~ 40 bytes each: several datagrams
    for k in range(n):
        link.queue(contract.named_float(link.mav, k * 0.01, "tens1", float(k)), sink.getsockname())
    link.flush()
    rx = contract.mavlink.MAVLink(None)
    values, sizes = [], []
    while len(values) < n:
        data = sink.recv(65536)
        sizes.append(len(data))
        values += [m.value for m in rx.parse_buffer(data)]
    assert values == [float(k) for k in range(n)]
    assert len(sizes) > 1 and max(sizes) <= transport.MAX_DATAGRAM_BYTES


def test_physics_telemetry_rate_must_fit_the_inner_and_outer_steps():
    mission = load_mission("paper-obstacles")
    link = transport.Link(0, src_system=1, src_component=1)
    try:
        for bad in (30.0, 200.0, 0.0, float("nan")):
            with pytest.raises(ValueError, match="telemetry_hz"):
                PhysicsNode(make_world(mission), link, onboard_addrs=[("127.0.0.1", 9)] * 4,
                            gcs_addr=None, telemetry_hz=bad)
        for good in (100.0, 50.0, 20.0, 10.0, 2.0):
            PhysicsNode(make_world(mission), link, onboard_addrs=[("127.0.0.1", 9)] * 4,
                        gcs_addr=None, telemetry_hz=good)
    finally:
        link.close()


def test_the_physics_command_refuses_a_telemetry_rate_naming_it_and_the_allowed_rates():
    import subprocess
    import sys

    out = subprocess.run([sys.executable, "-m", "slungload.cli", "physics", "--telemetry-hz",
                          "30", "--port-offset", "91"], capture_output=True, text=True,
                         timeout=300)
    assert out.returncode == 2
    assert "telemetry_hz = 30 must divide the inner rate 100 Hz" in out.stderr
    assert "100, 50, 20, 10 Hz" in out.stderr


def test_the_gcs_sees_telemetry_at_the_telemetry_rate_and_at_every_outer_instant():
    mission = load_mission("paper-obstacles")
    gcs, onboard = _sink(), _sink()
    link = transport.Link(0, src_system=1, src_component=1)
    node = PhysicsNode(make_world(mission), link, onboard_addrs=[onboard.getsockname()] * 4,
                       gcs_addr=gcs.getsockname(), telemetry_hz=20.0)
    rx = contract.mavlink.MAVLink(None)
    payload_times_ms = []
    gcs.settimeout(60.0)  # a deadline: each step's datagrams are waited for, up to the fence
    for k in range(101):  # 1 s of inner steps, each published as the physics' loops do
        node._k = k
        node._publish()
        # a fence from the same socket after the step's datagrams: what came before it is the
        # step's (whether or not the kernel had delivered them when the send returned)
        fence = f"fence {k}".encode()
        link.send_raw(fence, gcs.getsockname())
        while (data := gcs.recv(65536)) != fence:
            for m in rx.parse_buffer(data) or []:
                if m.get_type() == "LOCAL_POSITION_NED" and m.get_srcSystem() == 100:
                    payload_times_ms.append((k, m.time_boot_ms))
    link.close()
    assert [k for k, _ in payload_times_ms] == list(range(0, 101, 5))  # 20 Hz of 100 Hz
    assert {0, 50, 100} <= {k for k, _ in payload_times_ms}  # the outer instants (0.5 s)


def test_batched_body_velocity_is_the_rotation_transposed():
    from common.frames import ned_to_body, rotation_matrix

    rng = np.random.default_rng(3)
    q = rng.normal(size=(16, 4))
    q /= np.linalg.norm(q, axis=1, keepdims=True)
    v = rng.normal(size=(16, 3)) * 5.0
    expected = np.array([rotation_matrix(q[i]).T @ v[i] for i in range(16)])
    np.testing.assert_allclose(ned_to_body(q, v), expected, rtol=0, atol=1e-12)
    # and the ODOMETRY body velocity parses back to the NED velocity
    mav = contract.mavlink.MAVLink(None, 1, 1)
    truth = contract.VehicleTruth(0.5, np.zeros(3), v[0], q[0], np.zeros(3))
    back = contract.parse_odometry(contract.mavlink.MAVLink(None).parse_buffer(
        contract.odometry(mav, truth, ned_to_body(q, v)[0]).pack(mav))[0])
    np.testing.assert_allclose(back.velocity_ned_m_s, v[0], atol=1e-5)


def test_mpc_prediction_round_trips_and_long_horizons_are_thinned():
    mav = contract.mavlink.MAVLink(None, 3, contract.COMP_ONBOARD)
    rx = contract.mavlink.MAVLink(None)
    pts = np.column_stack([np.linspace(0, 10, 11), np.linspace(5, -5, 11)])
    msg = rx.parse_buffer(contract.mpc_prediction(mav, 2.5, 3, pts).pack(mav))[0]
    assert msg.array_id == 3 and msg.time_usec == 2_500_000
    np.testing.assert_allclose(contract.parse_mpc_prediction(msg), pts, atol=1e-5)
    long = np.column_stack([np.arange(61.0), np.zeros(61)])
    got = contract.parse_mpc_prediction(rx.parse_buffer(
        contract.mpc_prediction(mav, 0.0, 3, long).pack(mav))[0])
    assert len(got) == 29 and got[0, 0] == 0.0 and got[-1, 0] == 60.0
    assert np.all(np.diff(got[:, 0]) > 0)


def test_free_port_offset_skips_a_fleet_that_is_there():
    """A port offset is free only if every port of the fleet is: with one onboard port of offset
    o taken, o is never returned."""
    from mavlink_fleet.contract import Ports
    from mavlink_fleet.transport import free_port_offset

    first = free_port_offset(4, 100, 400, seed=1)
    taken = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    try:
        taken.bind(("127.0.0.1", Ports.shifted(first).onboard(3)))
        for seed in range(20):
            assert free_port_offset(4, 100, 400, seed=seed) != first
        with pytest.raises(RuntimeError, match="no free port offset"):
            free_port_offset(4, first, first + 1)
    finally:
        taken.close()


@pytest.mark.parametrize("text,ok", [("5100-5400", True), ("", True), ("400-100", False),
                                     ("100", False), ("a-b", False)])
def test_free_port_offsets_come_from_the_range_the_environment_gives(monkeypatch, text, ok):
    """$SLUNGLOAD_PORT_OFFSETS: each parallel test worker (or user of one host) its own range;
    a malformed one is refused naming the variable."""
    from mavlink_fleet import transport

    monkeypatch.setenv(transport.OFFSETS_ENV, text)
    if not ok:
        with pytest.raises(ValueError, match="SLUNGLOAD_PORT_OFFSETS"):
            transport.free_port_offset(4)
        return
    lo, hi = (5100, 5400) if text else (100, 400)
    assert transport.default_offset_range() == (lo, hi)
    assert all(lo <= transport.free_port_offset(4, seed=s) < hi for s in range(10))
