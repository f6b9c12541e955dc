"""Forged packets (issue 13's table), real MAVLink bytes over loopback UDP, signing off: a
message from a sender the contract does not name for it, or out of range, or stamped outside
the receiver's clock, changes nothing and is counted; the real peers' messages still are taken."""

from __future__ import annotations

import math
import os
import socket
import time

import numpy as np
import pytest

os.environ.setdefault("MAVLINK20", "1")

from sitl_helpers import flying_onboard  # noqa: E402

from mavlink_fleet import contract, transport  # noqa: E402
from mavlink_fleet.contract import mavlink  # noqa: E402
from slungload.mission import load_mission  # noqa: E402

WAIT_S = 60.0  # deadline of every wait below
HOVER = (np.array([5.0, 5.0, -10.0]), np.zeros(3), np.array([1.0, 0.0, 0.0, 0.0]), np.zeros(3))


@pytest.fixture(scope="module")
def mission():
    return load_mission("paper-obstacles")


def _sender(system: int, component: int) -> transport.Link:
    return transport.Link(0, src_system=system, src_component=component)


def _waypoint(link: transport.Link, t_s: float, uav: int, ne) -> object:
    return contract.waypoint(link.mav, t_s, uav, np.asarray(ne, dtype=float), 10.0)


@pytest.fixture()
def onboard(mission):
    """Onboard 1, armed and started, with the fence of paper-obstacles and way-points for
    20 s (slots 0..40); its physics and GCS addresses a sink socket."""
    node, link, sink = flying_onboard(mission)
    senders: list[transport.Link] = []

    def send(system: int, component: int, messages) -> None:
        tx = _sender(system, component)
        senders.append(tx)
        for msg in messages(tx):
            tx.send(msg, ("127.0.0.1", link.port))

    def take(until, what: str) -> list:
        """Poll the onboard until ``until()`` holds; the states it returned."""
        states = []
        deadline = time.monotonic() + WAIT_S
        while not until():
            assert time.monotonic() < deadline, f"never: {what}"
            s = node._poll(0.05)
            if s is not None:
                states.append(s)
        return states

    yield node, send, take
    node.control.close()
    for tx in senders:
        tx.close()
    link.close()
    sink.close()


def test_way_points_from_another_system_take_no_slot(onboard, mission):
    node, send, take = onboard
    before = node.buffer.window(0.0).copy()
    # 401 way-points "from 42.190", one per slot, 30 m off the real ones (issue 13: UAV 1
    # went 4.9 m into a no-fly zone)
    def forged(tx):
        return [_waypoint(tx, k * mission.mpc.dt_s, 1, (60.0, 60.0)) for k in range(401)]

    send(42, contract.COMP_GCS, forged)
    take(lambda: node.refusals.total >= 401, "401 forged way-points refused")
    np.testing.assert_array_equal(node.buffer.window(0.0), before)
    # the real ground station's next way-point is taken
    send(contract.SYS_GCS, contract.COMP_GCS,
         lambda tx: [_waypoint(tx, 41 * mission.mpc.dt_s, 1, (13.2, 5.0))])
    take(lambda: node.buffer.has(41), "the real way-point taken")
    assert node.refusals.total == 401


def test_way_points_outside_the_fence_or_far_ahead_are_refused(onboard, mission):
    node, send, take = onboard
    zone = mission.zones[0]
    inside_zone = (zone.centre_ne_m[0], zone.centre_ne_m[1] + 0.5 * zone.radius_m)
    t = 41 * mission.mpc.dt_s
    send(contract.SYS_GCS, contract.COMP_GCS, lambda tx: [
        _waypoint(tx, t, 1, inside_zone),
        _waypoint(tx, t, 1, (-50.0, 5.0)),  # south of the MPC box
        _waypoint(tx, t, 1, (5.0, 1e6)),
        _waypoint(tx, 4e6, 1, (5.0, 5.0)),  # stamped ~46 days ahead
        _waypoint(tx, t, 1, (math.nan, 5.0)),
    ])
    take(lambda: node.refusals.total >= 5, "five way-points refused")
    assert not node.buffer.has(41)
    reasons = " | ".join(node.refusals.by_reason)
    assert "inside no-fly zone 1's safety circle" in reasons
    assert "outside the mission's region" in reasons and "ahead of the clock" in reasons
    # counted by reason, not by value: the two outside the region are one entry (a flood of
    # forgeries must not grow the table and the log by one line each)
    assert node.refusals.by_reason["a way-point outside the mission's region (north 0..110 m, "
                                   "east 0..110 m)"] == 2 and len(node.refusals.by_reason) == 4


