"""mavlink_fleet.events: every telemetry fact the ground station, the web view and the replay
use, decoded from real MAVLink 2 bytes (packed by the senders' encoders, parsed back by
mavlink_fleet.codec and by pymavlink); and no message, whatever its values, makes ``decode``
raise or yield a non-finite number."""

from __future__ import annotations

import dataclasses
import enum
import math
import os

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

os.environ.setdefault("MAVLINK20", "1")

from common.mpc_status import MpcStatus  # noqa: E402
from mavlink_fleet import codec, contract, events, transport  # noqa: E402
from mavlink_fleet.contract import mavlink  # noqa: E402
from slungload.mission import load_mission  # noqa: E402
from slungload.processes.gcs_node import GroundStation  # noqa: E402
from web.frame import SceneInfo  # noqa: E402
from web.state import LiveState  # noqa: E402

M = 4
ONBOARD, AUTOPILOT = contract.COMP_ONBOARD, contract.COMP_AUTOPILOT
PHYSICS = (contract.SYS_PAYLOAD, AUTOPILOT)
GCS = (contract.SYS_GCS, contract.COMP_GCS)
ENC = mavlink.MAVLink(None)  # builds message objects; the source ids are set when packing


def _packed(msg, system: int, component: int) -> bytes:
    """``msg`` (a pymavlink message or a codec Outgoing) as system.component would send it."""
    return msg.pack(mavlink.MAVLink(None, srcSystem=system, srcComponent=component))


def _received(msg, system: int, component: int) -> list:
    """The message as each receiver parses it: pymavlink, and mavlink_fleet.codec when its
    fast path takes the message."""
    data = _packed(msg, system, component)
    out = [mavlink.MAVLink(None).parse_buffer(data)[0]]
    fast = codec.parse_datagram(data)
    if fast is not None:
        out += fast
    return out


def decoded(msg, system: int, component: int, n_uavs: int = M):
    """The event of ``msg`` sent by system.component; both parsers must give the same one."""
    got = [events.decode(r, n_uavs) for r in _received(msg, system, component)]
    assert all(g == got[0] for g in got), got
    return got[0]


def _finite_throughout(value) -> bool:
    if isinstance(value, enum.Enum | str | bool):
        return True
    if isinstance(value, int | float):
        return math.isfinite(value)
    if isinstance(value, tuple):
        return all(_finite_throughout(v) for v in value)
    if dataclasses.is_dataclass(value):
        return all(_finite_throughout(getattr(value, f.name)) for f in dataclasses.fields(value))
    return False  # an event holds nothing else (no arrays, no bytes)


# -- each event from a good message ----------------------------------------------------------
def test_heartbeats_of_the_fleet():
    beat = contract.heartbeat(ENC, mavlink.MAV_TYPE_ONBOARD_CONTROLLER,
                              mavlink.MAV_AUTOPILOT_INVALID, state=mavlink.MAV_STATE_STANDBY)
    ev = decoded(beat, 2, ONBOARD)
    assert ev == events.Heartbeat(2, ONBOARD, mavlink.MAV_TYPE_ONBOARD_CONTROLLER, 0,
                                  mavlink.MAV_STATE_STANDBY)
    assert ev.ready
    booting = contract.heartbeat(ENC, mavlink.MAV_TYPE_GENERIC, mavlink.MAV_AUTOPILOT_INVALID,
                                 base_mode=4, state=mavlink.MAV_STATE_BOOT)
    ev = decoded(booting, *PHYSICS)
    assert ev == events.Heartbeat(100, AUTOPILOT, mavlink.MAV_TYPE_GENERIC, 4,
                                  mavlink.MAV_STATE_BOOT)
    assert not ev.ready
    quad = contract.heartbeat(ENC, mavlink.MAV_TYPE_QUADROTOR, mavlink.MAV_AUTOPILOT_GENERIC)
    assert decoded(quad, 3, AUTOPILOT) == events.Heartbeat(
        3, AUTOPILOT, mavlink.MAV_TYPE_QUADROTOR, 0, mavlink.MAV_STATE_ACTIVE)
    # the ground station beats as a GCS (its onboards' failsafes watch it)
    gcs = contract.heartbeat(ENC, mavlink.MAV_TYPE_GCS, mavlink.MAV_AUTOPILOT_INVALID)
    assert decoded(gcs, *GCS) == events.Heartbeat(*GCS, mavlink.MAV_TYPE_GCS, 0,
                                                  mavlink.MAV_STATE_ACTIVE)
    # not a fleet process: something else at the GCS's id, the web view, a QGroundControl
    assert decoded(quad, *GCS) is None
    assert decoded(quad, contract.SYS_GCS, 191) is None
    assert decoded(quad, contract.SYS_GCS, 0) is None


