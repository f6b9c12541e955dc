"""The view of issue 16 without a browser: the camera's framing (a pinhole projection of the
formation it frames), what the panel says when paused, before any telemetry and at the end
(with and without the run folder's metrics.json), and the pause the physics confirms or refuses.
The browser test (test_web_view.py) measures the same things on a real page."""

from __future__ import annotations

import dataclasses
import json
import math

import numpy as np
import pytest

from mavlink_fleet import contract
from mavlink_fleet.contract import mavlink
from slungload.cli import outcome_lines
from slungload.mission import load_mission
from web.camera import (
    FOV_RAD,
    expected_formation_enu,
    framing_distance_m,
    framing_pose_enu,
)
from web.frame import SceneInfo
from web.outcome import RunFolderWatch, status_text_cut
from web.panel import state_line
from web.state import LiveState

REASON = "UAVs came 5.66 m apart (limit 20.60 m); tilt 31.2 deg over 30 deg"


def _project(points: np.ndarray, position: np.ndarray, look_at: np.ndarray, fov_rad: float,
             aspect: float) -> np.ndarray:
    """(K, 2) normalised device coordinates of a z-up pinhole camera at ``position``."""
    f = (look_at - position) / np.linalg.norm(look_at - position)
    right = np.cross(f, [0.0, 0.0, 1.0])
    right /= np.linalg.norm(right)
    up = np.cross(right, f)
    rel = points - position
    depth = rel @ f
    assert (depth > 0).all()
    t = math.tan(fov_rad / 2)
    return np.column_stack([(rel @ right) / (depth * t * aspect), (rel @ up) / (depth * t)])


@pytest.mark.parametrize("mission", ["klausen-circle", "paper-obstacles"])
@pytest.mark.parametrize("aspect", [0.9, 1.6])
def test_the_camera_frames_the_formation_at_the_start(mission, aspect):
    """The formation where the mission starts it, seen from the framing pose: all of it on the
    canvas, spanning between 15 % and 60 % of its width."""
    info = SceneInfo.from_mission(load_mission(mission))
    pts = expected_formation_enu(info.start_ne_m, info.directions_ne, info.start_l_m,
                                 info.altitude_m, info.wire_length_m)
    # UAVs at the flight altitude, l from the centre; the payload below, on the wire's length
    assert np.allclose(pts[:-1, 2], info.altitude_m)
    assert np.allclose(np.linalg.norm(pts[:-1, :2] - pts[-1, :2], axis=1), info.start_l_m)
    assert np.allclose(np.linalg.norm(pts[:-1] - pts[-1], axis=1), info.wire_length_m)
    position, look_at = framing_pose_enu(pts, FOV_RAD, aspect)
    ndc = _project(pts, position, look_at, FOV_RAD, aspect)
    assert (np.abs(ndc) < 1.0).all(), ndc
    span = (ndc[:, 0].max() - ndc[:, 0].min()) / 2.0
    assert 0.15 <= span <= 0.6, span


def test_framing_distance_is_a_share_of_the_canvas():
    """A sphere of radius r at the framing distance spans the asked share of the width; a
    narrow canvas (aspect < 1) takes the width, a wide one the height; tiny spheres are framed
    as MIN_FRAME_RADIUS_M."""
    r, fov = 6.0, math.radians(60.0)
    d = framing_distance_m(r, fov, 0.5, 0.4)
    assert r / (d * math.tan(fov / 2) * 0.5) == pytest.approx(0.4)
    d_wide = framing_distance_m(r, fov, 2.0, 0.4)
    assert r / (d_wide * math.tan(fov / 2)) == pytest.approx(0.4)
    assert framing_distance_m(0.0, fov, 1.0) == framing_distance_m(3.0, fov, 1.0)
    with pytest.raises(ValueError):
        framing_distance_m(r, fov, 1.0, 0.0)


def _frame(state: str = "flying", detail: str = "", *, known: bool = True, paused=False):
    info = SceneInfo.from_mission(load_mission("klausen-circle"))
    live = LiveState(info)
    f = live.snapshot()
    pos = np.zeros((info.n_uavs, 3)) if known else f.uav_position_ned_m
    return dataclasses.replace(f, mission_state=state, mission_detail=detail,
                               uav_position_ned_m=pos, paused=paused)


