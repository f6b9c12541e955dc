"""Starting the web server without hanging: ``start_server(make, host, port, stop)``.

viser's server starts in a thread of its own and the constructor waits for it without a
time-out; a server that cannot start (a port past 65535, a host it cannot listen on) leaves
that wait for ever, deaf to SIGTERM and Ctrl-C (they only set ``stop``). So the address is tried
here first, the constructor runs in a helper thread, and this (main) thread waits on it,
watching ``stop``, the server thread's death and a deadline.
"""

from __future__ import annotations

import errno
import socket
import sys
import threading
import time
from collections.abc import Callable
from typing import TypeVar

T = TypeVar("T")

# a backstop only: the server is up in ~1 s here, under 10 s on a busy 2-core host
STARTUP_TIMEOUT_S = 120.0


def check_can_listen(host: str, port: int) -> None:
    """ValueError naming --host/--port when a TCP server cannot listen on (host, port). A port
    in use is let through: viser then takes the next free one and the page's URL says which."""
    try:  # the address family the host names (an IPv6 host, "::", too)
        family, kind, proto, _, address = socket.getaddrinfo(
            host, port, type=socket.SOCK_STREAM, flags=socket.AI_PASSIVE)[0]
        with socket.socket(family, kind, proto) as sock:
            sock.setsockopt(socket.SOL_SOCKET, socket.SO_REUSEADDR, 1)
            sock.bind(address)
    except OSError as exc:
        if exc.errno == errno.EADDRINUSE:
            print(f"[web] port {port} on {host} is taken: the web server takes the next free "
                  "one (the URL below says which)", file=sys.stderr, flush=True)
            return
        raise ValueError(f"--host {host} --port {port}: the web server cannot listen there: "
                         f"{exc.strerror or exc}") from None


def start_server(make: Callable[[], T], host: str, port: int, stop: threading.Event, *,
                 timeout_s: float = STARTUP_TIMEOUT_S) -> T:
    """``make()`` (the server) once it has started; KeyboardInterrupt when ``stop`` is set
    first (SIGTERM, Ctrl-C), ValueError when it fails, its thread dies, or timeout_s passes."""
    check_can_listen(host, port)
    box: dict[str, object] = {}
    done = threading.Event()

    def build() -> None:
        try:
            box["server"] = make()
        except BaseException as exc:  # noqa: BLE001 - handed to the waiting thread
            box["error"] = exc
        finally:
            done.set()

    died = _watch_thread_deaths(box)
    try:
        threading.Thread(target=build, name="web server start", daemon=True).start()
        _wait(done, stop, box, time.monotonic() + timeout_s)
    finally:
        threading.excepthook = died
    where = f"{host}:{port}"
    if "error" in box:
        raise ValueError(f"the web server could not start on {where}: {box['error']}")
    return box["server"]  # type: ignore[return-value]


def _wait(done: threading.Event, stop: threading.Event, box: dict, deadline: float) -> None:
    while not done.wait(0.1):
        if stop.is_set():
            raise KeyboardInterrupt
        if "thread_error" in box:
            box["error"] = box["thread_error"]
            return
        if time.monotonic() > deadline:
            box["error"] = "it did not start in time (no answer from its thread)"
            return


def _watch_thread_deaths(box: dict):
    """Note in ``box`` the first exception that ends a thread while the server starts (viser's
    own thread dying leaves its constructor waiting for ever), reported as the reason rather
    than as a traceback; return the previous hook."""
    previous = threading.excepthook

    def hook(args) -> None:
        box.setdefault("thread_error", f"{args.exc_type.__name__}: {args.exc_value}")

    threading.excepthook = hook
    return previous