def test_command_acks_of_the_onboards_and_the_physics():
    ack = ENC.command_ack_encode(mavlink.MAV_CMD_MISSION_START, mavlink.MAV_RESULT_ACCEPTED,
                                 0, 0, contract.SYS_GCS, contract.COMP_GCS)
    assert decoded(ack, 1, ONBOARD) == events.CommandAck(
        1, ONBOARD, mavlink.MAV_CMD_MISSION_START, mavlink.MAV_RESULT_ACCEPTED)
    gust = ENC.command_ack_encode(contract.CMD_TRIGGER_GUST, mavlink.MAV_RESULT_DENIED, 0, 0,
                                  contract.SYS_GCS, 191)
    assert decoded(gust, *PHYSICS) == events.CommandAck(
        100, AUTOPILOT, contract.CMD_TRIGGER_GUST, mavlink.MAV_RESULT_DENIED)
    assert decoded(ack, M + 1, ONBOARD) is None  # no such UAV: it must not count as started
    assert decoded(ack, 0, ONBOARD) is None
    assert decoded(ack, 2, AUTOPILOT) is None


def test_positions_of_the_payload_and_of_each_uav():
    p, v = np.array([10.5, -3.25, -12.0]), np.array([1.0, 2.0, 3.0])
    assert decoded(contract.local_position(ENC, 12.34, p, v), *PHYSICS) == \
        events.PayloadPosition(12340, (10.5, -3.25, -12.0))
    assert decoded(contract.local_position(ENC, 0.02, p, v), 2, AUTOPILOT) == \
        events.VehiclePosition(2, 20, (10.5, -3.25, -12.0))
    latest = contract.local_position(ENC, (2**32 - 1) * 1e-3, p, v)  # the last uint32 ms
    assert decoded(latest, M, AUTOPILOT).time_ms == 2**32 - 1


def test_attitude_as_sent():
    q = np.array([0.5, -0.5, 0.5, 0.5])
    ev = decoded(contract.attitude_quaternion(ENC, 1.5, q, np.zeros(3)), 4, AUTOPILOT)
    assert ev == events.VehicleAttitude(4, 1500, (0.5, -0.5, 0.5, 0.5))


def test_named_values_of_the_physics():
    def named(name, value, source=PHYSICS):
        return decoded(contract.named_float(ENC, 3.0, name, value), *source)

    assert named(contract.tension_name(3), 7.25) == events.WireTension(3, 3000, 7.25)
    assert named("tens1", -0.5) == events.WireTension(1, 3000, -0.5)  # as the physics has it
    assert named(contract.NAME_TURBULENCE, 4.5) == events.Turbulence(3000, 4.5)
    assert named(contract.NAME_LATE_COMMANDS, 17.0) == events.LateCommands(3000, 17)
    # the same names from another source are not the physics'
    assert named("tens3", 7.25, (3, ONBOARD)) is None
    assert named("tens3", 7.25, (contract.SYS_PAYLOAD, ONBOARD)) is None
    assert named(contract.NAME_LATE_COMMANDS, 999.0, (3, ONBOARD)) is None


