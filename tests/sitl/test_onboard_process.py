"""The onboard process's step logic, driven by real MAVLink bytes over loopback UDP."""

from __future__ import annotations

import os
import select
import socket
import threading
import time

import numpy as np
import pytest

os.environ.setdefault("MAVLINK20", "1")

from mavlink_fleet import contract, transport  # noqa: E402
from slungload.mission import load_mission  # noqa: E402
from slungload.processes.onboard_node import OnboardNode  # noqa: E402

WAIT_S = 60.0  # deadline of every wait below (a busy host is slow, never this slow)


def _rx_queue_bytes(port: int) -> int | None:
    """Bytes queued in the 127.0.0.1 UDP socket bound to ``port`` (Linux /proc/net/udp), None
    where that cannot be read."""
    try:
        with open("/proc/net/udp") as f:
            lines = f.read().splitlines()[1:]
    except OSError:
        return None
    for line in lines:
        local, _, _, queues = line.split()[1:5]
        if local == f"0100007F:{port:04X}":
            return int(queues.split(":")[1], 16)
    return None


@pytest.fixture()
def rig():
    """An armed, started onboard of UAV 1 (free-running: the MPC solves in the background)
    with way-points for 20 s, a physics-side socket that receives its motor commands, a sender
    of ODOMETRY that returns once its states are queued at the onboard, and a step on the
    newest state."""
    mission = load_mission("paper-obstacles")
    physics = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    physics.bind(("127.0.0.1", 0))
    physics.settimeout(2.0)
    link = transport.Link(0, src_system=1, src_component=contract.COMP_ONBOARD)
    node = OnboardNode(1, link, mpc=mission.mpc, inner=mission.inner,
                       vehicle=mission.world.vehicle, gravity_m_s2=mission.world.gravity_m_s2,
                       altitude_m=10.0, physics_addr=physics.getsockname(),
                       gcs_addr=physics.getsockname(), lockstep=False)
    node.armed = node.started = True
    for k in range(41):
        node.buffer.put(k * mission.mpc.dt_s, np.array([0.5 * k, 0.0]))
    tx = transport.Link(0, src_system=1, src_component=contract.COMP_AUTOPILOT)
    rx = contract.mavlink.MAVLink(None)

    def send_state(t: float, truth: contract.VehicleTruth | None = None) -> None:
        """Send the state of time t (hover at 10 m, or ``truth``); return once it waits in the
        onboard's socket (loopback UDP is handed over by the kernel, on a busy host not always
        before send returns). Only the test thread reads that socket, so its queue grows by
        exactly this datagram."""
        truth = truth or contract.VehicleTruth(t, np.array([0.0, 0.0, -10.0]), np.zeros(3),
                                               np.array([1.0, 0.0, 0.0, 0.0]), np.zeros(3))
        before = _rx_queue_bytes(link.port)
        tx.send(contract.odometry(tx.mav, truth), ("127.0.0.1", link.port))
        if before is None:  # no /proc/net/udp: wait until the socket is readable at least
            select.select([link.sock], [], [], WAIT_S)
            return
        deadline = time.monotonic() + WAIT_S
        while (now := _rx_queue_bytes(link.port)) is not None and now <= before:
            assert time.monotonic() < deadline, "the state never reached the onboard's socket"
            time.sleep(0.001)

    def poll_newest():
        """The newest of the states waiting (all of them are read)."""
        s = node._poll(WAIT_S)
        assert s is not None
        return s

    def commands(n: int) -> list[float]:
        """Times of the motor commands the physics received since the last call: once ``n``
        have come (or WAIT_S passed), and any others already there."""
        out = []
        deadline = time.monotonic() + WAIT_S
        while True:
            wait_s = deadline - time.monotonic() if len(out) < n else 0.05
            if wait_s <= 0:
                return out
            physics.settimeout(wait_s)
            try:
                data = physics.recv(65536)
            except TimeoutError:
                return out
            for m in rx.parse_buffer(data) or []:
                if m.get_type() == "HIL_ACTUATOR_CONTROLS":
                    out.append(m.time_usec * 1e-6)

    def step_newest() -> None:
        node._step(poll_newest())
        assert node.worker.wait(WAIT_S)  # the outer step (if one was due) solved in the background

    yield node, send_state, step_newest, commands, poll_newest
    node.worker.close()
    link.close()
    tx.close()
    physics.close()


