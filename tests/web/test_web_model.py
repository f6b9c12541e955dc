"""The view's model without a browser: what LiveState makes of the wire messages, and the
geometry the scene draws. The live numbers are checked against the run metrics of the same
flight (groundstation.metrics), computed from the same samples."""

from __future__ import annotations

import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from common.frames import quat_from_euler, rotation_matrix
from groundstation.obstacles import zone_polytopes
from mavlink_fleet import contract
from mavlink_fleet.contract import mavlink
from slungload.mission import load_mission
from slungload.runner import run_mission
from web.frame import SceneInfo
from web.geometry import quadrotor_mesh, quat_ned_to_enu, tension_colours
from web.state import LiveState


class FakeClock:
    def __init__(self) -> None:
        self.now = 100.0

    def __call__(self) -> float:
        return self.now


def _through_the_wire(mav_out, rx, msg):
    """Pack as the sender would and parse as the listener does (MAVLink 2 bytes)."""
    return rx.parse_buffer(msg.pack(mav_out))[0]


@pytest.fixture(scope="module")
def streamed():
    """paper-obstacles flown in-process, then streamed as the physics and the ground station
    send it (the payload last in each instant) into a LiveState, as a flight at x2 would."""
    mission = load_mission("paper-obstacles")
    result = run_mission(mission)
    s = result.series
    info = SceneInfo.from_mission(mission)
    clock = FakeClock()
    state = LiveState(info, clock=clock)
    tx = mavlink.MAVLink(None)
    rx = mavlink.MAVLink(None)
    m, n = info.n_uavs, info.horizon_n
    refs = s.outer_uav_reference_ne_m

    def send(msg, sysid, comp):
        tx.srcSystem, tx.srcComponent = sysid, comp
        state.feed(_through_the_wire(tx, rx, msg))

    def send_waypoint(k):
        for i in range(m):
            send(contract.waypoint(tx, k * info.dt_s, i + 1, refs[k, i], info.altitude_m),
                 contract.SYS_GCS, contract.COMP_GCS)

    send(tx.statustext_encode(mavlink.MAV_SEVERITY_INFO, b"mission: waiting"), contract.SYS_GCS, contract.COMP_GCS)
    for _ in range(2):  # the ground station repeats the preload until every UAV started
        for k in range(n - 1):
            send_waypoint(k)
    send(tx.statustext_encode(mavlink.MAV_SEVERITY_INFO, b"mission: flying"), contract.SYS_GCS, contract.COMP_GCS)
    dt_ms = round(info.dt_s * 1e3)
    sent_k = []
    for j, t in enumerate(s.time_s):
        for i in range(m):
            send(contract.local_position(tx, t, s.uav_position_ned_m[j, i], np.zeros(3)),
                 i + 1, 1)
            send(contract.attitude_quaternion(tx, t, s.uav_quat_wxyz[j, i], np.zeros(3)), i + 1, 1)
        send(contract.local_position(tx, t, s.payload_position_ned_m[j], np.zeros(3)), 100, 1)
        for i in range(m):
            send(contract.named_float(tx, t, f"tens{i + 1}", s.wire_tension_n[j, i]), 100, 1)
        t_ms = contract.msec(t)
        if t_ms % dt_ms == 0 and t_ms // dt_ms + n - 1 < len(refs):
            send_waypoint(t_ms // dt_ms + n - 1)
            sent_k.append(t_ms // dt_ms + n - 1)
        clock.now += 0.01 / 2.0  # x2: a 10 ms step every 5 ms of wall time
    send(tx.statustext_encode(mavlink.MAV_SEVERITY_INFO, b"mission: completed"), contract.SYS_GCS, contract.COMP_GCS)
    return state.snapshot(), result, info, sent_k


def test_live_numbers_are_the_run_metrics(streamed):
    frame, result, _, _ = streamed
    metrics = result.metrics
    assert frame.e_mean_m == pytest.approx(metrics.e_mean_m, rel=1e-4)
    assert frame.e_max_m == pytest.approx(metrics.e_max_m, rel=1e-4)
    assert frame.min_zone_clearance_m == pytest.approx(metrics.min_zone_clearance_m, abs=1e-4)
    assert frame.min_uav_separation_m == pytest.approx(metrics.min_uav_separation_m, abs=1e-4)
    assert len(frame.history.e_m) == len(result.series.outer_time_s)
    assert frame.mission_state == "completed"
    assert frame.time_s == pytest.approx(result.series.time_s[-1], abs=1e-3)


def test_speed_is_measured_from_sim_and_wall_time(streamed):
    frame, *_ = streamed
    assert frame.speed == pytest.approx(2.0, rel=0.02)


def test_waypoint_buffer_is_the_last_n_received(streamed):
    frame, result, info, sent_k = streamed
    refs = result.series.outer_uav_reference_ne_m
    last = sent_k[-info.horizon_n:]
    assert np.allclose(frame.waypoints_ne_m, refs[last].transpose(1, 0, 2), atol=1e-4)


def test_reference_path_is_the_planner_reference(streamed):
    frame, result, info, _ = streamed
    ref = result.series.outer_reference_ne_m
    l_m = result.series.outer_l_m
    assert np.allclose(frame.reference_ned_m[:, :2], ref, atol=1e-4)
    hang = np.sqrt(info.wire_length_m ** 2 - l_m ** 2)
    assert np.allclose(frame.reference_ned_m[:, 2], -info.altitude_m + hang, atol=1e-3)


@settings(max_examples=60, deadline=None)
@given(m=st.integers(2, 16), rot=st.floats(0.0, 2 * math.pi), l_m=st.floats(0.5, 10.0),
       n=st.floats(-200, 200), e=st.floats(-200, 200))
def test_payload_reference_inverts_the_formation(m, rot, l_m, n, e):
    angles = rot + 2 * math.pi * np.arange(1, m + 1) / m
    dirs = np.column_stack([np.cos(angles), np.sin(angles)])
    info = _info(m, dirs)
    uav = np.array([n, e]) + l_m * dirs  # (9)
    ne, l_back = info.payload_reference(uav)
    assert np.allclose(ne, [n, e], atol=1e-9) and l_back == pytest.approx(l_m, abs=1e-9)


def _info(m, dirs, zones=()):
    return SceneInfo(mission_name="t", n_uavs=m, horizon_n=10, dt_s=0.5, altitude_m=10.0,
                     wire_length_m=6.0, max_tension_n=30.0, static_tension_n=1.0,
                     uav_radius_m=0.3, safety_distance_m=0.41, directions_ne=dirs, zones=zones,
                     goal_ne_m=np.zeros(2), goal_radius_m=1.0, start_ne_m=np.zeros(2))


def test_active_edges_are_the_planners():
    mission = load_mission("paper-obstacles")
    info = SceneInfo.from_mission(mission)
    polys = zone_polytopes(mission.zones, mission.formation, n_edges=mission.planner.n_edges)
    rng = np.random.default_rng(3)
    pts = rng.uniform(0, 110, size=(200, 2))
    for zone, poly in zip(info.zones, polys, strict=True):
        assert list(zone.active_edges(pts)) == [poly.active_edge(p) for p in pts]
        for k in range(poly.n_edges):  # the drawn edge lies on the edge's line, at its ends
            a, b = poly.half_plane(k)
            ends = zone.edge_ends_ne_m(k)
            assert np.allclose(ends @ a, b)
            assert np.allclose(np.linalg.norm(ends - poly.zone.centre_ne_m, axis=1),
                               poly.vertex_radius_m)


def test_tension_colours():
    c = tension_colours(np.array([0.0, 1e-3, 1.0, 2.0, 5.0, np.nan]), 2.0)
    assert tuple(c[0]) == tuple(c[5]) == (150, 150, 150)  # slack and unknown are grey
    assert c[1][2] > 200 and c[1][0] < 60  # just taut: blue
    assert tuple(c[3]) == tuple(c[4]) and c[3][0] > 200 and c[3][2] < 60  # top, clipped: red


def test_quadrotor_is_drawn_upright_and_heading_where_it_flies():
    verts, faces = quadrotor_mesh(0.3)
    assert faces.max() < len(verts) and np.linalg.norm(verts[:, :2], axis=1).max() <= 0.3
    # heading east (yaw 90 deg) and level: body x -> east (viser x), body up -> viser z
    q = quat_ned_to_enu(quat_from_euler(0.0, 0.0, math.pi / 2))
    r = rotation_matrix(q)
    assert np.allclose(r @ [1, 0, 0], [1, 0, 0], atol=1e-12)
    assert np.allclose(r @ [0, 0, 1], [0, 0, 1], atol=1e-12)
    # rolled right 20 deg (NED): the right side goes down, body +y (left in FLU) goes up
    r = rotation_matrix(quat_ned_to_enu(quat_from_euler(math.radians(20), 0.0, 0.0)))
    assert (r @ [0, 1, 0])[2] == pytest.approx(math.sin(math.radians(20)))


def test_mpc_predictions_are_each_uavs_latest():
    info = SceneInfo.from_mission(load_mission("paper-obstacles"))
    state = LiveState(info, clock=FakeClock())
    rx = mavlink.MAVLink(None)
    rng = np.random.default_rng(5)
    sent = {}
    for t in (0.5, 1.0):
        for i in (1, 3):
            mav = mavlink.MAVLink(None, srcSystem=i, srcComponent=contract.COMP_ONBOARD)
            sent[i] = rng.normal(size=(11, 2)) * 10
            state.feed(_through_the_wire(mav, rx, contract.mpc_prediction(mav, t, i, sent[i])))
    # the same message from an autopilot component is not an onboard's prediction
    ap = mavlink.MAVLink(None, srcSystem=2, srcComponent=contract.COMP_AUTOPILOT)
    state.feed(_through_the_wire(ap, rx, contract.mpc_prediction(ap, 1.0, 2, np.zeros((11, 2)))))
    pred = state.snapshot().mpc_prediction_ne_m
    assert pred.shape == (info.n_uavs, 11, 2)
    np.testing.assert_allclose(pred[0], sent[1], rtol=1e-6)
    np.testing.assert_allclose(pred[2], sent[3], rtol=1e-6)
    assert np.isnan(pred[1]).all() and np.isnan(pred[3]).all()


def test_the_panel_knows_which_processes_fell_silent():
    """A process heard (HEARTBEAT) and then silent for the mission's heartbeat time-out is
    shown lost; heard again, it is not."""
    mission = load_mission("paper-obstacles")
    info = SceneInfo.from_mission(mission)
    clock = FakeClock()
    state = LiveState(info, clock=clock)
    rx = mavlink.MAVLink(None)

    def beat(system, component, mav_type):
        mav = mavlink.MAVLink(None, srcSystem=system, srcComponent=component)
        state.feed(_through_the_wire(mav, rx, contract.heartbeat(
            mav, mav_type, mavlink.MAV_AUTOPILOT_INVALID, state=mavlink.MAV_STATE_ACTIVE)))

    def everyone_but_onboard_2():
        beat(contract.SYS_PAYLOAD, contract.COMP_AUTOPILOT, mavlink.MAV_TYPE_GENERIC)
        beat(contract.SYS_GCS, contract.COMP_GCS, mavlink.MAV_TYPE_GCS)
        for i in (1, 3, 4):
            beat(i, contract.COMP_ONBOARD, mavlink.MAV_TYPE_ONBOARD_CONTROLLER)

    everyone_but_onboard_2()
    beat(2, contract.COMP_ONBOARD, mavlink.MAV_TYPE_ONBOARD_CONTROLLER)
    first = state.snapshot()
    assert first.processes_heard == 6 and first.lost_processes == ()
    timeout = mission.failsafe.heartbeat_timeout_s
    for _ in range(int(timeout)):  # onboard 2 falls silent; the others beat at 1 Hz
        clock.now += 1.0
        everyone_but_onboard_2()
    assert state.snapshot().lost_processes == ()  # not yet: silent for the time-out exactly
    clock.now += 1.0
    everyone_but_onboard_2()
    assert state.snapshot().lost_processes == ("onboard 2",)
    beat(2, contract.COMP_ONBOARD, mavlink.MAV_TYPE_ONBOARD_CONTROLLER)
    assert state.snapshot().lost_processes == ()


def test_replay_frame_at_a_slider_value_is_that_instant():
    """The replay slider gives decimal times (15.2 s); the recorded telemetry times are whole
    milliseconds held as floats (15200 ms * 1e-3 = 15.200000000000001 > 15.2). frame_at must
    show the instant the slider names, never the sample before it."""
    from web.replay import Recording

    info = SceneInfo.from_mission(load_mission("klausen-circle"))
    m = info.n_uavs
    t_ms = np.arange(0, 40_001, 20)  # 50 Hz for 40 s, as the ground station records it
    time_s = t_ms * 1e-3
    n = len(time_s)
    payload = np.column_stack([time_s, np.zeros(n), np.full(n, -4.0)])
    uavs = np.repeat(payload[:, None, :], m, axis=1) + [0.0, 0.0, -6.0]
    rec = Recording(info, time_s, uavs, np.tile([1.0, 0.0, 0.0, 0.0], (n, m, 1)), payload,
                    np.zeros((n, m)), np.zeros(0), np.zeros((0, m, 2)), np.zeros((0, 2)),
                    np.zeros(0), np.zeros(0), np.zeros(0), ((0.0, "flying", ""),))
    wrong = []
    for k in range(401):  # every value of the 0.1 s slider, as the browser and Python make it
        for value in (0.1 * k, round(0.1 * k, 1), k / 10):
            frame = rec.frame_at(value)
            if round(frame.time_s * 1e3) != 100 * k:
                wrong.append((value, frame.time_s))
    assert not wrong, wrong[:10]
    # between samples it is still the sample at or before the time
    assert rec.frame_at(15.219).time_s == pytest.approx(15.20)
    assert rec.frame_at(15.2 - 1e-3).time_s == pytest.approx(15.18)