def test_a_disarm_from_a_stranger_or_with_a_nan_parameter_is_ignored(onboard):
    node, send, take = onboard

    def disarm(param1):
        return lambda tx: [tx.mav.command_long_encode(1, contract.COMP_ONBOARD,
                                                      mavlink.MAV_CMD_COMPONENT_ARM_DISARM, 0,
                                                      param1, 0, 0, 0, 0, 0, 0)]

    send(42, contract.COMP_GCS, disarm(0.0))  # issue 13: onboard 2 exited, "done"
    send(contract.SYS_GCS, 1, disarm(0.0))  # the GCS's system, another component
    send(contract.SYS_GCS, contract.COMP_GCS, disarm(math.nan))
    take(lambda: node.refusals.total >= 3, "three disarms refused")
    assert node.armed and not node.done
    send(contract.SYS_GCS, contract.COMP_GCS, disarm(0.0))  # the ground station's own
    take(lambda: node.done, "the real disarm obeyed")


def test_a_state_stamped_far_ahead_does_not_poison_the_stream(onboard):
    node, send, take = onboard

    def state(t_s):
        return lambda tx: [contract.odometry(tx.mav, contract.VehicleTruth(t_s, *HOVER))]

    send(1, contract.COMP_AUTOPILOT, state(0.01))
    assert [s.time_s for s in take(lambda: node.state_window.newest_s >= 0.01, "a state")] \
        == [pytest.approx(0.01)]
    node._step(contract.VehicleTruth(0.01, *HOVER))
    # "from 1.1" stamped 1e6 s (the onboard then ignored every real state) and 5e6 s (it
    # crashed packing time_boot_ms), one from another component, one from another UAV
    send(1, contract.COMP_AUTOPILOT, state(1e6))
    send(1, contract.COMP_AUTOPILOT, state(5e6))
    send(1, contract.COMP_ONBOARD, state(0.5))
    send(2, contract.COMP_AUTOPILOT, state(0.5))  # not refused: another UAV's, not for it
    take(lambda: node.refusals.total >= 3, "three states refused")
    send(1, contract.COMP_AUTOPILOT, state(0.02))
    got = take(lambda: node.state_window.newest_s >= 0.02, "the next real state")
    assert [s.time_s for s in got] == [pytest.approx(0.02)]
    node._step(got[0])  # flown on; the forged ones left no trace in the clock
    assert node._last_t == pytest.approx(0.02)


def test_the_physics_takes_motor_commands_only_from_each_uavs_onboard(mission):
    from slungload.processes.physics_node import PhysicsNode
    from slungload.runner import make_world

    link = transport.Link(0, src_system=1, src_component=1)
    node = PhysicsNode(make_world(mission), link, onboard_addrs=[("127.0.0.1", 9)] * 4,
                       gcs_addr=None)
    senders = []

    def send(system, component, t_usec, controls):
        tx = _sender(system, component)
        senders.append(tx)
        tx.send(tx.mav.hil_actuator_controls_encode(t_usec, list(controls) + [0.0] * 12, 0, 0),
                ("127.0.0.1", link.port))

    def receive_until(cond, what):
        deadline = time.monotonic() + WAIT_S
        while not cond():
            assert time.monotonic() < deadline, f"never: {what}"
            node._receive(0.05)

    try:
        hover = [0.5] * 4
        send(3, contract.COMP_ONBOARD, 0, hover)  # UAV 3's onboard, for the state at t = 0
        receive_until(lambda: 2 in node._answered, "UAV 3's real command")
        # issue 13: one "from 3.191", motors 0, stamped 2^63-1 felled UAV 3 for the whole run
        send(3, contract.COMP_ONBOARD, 2**63 - 1, [0.0] * 4)
        send(42, contract.COMP_ONBOARD, 0, [0.0] * 4)  # a system that is no UAV
        send(3, contract.COMP_AUTOPILOT, 0, [0.0] * 4)  # the right system, not its onboard
        send(3, contract.COMP_ONBOARD, 0, [math.nan, 0.5, 0.5, 0.5])
        send(3, contract.COMP_ONBOARD, 0, [1.5, 0.5, 0.5, 0.5])
        receive_until(lambda: node.refusals.total >= 5, "five commands refused")
        np.testing.assert_allclose(node._cmd[2], hover, atol=1e-7)
        assert node._cmd_time[2] == 0.0
        # the wind may be set by the GCS or the web view only
        w20 = node.world.atmosphere.config.turbulence.w20_m_s
        tx = _sender(42, 1)
        senders.append(tx)
        tx.send(tx.mav.param_set_encode(contract.SYS_PAYLOAD, 1, contract.PARAM_TURBULENCE.encode(),
                                        14.5, mavlink.MAV_PARAM_TYPE_REAL32),
                ("127.0.0.1", link.port))
        receive_until(lambda: node.refusals.total >= 6, "the stranger's PARAM_SET refused")
        assert node.world.atmosphere.config.turbulence.w20_m_s == w20
        assert node.stats.refused == 6
    finally:
        for tx in senders:
            tx.close()
        link.close()


