"""Pause and resume from the page reach the physics process, on its default clock (lockstep
throttled to the wall clock, x1). It answers them before any onboard has started, so no fleet is
needed."""

from __future__ import annotations

import re

import pytest
from browser_helpers import PAGE_S, PY, VIEWPORT, Proc, free_offset, start_web, wait_for_text

from mavlink_fleet import contract

pytestmark = pytest.mark.slow


def test_pause_and_resume_reach_the_physics(browser, tmp_path):
    off = free_offset(4)
    ports = contract.Ports.shifted(off)
    physics = Proc([PY, "-m", "slungload.cli", "physics", "--mission", "klausen-circle",
                    "--port-offset", str(off), "--speed", "1"], tmp_path / "physics.log")
    web = page = None
    try:
        # it compiles (and answers nothing but its boot heartbeat) before it says ready
        physics.wait_stderr("lockstep x1, port", 300.0)
        physics.wait_stderr("; ready", 300.0)
        web, url = start_web(["web", "--listen", f"127.0.0.1:{contract.Ports.shifted(off).gcs_forward}",
                              "--physics", f"127.0.0.1:{ports.physics}",
                              "--mission", "klausen-circle"], tmp_path / "web.log")
        page = browser.new_page(viewport=VIEWPORT)
        page.goto(url)
        wait_for_text(page, "mission state:", PAGE_S)
        page.get_by_role("button", name="Pause").click()
        wait_for_text(page, r"physics: pause/resume accepted", PAGE_S)
        wait_for_text(page, r"mission state: paused", PAGE_S)  # once the physics said so
        physics.wait_stderr("paused", PAGE_S)
        page.get_by_role("button", name="Resume").click()  # the button now offers to resume
        physics.wait_stderr("resumed", PAGE_S)
    finally:
        if page is not None:
            page.close()
        if web is not None:
            web.stop()
        physics.stop()
    log = (tmp_path / "physics.log").read_text()
    assert re.search(r"\[physics\] paused\n(.*\n)*\[physics\] resumed", log), log