def test_slack_times_of_the_physics():
    """"slack<i>": wire i's slack time since the physics' t = 0, never more than that time."""
    def named(name, value, t_s=3.0, source=PHYSICS):
        return decoded(contract.named_float(ENC, t_s, name, value), *source)

    assert named(contract.slack_name(2), 1.25) == events.WireSlackTime(2, 3000, 1.25)
    assert named("slack4", 0.0) == events.WireSlackTime(4, 3000, 0.0)
    assert named("slack1", 3.0) == events.WireSlackTime(1, 3000, 3.0)  # slack from t = 0
    # the float32 of a count equal to the time can be above it (0.10 ms at 3600.006 s): taken
    assert float(np.float32(3600.006)) > 3600.006
    assert named("slack1", 3600.006, t_s=3600.006) is not None
    for value in (3.01, -0.001, math.nan, math.inf):
        assert named("slack1", value) is None, value
    for name in ("slack0", "slack5", "slackX", "slack01"):
        assert named(name, 1.0) is None, name
    assert named("slack3", 1.0, source=(3, ONBOARD)) is None
    assert named("slack3", 1.0, source=(3, AUTOPILOT)) is None


def test_named_values_of_the_onboards():
    status = contract.named_float(ENC, 2.5, contract.NAME_MPC_STATUS, float(MpcStatus.SOFT))
    assert decoded(status, 2, ONBOARD) == events.MpcStatusReport(2, 2500, MpcStatus.SOFT)
    solve = contract.named_float(ENC, 2.5, contract.NAME_MPC_SOLVE_MS, 12.5)
    assert decoded(solve, 2, ONBOARD) == events.MpcSolveTime(2, 2500, 12.5)
    assert decoded(status, 2, AUTOPILOT) is None
    assert decoded(status, *PHYSICS) is None
    assert decoded(status, M + 1, ONBOARD) is None
    for code in (3.0, 0.5, -1.0, math.nan, math.inf):
        bad = contract.named_float(ENC, 2.5, contract.NAME_MPC_STATUS, code)
        assert decoded(bad, 2, ONBOARD) is None, code


def test_mpc_prediction():
    pts = np.arange(22, dtype=float).reshape(11, 2) * 0.5
    msg = contract.mpc_prediction(ENC, 4.0, 3, pts)
    ev = decoded(msg, 3, ONBOARD)
    assert ev == events.MpcPrediction(3, 4_000_000, tuple(map(tuple, pts.tolist())))
    assert decoded(msg, 2, ONBOARD) is None  # array_id names UAV 3, the sender is UAV 2
    assert decoded(msg, 3, AUTOPILOT) is None
    other = ENC.debug_float_array_encode(0, b"other", 3, [0.0] * 58)
    assert decoded(other, 3, ONBOARD) is None
    half = [1.0, math.nan, 2.0, 3.0] + [math.nan] * 54  # a pair with a NaN is padding
    ev = decoded(ENC.debug_float_array_encode(0, b"mpc_nom", 1, half), 1, ONBOARD)
    assert ev.nominal_ne_m == ((2.0, 3.0),)


def test_waypoints_from_the_ground_station():
    wp = contract.waypoint(ENC, 6.5, 2, np.array([40.25, -2.5]), 10.0)
    assert decoded(wp, *GCS) == events.WaypointSent(2, 6500, (40.25, -2.5))
    assert decoded(wp, contract.SYS_GCS, 191) is None  # the web view sends no way-points
    assert decoded(wp, 2, ONBOARD) is None
    for target in (0, M + 1):
        assert decoded(contract.waypoint(ENC, 6.5, target, np.zeros(2), 10.0), *GCS) is None
    velocity = contract.velocity_setpoint(ENC, 6.5, 2, ONBOARD, np.ones(2), 0.0)
    assert decoded(velocity, *GCS) is None  # not the way-point type mask
    to_autopilot = ENC.set_position_target_local_ned_encode(
        6500, 2, AUTOPILOT, mavlink.MAV_FRAME_LOCAL_NED, contract.WAYPOINT_TYPE_MASK,
        1.0, 2.0, -10.0, 0, 0, 0, 0, 0, 0, 0, 0)
    assert decoded(to_autopilot, *GCS) is None
    nan_wp = contract.waypoint(ENC, 6.5, 2, np.array([math.nan, 0.0]), 10.0)
    assert decoded(nan_wp, *GCS) is None


