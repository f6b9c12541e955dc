"""Hypothesis over the receive paths: arbitrary valid-CRC MAVLink 2 messages (any type of the
dialect, any field values: NaN, inf, huge, 2^32 - 1 stamps, any bytes in names) packed by
pymavlink and parsed as a Link parses a datagram. No exception escapes; a message from a sender
the contract does not name changes nothing."""

from __future__ import annotations

import math
import os

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

os.environ.setdefault("MAVLINK20", "1")

from sitl_helpers import flying_onboard  # noqa: E402

from mavlink_fleet import contract, transport  # noqa: E402
from mavlink_fleet.codec import parse_datagram  # noqa: E402
from mavlink_fleet.contract import mavlink  # noqa: E402
from slungload.mission import load_mission  # noqa: E402

CLASSES = sorted(mavlink.mavlink_map.values(), key=lambda c: c.id)
_INT_BITS = {"int8_t": (8, True), "uint8_t": (8, False), "int16_t": (16, True),
             "uint16_t": (16, False), "int32_t": (32, True), "uint32_t": (32, False),
             "int64_t": (64, True), "uint64_t": (64, False), "uint8_t_mavlink_version": (8, False)}
_FLOATS = st.one_of(st.sampled_from([math.nan, math.inf, -math.inf, 0.0, 1e30, -1e30, 3.4e38,
                                     1.0, 0.5]),
                    st.floats(width=32, allow_nan=True, allow_infinity=True))


def _scalar(ftype: str):
    if ftype in ("float", "double"):
        return _FLOATS
    if ftype == "char":
        return st.binary(max_size=1)
    bits, signed = _INT_BITS[ftype]
    lo, hi = (-(1 << (bits - 1)), (1 << (bits - 1)) - 1) if signed else (0, (1 << bits) - 1)
    return st.one_of(st.sampled_from([lo, hi, 0, 1]), st.integers(lo, hi))


# the messages the receivers act on, drawn half the time, with their addressing fields mostly
# the receivers' own (a uniform draw would almost never address UAV 1 with a known command)
HANDLED = [mavlink.MAVLink_odometry_message, mavlink.MAVLink_set_position_target_local_ned_message,
           mavlink.MAVLink_command_long_message, mavlink.MAVLink_hil_actuator_controls_message,
           mavlink.MAVLink_param_set_message, mavlink.MAVLink_heartbeat_message,
           # what a ground station asks the vehicles (issue 14)
           mavlink.MAVLink_param_request_list_message, mavlink.MAVLink_param_request_read_message,
           mavlink.MAVLink_mission_request_list_message]
_AIMED = {
    "target_system": st.sampled_from([1, 0, contract.SYS_PAYLOAD, 2]),
    "target_component": st.sampled_from([contract.COMP_ONBOARD, 0, 1]),
    "command": st.sampled_from([mavlink.MAV_CMD_COMPONENT_ARM_DISARM, mavlink.MAV_CMD_MISSION_START,
                                mavlink.MAV_CMD_DO_PAUSE_CONTINUE, contract.CMD_TRIGGER_GUST,
                                mavlink.MAV_CMD_SET_MESSAGE_INTERVAL,
                                mavlink.MAV_CMD_REQUEST_MESSAGE, mavlink.MAV_CMD_DO_SET_MODE,
                                mavlink.MAV_CMD_REQUEST_AUTOPILOT_CAPABILITIES,
                                mavlink.MAV_CMD_GET_HOME_POSITION]),
    "type_mask": st.just(contract.WAYPOINT_TYPE_MASK),
    "param_id": st.sampled_from([contract.PARAM_TURBULENCE.encode(), b"FS_HOLD_S",
                                 b"FS_LAND_ALT"]),
    "time_usec": st.sampled_from([0, 10_000, 2**63 - 1, 2**64 - 1]),
}


@st.composite
def messages(draw, sources):
    """(packed bytes) of a random message of the dialect from one of ``sources``."""
    aimed = draw(st.booleans())
    cls = draw(st.sampled_from(HANDLED if aimed else CLASSES))
    values = []
    for name, ftype, n in zip(cls.fieldnames, cls.fieldtypes, cls.array_lengths, strict=True):
        if aimed and name in _AIMED and draw(st.integers(0, 3)):
            values.append(draw(_AIMED[name]))
        elif ftype == "char":
            values.append(draw(st.binary(max_size=max(n, 1))))
        elif n:
            values.append(draw(st.lists(_scalar(ftype), min_size=n, max_size=n)))
        else:
            values.append(draw(_scalar(ftype)))
    system, component = draw(sources)
    mav = mavlink.MAVLink(None, srcSystem=system, srcComponent=component)
    try:
        return cls(*values).pack(mav)
    except Exception:  # a value pymavlink itself cannot pack (e.g. a char array too long)
        from hypothesis import assume

        assume(False)