def test_the_ground_station_refuses_telemetry_stamped_outside_the_fleet_clock(mission):
    from slungload.processes.gcs_node import GroundStation

    link = transport.Link(0, src_system=contract.SYS_GCS, src_component=contract.COMP_GCS)
    try:
        gs = GroundStation(mission, link)
        gs._last_addr = ("127.0.0.1", 9)
        physics = mavlink.MAVLink(None, srcSystem=contract.SYS_PAYLOAD,
                                  srcComponent=contract.COMP_AUTOPILOT)
        rx = mavlink.MAVLink(None)

        def dispatch(t_ms: int, p) -> None:
            msg = physics.local_position_ned_encode(t_ms, *p, 0.0, 0.0, 0.0)
            for m in rx.parse_buffer(msg.pack(physics)):
                gs._dispatch(m)

        dispatch(500, (5.0, 5.0, -8.0))
        # issue 13: "from 100" stamped 2^32-1 ms ended the mission at t = 15 s
        dispatch(2**32 - 1, (100.0, 100.0, -8.0))
        dispatch(400_000, (100.0, 100.0, -8.0))  # within the limit, but 400 s ahead
        dispatch(600, (5.1, 5.0, -8.0))
        assert sorted(gs.rec.load) == [500, 600]
        assert gs.refusals.total == 2
        assert gs.telemetry_window.newest_s == pytest.approx(0.6)
        assert not gs.over
    finally:
        link.close()


def _forgeries(ports: contract.Ports) -> list[tuple[bytes, int]]:
    """Issue 13's forged packets that need no key to refuse (a wrong sender, a stamp off the
    clock, a value out of range), as (datagram, port): the soak's kinds but those only a key
    tells (from the right source) and the random ones."""
    from slungload.forge_soak import forgery_kinds

    return [make(k) for name, make in forgery_kinds(ports, 4).items()
            if "right source" not in name and "random" not in name for k in range(20)]