@pytest.mark.parametrize(("text", "want"), [
    (b"mission: flying", ("flying", "")),
    (b"mission: failed: UAV 2 entered zone 1", ("failed", "UAV 2 entered zone 1")),
    (b"mission:completed", ("completed", "")),
    (b"hello", None), (b" mission: flying", None), (b"\xff\xfe", None)])
def test_mission_status(text, want):
    msg = ENC.statustext_encode(mavlink.MAV_SEVERITY_INFO, text)
    ev = decoded(msg, *GCS)
    assert ev == (None if want is None else events.MissionStatus(*want))
    assert decoded(msg, contract.SYS_GCS, 191) is None
    assert decoded(msg, *PHYSICS) is None


def test_param_value_of_the_physics():
    msg = ENC.param_value_encode(contract.PARAM_TURBULENCE.encode(), 4.5,
                                 mavlink.MAV_PARAM_TYPE_REAL32, 1, 0)
    assert decoded(msg, *PHYSICS) == events.ParamValue(contract.PARAM_TURBULENCE, 4.5)
    assert decoded(msg, 2, ONBOARD) is None
    for value in (-1.0, math.nan, math.inf):
        bad = ENC.param_value_encode(contract.PARAM_TURBULENCE.encode(), value,
                                     mavlink.MAV_PARAM_TYPE_REAL32, 1, 0)
        assert decoded(bad, *PHYSICS) is None
    other = ENC.param_value_encode(b"SYSID_THISMAV", 1.0, mavlink.MAV_PARAM_TYPE_REAL32, 1, 0)
    assert decoded(other, *PHYSICS) is None


# -- the guards ------------------------------------------------------------------------------
@pytest.mark.parametrize("name", ["tensX", "tens0", "tens99", "tens5", "tens01", "tens",
                                  "tens-1", "Tens1", "tens1 "])
def test_a_name_that_is_not_a_wire_of_four(name):
    assert decoded(contract.named_float(ENC, 1.0, name, 2.0), *PHYSICS) is None


@pytest.mark.parametrize("system", [0, M + 1, 99, 101, 254, 255])
def test_a_uav_outside_the_fleet(system):
    p = np.zeros(3)
    for msg, comp in ((contract.local_position(ENC, 1.0, p, p), AUTOPILOT),
                      (contract.attitude_quaternion(ENC, 1.0, np.array([1.0, 0, 0, 0]), p),
                       AUTOPILOT),
                      (contract.heartbeat(ENC, mavlink.MAV_TYPE_QUADROTOR, 0), AUTOPILOT),
                      (contract.heartbeat(ENC, mavlink.MAV_TYPE_ONBOARD_CONTROLLER, 0), ONBOARD),
                      (contract.named_float(ENC, 1.0, contract.NAME_MPC_STATUS, 0.0), ONBOARD),
                      (contract.mpc_prediction(ENC, 1.0, system, np.zeros((11, 2))), ONBOARD)):
        assert decoded(msg, system, comp) is None, _received(msg, system, comp)[0]


def test_the_fleet_size_is_the_callers():
    msg = contract.local_position(ENC, 1.0, np.zeros(3), np.zeros(3))
    assert decoded(msg, 6, AUTOPILOT, n_uavs=6) == events.VehiclePosition(6, 1000, (0.0,) * 3)
    assert decoded(msg, 6, AUTOPILOT, n_uavs=5) is None


@pytest.mark.parametrize("q", [(0.0, 0.0, 0.0, 0.0), (math.nan, 0.0, 0.0, 1.0),
                               (1.0, math.inf, 0.0, 0.0), (1e-7, 0.0, 0.0, 0.0),
                               (0.001, 5.0, 0.0, 0.0), (0.9, 0.0, 0.0, 0.0)])
def test_a_quaternion_that_is_no_rotation(q):
    msg = contract.attitude_quaternion(ENC, 1.0, np.array(q), np.zeros(3))
    assert decoded(msg, 1, AUTOPILOT) is None