def test_an_outer_instant_the_onboard_never_saw_still_runs_the_mpc(rig):
    """Free-running, an onboard that fell behind takes only the newest state: when the state of the
    outer instant t = 0.5 s was skipped, the MPC runs at the first state after it."""
    node, send_state, step_newest, _, _ = rig
    send_state(0.0)
    step_newest()
    assert node.outer.last.time_s == pytest.approx(0.0)
    send_state(0.49)
    step_newest()
    send_state(0.50)  # two states waiting: the newest (0.51) is taken, 0.50 is never stepped
    send_state(0.51)
    step_newest()
    assert node.outer.last.time_s == pytest.approx(0.51)
    assert node.control.last_outer_k == 1
    send_state(0.52)
    step_newest()
    assert node.outer.last.time_s == pytest.approx(0.51)  # once per instant


def test_free_running_onboard_answers_the_outer_instant_and_every_state(rig):
    node, send_state, step_newest, commands, _ = rig
    times = [0.0, 0.01, 0.02, 0.49, 0.5, 0.51]
    for t in times:
        send_state(t)
        step_newest()
    assert commands(len(times)) == pytest.approx(times)
    assert node.control.last_outer_k == 1


def test_free_running_onboard_answers_states_while_its_mpc_solves(rig):
    """The solve runs in the background: with a solve held until the test lets it go, the
    states of the next inner steps are answered before the solve is done, and its input
    applies after."""
    node, send_state, step_newest, commands, poll_newest = rig
    send_state(0.0)
    step_newest()
    assert commands(1) == pytest.approx([0.0])
    solve = node.outer.outer_step
    release = threading.Event()

    def slow_solve(*args):
        assert release.wait(WAIT_S), "the test never let the solve finish"
        return solve(*args)

    node.outer.outer_step = slow_solve
    ramp_before = node.outer.ramp
    send_state(0.5)  # the outer instant: answered, then the solve starts
    node._step(poll_newest())
    answered_while_busy = []
    try:
        for t in (0.51, 0.52, 0.53):
            send_state(t)
            node._step(poll_newest())
            answered_while_busy.append(node.worker.busy)
        assert commands(4) == pytest.approx([0.5, 0.51, 0.52, 0.53])
        assert all(answered_while_busy)
        assert node.outer.ramp is ramp_before  # u_1 not applied yet
    finally:
        release.set()
    assert node.worker.wait(WAIT_S)
    assert node.outer.ramp[0] == pytest.approx(0.5)  # the new ramp starts at its instant
    assert [r.time_s for r in node.worker.results()][-1] == pytest.approx(0.5)


def test_nan_and_non_unit_states_are_refused_counted_and_never_reach_the_integrators(rig):
    """States with NaN velocity, an infinite position, a quaternion of norm 2 or a NaN body rate
    are dropped at the socket and counted; the valid state after them is flown, its motor
    commands and the inner loop's integrators finite; a refused state gets no answer."""
    node, send_state, step_newest, commands, poll_newest = rig
    send_state(0.0)
    step_newest()
    assert commands(1) == pytest.approx([0.0])
    hover = dict(position_ned_m=np.array([0.0, 0.0, -10.0]), velocity_ned_m_s=np.zeros(3),
                 quat_wxyz=np.array([1.0, 0.0, 0.0, 0.0]), rate_frd_rad_s=np.zeros(3))
    bad = [dict(hover, velocity_ned_m_s=np.array([np.nan, 0.0, 0.0])),
           dict(hover, position_ned_m=np.array([0.0, np.inf, -10.0])),
           dict(hover, quat_wxyz=np.array([2.0, 0.0, 0.0, 0.0])),
           dict(hover, rate_frd_rad_s=np.array([0.0, 0.0, np.nan]))]
    for j, fields in enumerate(bad):  # stamped later than the good one: still never taken
        send_state(0.5 + j, contract.VehicleTruth(0.5 + j, **fields))
    send_state(0.01)
    s = poll_newest()
    assert s.time_s == pytest.approx(0.01)
    assert node.bad_states == len(bad)
    node._step(s)
    assert node.worker.wait(WAIT_S)
    assert commands(1) == pytest.approx([0.01])  # the good one answered, no bad one
    inner = node.control.inner
    assert np.isfinite(inner.vel_int).all() and np.isfinite(inner.alt_int).all()
    assert np.isfinite(node._last_cmd).all()
