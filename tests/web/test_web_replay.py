"""``slungload replay`` of the session's finished SITL run (issue 6, done-when 3): it opens on the
final frame, and the time slider moves the scene to the telemetry of the chosen instant."""

from __future__ import annotations

import json
import re
import time

import numpy as np
import pytest
from browser_helpers import (
    PAGE_S,
    VIEWPORT,
    checkbox,
    click_slider,
    node_position,
    page_text,
    scene_view,
    sim_time_s,
    start_web,
    wait_for_sim_time_after,
    wait_for_text,
    wait_until,
)

from common.frames import ned_to_enu
from groundstation.run_series import RunSeries
from slungload.run_folder import load_series
from web.camera import framing_distance_m
from web.replay import Recording

pytestmark = pytest.mark.slow  # a SITL flight watched in the browser


@pytest.fixture(scope="module")
def replay_page(browser, flight):
    web, url = start_web(["replay", str(flight.run)], flight.run / "logs" / "replay.log")
    page = browser.new_page(viewport=VIEWPORT)
    try:
        page.goto(url)
        wait_for_text(page, r"mission state: \w+", PAGE_S)
        yield page
    finally:
        page.close()
        web.stop()


def _index_at(series: RunSeries, t_s: float) -> int:
    """The recorded instant a time picked on the slider names (to the millisecond)."""
    return int(np.searchsorted(series.time_s, t_s + 1e-6, side="right") - 1)


def _payload_at(series: RunSeries, t_s: float) -> np.ndarray:
    return ned_to_enu(series.payload_position_ned_m[_index_at(series, t_s)])


def _set_time(page, series: RunSeries, fraction: float) -> float:
    """Click the time slider at ``fraction``; wait until the panel shows the recorded instant
    the slider's value names (shown to 0.01 s); returns the slider's value."""
    t_set = click_slider(page, "Time (s)", fraction)
    shown = series.time_s[_index_at(series, t_set)]
    assert abs(shown - t_set) < 0.05, (t_set, shown)  # 50 Hz telemetry: a sample every 0.02 s
    wait_for_text(page, rf"sim time {re.escape(f'{shown:.2f}')} s", PAGE_S)
    return t_set


def test_replay_opens_on_the_final_frame(flight, replay_page):
    series, _ = load_series(flight.run)
    metrics = json.loads((flight.run / "metrics.json").read_text())
    page = replay_page
    assert sim_time_s(page) == pytest.approx(series.time_s[-1], abs=0.01)
    text = page_text(page)
    assert ("mission state: completed" if metrics["completed"] else "mission state: failed") in text
    e_mean = float(re.search(r"E_mean ([0-9.]+) m", text).group(1))
    assert e_mean == pytest.approx(metrics["e_mean_m"], abs=6e-4)  # shown to 3 decimals
    pos = node_position(page, "/payload")
    assert np.allclose(pos, _payload_at(series, series.time_s[-1]), atol=1e-3)


def test_time_slider_moves_the_scene(flight, replay_page):
    series, _ = load_series(flight.run)
    page = replay_page
    before = np.array(node_position(page, "/payload"))
    t_set = _set_time(page, series, 0.3)
    assert 0.2 * series.time_s[-1] < t_set < 0.4 * series.time_s[-1]
    want = _payload_at(series, t_set)
    wait_until(lambda: np.allclose(node_position(page, "/payload"), want, atol=1e-3), PAGE_S,
               lambda: f"the payload is at {node_position(page, '/payload')}, not at {want} "
                       f"(t = {t_set} s)")  # the pose lands with the next rendered frame
    pos = np.array(node_position(page, "/payload"))
    assert np.allclose(pos, want, atol=1e-3), (pos, t_set)
    assert np.linalg.norm(pos - before) > 1.0  # the payload has moved back along its path
    assert "mission state: flying" in page_text(page)
    uav1 = np.array(node_position(page, "/fleet/uav1"))
    j = _index_at(series, t_set)
    assert np.allclose(uav1, ned_to_enu(series.uav_position_ned_m[j, 0]), atol=1e-3)


def test_play_advances_the_replay(flight, replay_page):
    """Play advances the replay at real time: the time shown moves on, never faster than the
    wall clock (the page shows it a frame or so late, so only by less), nor much slower."""
    page = replay_page
    series, _ = load_series(flight.run)
    _set_time(page, series, 0.2)  # far from the end, where it would loop back to the start
    t0 = sim_time_s(page)
    wall0 = time.monotonic()
    checkbox(page, "Play").click()
    try:
        t1 = wait_for_sim_time_after(page, t0 + 1.0)
        wall1 = time.monotonic()
    finally:
        checkbox(page, "Play").click()
    assert not checkbox(page, "Play").is_checked()
    # never ahead of the wall clock (+ 0.1 s: t0 is the sample at or before the slider's value,
    # shown to 0.01 s) ...
    assert 1.0 < t1 - t0 <= wall1 - wall0 + 0.1, (t0, t1, wall1 - wall0)
    # ... and not far behind it: 1 s of replay took no more than 3 s of wall time, give or take
    # what a busy host adds before the page shows it
    assert wall1 - wall0 <= 3.0 * (t1 - t0) + 6.0, (t0, t1, wall1 - wall0)