@pytest.mark.parametrize(("name", "value"), [
    ("tens2", math.nan), ("tens2", math.inf), (contract.NAME_TURBULENCE, -0.5),
    (contract.NAME_TURBULENCE, math.nan), (contract.NAME_LATE_COMMANDS, -5.0),
    (contract.NAME_LATE_COMMANDS, math.nan), (contract.NAME_LATE_COMMANDS, -math.inf)])
def test_a_named_value_out_of_range(name, value):
    assert decoded(contract.named_float(ENC, 1.0, name, value), *PHYSICS) is None
    assert decoded(contract.named_float(ENC, 1.0, contract.NAME_MPC_SOLVE_MS, -1.0),
                   1, ONBOARD) is None


def test_fields_a_parser_never_gives_are_refused_not_raised():
    """Message objects built by hand (a test, another parser, an older pymavlink): bytes names,
    bad bytes, huge or negative integers, floats in integer fields, None."""
    def named(name, value=2.0, t=1000):
        msg = ENC.named_value_float_encode(0, b"x", 0.0)
        msg.name, msg.value, msg.time_boot_ms = name, value, t
        msg._header = mavlink.MAVLink_header(msg.id, srcSystem=100, srcComponent=1)
        return events.decode(msg, M)

    assert named(b"tens2\x00\x00") == events.WireTension(2, 1000, 2.0)  # bytes are decoded
    assert named("tens2\x00junk") == events.WireTension(2, 1000, 2.0)
    assert named(b"tens\xff\xfe") is None  # not UTF-8 either: no UnicodeDecodeError
    assert named("tens" + "1" * 5000) is None  # int() is never asked for 5000 digits
    assert named(None) is None and named(42) is None and named(["tens1"]) is None
    assert named("tens2", t=2**32) is None and named("tens2", t=-1) is None
    assert named("tens2", t=1000.0) is None  # a float is no time_boot_ms
    assert named("tens2", value="2.0") is None and named("tens2", value=None) is None
    assert named("tens2", value=10**400) is None  # no float holds it
    assert named("tens2", value=np.float32(2.5)) == events.WireTension(2, 1000, 2.5)
    msg = ENC.local_position_ned_encode(0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0)
    for system in (-1, 256, 2**70, None, 1.0):
        msg._header = mavlink.MAVLink_header(msg.id, srcSystem=system, srcComponent=1)
        assert events.decode(msg, M) is None
    assert events.decode(ENC.ping_encode(0, 0, 0, 0), M) is None  # a type it does not know
    assert events.decode(mavlink.MAVLink_bad_data(b"\x00", "bad"), M) is None


# -- random messages -------------------------------------------------------------------------
f32 = st.floats(width=32)  # NaN and inf included
u8, u16, u32 = st.integers(0, 2**8 - 1), st.integers(0, 2**16 - 1), st.integers(0, 2**32 - 1)
u64 = st.integers(0, 2**64 - 1)
systems = st.one_of(st.sampled_from([0, 1, 2, M, M + 1, 100, 255]), u8)
components = st.one_of(st.sampled_from([0, AUTOPILOT, contract.COMP_GCS, ONBOARD]), u8)
NAMES = [contract.tension_name(i) for i in range(0, 6)] + [
    contract.slack_name(i) for i in range(0, 6)] + [
    "tensX", "tens99", "slackX", "slack99", contract.NAME_TURBULENCE, contract.NAME_LATE_COMMANDS,
    contract.NAME_MPC_STATUS, contract.NAME_MPC_SOLVE_MS, contract.MPC_PREDICTION]


def _names(size: int):
    return st.one_of(st.sampled_from([n.encode() for n in NAMES]),
                     st.text(max_size=size).map(lambda s: s.encode()[:size]),
                     st.binary(max_size=size))


