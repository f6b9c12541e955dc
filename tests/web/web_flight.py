"""One SITL flight watched in the browser (session fixture ``flight`` in conftest.py).

The fleet is started process by process (``slungload gcs|physics|onboard``), the ground station
first, so the page can be seen to say "waiting" before the UAVs exist; the web process
listens where the ground station forwards. The flight records what the page showed and what the
physics did; test_web_live.py checks it, test_web_replay.py replays its run folder.
"""

from __future__ import annotations

import dataclasses
import io
import time
from types import SimpleNamespace

import numpy as np
from browser_helpers import (
    PAGE_S,
    PY,
    Proc,
    canvas_screenshot,
    click_slider,
    free_offset,
    node_position,
    page_text,
    scene_tree,
    sim_time_s,
    start_web,
    wait_for_sim_time_after,
    wait_for_text,
)

from mavlink_fleet import contract, transport
from slungload.mission import load_mission, mission_to_toml

MISSION = "klausen-circle"
# Lockstep throttled to twice the wall clock (the physics' default clock, --speed 2; the
# onboards in lockstep too): the page is clicked while the UAVs fly, and a flight as fast as
# possible (--lockstep) of this mission (36 s simulated) can end in 4 s of wall time, before
# the clicks are done. A busy host only slows the flight down; nothing here assumes its speed.
SPEED = 2.0
CONTROL_S = 60.0  # deadline for an answer of the physics to a control of the page
# deadline for the whole flight: 36 s simulated at x2, or slower on a busy host (lockstep
# never skips a step: a slow host makes a slow flight)
FLIGHT_S = 600.0
CLI = [PY, "-m", "slungload.cli"]


def _read_w20(physics_port: int) -> float:
    """Ask the physics process itself (PARAM_REQUEST_READ) which W20 it applies."""
    link = transport.Link(0, src_system=contract.SYS_GCS, src_component=200)
    try:
        req = link.mav.param_request_read_encode(contract.SYS_PAYLOAD, contract.COMP_AUTOPILOT,
                                                 contract.PARAM_TURBULENCE.encode(), -1)
        deadline = time.monotonic() + CONTROL_S
        while time.monotonic() < deadline:
            link.send(req, (contract.HOST, physics_port))
            for msg, _, _ in link.poll(0.3):
                if msg.get_type() == "PARAM_VALUE":
                    return float(msg.param_value)
        raise AssertionError("the physics process did not answer PARAM_REQUEST_READ")
    finally:
        link.close()


def _canvas_stats(png: bytes) -> dict:
    from PIL import Image

    img = np.asarray(Image.open(io.BytesIO(png)).convert("RGB")).astype(float)
    grey = img.mean(axis=2)
    return {"std": float(grey.std()),
            "coloured_px": float(np.mean(img.max(axis=2) - img.min(axis=2) > 60))}


# an empty viser canvas on this page layout: std ~ 6, no saturated pixels; a flight's scene
# (grid, paths, UAVs, wires, way-points): std ~ 14, ~0.4 % saturated
CANVAS_MIN_STD = 9.0
CANVAS_MIN_COLOURED = 0.001


def _settled_canvas(page, timeout_s: float = 60.0) -> dict:
    """The canvas's statistics once the scene is drawn: a software-rendered WebGL canvas on a
    busy host can be a few frames behind the scene tree, so re-take the picture until it
    shows more than an empty canvas would (CANVAS_MIN_*) or timeout_s passes;
    the most detailed picture seen is returned either way (the test judges it)."""
    best: dict | None = None
    deadline = time.monotonic() + timeout_s
    while True:
        stats = _canvas_stats(canvas_screenshot(page))
        if best is None or stats["std"] > best["std"]:
            best = stats
        shows = stats["std"] > CANVAS_MIN_STD and stats["coloured_px"] > CANVAS_MIN_COLOURED
        if shows or time.monotonic() > deadline:
            return best
        time.sleep(0.5)


