"""The run folder's figures read (issue 16): what each one draws, read off its matplotlib
objects, and ``slungload report`` redrawing every figure a run wrote."""

from __future__ import annotations

import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
from matplotlib.colors import to_rgb
from matplotlib.lines import Line2D

from groundstation.metrics import tracking_errors_m
from groundstation.run_series import RunSeries
from slungload import figures
from slungload.mission import load_mission
from slungload.run_folder import BETA_STUDY_NAME, beta_study_figure

D_UAV_M = 0.3
META = {"mission": "synthetic", "uav_radius_m": np.array(D_UAV_M),
        "safety_distance_m": np.array(0.6),
        "zone_centre_ne_m": np.array([[20.0, 10.0], [0.0, 30.0]]),
        "zone_radius_m": np.array([3.0, 4.0]), "goal_ne_m": np.array([10.0, 20.0])}
PNG_SIGNATURE = b"\x89PNG\r\n\x1a\n"


def synthetic_series(m: int, n_samples: int = 200, seed: int = 0) -> RunSeries:
    """M UAVs on a ring of 5 m about a payload flying east, each wobbling on its own, so no
    two pair distances are equal; the payload trails its reference by a known offset."""
    rng = np.random.default_rng(seed)
    t_s = np.linspace(0.0, 20.0, n_samples)
    load = np.stack([10.0 + 0 * t_s, 10.0 + 0.5 * t_s, -10.0 + 0 * t_s], axis=1)
    ang = 2 * np.pi * np.arange(m) / m
    ring = 5.0 * np.stack([np.cos(ang), np.sin(ang), np.zeros(m)], axis=1)
    wobble = 0.3 * np.sin(np.outer(t_s, rng.uniform(0.2, 1.0, m)))[:, :, None] * rng.normal(
        size=(1, m, 3))
    uav = load[:, None, :] + ring[None] + wobble + np.array([0.0, 0.0, -5.0])
    quat = np.zeros((n_samples, m, 4))
    quat[..., 0] = 1.0
    k = n_samples // 10
    outer_idx = np.arange(0, n_samples, 10)[:k]
    outer_load = load[outer_idx, :2]
    return RunSeries(
        time_s=t_s, uav_position_ned_m=uav, uav_quat_wxyz=quat, payload_position_ned_m=load,
        wire_tension_n=np.full((n_samples, m), 2.0), outer_time_s=t_s[outer_idx],
        outer_payload_ne_m=outer_load,
        outer_reference_ne_m=outer_load + np.array([0.1, 0.05]) * np.arange(k)[:, None] / k,
        outer_l_m=np.full(k, 5.0), outer_uav_reference_ne_m=uav[outer_idx, :, :2],
        outer_uav_ne_m=uav[outer_idx, :, :2])


def _lines(fig) -> list[Line2D]:
    return [line for ax in fig.axes for line in ax.get_lines()]


def _by_label(fig, label: str) -> Line2D:
    (line,) = [ln for ln in _lines(fig) if ln.get_label() == label]
    return line


def _rgb(line: Line2D) -> tuple[float, float, float]:
    return to_rgb(line.get_color())


def test_uav_styles_are_distinct_and_never_a_reserved_colour():
    styles = [figures.uav_style(i) for i in range(32)]
    assert len({(s["color"], s["ls"]) for s in styles}) == 32
    reserved = {to_rgb(c) for c in (figures.ZONE_COLOUR, figures.LIMIT_COLOUR,
                                    figures.PAYLOAD_COLOUR, figures.REFERENCE_COLOUR,
                                    figures.ENVELOPE_COLOUR)}
    assert not {to_rgb(s["color"]) for s in styles} & reserved


def test_separation_of_four_uavs_shows_every_pair_and_a_limit_no_curve_shares():
    series = synthetic_series(4)
    fig = figures.separation_figure(series, META)
    uav = series.uav_position_ned_m
    for i in range(4):
        for j in range(i + 1, 4):
            line = _by_label(fig, f"UAV {i + 1} to UAV {j + 1}")
            np.testing.assert_allclose(line.get_ydata(),
                                       np.linalg.norm(uav[:, i] - uav[:, j], axis=1))
    limit = _by_label(fig, f"limit 2 d_UAV = {2 * D_UAV_M:.2f} m")
    np.testing.assert_allclose(limit.get_ydata(), 2 * D_UAV_M)
    data = [ln for ln in _lines(fig) if ln is not limit]
    assert len(data) == 6 + 1  # the pairs and the closest-pair band
    assert all(_rgb(ln) != _rgb(limit) for ln in data)
    (band,) = [ln for ln in data if ln.get_label().startswith("closest two UAVs")]
    assert all(band.get_zorder() < ln.get_zorder() for ln in data if ln is not band)
    assert band.get_alpha() < 1.0


