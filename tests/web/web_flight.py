"""One SITL flight watched in the browser at 1600 x 1000 (session fixture ``flight`` in
conftest.py).

The fleet is started process by process (``slungload gcs|physics|onboard``), the ground station
first, so the page can be seen to say "waiting" before the UAVs exist; the web process
listens where the ground station forwards and knows the run folder (``--run-folder``). The
mission fails on purpose at its end: a separation margin no formation keeps gives a failure
reason longer than a STATUSTEXT holds. The flight records what the page showed and what the
physics did, and saves a screenshot of each state in the run folder (web/*.png);
test_web_live.py and test_web_view.py check it, test_web_replay.py replays its run folder.
"""

from __future__ import annotations

import dataclasses
import io
import re
import time
from types import SimpleNamespace

import numpy as np
from browser_helpers import (
    PAGE_S,
    PY,
    VIEWPORT,
    Proc,
    canvas_screenshot,
    click_slider,
    close_notifications,
    free_offset,
    node_position,
    on_screen,
    page_text,
    scene_tree,
    scene_view,
    sim_time_s,
    slider,
    start_web,
    wait_for_sim_time_after,
    wait_for_text,
)
from waiting import wait_until

from mavlink_fleet import contract, transport
from slungload.mission import load_mission, mission_to_toml
from web.scene import LABEL_HEIGHT_M, LABEL_SCREEN_SCALE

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
# no formation keeps its UAVs 20 m + 2 d_UAV apart: the flight fails at its end, and its reason
# "UAVs came 5.6 m apart (limit 20.60 m)" overflows the ground station's 50-byte STATUSTEXT
SEPARATION_MARGIN_M = 20.0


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


def _framed(page, m: int) -> dict:
    """The browser's camera and scene once the follow camera looks at the formation: every
    UAV, its label and the payload in the scene, the camera's forward pointing at the centre
    of their box (within 1 degree)."""
    names = [f"/fleet/uav{i}" for i in range(1, m + 1)] + ["/payload"]
    labels = {f"/fleet/uav{i}/label": (f"/fleet/uav{i}", (0.0, 0.0, LABEL_HEIGHT_M))
              for i in range(1, m + 1)}
    last: dict = {}

    def framed():
        view = scene_view(page, names, labels)
        last["view"] = view
        if view is None or any(v is None for v in view["nodes"].values()):
            return None
        pts = np.array([view["nodes"][n]["world"] for n in names])
        centre = (pts.min(axis=0) + pts.max(axis=0)) / 2
        to_centre = centre - np.array(view["position"])
        cos = np.dot(view["forward"], to_centre) / (np.linalg.norm(view["forward"])
                                                   * np.linalg.norm(to_centre))
        return view if cos > np.cos(np.radians(1.0)) else None

    return wait_until(framed, PAGE_S, lambda: f"the camera never looked at the formation: "
                                             f"{last.get('view')}", poll_s=0.3)


def _label_width_px(page, text: str, font_px: float) -> float:
    """The width of ``text`` in the page's sans-serif font at ``font_px`` (the labels' own
    font stack is the system one: the test's margin covers the difference)."""
    return page.evaluate("""([t, px]) => { const c = document.createElement("canvas")
        .getContext("2d"); c.font = px + "px system-ui, -apple-system, sans-serif";
        return c.measureText(t).width; }""", [text, font_px])


def _above_the_fold(page) -> dict:
    """For each thing the panels must show unscrolled at 1600 x 1000: on_screen()."""
    track, _ = slider(page, "Turbulence W20")
    things = {
        "mission state": page.locator("p").filter(has_text="mission state:").first,
        "sim time": page.locator("p").filter(has_text="sim time").first,
        "Pause/Resume": page.get_by_role("button", name=re.compile(r"^(Pause|Resume)$")),
        "Turbulence W20": track,
        "Trigger gust": page.get_by_role("button", name="Trigger gust"),
        "legend": page.get_by_text("payload reference (from the way-points)"),
        "legend's tension scale": page.get_by_text("wire tension (N)", exact=True),
    }
    return {name: on_screen(loc) for name, loc in things.items()}


def _shoot(page, run, name: str) -> None:
    """A screenshot of the page as it is, into the run folder's web/."""
    close_notifications(page)
    page.screenshot(path=str(run / "web" / f"{name}.png"))


def _opacity(page) -> float:
    """The opacity the state line is drawn with (viser dims a page whose server is gone)."""
    return page.locator("p").filter(has_text="mission state:").first.evaluate(
        """(el) => { let o = 1; for (let e = el; e; e = e.parentElement)
            o *= +getComputedStyle(e).opacity; return o; }""")


