"""The built-in missions flown in one process (issue 3 item 5, issue 4 item 2), and the CLI."""

from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from groundstation.metrics import METRIC_KEYS
from slungload.mission import load_mission
from slungload.runner import run_mission


@pytest.fixture(scope="module")
def circle():
    return run_mission(load_mission("klausen-circle"))


@pytest.fixture(scope="module")
def obstacles():
    return run_mission(load_mission("paper-obstacles"))


def test_klausen_circle_completes_with_small_tracking_error(circle):
    m = circle.metrics
    print(f"klausen-circle: E_mean = {m.e_mean_m:.3f} m, E_max = {m.e_max_m:.3f} m, "
          f"max tilt {m.max_tilt_deg:.1f} deg, max tension {m.max_wire_tension_n:.2f} N")
    assert m.completed, m.failure_reason
    assert m.e_max_m < 0.5
    assert m.mpc_fallback_steps == 0
    # the payload really went round: it covered the whole arc of the trajectory
    traj = circle.mission.trajectory
    path = circle.series.payload_position_ned_m[:, :2]
    travelled = np.sum(np.linalg.norm(np.diff(path, axis=0), axis=1))
    assert travelled == pytest.approx(traj.arc_length_m(traj.duration_s), rel=0.05)


def test_paper_obstacles_without_wind_completes_safely(obstacles):
    m, mission = obstacles.metrics, obstacles.mission
    s = obstacles.series
    print(f"paper-obstacles, no wind: E_mean = {m.e_mean_m:.3f} m (paper 0.35), "
          f"E_max = {m.e_max_m:.3f} m (paper 1.12), clearance {m.min_zone_clearance_m:.2f} m, "
          f"{m.sim_time_s:.0f} s")
    assert m.completed, m.failure_reason
    goal = np.asarray(mission.planner.goal_ne_m)
    assert np.linalg.norm(s.payload_position_ned_m[-1, :2] - goal) <= 1.0
    # every UAV centre at least d_UAV outside every zone's true circle
    d_uav = mission.world.vehicle.radius_m
    for z in mission.zones:
        dist = np.linalg.norm(s.uav_position_ned_m[:, :, :2] - np.asarray(z.centre_ne_m),
                              axis=-1)
        assert dist.min() >= z.radius_m + d_uav
    assert m.min_uav_separation_m >= 2 * d_uav
    assert np.all(np.asarray(m.slack_time_s) == 0.0), "a wire went slack"
    assert m.max_tilt_deg < 30.0


def test_paper_obstacles_in_gust_and_turbulence_completes_at_or_below_the_paper():
    import dataclasses

    from vehicle_sim.atmosphere import GustConfig, TurbulenceConfig

    mission = load_mission("paper-obstacles")
    air = dataclasses.replace(mission.atmosphere, turbulence=TurbulenceConfig(w20_m_s=5.0),
                              gust=GustConfig(amplitude_ned_m_s=(2.0, 2.0, 0.0)))
    m = run_mission(dataclasses.replace(mission, atmosphere=air)).metrics
    print(f"paper-obstacles, W20 = 5 m/s, gust [2, 2, 0] m/s: E_mean = {m.e_mean_m:.3f} m "
          f"(paper 0.53), E_max = {m.e_max_m:.3f} m (paper 1.38), tilt {m.max_tilt_deg:.1f} deg")
    assert m.completed, m.failure_reason
    assert m.e_mean_m <= 0.53 and m.e_max_m <= 1.38


def test_beta_study_figure_is_written(tmp_path: Path):
    from slungload.run_folder import beta_paths, draw_beta_study

    mission = load_mission("paper-obstacles")
    paths = beta_paths(mission)
    a, b = paths["beta = 0.001"], paths["beta = 1e-05"]
    gap = max(np.min(np.linalg.norm(b - p, axis=1)) for p in a)  # one-sided Hausdorff
    print(f"beta study: the two reference paths are up to {gap:.1f} m apart")
    assert gap > 5.0
    out = draw_beta_study(mission, tmp_path / "beta.png")
    assert out.stat().st_size > 10_000


def test_simulate_cli_prints_metrics_and_writes_the_run_folder(tmp_path: Path):
    out = tmp_path / "run"
    proc = subprocess.run(
        [sys.executable, "-m", "slungload.cli", "simulate", "--mission", "klausen-circle",
         "--json", "--out", str(out)],
        capture_output=True, text=True, timeout=600,
    )
    assert proc.returncode == 0, proc.stderr
    lines = proc.stdout.strip().splitlines()
    assert len(lines) == 1  # one JSON object, nothing else on stdout
    metrics = json.loads(lines[0])
    assert list(metrics) == list(METRIC_KEYS)
    assert metrics["completed"] is True
    assert "t = " in proc.stderr  # progress went to stderr
    for name in ("metrics.json", "timeseries.npz", "mission.toml", "paths.png",
                 "tracking_error.png", "wire_tensions.png", "attitude_uav1.png"):
        assert (out / name).is_file(), name
    assert json.loads((out / "metrics.json").read_text())["e_mean_m"] == metrics["e_mean_m"]
    # report redraws the figures from the saved series
    (out / "paths.png").unlink()
    rep = subprocess.run([sys.executable, "-m", "slungload.cli", "report", str(out)],
                         capture_output=True, text=True, timeout=300)
    assert rep.returncode == 0, rep.stderr
    assert (out / "paths.png").is_file()
    # and the resolved mission flies the same run again
    again = subprocess.run(
        [sys.executable, "-m", "slungload.cli", "simulate", "--mission",
         str(out / "mission.toml"), "--json"], capture_output=True, text=True, timeout=600)
    assert json.loads(again.stdout)["e_mean_m"] == metrics["e_mean_m"]


def test_bad_cli_input_names_the_field(tmp_path: Path):
    proc = subprocess.run(
        [sys.executable, "-m", "slungload.cli", "simulate", "--mission", "klausen-circle",
         "--turbulence", "-3", "--json"], capture_output=True, text=True, timeout=300)
    assert proc.returncode == 2
    assert "w20_m_s" in proc.stderr and proc.stdout == ""