codes = st.one_of(st.sampled_from([0.0, 1.0, 2.0]), f32)
floats58 = st.lists(f32, min_size=58, max_size=58)
# per message type the decoder reads: a strategy for its encode arguments (pymavlink's order)
ARGS = {
    "HEARTBEAT": st.tuples(u8, u8, u8, u32, u8, u8),
    "COMMAND_ACK": st.tuples(u16, u8, u8, st.integers(-2**31, 2**31 - 1), u8, u8),
    "LOCAL_POSITION_NED": st.tuples(u32, f32, f32, f32, f32, f32, f32),
    "ATTITUDE_QUATERNION": st.tuples(u32, f32, f32, f32, f32, f32, f32, f32,
                                     st.lists(f32, min_size=4, max_size=4)),
    "NAMED_VALUE_FLOAT": st.tuples(u32, _names(10), codes),
    "DEBUG_FLOAT_ARRAY": st.tuples(u64, _names(10), st.one_of(st.integers(0, M + 1), u16),
                                   floats58),
    "SET_POSITION_TARGET_LOCAL_NED": st.tuples(
        u32, systems, components, u8,
        st.one_of(st.just(contract.WAYPOINT_TYPE_MASK), u16), *[f32] * 11),
    "STATUSTEXT": st.tuples(u8, st.one_of(st.text(max_size=40).map(
        lambda s: ("mission:" + s).encode()[:50]), st.binary(max_size=50)), u16, u8),
    "PARAM_VALUE": st.tuples(st.one_of(st.just(contract.PARAM_TURBULENCE.encode()),
                                       st.binary(max_size=16)), f32, u8, u16, u16),
}
messages = st.one_of(*[st.tuples(st.just(kind), args) for kind, args in ARGS.items()])
# the contract's sources (UAV i's autopilot and onboard, the physics, the ground station), their
# neighbours outside the fleet, and any system.component
sources = st.one_of(st.sampled_from([(1, AUTOPILOT), (M, AUTOPILOT), (2, ONBOARD), (M, ONBOARD),
                                     PHYSICS, GCS, (M + 1, AUTOPILOT), (M + 1, ONBOARD)]),
                    st.tuples(systems, components))


def _encode(kind: str, args):
    return getattr(ENC, f"{kind.lower()}_encode")(*args)


def test_the_random_messages_cover_every_type_the_decoder_knows():
    assert set(ARGS) == set(events.MESSAGE_TYPES)


@settings(max_examples=1500, deadline=None)
@given(message=messages, source=sources)
def test_no_message_raises_or_yields_a_non_finite_event(message, source):
    ev = decoded(_encode(*message), *source)
    assert ev is None or _finite_throughout(ev), ev
    if isinstance(ev, events.VehiclePosition | events.VehicleAttitude | events.MpcStatusReport
                  | events.MpcSolveTime | events.MpcPrediction | events.WaypointSent):
        assert 1 <= ev.uav <= M
    if isinstance(ev, events.WireTension | events.WireSlackTime):
        assert 1 <= ev.wire <= M


@settings(max_examples=300, deadline=None)
@given(data=floats58, t_us=u64, uav=st.integers(1, M))
def test_an_mpc_prediction_keeps_its_finite_pairs(data, t_us, uav):
    ev = decoded(ENC.debug_float_array_encode(t_us, b"mpc_nom", uav, data), uav, ONBOARD)
    pairs = np.array(data, dtype=np.float32).astype(float).reshape(-1, 2)
    want = tuple(map(tuple, pairs[np.isfinite(pairs).all(axis=1)].tolist()))
    assert ev == events.MpcPrediction(uav, t_us, want)


@settings(max_examples=500, deadline=None)
@given(name=st.sampled_from(NAMES), value=f32, t_ms=u32,
       source=st.sampled_from([PHYSICS, (1, ONBOARD), (M, ONBOARD)]))
def test_a_named_value_of_the_contract_is_finite_and_in_range(name, value, t_ms, source):
    ev = decoded(ENC.named_value_float_encode(t_ms, name.encode(), value), *source)
    if ev is None:
        return
    assert _finite_throughout(ev) and ev.time_ms == t_ms
    match ev:
        case events.WireTension(wire=i, tension_n=v):
            assert source == PHYSICS and name == f"tens{i}" and 1 <= i <= M and v == value
        case events.WireSlackTime(wire=i, slack_time_s=v):
            assert source == PHYSICS and name == f"slack{i}" and 1 <= i <= M and v == value
            assert 0.0 <= v <= t_ms * 1e-3 * (1 + 2.0**-23) + 1e-6
        case events.Turbulence(w20_m_s=v) | events.MpcSolveTime(solve_ms=v):
            assert v == value >= 0.0
        case events.LateCommands(count=n):
            assert n == int(value) >= 0
        case events.MpcStatusReport(uav=i, status=status):
            assert (i, ONBOARD) == source and status == value
        case _:
            pytest.fail(f"{name} from {source} gave {ev}")


