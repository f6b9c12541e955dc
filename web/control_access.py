"""Who may use the controls that change the flight (pause, turbulence W20, gust).

The page is a viewer; its controls go to the physics as MAVLink. On loopback (the default,
``--host 127.0.0.1``) the controls are open: whoever reaches the page is on this machine and can
already send UDP to the physics. Bound beyond loopback the controls are off (view only) unless
``--allow-control`` is given; then only a browser that opened the URL with the run's token (printed
in the terminal, never served) gets them.

How the token reaches the server: Viser's page connects its websocket to the address given by its
``websocket`` query parameter, so the printed URL is
``http://HOST:PORT/?websocket=ws://HOST:PORT/?token=T`` (absolute: the page's websocket worker
does not resolve a relative one); the websocket's request path then carries ``?token=T`` and
``allows(path)`` compares it in constant time. Without it (or with a wrong one) a visitor sees the controls greyed out, and a click that
reaches the server anyway (a forged websocket message) is refused there too.
"""

from __future__ import annotations

import hmac
import secrets
import urllib.parse
from dataclasses import dataclass

TOKEN_PARAM = "token"


@dataclass(frozen=True)
class ControlAccess:
    """``open``: everyone gets the controls; else only a websocket path with ``token``."""

    open: bool
    token: str | None = None  # None and not open: view only

    @classmethod
    def for_host(cls, *, loopback: bool, allow_control: bool,
                 token: str | None = None) -> ControlAccess:
        if loopback:
            return cls(open=True)
        if not allow_control:
            return cls(open=False)
        return cls(open=False, token=token or secrets.token_urlsafe(16))

    @property
    def view_only(self) -> bool:
        return not self.open and self.token is None

    def allows(self, websocket_path: str | None) -> bool:
        """Whether a browser whose websocket asked for ``websocket_path`` gets the controls."""
        if self.open:
            return True
        if self.token is None or not websocket_path:
            return False
        query = urllib.parse.urlsplit(websocket_path).query
        given = urllib.parse.parse_qs(query).get(TOKEN_PARAM, [""])[0]
        return hmac.compare_digest(given.encode(), self.token.encode())

    def page_url(self, host: str, port: int) -> str:
        """The URL to print for a browser reaching the page at ``host``:``port``."""
        if self.token is None:
            return f"http://{host}:{port}"
        return f"http://{host}:{port}/?websocket=ws://{host}:{port}/?{TOKEN_PARAM}={self.token}"

    def describe(self) -> str:
        if self.open:
            return "controls open (loopback only)"
        if self.token is None:
            return ("controls off: view only (bound beyond loopback; --allow-control gives them "
                    "to browsers that open the URL with the token)")
        return "controls only for the URL with the token (keep it private)"
