"""What a user sees at 1600 x 1000 (issue 16, "The view"), checked on the session's flight
(web_flight.py): the formation framed, its labels apart, a legend, the state, time and controls
unscrolled, "paused", the end with its whole failure reason, the run folder and the replay
command, Pause refused after the end, the end kept on the page once the view stops."""

from __future__ import annotations

import itertools
import json
import re

import numpy as np
import pytest
from browser_helpers import VIEWPORT
from web_flight import SEPARATION_MARGIN_M

from slungload.cli import outcome_lines
from slungload.mission import load_mission

pytestmark = pytest.mark.slow  # a SITL flight watched in the browser

MIN_WIDTH_SHARE = 0.15  # the bound: the formation spans this much of the canvas
SCREENSHOTS = ("1_open", "2_flying", "3_paused", "4_over", "5_pause_refused", "6_view_stopped")


def _formation_px(flight) -> np.ndarray:
    """(M + 1, 2) where the browser draws the UAVs and the payload (CSS px)."""
    names = [f"/fleet/uav{i}" for i in range(1, flight.n_uavs + 1)] + ["/payload"]
    return np.array([flight.view["nodes"][n]["px"] for n in names])


def test_the_formation_fills_a_sensible_part_of_the_canvas(flight):
    x0, y0, width, height = flight.view["canvas"]
    px = _formation_px(flight)
    span = (px[:, 0].max() - px[:, 0].min()) / width
    print(f"the formation spans {span:.0%} of the canvas width ({width:.0f} px), "
          f"fov {flight.view['fov_deg']:.0f} deg")
    assert span >= MIN_WIDTH_SHARE, span
    # all of it on the canvas, in front of the camera
    assert all(flight.view["nodes"][n]["in_front"] for n in flight.view["nodes"])
    assert (px[:, 0] > x0).all() and (px[:, 0] < x0 + width).all(), px
    assert (px[:, 1] > y0).all() and (px[:, 1] < y0 + height).all(), px


def test_uav_labels_do_not_overlap(flight):
    """Each "UAV i" label as viser lays it out (bottom-centre anchored at the label's node,
    one line of 1.2 em, padding 0.2 line): boxes widened by 15 % for the font, none meets
    another."""
    em = flight.label_font_px
    line = 1.2 * em
    w = 1.15 * (flight.label_width_px + 0.2 * line)
    h = 1.15 * 1.2 * line
    boxes = []
    for i in range(1, flight.n_uavs + 1):
        x, y = flight.view["nodes"][f"/fleet/uav{i}/label"]["px"]
        boxes.append((x - w / 2, y - h, x + w / 2, y))
    for (i, a), (j, b) in itertools.combinations(enumerate(boxes, 1), 2):
        apart = a[2] <= b[0] or b[2] <= a[0] or a[3] <= b[1] or b[3] <= a[1]
        assert apart, f"the labels of UAV {i} and UAV {j} overlap: {a} and {b}"


def test_state_time_controls_and_legend_are_shown_unscrolled(flight):
    hidden = {k: v["rect"] for k, v in flight.fold.items() if not v["shown"]}
    assert hidden == {}, f"not on the {VIEWPORT} screen unscrolled: {hidden}"


def test_the_sliders_tooltip_leaves_the_pause_button_clear(flight):
    """The tooltip (up: it was waited for visible; it takes no pointer, so it is compared by
    its rectangle) meets not the button, which stays the topmost thing at its centre."""
    t, b = flight.tooltip["rect"], flight.pause_under_tooltip["rect"]
    assert t[2] > t[0] and t[3] > t[1], t
    apart = t[2] <= b[0] or b[2] <= t[0] or t[3] <= b[1] or b[3] <= t[1]
    assert apart, f"the tooltip {t} covers the Pause button {b}"
    assert flight.pause_under_tooltip["shown"], flight.pause_under_tooltip


def test_charts_name_their_units_and_read_no_placeholder(flight):
    assert "tracking error E (m) over t (s)" in flight.text
    assert "wire tensions (N) over t (s)" in flight.text
    assert not any("--" in t for t in flight.charts_text), flight.charts_text


def test_paused_says_paused(flight):
    assert flight.paused_state.startswith("paused"), flight.paused_state
    assert flight.resumed_state == "flying"
    # the physics paused once (the click after the end never reached it)
    assert len(re.findall(r"\[physics\] paused\n", flight.physics_log)) == 1


def test_the_end_shows_the_outcome_the_run_folder_and_the_replay_command(flight):
    metrics = json.loads((flight.run / "metrics.json").read_text())
    assert not metrics["completed"]
    for line in outcome_lines(metrics, flight.run):  # the terminal's words, every line
        assert line in flight.final_text, (line, flight.final_text[:1500])
    assert f"replay: slungload replay {flight.run}" in flight.final_text


def test_the_whole_failure_reason_is_shown(flight):
    reason = json.loads((flight.run / "metrics.json").read_text())["failure_reason"]
    d_uav = load_mission(str(flight.run / "mission.toml")).formation.uav_radius_m
    limit = f"(limit {2 * d_uav + SEPARATION_MARGIN_M:.2f} m)"
    assert limit in reason, reason  # the reason the mission was made to fail for
    # longer than the ground station's STATUSTEXT can carry, whole in the state line
    assert len(f"mission: failed: {reason}".encode()) > 50
    assert f"mission state: failed — {reason}" in flight.final_text


def test_pause_after_the_end_is_refused(flight):
    assert flight.refusal.startswith("pause refused: the flight is over (failed)"), \
        flight.refusal


def test_a_stopped_view_keeps_the_end_on_the_page(flight):
    assert "mission state: failed" in flight.stopped_text
    assert f"replay: slungload replay {flight.run}" in flight.stopped_text


def test_a_screenshot_of_each_state_is_in_the_run_folder(flight):
    from PIL import Image

    for name in SCREENSHOTS:
        path = flight.run / "web" / f"{name}.png"
        assert path.is_file(), path
        assert Image.open(path).size == (VIEWPORT["width"], VIEWPORT["height"])