def _parsed(data: bytes) -> list:
    """What Link.poll hands on for one datagram."""
    msgs = parse_datagram(data)
    if msgs is None:
        rx = mavlink.MAVLink(None)
        rx.robust_parsing = True
        msgs = rx.parse_buffer(data) or []
    return [m for m in msgs if m.get_type() != "BAD_DATA"]


STRANGERS = st.tuples(st.integers(0, 255), st.integers(0, 255)).filter(
    lambda s: s not in ((contract.SYS_GCS, contract.COMP_GCS), (1, contract.COMP_AUTOPILOT)))


@pytest.fixture(scope="module")
def onboard():
    node, link, sink = flying_onboard(load_mission("paper-obstacles"))
    yield node
    node.control.close()
    link.close()
    sink.close()


def _onboard_state(node) -> tuple:
    return (node.armed, node.started, node.done, node.mission_t0, node._last_t,
            node.state_window.newest_s, node.buffer.window(0.0).tobytes(),
            node.control.holding(0), node.failsafe.mode)


@settings(max_examples=500, deadline=None, suppress_health_check=[HealthCheck.too_slow,
                                                                   HealthCheck.function_scoped_fixture])
@given(data=messages(STRANGERS))
def test_an_onboard_takes_nothing_from_a_stranger(onboard, data):
    before = _onboard_state(onboard)
    for msg in _parsed(data):
        assert onboard._handle(msg) is None
    assert _onboard_state(onboard) == before


@settings(max_examples=500, deadline=None, suppress_health_check=[HealthCheck.too_slow,
                                                                   HealthCheck.function_scoped_fixture])
@given(data=messages(st.sampled_from([(contract.SYS_GCS, contract.COMP_GCS),
                                      (1, contract.COMP_AUTOPILOT)])))
def test_an_onboard_survives_anything_its_peers_could_send(onboard, data):
    """From the very sources it listens to, any message and any values: no exception, and
    whatever it takes is finite (a state, a way-point)."""
    for msg in _parsed(data):
        s = onboard._handle(msg)
        if s is not None:
            assert all(np.isfinite(v).all() for v in (s.position_ned_m, s.velocity_ned_m_s,
                                                       s.quat_wxyz, s.rate_frd_rad_s))
    if not onboard.buffer.empty:  # (a pause from the ground station empties it: it holds)
        assert np.isfinite(onboard.buffer.window(max(onboard._last_t, 0.0))).all()
    else:
        assert onboard.control.holding(0)
    # each example from the same flying onboard: a disarm, a start or a pause may have come
    onboard.armed = onboard.started = True
    onboard.done = False
    if onboard.failsafe.resume():
        onboard.control.hold_position(0, None)
    if onboard.buffer.empty:
        for k in range(41):
            onboard.buffer.put(k * onboard.mpc.dt_s, np.array([5.0 + 0.2 * k, 5.0]))


@pytest.fixture(scope="module")
def physics():
    from slungload.processes.physics_node import PhysicsNode
    from slungload.runner import make_world

    mission = load_mission("paper-obstacles")
    link = transport.Link(0, src_system=1, src_component=1)
    node = PhysicsNode(make_world(mission), link, onboard_addrs=[("127.0.0.1", 9)] * 4,
                       gcs_addr=None)
    yield node
    link.close()


PHYSICS_STRANGERS = st.tuples(st.integers(0, 255), st.integers(0, 255)).filter(
    lambda s: not (s[1] == contract.COMP_ONBOARD and 1 <= s[0] <= 4)
    and s not in ((contract.SYS_GCS, contract.COMP_GCS), (contract.SYS_GCS, contract.COMP_WEB)))


@settings(max_examples=500, deadline=None, suppress_health_check=[HealthCheck.too_slow,
                                                                   HealthCheck.function_scoped_fixture])
@given(data=messages(PHYSICS_STRANGERS))
def test_the_physics_takes_nothing_from_a_stranger(physics, data):
    before = (physics._cmd.tobytes(), physics._cmd_time.tobytes(), physics.paused,
              physics.world.atmosphere.config, physics.failsafe_params)
    link = physics.link
    msgs = _parsed(data)
    link.poll = lambda timeout_s=0.0: [(m, ("127.0.0.1", 9), data) for m in msgs]
    try:
        physics._receive(0.0)
    finally:
        del link.poll
    assert (physics._cmd.tobytes(), physics._cmd_time.tobytes(), physics.paused,
            physics.world.atmosphere.config, physics.failsafe_params) == before