def _fly_short_mission_under(tmp_path, spray, *sitl_flags):
    """Fly the short mission in lockstep SITL (``sitl_flags`` added) while ``spray(ports,
    out, stop)`` runs in a thread until the launcher exits; check the flight is the in-process
    one (lockstep is exact: nothing forged got in). Returns (the run folder, physics_stats)."""
    import json
    import subprocess
    import sys

    from sitl_helpers import free_offset, short_mission_file

    from slungload.runner import run_mission
    from slungload.soak_run import communicate_while

    mission_file = short_mission_file(tmp_path)
    offset = free_offset()
    out = tmp_path / "run"
    proc = subprocess.Popen([sys.executable, "-m", "slungload.cli", "sitl", "--mission",
                             str(mission_file), "--lockstep", "--no-web", *sitl_flags, "--json",
                             "--out", str(out), "--port-offset", str(offset)],
                            stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    ports = contract.Ports.shifted(offset)
    stdout, stderr = communicate_while(proc, lambda stop: spray(ports, out, stop),
                                       timeout_s=900)
    assert proc.returncode == 0, stderr[-3000:]
    sitl = json.loads(stdout)
    ref = run_mission(load_mission(mission_file))
    print(f"\nSITL E_mean {sitl['e_mean_m']:.6f} / E_max {sitl['e_max_m']:.6f} m vs in-process "
          f"{ref.metrics.e_mean_m:.6f} / {ref.metrics.e_max_m:.6f} m")
    assert sitl["completed"] is True and ref.metrics.completed
    got, want = np.load(out / "timeseries.npz"), ref.series.to_arrays()
    for key in ("outer_payload_ne_m", "outer_uav_ne_m"):
        assert got[key].shape == want[key].shape, key
        assert float(np.max(np.abs(got[key] - want[key]))) <= 1e-3, key
    return out, json.loads((out / "physics_stats.json").read_text())


@pytest.mark.slow
def test_a_lockstep_flight_under_forged_packets_flies_as_the_clean_one(tmp_path):
    """Signing off: issue 13's forgeries sprayed at every process (~1,000 datagrams a second)
    through a whole lockstep flight of the short mission: it flies as the in-process run does,
    and every process counted what it refused."""
    sent = [0]

    def spray(ports, out, stop):
        forged = _forgeries(ports)
        sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        while not stop.is_set():
            for data, port in forged:
                sock.sendto(data, ("127.0.0.1", port))
                sent[0] += 1
            stop.wait(len(forged) / 1000.0)
        sock.close()

    out, stats = _fly_short_mission_under(tmp_path, spray, "--no-signing")
    print(f"{sent[0]} forged datagrams")
    assert stats["refused"] > 0 and stats["failsafe_uavs"] == []
    logs = {p.stem: p.read_text() for p in (out / "logs").glob("*.log")}
    for name in ("onboard_1", "onboard_2", "onboard_4", "gcs", "physics"):
        assert "refused" in logs[name], name


@pytest.mark.slow
def test_with_signing_forged_wrong_key_and_replayed_packets_are_all_dropped(tmp_path):
    """Signing on (the default), the suite's short version of ``slungload soak forge``: every
    kind of issue 13's forgeries unsigned and signed with a wrong key, and the fleet's own
    datagrams replayed to the ground station, through a flight of the short mission: each
    process counted exactly what was sent to it (less at most what the kernel dropped for a
    full socket buffer, reported), nothing reached the contract's checks, and every metric is
    the clean lockstep flight's."""
    from sitl_helpers import short_mission_file

    from slungload.forge_soak import soak_forge

    # x4: the 26.5 s flight lasts 6.6 s of wall time at least (lockstep never runs ahead of
    # it), the sender is done in 4 s of it
    summary = soak_forge(200, tmp_path / "soak", mission=str(short_mission_file(tmp_path)),
                         speed=4.0, window_s=4.0)
    kernel = summary["kernel_receive_buffer_drops"] or 0
    assert summary["returncode"] == 0 and summary["tracebacks"] == []
    assert summary["rounds"] == 200 and len(summary["kinds"]) >= 16
    assert summary["sent"]["replayed_frames"] > 200  # a forward datagram holds several
    for name, p in summary["per_process"].items():
        sent, counted = p["sent"], p["counted"]
        assert counted is not None, f"{name} wrote no signing line"
        assert sent[0] > 0 and sent[1] > 0, name
        for want, got in zip(sent, counted, strict=True):
            assert want - kernel <= got <= want, (name, sent, counted, kernel)
    assert summary["physics_refused_by_contract"] == 0
    assert summary["metrics"]["completed"] is True
    assert summary["metrics_differ"] == [], (summary["metrics"], summary["clean_metrics"])


def test_the_ground_station_keeps_stray_telemetry_out_of_its_streams(mission):
    """Signing off, values a fuzzer hits (the soak found them: a run judged failed on "tilt
    180 deg" from one stray ATTITUDE_QUATERNION): a sample stamped 0 mid-flight, a position
    100 m off the stream, a quaternion that is no rotation. The real stream goes on."""
    from slungload.processes.gcs_node import GroundStation

    link = transport.Link(0, src_system=contract.SYS_GCS, src_component=contract.COMP_GCS)
    try:
        gs = GroundStation(mission, link)
        gs._last_addr = ("127.0.0.1", 9)
        uav = mavlink.MAVLink(None, srcSystem=2, srcComponent=contract.COMP_AUTOPILOT)
        rx = mavlink.MAVLink(None)

        def position(t_ms, north):
            for m in rx.parse_buffer(uav.local_position_ned_encode(
                    t_ms, north, 5.0, -10.0, 0, 0, 0).pack(uav)):
                gs._dispatch(m)

        def attitude(t_ms, q):
            for m in rx.parse_buffer(uav.attitude_quaternion_encode(
                    t_ms, *q, 0.0, 0.0, 0.0).pack(uav)):
                gs._dispatch(m)

        for k in range(0, 3001, 20):  # 3 s of UAV 2 flying north at 1 m/s
            position(k, 5.0 + k * 1e-3)
            attitude(k, (1.0, 0.0, 0.0, 0.0))
        position(0, 80.0)  # stamped 0, mid-flight
        position(3020, 108.0)  # 100 m off where it was 20 ms ago
        attitude(3020, (0.001, 5.0, 0.0, 0.0))  # read as a 180 deg tilt
        attitude(0, (0.0, 1.0, 0.0, 0.0))  # a unit quaternion, but stamped 0: a 180 deg tilt
        assert gs.refusals.total == 3  # the fourth is no rotation: decoded to nothing
        position(3040, 8.04)
        assert gs.rec.pos[0][1][0] == pytest.approx(5.0)  # t = 0 as the real stream had it
        assert gs.rec.pos[3040][1][0] == pytest.approx(8.04)
        assert 3020 not in gs.rec.pos or np.isnan(gs.rec.pos[3020][1][0])
        assert gs.rec.quat[0][1][0] == pytest.approx(1.0)
    finally:
        link.close()


def test_the_ground_station_forwards_only_the_fleets_datagrams(mission):
    """A stranger's datagram goes no further than the ground station (with signing off a
    fuzzer's pause "from 250.190" reached another fleet's physics through the forward)."""
    from slungload.processes.gcs_node import GroundStation

    viewer = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    viewer.bind(("127.0.0.1", 0))
    viewer.settimeout(WAIT_S)
    link = transport.Link(0, src_system=contract.SYS_GCS, src_component=contract.COMP_GCS)
    senders = []
    try:
        gs = GroundStation(mission, link, forward=[viewer.getsockname()])
        for system, component in ((42, 1), (contract.SYS_PAYLOAD, contract.COMP_AUTOPILOT)):
            tx = _sender(system, component)
            senders.append(tx)
            tx.send(tx.mav.local_position_ned_encode(500, 5.0, 5.0, -8.0, 0, 0, 0),
                    ("127.0.0.1", link.port))
        deadline = time.monotonic() + WAIT_S
        while gs.link.received < 2:
            assert time.monotonic() < deadline, "the two datagrams never came"
            gs._pump(0.05)
        viewer.settimeout(0.5)
        seen = []  # what reached the viewer, the ground station's own heartbeats aside
        with pytest.raises(TimeoutError):
            while True:
                seen += [(m.get_srcSystem(), m.get_type())
                         for m in mavlink.MAVLink(None).parse_buffer(viewer.recv(65536))
                         if m.get_srcSystem() != contract.SYS_GCS]
        assert seen == [(contract.SYS_PAYLOAD, "LOCAL_POSITION_NED")]
    finally:
        for tx in senders:
            tx.close()
        link.close()
        viewer.close()


def test_a_restarted_onboard_takes_its_window_far_from_t0(mission):
    """An onboard restarted at t = 23 s has not flown yet (its step clock is unset) but hears
    the physics: the window the ground station re-sends (23 .. 28 s) is near its clock, not
    refused as "ahead" of t = 0."""
    node, link, sink = flying_onboard(mission)
    tx = _sender(1, contract.COMP_AUTOPILOT)
    gcs = _sender(contract.SYS_GCS, contract.COMP_GCS)
    try:
        node.started, node._last_t = False, -1.0
        node.buffer.clear()
        tx.send(contract.odometry(tx.mav, contract.VehicleTruth(23.0, *HOVER)),
                ("127.0.0.1", link.port))
        for k in range(46, 56):
            gcs.send(_waypoint(gcs, k * mission.mpc.dt_s, 1, (5.0, 5.0)), ("127.0.0.1", link.port))
        deadline = time.monotonic() + WAIT_S
        while not all(node.buffer.has(k) for k in range(46, 56)):
            assert time.monotonic() < deadline, f"window refused: {node.refusals.by_reason}"
            node._poll(0.05)
        assert node.refusals.total == 0
    finally:
        node.control.close()
        for ln in (tx, gcs, link):
            ln.close()
        sink.close()


def test_unsigned_a_forged_onboard_heartbeat_moves_no_live_onboard(mission):
    """Signing off (issue 13: forged HEARTBEATs "from 1..4.191" became the ground station's
    fleet): an onboard's address, once heard, is not moved by a heartbeat from elsewhere while
    the onboard lives; the contract's port displaces a stranger's; a silent one may move."""
    from mavlink_fleet.inbound import OnboardAddresses
    from slungload.processes.gcs_node import GroundStation

    book = OnboardAddresses(3.0, authenticated=False, contract_port=lambda i: 14600 + i)
    real, forger = ("127.0.0.1", 14602), ("127.0.0.1", 40000)
    assert book.heard(2, forger, 0.0)  # first heard, before the onboard: kept ...
    assert book.heard(2, real, 0.5) and book.address[2] == real  # ... until the contract's port
    assert not book.heard(2, forger, 1.0) and book.address[2] == real
    assert book.heard(2, real, 2.5) and not book.heard(2, forger, 5.0)  # alive: 2.5 s silent
    assert book.heard(2, ("10.0.0.9", 5555), 5.6)  # silent 3.1 s: restarted elsewhere
    assert OnboardAddresses(3.0, authenticated=True).heard(2, forger, 0.0)

    link = transport.Link(0, src_system=contract.SYS_GCS, src_component=contract.COMP_GCS)
    try:
        gs = GroundStation(mission, link, onboard_port=lambda i: 14600 + i)
        rx = mavlink.MAVLink(None)

        def beat(addr, state):
            mav = mavlink.MAVLink(None, srcSystem=2, srcComponent=contract.COMP_ONBOARD)
            gs._last_addr = addr
            for m in rx.parse_buffer(contract.heartbeat(
                    mav, mavlink.MAV_TYPE_ONBOARD_CONTROLLER, mavlink.MAV_AUTOPILOT_INVALID,
                    state=state).pack(mav)):
                gs._dispatch(m)

        beat(real, mavlink.MAV_STATE_STANDBY)
        assert gs.onboard[2] == real and 2 in gs.ready
        gs.flying, gs.started = True, {2}
        beat(forger, mavlink.MAV_STATE_STANDBY)  # "restarted": would be re-armed at the forger
        assert gs.onboard[2] == real and gs.started == {2} and 2 not in gs.rejoining
        assert gs.refusals.total == 1
    finally:
        link.close()


def test_an_autopilot_state_with_nan_or_no_rotation_is_refused(mission):
    """The onboard's real-autopilot path: LOCAL_POSITION_NED with a NaN velocity, and an
    ATTITUDE_QUATERNION that is no rotation, never become its state; the finite one does.
    Real MAVLink bytes from UAV 1's autopilot (1.1), parsed as the autopilot link parses them."""
    from slungload.processes.autopilot_link import AutopilotLink

    node, link, sink = flying_onboard(mission)
    ap = mavlink.MAVLink(None, srcSystem=1, srcComponent=contract.COMP_AUTOPILOT)
    # its clock on the mission's first (SYSTEM_TIME: booted at the mission clock's 0)
    frames = [ap.system_time_encode(contract.MISSION_EPOCH_UNIX_S * 10**6, 0),
              ap.attitude_quaternion_encode(100, 0.0, 3.0, 0.0, 0.0, 0, 0, 0, [0.0] * 4),
              ap.local_position_ned_encode(100, 5.0, 5.0, -10.0, math.nan, 0.0, 0.0),
              ap.local_position_ned_encode(110, 5.0, 5.0, -10.0, 0.5, 0.0, 0.0)]
    parsed = mavlink.MAVLink(None).parse_buffer(b"".join(f.pack(ap) for f in frames))

    class _Conn:  # the autopilot's bytes, already read from its port
        def __init__(self, msgs):
            self.msgs = list(msgs)

        def recv_msg(self):
            return self.msgs.pop(0) if self.msgs else None

    try:
        node.autopilot = AutopilotLink(_Conn(parsed), 1, altitude_m=10.0)
        newest = node._poll_autopilot()
        assert node.bad_states == 2
        assert newest is not None and newest.time_s == pytest.approx(0.11)
        assert np.allclose(newest.velocity_ned_m_s, [0.5, 0.0, 0.0])
        assert node._ap_quat is None  # the non-rotation was not taken as the attitude
    finally:
        node.autopilot = None
        node.control.close()
        link.close()
        sink.close()