def test_the_state_line_says_paused_and_no_telemetry_yet():
    assert state_line(_frame(paused=True), None).startswith("mission state: **paused**")
    assert state_line(_frame(), None) == "mission state: **flying**"
    assert "no telemetry from the fleet yet" in state_line(_frame(known=False), None)
    # a failed flight is failed, paused or not
    assert state_line(_frame("failed", paused=True), None).startswith("mission state: **failed")
    # a reason's underscores are text, not markdown emphasis
    assert "d\\_UAV" in state_line(_frame("failed", "below 2 d_UAV"), None)


def test_the_end_before_and_after_the_run_folder_is_written(tmp_path):
    clock = [0.0]
    watch = RunFolderWatch(tmp_path, clock=lambda: clock[0])
    assert watch.outcome("flying", "") is None
    # the ground station's STATUSTEXT holds 50 bytes: its cut reason is marked as cut
    cut = "mission: failed: " + REASON
    detail = cut.encode()[:50].decode()[len("mission: failed: "):]
    assert status_text_cut("failed", detail)
    early = watch.outcome("failed", detail)
    assert early.metrics is None and early.reason == detail + "…"
    assert any("is writing it" in ln for ln in early.lines)
    assert f"replay: slungload replay {tmp_path}" in early.lines
    metrics = {"completed": False, "failure_reason": REASON, "sim_time_s": 36.0}
    (tmp_path / "metrics.json").write_text(json.dumps(metrics))
    assert watch.outcome("failed", detail).metrics is None  # looked 0 s ago: not again yet
    clock[0] += 1.0
    done = watch.outcome("failed", detail)
    assert done.reason == REASON  # whole
    assert done.lines == tuple(outcome_lines(metrics, tmp_path))
    assert state_line(_frame("failed", detail), done) == f"mission state: **failed** — {REASON}"


def test_the_end_without_a_run_folder_and_in_a_replay(tmp_path):
    nowhere = RunFolderWatch(None).outcome("completed", "")
    assert nowhere.lines[0] == "COMPLETED"
    assert "--run-folder" in nowhere.lines[1]
    metrics = {"completed": True, "sim_time_s": 36.0, "e_mean_m": 0.2, "e_max_m": 0.4,
               "max_tilt_deg": 9.0}
    (tmp_path / "metrics.json").write_text(json.dumps(metrics))
    replay = RunFolderWatch(tmp_path, live=False).outcome("completed", "")
    assert replay.lines[0].startswith("COMPLETED in 36.0 s")
    assert not any(ln.startswith("replay:") for ln in replay.lines)  # it is the replay


def _ack(state: LiveState, result: int) -> None:
    tx, rx = mavlink.MAVLink(None), mavlink.MAVLink(None)
    tx.srcSystem, tx.srcComponent = contract.SYS_PAYLOAD, contract.COMP_AUTOPILOT
    msg = tx.command_ack_encode(mavlink.MAV_CMD_DO_PAUSE_CONTINUE, result, 0, 0,
                                contract.SYS_GCS, contract.COMP_WEB)
    state.feed(rx.parse_buffer(msg.pack(tx))[0])


def test_paused_only_once_the_physics_says_so():
    state = LiveState(SceneInfo.from_mission(load_mission("klausen-circle")))
    state.note_pause_request(True)
    f = state.snapshot()
    assert f.pause_wanted and not f.paused  # asked, not answered
    _ack(state, mavlink.MAV_RESULT_ACCEPTED)
    assert state.snapshot().paused
    state.note_pause_request(False)
    _ack(state, mavlink.MAV_RESULT_ACCEPTED)
    assert not state.snapshot().paused
    state.note_pause_request(True)
    _ack(state, mavlink.MAV_RESULT_UNSUPPORTED)  # lockstep as fast as possible
    f = state.snapshot()
    assert not f.paused and not f.pause_wanted  # the button offers Pause again
    assert "unsupported" in f.control_text