def _formation_centre_at(series: RunSeries, t_s: float) -> np.ndarray:
    """The centre of the box around the UAVs and the payload at ``t_s`` (ENU)."""
    j = _index_at(series, t_s)
    pts = ned_to_enu(np.vstack([series.uav_position_ned_m[j],
                                series.payload_position_ned_m[j][None]]))
    return (pts.min(axis=0) + pts.max(axis=0)) / 2


def _camera_on_formation(page, series: RunSeries, t_s: float) -> np.ndarray:
    """The browser camera's position once it looks at the centre of the formation drawn where
    the recording has it at ``t_s``, and has stood still between two looks (the follow
    camera's messages land with the frames after the one that moved the formation)."""
    want = _payload_at(series, t_s)
    names = [f"/fleet/uav{i}" for i in range(1, series.n_uavs + 1)] + ["/payload"]
    last: dict = {}

    def following():
        view = scene_view(page, names)
        if view is None or any(view["nodes"][n] is None for n in names) or not np.allclose(
                node_position(page, "/payload"), want, atol=1e-3):
            return None
        pts = np.array([view["nodes"][n]["world"] for n in names])  # three.js' frame
        to_centre = (pts.min(axis=0) + pts.max(axis=0)) / 2 - np.array(view["position"])
        cos = np.dot(view["forward"], to_centre) / (np.linalg.norm(view["forward"])
                                                   * np.linalg.norm(to_centre))
        pos = np.array(view["position"])
        steady = "pos" in last and np.allclose(pos, last["pos"], atol=1e-6)
        last.update(pos=pos, cos=cos)
        return (pos,) if steady and cos > np.cos(np.radians(0.5)) else None

    (pos,) = wait_until(following, PAGE_S, lambda: f"the camera does not look at the formation "
                                                 f"at t = {t_s} s: {last}", poll_s=0.3)
    return pos


def test_follow_camera_keeps_the_formation_in_view(flight, replay_page):
    """On by default; the camera translates with the formation's centre."""
    page = replay_page
    series, _ = load_series(flight.run)
    assert checkbox(page, "Follow the formation").is_checked()
    pairs = []
    for fraction in (0.5, 0.8):
        t_set = _set_time(page, series, fraction)
        pairs.append((_camera_on_formation(page, series, t_set),
                      _formation_centre_at(series, t_set)))
    (cam_a, centre_a), (cam_b, centre_b) = pairs
    # (three.js frame against ENU: compare lengths, not axes)
    moved = np.linalg.norm(centre_b - centre_a)
    assert moved > 3.0
    assert np.linalg.norm(cam_b - cam_a) == pytest.approx(moved, rel=0.05)


def _camera_distance_and_framing_m(page, n_uavs: int) -> tuple[float, float]:
    """(the camera's distance from the formation's centre, the distance web.camera frames the
    formation at with the browser's own fov and aspect), from the browser's scene."""
    names = [f"/fleet/uav{i}" for i in range(1, n_uavs + 1)] + ["/payload"]
    view = scene_view(page, names)
    pts = np.array([view["nodes"][n]["world"] for n in names])
    lo, hi = pts.min(axis=0), pts.max(axis=0)
    dist = float(np.linalg.norm(np.array(view["position"]) - (lo + hi) / 2))
    framing = framing_distance_m(float(np.linalg.norm(hi - lo) / 2),
                                 np.radians(view["fov_deg"]), view["aspect"])
    return dist, framing


def test_whole_mission_then_follow_zooms_back_to_the_formation(flight, replay_page):
    page = replay_page
    n = flight.n_uavs
    page.get_by_role("button", name="Show the whole mission").click()
    wait_until(lambda: not checkbox(page, "Follow the formation").is_checked(), PAGE_S,
               "the whole mission did not stop the follow camera")
    far = wait_until(lambda: (d := _camera_distance_and_framing_m(page, n))[0] > 2 * d[1]
                     and d, PAGE_S, "the camera did not move away to the whole mission")
    checkbox(page, "Follow the formation").click()
    near = wait_until(lambda: (d := _camera_distance_and_framing_m(page, n))[0]
                      == pytest.approx(d[1], rel=0.02) and d, PAGE_S,
                      lambda: f"following again, the camera is not at the framing distance: "
                              f"{_camera_distance_and_framing_m(page, n)}")
    print(f"whole mission from {far[0]:.0f} m, the formation framed from {near[0]:.1f} m")


def test_tlog_and_run_folder_replay_the_same_flight(flight):
    """The .tlog, read with the live listener's meaning, gives the run folder's E(i)."""
    from_dir = Recording.from_run_dir(flight.run)
    from_tlog = Recording.from_tlog(flight.run / "flight.tlog")
    n = len(from_dir.e_m)
    assert n > 50
    assert np.allclose(from_tlog.e_time_s[:n], from_dir.e_time_s)
    assert np.allclose(from_tlog.e_m[:n], from_dir.e_m, atol=1e-4)  # float32 on the wire
    end = "completed" if json.loads((flight.run / "metrics.json").read_text())["completed"] \
        else "failed"
    assert [s[1] for s in from_tlog.status] == ["waiting", "flying", end]
    f_dir, f_tlog = from_dir.frame_at(20.0), from_tlog.frame_at(20.0)
    assert np.allclose(f_dir.payload_position_ned_m, f_tlog.payload_position_ned_m, atol=1e-4)
    assert np.allclose(f_dir.waypoints_ne_m, f_tlog.waypoints_ne_m, atol=1e-4)
