"""A real browser (Debian's chromium driven by Playwright) for the web tests.

Without a browser the browser tests skip, saying why; under CI (CI=true) they fail instead.
"""

from __future__ import annotations

import os

import pytest
from browser_helpers import CHROMIUM, CHROMIUM_ARGS


def _no_browser(reason: str):
    if os.environ.get("CI") == "true":
        pytest.fail(f"CI needs a browser for the web tests: {reason}")
    pytest.skip(f"no browser for the web tests: {reason} (apt-get install -y chromium; "
                "pip install playwright)")


@pytest.fixture(scope="session")
def browser():
    try:
        from playwright.sync_api import sync_playwright
    except ImportError:
        _no_browser("the playwright Python package is not installed")
    if not os.path.exists(CHROMIUM):
        _no_browser(f"{CHROMIUM} does not exist")
    with sync_playwright() as p:
        try:
            b = p.chromium.launch(executable_path=CHROMIUM, args=CHROMIUM_ARGS)
        except Exception as exc:  # noqa: BLE001 - any launch failure means: no browser
            _no_browser(f"chromium did not start: {exc}")
        yield b
        b.close()


@pytest.fixture(scope="session")
def flight(browser, tmp_path_factory):
    """One klausen-circle SITL flight watched in the browser; its run folder keeps a
    screenshot of each state the page went through (web/*.png)."""
    from web_flight import fly_and_watch

    return fly_and_watch(browser, tmp_path_factory.mktemp("web_live") / "run")