wild = st.one_of(st.none(), st.booleans(), st.integers(-2**80, 2**80), st.floats(),
                 st.text(max_size=12), st.binary(max_size=12),
                 st.lists(st.floats(), max_size=60), st.tuples(st.integers(), st.text()))


@settings(max_examples=800, deadline=None)
@given(message=messages, source=st.tuples(st.one_of(systems, wild), st.one_of(components, wild)),
       data=st.data())
def test_no_field_value_raises(message, source, data):
    """Any value in any field of a message object, as no parser gives them."""
    msg = _encode(*message)
    for field in msg.get_fieldnames():
        if data.draw(st.booleans(), label=f"replace {field}"):
            setattr(msg, field, data.draw(wild, label=field))
    msg._header = mavlink.MAVLink_header(msg.id, srcSystem=source[0], srcComponent=source[1])
    ev = events.decode(msg, M)
    assert ev is None or _finite_throughout(ev), ev


# -- the consumers carry on ------------------------------------------------------------------
@pytest.fixture(scope="module")
def mission():
    return load_mission("paper-obstacles")


@pytest.fixture(scope="module")
def gcs_link():
    link = transport.Link(0, src_system=contract.SYS_GCS, src_component=contract.COMP_GCS)
    yield link
    link.close()


def _ground_station(mission, link) -> GroundStation:
    gs = GroundStation(mission, link)
    gs._last_addr = ("127.0.0.1", 9)  # as _pump sets it before each message
    return gs


def _raw_named(name, value, system=100, component=1, t_ms=700):
    msg = ENC.named_value_float_encode(0, b"x", 0.0)
    msg.name, msg.value, msg.time_boot_ms = name, value, t_ms
    msg._header = mavlink.MAVLink_header(msg.id, srcSystem=system, srcComponent=component)
    return msg


def test_the_ground_station_carries_on_after_bad_tensions(mission, gcs_link):
    gs = _ground_station(mission, gcs_link)
    for name, value in (("tensX", 1.0), ("tens0", 1.0), ("tens99", 1.0), ("tens3", math.nan)):
        for msg in _received(contract.named_float(ENC, 0.7, name, value), *PHYSICS):
            gs._dispatch(msg)
    # a bytes name that is not UTF-8 (a bytes name's decode() raised here), a str one with a NUL
    gs._dispatch(_raw_named(b"tens\xff", 5.0))
    gs._dispatch(_raw_named("tens2\x00", 3.5))
    row = gs.rec.tension[700]
    assert row[1] == 3.5 and np.isnan(row[[0, 2, 3]]).all()


def test_the_ground_station_counts_only_its_fleets_acks(mission, gcs_link):
    gs = _ground_station(mission, gcs_link)
    ack = ENC.command_ack_encode(mavlink.MAV_CMD_MISSION_START, mavlink.MAV_RESULT_ACCEPTED,
                                 0, 0, contract.SYS_GCS, contract.COMP_GCS)
    for system in (gs.m + 1, 0, 200):
        for msg in _received(ack, system, ONBOARD):
            gs._dispatch(msg)
    assert gs.started == set()  # a stranger's ack must not make the fleet look started
    for msg in _received(ack, 2, ONBOARD):
        gs._dispatch(msg)
    assert gs.started == {2}


@settings(max_examples=300, deadline=None)
@given(batch=st.lists(st.tuples(messages, sources), max_size=20))
def test_the_consumers_take_any_message(mission, gcs_link, batch):
    gs = _ground_station(mission, gcs_link)
    view = LiveState(SceneInfo.from_mission(mission))
    for message, source in batch:
        for msg in _received(_encode(*message), *source):
            gs._dispatch(msg)
            view.feed(msg)
    view.snapshot()
