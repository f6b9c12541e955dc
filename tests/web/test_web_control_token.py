"""The page's flight controls beyond loopback (issue 13): without the run's token a visitor's
"Trigger gust" changes nothing in the physics, with it the gust is triggered. The web view is
bound to every interface with ``--allow-control``; both browsers reach it on 127.0.0.1."""

from __future__ import annotations

import re

import pytest
from browser_helpers import PAGE_S, PY, Proc, free_offset, start_web, wait_for_text

from mavlink_fleet import contract

pytestmark = pytest.mark.slow

GUST = r"\[physics\] gust .* triggered at t ="


def _gust_button(page):
    return page.get_by_role("button", name="Trigger gust")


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

        visitor = browser.new_page(viewport={"width": 1400, "height": 860})
        visitor.goto(f"http://127.0.0.1:{port}/")
        wait_for_text(visitor, "controls: controls only for the URL with the token", PAGE_S)
        web.wait_stderr("connected without the controls", PAGE_S)
        button = _gust_button(visitor)
        button.wait_for(timeout=PAGE_S * 1000)
        assert button.is_disabled()
        button.click(force=True)  # a click on the greyed-out button sends nothing
        # A visitor who forges the click in the page (viser's own message for that button,
        # sent on its websocket): it reaches the server, which refuses it.
        uuid = button.get_attribute("id")
        visitor.evaluate("""(uuid) => window.__viserMutable.sendMessage(
            {type: "GuiUpdateMessage", uuid: uuid, updates: {value: true}})""", uuid)
        web.wait_stderr("refused gust from browser", PAGE_S)

        owner = browser.new_page(viewport={"width": 1400, "height": 860})
        owner.goto(f"http://127.0.0.1:{port}{query}")
        wait_for_text(owner, "mission state:", PAGE_S)
        web.wait_stderr("connected with the controls", PAGE_S)
        owner_button = _gust_button(owner)
        owner_button.wait_for(timeout=PAGE_S * 1000)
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