def test_separation_of_sixteen_uavs_maps_each_uavs_nearest_neighbour():
    series = synthetic_series(16, seed=3)
    fig = figures.separation_figure(series, META)
    uav = series.uav_position_ned_m
    d = np.linalg.norm(uav[:, :, None] - uav[:, None], axis=-1) + np.diag(np.full(16, np.inf))
    (image,) = [im for ax in fig.axes for im in ax.get_images()]
    # n_samples <= 2000: the map's columns are the samples themselves
    np.testing.assert_allclose(image.get_array(), d.min(axis=2).T)
    assert image.norm.vmin == pytest.approx(2 * D_UAV_M)  # the darkest colour is the limit
    # the closest pair named in the band's legend is the closest pair
    (band,) = [ln for ln in _lines(fig) if ln.get_label().startswith("closest two UAVs")]
    k, i, j = np.unravel_index(np.argmin(d), d.shape)
    assert f"UAV {min(i, j) + 1} and {max(i, j) + 1} " in band.get_label()
    assert f"least {d[k, i, j]:.2f} m" in band.get_label()
    limit = _by_label(fig, f"limit 2 d_UAV = {2 * D_UAV_M:.2f} m")
    assert _rgb(band) != _rgb(limit)
    assert len(_lines(fig)) == 2  # no tangle of 16 (or 120) curves
    assert "nearest neighbour" in fig.axes[0].get_title()


def test_zone_distances_have_a_title_and_limits_no_uav_shares():
    series = synthetic_series(4)
    fig = figures.zone_distances_figure(series, META)
    assert fig.axes[0].get_title().strip()
    for h, ax in enumerate(fig.axes):
        lines = ax.get_lines()
        uavs = [ln for ln in lines if ln.get_label().startswith("UAV ")]
        limits = [ln for ln in lines if ln.get_label().startswith("R + d_UAV")]
        assert len(uavs) == 4 and len(limits) == 2, h
        assert {_rgb(ln) for ln in uavs}.isdisjoint({_rgb(ln) for ln in limits})
        r = META["zone_radius_m"][h]
        assert sorted(ln.get_ydata()[0] for ln in limits) == pytest.approx(
            [r + D_UAV_M, r + D_UAV_M + 0.6])


def test_paths_draw_the_reference_above_the_payload_in_its_own_colour():
    series = synthetic_series(4)
    fig = figures.paths_figure(series, META)
    ref = _by_label(fig, "payload reference (planned)")
    payload = _by_label(fig, "payload (flown)")
    assert ref.get_zorder() > payload.get_zorder()
    assert ref.get_linewidth() < payload.get_linewidth()  # the payload's line shows beside it
    others = [ln for ln in _lines(fig) if ln is not ref]
    assert all(_rgb(ln) != _rgb(ref) for ln in others)
    np.testing.assert_allclose(ref.get_xydata(), series.outer_reference_ne_m[:, ::-1])


def test_tracking_error_says_what_it_is_in_words_and_marks_mean_and_max():
    series = synthetic_series(4)
    fig = figures.tracking_error_figure(series, META)
    ax = fig.axes[0]
    title = ax.get_title()
    assert "tracking error" in title and "distance" in title and "reference" in title
    assert ax.get_ylabel().endswith("(m)") and "E(i)" not in ax.get_ylabel()
    e = tracking_errors_m(series.outer_payload_ne_m, series.outer_reference_ne_m)
    mean = _by_label(fig, f"mean {e.mean():.3f} m")
    np.testing.assert_allclose(mean.get_ydata(), e.mean())
    top = _by_label(fig, f"max {e.max():.3f} m")
    assert top.get_ydata()[0] == pytest.approx(e.max())


def test_beta_study_explains_beta_in_words():
    mission = load_mission("paper-obstacles")
    line = np.array([[5.0, 5.0], [100.0, 100.0]])
    fig = beta_study_figure(mission, {"beta = 0.001": line, "beta = 1e-05": line + 3.0})
    ax = fig.axes[0]
    legend = ax.get_legend()
    explained = legend.get_title().get_text()
    assert "goal" in explained and "formation" in explained and "beta" in explained
    assert "planner" in ax.get_title() and "reference path" in ax.get_title()
    assert [t.get_text() for t in legend.get_texts()] == ["beta = 0.001", "beta = 1e-05"]


# The shortest flight that writes every figure: a planner (so the beta study) and a zone (so
# the zone distances); the payload hops 10 m east at the formation's full size (~10 s flown).
SHORT_HOP = """
name = "short-hop"
seed = 0

[world]
n_uavs = 4

[flight]
start_ne_m = [10.0, 10.0]
start_l_m = 5.0

[planner]
goal_ne_m = [10.0, 20.0]

[completion]
time_limit_s = 40.0

[[zones]]
centre_ne_m = [22.0, 15.0]
radius_m = 2.0
"""


def test_report_redraws_every_figure_the_run_wrote(tmp_path: Path):
    mission = tmp_path / "short-hop.toml"
    mission.write_text(SHORT_HOP)
    run = tmp_path / "run"
    fly = subprocess.run([sys.executable, "-m", "slungload.cli", "simulate", "--mission",
                          str(mission), "--json", "--out", str(run)],
                         capture_output=True, text=True, timeout=600)
    assert fly.returncode == 0, fly.stderr
    written = sorted(p.name for p in run.glob("*.png"))
    assert {BETA_STUDY_NAME, "zone_distances.png", *figures.FIGURE_NAMES} == set(written)
    for p in run.glob("*.png"):
        p.unlink()
    rep = subprocess.run([sys.executable, "-m", "slungload.cli", "report", str(run)],
                         capture_output=True, text=True, timeout=300)
    assert rep.returncode == 0, rep.stderr
    assert sorted(p.name for p in run.glob("*.png")) == written
    assert sorted(Path(line).name for line in rep.stdout.split()) == written
    for name in written:
        data = (run / name).read_bytes()
        assert data.startswith(PNG_SIGNATURE) and len(data) > 1000, name
