"""Helpers of the browser tests: the browser's view of the page, and the processes under test."""

from __future__ import annotations

import os
import re
import subprocess
import sys
import threading
import time
from pathlib import Path

from waiting import wait_until

CHROMIUM = "/usr/bin/chromium"
CHROMIUM_ARGS = ["--headless", "--no-sandbox", "--enable-unsafe-swiftshader", "--disable-gpu",
                 "--disable-background-networking"]
PY = sys.executable
# Deadlines of the waits below. Generous: a busy host (two cores shared with other test runs)
# can take seconds to render a page or answer a click, and a wait returns as soon as its
# condition holds, so only a failing test waits this long.
PAGE_S = 60.0


def page_text(page) -> str:
    return page.locator("body").inner_text()


def wait_for_text(page, pattern: str, timeout_s: float, *, also=None) -> re.Match:
    """Poll the page until ``pattern`` matches its text; ``also()`` runs between polls."""
    deadline = time.monotonic() + timeout_s
    text = ""
    while time.monotonic() < deadline:
        text = page_text(page)
        if (m := re.search(pattern, text)) is not None:
            return m
        if also is not None:
            also()
        time.sleep(0.1)
    raise AssertionError(f"the page never showed /{pattern}/ in {timeout_s} s; it shows:\n"
                         f"{text[:1500]}")


def sim_time_s(page) -> float:
    return float(wait_for_text(page, r"sim time ([0-9.]+) s", PAGE_S).group(1))


def wait_for_sim_time_after(page, t_s: float, timeout_s: float = PAGE_S) -> float:
    """The panel's simulation time once it shows more than ``t_s``."""
    def later():
        t = float(wait_for_text(page, r"sim time ([0-9.]+) s", timeout_s).group(1))
        return t if t > t_s else None

    return wait_until(later, timeout_s, f"the panel's sim time never passed {t_s} s")


def scene_tree(page) -> dict:
    """The browser's own scene tree: node name -> visible (viser's e2e hook)."""
    return page.evaluate("""() => {
        const s = window.__viserSceneTree.getState();
        const out = {};
        for (const [k, v] of Object.entries(s)) out[k] = v.effectiveVisibility !== false;
        return out;
    }""")


def node_position(page, name: str) -> list[float] | None:
    return page.evaluate("(n) => { const p = window.__viserMutable.nodePoseData[n];"
                         " return p ? p.position : null; }", name)


VIEWPORT = {"width": 1600, "height": 1000}  # the screen (issue 16)

_SCENE_VIEW = """([names, offsets]) => {
    const m = window.__viserMutable, cam = m.camera, canvas = m.canvas;
    if (!cam || !canvas) return null;
    cam.updateMatrixWorld();
    const r = canvas.getBoundingClientRect(), V = cam.position.constructor;
    const c = cam.matrixWorld.elements, nodes = {};
    const points = names.map((n) => [n, n, [0, 0, 0]]).concat(offsets);
    for (const [key, n, local] of points) {
        const ref = m.nodeRefFromName[n], obj = ref && (ref.current ?? ref);
        if (!obj || !obj.matrixWorld) { nodes[key] = null; continue; }
        obj.updateWorldMatrix(true, false);
        const p = obj.localToWorld(new V(...local)), q = p.clone().project(cam);
        nodes[key] = {world: p.toArray(),
                      px: [r.x + (q.x + 1) / 2 * r.width, r.y + (1 - q.y) / 2 * r.height],
                      in_front: q.z > -1 && q.z < 1};
    }
    return {canvas: [r.x, r.y, r.width, r.height], fov_deg: cam.fov, aspect: cam.aspect,
            position: cam.position.toArray(), forward: [-c[8], -c[9], -c[10]], nodes};
}"""


def scene_view(page, names: list[str],
               offsets: dict[str, tuple[str, tuple[float, float, float]]] | None = None
               ) -> dict | None:
    """The browser's camera (position, forward, fov, aspect), the canvas rectangle (CSS px)
    and, for each named scene node, its world position and where three.js' own projection
    puts it on the page (None for a node not in the scene yet). ``offsets``: more points,
    key -> (node, position in that node's frame), for what is no three.js object of its own
    (viser draws every label in one instanced mesh)."""
    extra = [[k, n, list(p)] for k, (n, p) in (offsets or {}).items()]
    return page.evaluate(_SCENE_VIEW, [names, extra])


_ON_SCREEN = """(el) => {
    const r = el.getBoundingClientRect();
    const inside = r.width > 0 && r.height > 0 && r.left >= 0 && r.top >= 0
        && r.right <= window.innerWidth && r.bottom <= window.innerHeight;
    const hit = inside && document.elementFromPoint(r.left + r.width / 2, r.top + r.height / 2);
    return {shown: !!hit && (el.contains(hit) || hit.contains(el)),
            rect: [r.left, r.top, r.right, r.bottom]};
}"""