def fly_and_watch(browser, run):
    """Fly MISSION with the web view open in ``browser``; return what was seen."""
    logs = run / "logs"
    logs.mkdir(parents=True)
    base = load_mission(MISSION)
    # 36 s of flight instead of 50 (x2: 18 s of wall time, time enough for the clicks)
    mission = dataclasses.replace(
        base, trajectory=dataclasses.replace(base.trajectory, accelerate_s=12.0,
                                             cruise_s=12.0, decelerate_s=12.0),
        completion=dataclasses.replace(base.completion,
                                       separation_margin_m=SEPARATION_MARGIN_M))
    mfile = run / "mission.toml"
    mfile.write_text(mission_to_toml(mission))
    m = mission.world.n_uavs
    off = free_offset(m)
    ports = contract.Ports.shifted(off)
    listen = contract.Ports.shifted(off).gcs_forward
    common = ["--mission", str(mfile), "--port-offset", str(off)]
    obs = SimpleNamespace(run=run, n_uavs=m, physics_port=ports.physics, states=[])
    (run / "web").mkdir()
    procs: list[Proc] = []
    page = None
    try:
        web, url = start_web(["web", "--listen", f"127.0.0.1:{listen}", "--physics",
                              f"127.0.0.1:{ports.physics}", "--mission", str(mfile),
                              "--run-folder", str(run)], logs / "web.log")
        procs.append(web)
        page = browser.new_page(viewport=VIEWPORT)
        page.goto(url)
        obs.states.append(wait_for_text(page, r"mission state: ([^\n]+)", PAGE_S).group(1))
        obs.open_text = page_text(page)
        _shoot(page, run, "1_open")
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

        # paused, the page says so, and the measured speed falls to zero (the clock stands):
        # the slow looks at the page are taken then, while the flight waits for them (once
        # the clock has run: the physics logs the turbulence set below at its t > 0)
        wait_for_sim_time_after(page, 0.0, CONTROL_S)
        page.get_by_role("button", name="Pause").click()
        obs.paused_state = wait_for_text(page, r"mission state: (paused[^\n]*)",
                                         CONTROL_S).group(1)
        wait_for_text(page, r"speed \(sim s per wall s\) x0\.00", CONTROL_S)
        _shoot(page, run, "3_paused")
        # the view at the 1600 x 1000: the formation framed, what stays unscrolled
        obs.view = _framed(page, m)
        obs.label_font_px = 12.0 * LABEL_SCREEN_SCALE  # viser: 12 CSS px at scale 1
        obs.label_width_px = _label_width_px(page, f"UAV {m}", obs.label_font_px)
        obs.fold = _above_the_fold(page)
        # the slider's value tooltip, shown while its thumb is held, covers not the Pause
        # button above it (held where it is: the value does not change)
        _, thumb = slider(page, "Turbulence W20")
        box = thumb.bounding_box()
        page.mouse.move(box["x"] + box["width"] / 2, box["y"] + box["height"] / 2)
        page.mouse.down()
        try:
            tooltip = page.locator(".mantine-Slider-label")
            tooltip.wait_for(state="visible", timeout=PAGE_S * 1000)
            obs.tooltip = on_screen(tooltip)
            obs.pause_under_tooltip = on_screen(
                page.get_by_role("button", name=re.compile(r"^(Pause|Resume)$")))
        finally:
            page.mouse.up()
        obs.charts_text = page.locator(".u-legend").all_inner_texts()
        # turbulence: drive the slider in the page, then ask the physics; and a gust. Both
        # while paused (the clock stood after the start, t > 0): a flight left to fly on
        # ends in 18 s of wall time at x2, which these clicks can outlast on a busy host,
        # and the view refuses disturbances once the flight is over
        obs.slider_value = click_slider(page, "Turbulence W20", 0.6)
        obs.page_w20 = float(wait_for_text(
            page, rf"physics: turbulence W20 = ({obs.slider_value:g}) m/s", CONTROL_S).group(1))
        obs.physics_w20 = _read_w20(ports.physics)
        page.get_by_role("button", name="Trigger gust").click()
        obs.gust_text = wait_for_text(page, r"physics: gust \w+", CONTROL_S).group(0)
        page.get_by_role("button", name="Resume").click()
        obs.resumed_state = wait_for_text(page, r"mission state: (flying)", CONTROL_S).group(1)
        # the panel's simulation time advances (however fast this host flies it): read at
        # once after the resume, while most of the mission is still to fly (the clock stands
        # once the mission ends)
        obs.sim_a = sim_time_s(page)
        obs.sim_b = wait_for_sim_time_after(page, obs.sim_a, CONTROL_S)
        # and the measured speed comes back from the pause's x0.00 (it needs 0.5 s of wall
        # time between two telemetry samples); the page's text then is kept for the test
        obs.flying_text = wait_for_text(page, r"speed \(sim s per wall s\) x(?!0\.00\b)[0-9.]+",
                                        CONTROL_S).string
        _shoot(page, run, "2_flying")

        obs.tree = scene_tree(page)
        obs.uav_positions = [node_position(page, f"/fleet/uav{i}") for i in range(1, m + 1)]
        obs.payload_position = node_position(page, "/payload")
        obs.text = page_text(page)
        obs.canvas = _settled_canvas(page)

        gcs.proc.wait(timeout=FLIGHT_S)
        obs.gcs_code = gcs.proc.returncode
        obs.states.append(wait_for_text(page, r"mission state: (completed|failed)",
                                        CONTROL_S).group(1))
        # the outcome in the terminal's words, once the view has read metrics.json
        wait_for_text(page, rf"replay: slungload replay {re.escape(str(run))}", CONTROL_S)
        obs.final_text = page_text(page)
        _shoot(page, run, "4_over")
        page.get_by_role("button", name="Pause").click()
        obs.refusal = wait_for_text(page, r"pause refused: [^\n]+", CONTROL_S).group(0)
        _shoot(page, run, "5_pause_refused")
        # the view stopped (as slungload sitl stops it): the page keeps the end, dimmed
        web.stop()
        wait_until(lambda: _opacity(page) < 0.9, PAGE_S, "the page never noticed the view stop")
        obs.stopped_text = page_text(page)
        _shoot(page, run, "6_view_stopped")
    finally:
        if page is not None:
            page.close()
        for p in reversed(procs):
            p.stop()
    obs.physics_log = (logs / "physics.log").read_text()
    return obs
