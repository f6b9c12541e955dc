"""Who gets the page's flight controls (web.control_access): open on loopback, view only beyond
it, and with ``--allow-control`` only the websocket that carries the run's token."""

from __future__ import annotations

import urllib.parse

from web.control_access import ControlAccess


def _websocket_path(url: str) -> str:
    """The request path the page's websocket asks for when a browser opens ``url``."""
    ws = urllib.parse.parse_qs(urllib.parse.urlsplit(url).query)["websocket"][0]
    parts = urllib.parse.urlsplit(ws)
    return parts.path + ("?" + parts.query if parts.query else "")


def test_loopback_controls_are_open_to_every_browser():
    access = ControlAccess.for_host(loopback=True, allow_control=False)
    assert access.allows(None) and access.allows("/")
    assert access.page_url("127.0.0.1", 8080) == "http://127.0.0.1:8080"


def test_beyond_loopback_without_allow_control_nobody_gets_them():
    access = ControlAccess.for_host(loopback=False, allow_control=False)
    assert access.view_only
    assert not access.allows("/") and not access.allows("/?token=")
    assert access.page_url("0.0.0.0", 8080) == "http://0.0.0.0:8080"


def test_with_allow_control_only_the_printed_token_gets_them():
    access = ControlAccess.for_host(loopback=False, allow_control=True)
    other = ControlAccess.for_host(loopback=False, allow_control=True)
    assert access.token != other.token and len(access.token) >= 20  # fresh, 128 bits
    path = _websocket_path(access.page_url("10.0.0.5", 8080))
    assert access.allows(path)
    assert not other.allows(path)
    for forged in (None, "", "/", "/?token=", f"/?token={access.token[:-1]}",
                   f"/?token={access.token}x", f"/?tok={access.token}", "/?token=%00"):
        assert not access.allows(forged), forged
