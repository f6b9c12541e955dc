"""The page's flight controls beyond loopback (issue 13): without the run's token a visitor's
"Trigger gust" changes nothing in the physics, with it the gust is triggered. The web view is
bound to every interface with ``--allow-control``; both browsers reach it on 127.0.0.1."""

from __future__ import annotations

import re

import pytest
from browser_helpers import PAGE_S, PY, VIEWPORT, Proc, free_offset, start_web, wait_for_text

from mavlink_fleet import contract

pytestmark = pytest.mark.slow

GUST = r"\[physics\] gust .* triggered at t ="


def _open(browser, url: str, web, page_says: str, web_says: str):
    """A new page at ``url`` once it shows ``page_says`` and the web view logged ``web_says``;
    (the page, its "Trigger gust" button)."""
    page = browser.new_page(viewport=VIEWPORT)
    page.goto(url)
    wait_for_text(page, page_says, PAGE_S)
    web.wait_stderr(web_says, PAGE_S)
    button = page.get_by_role("button", name="Trigger gust")
    button.wait_for(timeout=PAGE_S * 1000)
    return page, button


def test_only_the_token_url_triggers_a_gust(browser, tmp_path):
    off = free_offset(4)
    ports = contract.Ports.shifted(off)
    physics = Proc([PY, "-m", "slungload.cli", "physics", "--mission", "klausen-circle",
                    "--port-offset", str(off), "--speed", "1"], tmp_path / "physics.log")
    web = visitor = owner = None
    try:
        physics.wait_stderr("; ready", 300.0)
        web, url = start_web(["web", "--host", "0.0.0.0", "--allow-control",
                              "--listen", f"127.0.0.1:{ports.gcs_forward}",
                              "--physics", f"127.0.0.1:{ports.physics}",
                              "--mission", "klausen-circle"], tmp_path / "web.log")
        m = re.fullmatch(r"http://0\.0\.0\.0:(\d+)/\?websocket=ws://0\.0\.0\.0:\1/\?token="
                         r"([\w-]+)", url)
        assert m, f"the printed URL carries no token: {url}"
        port, token = m.groups()
        query = f"/?websocket=ws://127.0.0.1:{port}/?token={token}"

        visitor, button = _open(browser, f"http://127.0.0.1:{port}/", web,
                                "controls: controls only for the URL with the token",
                                "connected without the controls")
        assert button.is_disabled()
        button.click(force=True)  # a click on the greyed-out button sends nothing
        # A visitor who forges the click in the page (viser's own message for that button,
        # sent on its websocket): it reaches the server, which refuses it.
        uuid = button.get_attribute("id")
        visitor.evaluate("""(uuid) => window.__viserMutable.sendMessage(
            {type: "GuiUpdateMessage", uuid: uuid, updates: {value: true}})""", uuid)
        web.wait_stderr("refused gust from browser", PAGE_S)

        owner, owner_button = _open(browser, f"http://127.0.0.1:{port}{query}", web,
                                    "mission state:", "connected with the controls")
        assert not owner_button.is_disabled()
        owner_button.click()
        wait_for_text(owner, r"physics: gust accepted", PAGE_S)
        physics.wait_stderr("triggered at t =", PAGE_S)
    finally:
        for page in (visitor, owner):
            if page is not None:
                page.close()
        if web is not None:
            web.stop()
        physics.stop()
    # The owner's click came after the visitor's on the same queue to the physics: one gust.
    assert len(re.findall(GUST, (tmp_path / "physics.log").read_text())) == 1