def fly_and_watch(browser, run):
    """Fly MISSION with the web view open in ``browser``; return what was seen."""
    logs = run / "logs"
    logs.mkdir(parents=True)
    base = load_mission(MISSION)
    # 36 s of flight instead of 50 (x2: 18 s of wall time, time enough for the clicks)
    mission = dataclasses.replace(base, trajectory=dataclasses.replace(
        base.trajectory, accelerate_s=12.0, cruise_s=12.0, decelerate_s=12.0))
    mfile = run / "mission.toml"
    mfile.write_text(mission_to_toml(mission))
    m = mission.world.n_uavs
    off = free_offset(m)
    ports = contract.Ports.shifted(off)
    listen = contract.Ports.shifted(off).gcs_forward
    common = ["--mission", str(mfile), "--port-offset", str(off)]
    obs = SimpleNamespace(run=run, n_uavs=m, physics_port=ports.physics, states=[])
    procs: list[Proc] = []
    page = None
    try:
        web, url = start_web(["web", "--listen", f"127.0.0.1:{listen}", "--physics",
                              f"127.0.0.1:{ports.physics}", "--mission", str(mfile)],
                             logs / "web.log")
        procs.append(web)
        page = browser.new_page(viewport={"width": 1400, "height": 860})
        page.goto(url)
        obs.states.append(wait_for_text(page, r"mission state: ([^\n]+)", PAGE_S).group(1))
        gcs = Proc([*CLI, "gcs", *common, "--out", str(run), "--forward",
                    f"127.0.0.1:{listen}"], logs / "gcs.log")
        procs.append(gcs)
        obs.states.append(wait_for_text(page, r"mission state: (waiting)", 300.0).group(1))
        physics = Proc([*CLI, "physics", *common, "--speed", str(SPEED)],
                       logs / "physics.log")
        procs.append(physics)
        for i in range(1, m + 1):
            procs.append(Proc([*CLI, "onboard", "--id", str(i), *common],
                              logs / f"onboard_{i}.log"))
        # every process compiles before it says ready, then the ground station starts
        obs.states.append(wait_for_text(page, r"mission state: (flying)", 300.0).group(1))

        # turbulence: drive the slider in the page, then ask the physics
        obs.slider_value = click_slider(page, "Turbulence W20", 0.6)
        obs.page_w20 = float(wait_for_text(
            page, rf"physics: turbulence W20 = ({obs.slider_value:g}) m/s", CONTROL_S).group(1))
        obs.physics_w20 = _read_w20(ports.physics)
        page.get_by_role("button", name="Trigger gust").click()
        obs.gust_text = wait_for_text(page, r"physics: gust \w+", CONTROL_S).group(0)

        # the panel's simulation time advances (however fast this host flies it)
        obs.sim_a = sim_time_s(page)
        obs.sim_b = wait_for_sim_time_after(page, obs.sim_a, CONTROL_S)
        # the measured speed needs 0.5 s of wall time between two telemetry samples
        wait_for_text(page, r"speed \(sim s per wall s\) x[0-9.]+", CONTROL_S)
        obs.tree = scene_tree(page)
        obs.uav_positions = [node_position(page, f"/fleet/uav{i}") for i in range(1, m + 1)]
        obs.payload_position = node_position(page, "/payload")
        obs.text = page_text(page)
        obs.canvas = _settled_canvas(page)
        page.screenshot(path=str(run / "web_view.png"))

        gcs.proc.wait(timeout=FLIGHT_S)
        obs.gcs_code = gcs.proc.returncode
        obs.states.append(wait_for_text(page, r"mission state: (completed|failed)",
                                        CONTROL_S).group(1))
        obs.final_text = page_text(page)
    finally:
        if page is not None:
            page.close()
        for p in reversed(procs):
            p.stop()
    obs.physics_log = (logs / "physics.log").read_text()
    return obs
