"""The browser view of a real SITL flight (issue 6, done-when 1 and 2): checks on what the page
showed during the session's flight (web_flight.py)."""

from __future__ import annotations

import json
import re

import numpy as np
import pytest
from web_flight import CANVAS_MIN_COLOURED, CANVAS_MIN_STD

pytestmark = pytest.mark.slow  # a SITL flight watched in the browser


def test_mission_state_goes_from_waiting_to_flying(flight):
    assert flight.states[0] == "no ground station yet"
    assert flight.states[1:3] == ["waiting", "flying"]
    assert flight.gcs_code == 0
    # then the ground station's verdict (the turbulence set from the page may fail the mission)
    completed = json.loads((flight.run / "metrics.json").read_text())["completed"]
    assert flight.states[3] == ("completed" if completed else "failed"), flight.final_text[:600]


def test_simulation_time_advances_in_the_panel(flight):
    assert flight.sim_b > flight.sim_a > 0.0
    # the measured speed, whatever this host manages (lockstep: a busy host slows the flight)
    speed = re.search(r"speed \(sim s per wall s\) x([0-9.]+)", flight.flying_text)
    assert speed is not None and float(speed.group(1)) > 0.0, flight.flying_text[:800]


def test_canvas_shows_the_scene(flight):
    stats = flight.canvas  # web_flight: what an empty canvas and a flight's scene measure
    assert (stats["std"] > CANVAS_MIN_STD and stats["coloured_px"] > CANVAS_MIN_COLOURED), stats
    assert (flight.run / "web" / "2_flying.png").stat().st_size > 20_000


def test_m_uavs_and_the_payload_are_in_the_browser_scene(flight):
    tree = flight.tree
    uavs = sorted(k for k in tree if re.fullmatch(r"/fleet/uav\d+", k))
    assert uavs == sorted(f"/fleet/uav{i}" for i in range(1, flight.n_uavs + 1))
    assert all(tree[k] for k in uavs), "a UAV node is hidden"
    assert tree.get("/payload") and tree.get("/formation/wires")
    assert tree.get("/mpc_prediction"), "the onboards' MPC predictions are not drawn"
    # placed where the telemetry says: UAVs at the flight altitude (z up), payload below them
    z_uav = np.array([p[2] for p in flight.uav_positions])
    assert np.allclose(z_uav, 10.0, atol=1.0), z_uav
    assert 0.5 < flight.payload_position[2] < z_uav.min() - 1.0
    assert f"scene: {flight.n_uavs} UAVs · payload · {flight.n_uavs} wires" in flight.text


def test_turbulence_slider_changes_the_physics(flight):
    assert flight.slider_value == pytest.approx(9.0, abs=1.0)  # clicked at 60 % of 0..15
    assert flight.physics_w20 == pytest.approx(flight.slider_value)
    assert flight.page_w20 == pytest.approx(flight.slider_value)
    line = re.search(r"turbulence W20 set to ([0-9.]+) m/s at t = ([0-9.]+) s",
                     flight.physics_log)
    assert line is not None and float(line.group(1)) == pytest.approx(flight.slider_value)
    assert float(line.group(2)) > 0.0  # while flying (the clock only runs once started)


def test_gust_button_reaches_the_physics(flight):
    assert flight.gust_text == "physics: gust accepted"
    assert re.search(r"gust \(0\.0, 4\.0, 0\.0\) m/s triggered", flight.physics_log)