def on_screen(locator) -> dict:
    """Whether the element is on the screen as the page is now, unscrolled: inside the
    viewport and the topmost thing at its centre (not clipped by a scrolled panel, not covered
    by a tooltip); with its rectangle."""
    return locator.evaluate(_ON_SCREEN)


def slider(page, label: str):
    """(track, thumb) of the GUI slider labelled ``label``."""
    row = page.get_by_text(label, exact=True).locator(
        "xpath=ancestor::div[.//div[contains(@class,'mantine-Slider-root')]][1]")
    return row.locator(".mantine-Slider-root"), row.locator("[role=slider]")


def click_slider(page, label: str, fraction: float) -> float:
    """Click the slider's track at ``fraction`` of its length; returns the value it shows.
    (The panel reflows as its text updates, so a click that lands elsewhere is repeated.)"""
    track, thumb = slider(page, label)
    lo, hi = (float(thumb.get_attribute(a)) for a in ("aria-valuemin", "aria-valuemax"))
    for _ in range(5):
        track.scroll_into_view_if_needed()
        box = track.bounding_box()
        page.mouse.click(box["x"] + fraction * box["width"], box["y"] + box["height"] / 2)
        value = float(thumb.get_attribute("aria-valuenow"))
        if abs(value - (lo + fraction * (hi - lo))) < 0.08 * (hi - lo):
            return value
    raise AssertionError(f"the slider {label!r} shows {value}, not ~{fraction:.0%} of "
                         f"[{lo}, {hi}]")


def checkbox(page, label: str):
    """The GUI checkbox labelled ``label``."""
    return page.get_by_text(label, exact=True).locator(
        "xpath=ancestor::div[.//input[@type='checkbox']][1]").locator("input[type=checkbox]")


def close_notifications(page) -> None:
    """Close viser's notifications (e.g. "software WebGL") so they cover nothing."""
    notes = page.locator(".mantine-Notification-root")
    for button in page.locator(".mantine-Notification-closeButton").all():
        button.click()
    deadline = time.monotonic() + PAGE_S
    while notes.count() and time.monotonic() < deadline:  # they fade out
        time.sleep(0.05)


def canvas_screenshot(page) -> bytes:
    """PNG of the 3D canvas left of the control panel and above the axes widget (bottom
    left), notifications closed: what is left is the scene alone."""
    close_notifications(page)
    box = page.locator("canvas").first.bounding_box()
    clip = {"x": box["x"], "y": box["y"], "width": box["width"] * 0.7,
            "height": box["height"] * 0.85}
    return page.screenshot(clip=clip)


class Proc:
    """A child process whose stdout is collected by a thread (so it never blocks)."""

    def __init__(self, argv: list[str], log_path: Path) -> None:
        self.log_path = log_path
        self._log = open(log_path, "w")  # noqa: SIM115
        self.proc = subprocess.Popen(argv, stdout=subprocess.PIPE, stderr=self._log, text=True,
                                     env=dict(os.environ, PYTHONUNBUFFERED="1"))
        self.lines: list[str] = []
        self._reader = threading.Thread(target=self._read, daemon=True)
        self._reader.start()

    def _read(self) -> None:
        for line in self.proc.stdout:
            self.lines.append(line.rstrip("\n"))

    def wait_line(self, prefix: str, timeout_s: float) -> str:
        deadline = time.monotonic() + timeout_s
        while time.monotonic() < deadline:
            for line in self.lines:
                if line.startswith(prefix):
                    return line
            if self.proc.poll() is not None:
                break
            time.sleep(0.05)
        raise AssertionError(f"no '{prefix}' line from {self.proc.args[3:5]}; stderr:\n"
                             f"{self.log_path.read_text()[-3000:]}")

    def wait_stderr(self, text: str, timeout_s: float) -> None:
        """Wait until the process has logged ``text`` (its stderr goes to the log file)."""
        deadline = time.monotonic() + timeout_s
        while time.monotonic() < deadline:
            if text in self.log_path.read_text():
                return
            if self.proc.poll() is not None:
                break
            time.sleep(0.05)
        raise AssertionError(f"{self.proc.args[3:5]} never logged {text!r}:\n"
                             f"{self.log_path.read_text()[-3000:]}")

    def stop(self, grace_s: float = 5.0) -> None:
        if self.proc.poll() is None:
            self.proc.terminate()
            try:
                self.proc.wait(grace_s)
            except subprocess.TimeoutExpired:
                self.proc.kill()
                self.proc.wait()
        self._log.close()


def start_web(argv: list[str], log_path: Path) -> tuple[Proc, str]:
    """``python -m web.cli ARGV`` on a free web port; returns (process, URL)."""
    p = Proc([PY, "-m", "web.cli", *argv, "--port", "0"], log_path)
    try:
        url = p.wait_line("web view: ", 300.0).split()[-1]
    except AssertionError:
        p.stop()
        raise
    return p, url


def free_offset(n_uavs: int) -> int:
    """A port offset whose every SITL UDP port (mavlink_fleet.contract.Ports) is free now."""
    from mavlink_fleet import transport

    return transport.free_port_offset(n_uavs)
