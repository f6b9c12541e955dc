"""A web server that cannot start ends the command with a message, and SIGTERM or Ctrl-C end it
while it starts (issue 16: `slungload web --port 99999` hung, deaf to both; needed kill -9)."""

from __future__ import annotations

import os
import re
import signal
import subprocess
import sys
import threading
import time
from pathlib import Path

import pytest
from waiting import wait_until

from mavlink_fleet import transport
from web.server_start import check_can_listen, start_server

ROOT = Path(__file__).resolve().parents[2]


def test_a_server_whose_constructor_fails_is_refused_with_its_reason():
    def make():
        raise OSError("no such interface")

    with pytest.raises(ValueError, match=r"^the web server could not start on 127.0.0.1:0: "
                                         r"no such interface$"):
        start_server(make, "127.0.0.1", 0, threading.Event())


def test_a_server_thread_that_dies_ends_the_wait_at_once_without_a_traceback(capsys):
    """As viser's server thread with port 65536: it dies, its constructor waits for ever."""
    def make():
        def serve():
            raise OverflowError("bind(): port must be 0-65535.")

        threading.Thread(target=serve, daemon=True).start()
        threading.Event().wait()  # the constructor's wait for "ready"

    hook = threading.excepthook
    began = time.monotonic()
    with pytest.raises(ValueError, match=re.escape(
            "could not start on 127.0.0.1:0: OverflowError: bind(): port must be 0-65535.")):
        start_server(make, "127.0.0.1", 0, threading.Event())
    assert time.monotonic() - began < 30.0
    assert threading.excepthook is hook  # put back
    assert "Traceback" not in capsys.readouterr().err


def test_stop_during_the_start_interrupts_it():
    stop = threading.Event()
    threading.Timer(0.3, stop.set).start()
    with pytest.raises(KeyboardInterrupt):
        start_server(lambda: threading.Event().wait(), "127.0.0.1", 0, stop)


# `slungload web` whose server never starts: SIGTERM must end it, exit 130, no traceback
HANGING_WEB = """
import sys, threading
import web.cli as cli

def hang(host, port):
    print("starting the server", file=sys.stderr, flush=True)
    threading.Event().wait()

cli._serve = hang
sys.exit(cli.main(["web", "--port", "0", "--port-offset", sys.argv[1]]))
"""


@pytest.mark.parametrize("sig", [signal.SIGTERM, signal.SIGINT])
def test_sigterm_or_ctrl_c_ends_a_web_view_whose_server_hangs(sig, tmp_path: Path):
    log = tmp_path / "web.log"
    with open(log, "w") as f:
        proc = subprocess.Popen([sys.executable, "-c", HANGING_WEB,
                                 str(transport.free_port_offset(4))], stderr=f, cwd=ROOT,
                                env=dict(os.environ, PYTHONPATH=str(ROOT)))
    try:
        wait_until(lambda: "starting the server" in log.read_text() or proc.poll() is not None,
                   180, lambda: f"the web command did not get to its server: {log.read_text()}")
        proc.send_signal(sig)
        code = proc.wait(timeout=30)
    finally:
        if proc.poll() is None:
            proc.kill()
            proc.wait()
    err = log.read_text()
    assert code == 130, err
    assert "slungload web: interrupted" in err and "Traceback" not in err


@pytest.mark.parametrize("host", ["127.0.0.1", "0.0.0.0", "localhost", "::"])
def test_the_hosts_a_server_can_listen_on_pass_the_check(host):
    check_can_listen(host, 0)  # IPv6's "::" too (its own address family)


def test_a_host_that_is_not_this_machine_is_refused_naming_it():
    with pytest.raises(ValueError, match=r"^--host 192.0.2.1 --port 0: the web server cannot "
                                         r"listen there: "):
        check_can_listen("192.0.2.1", 0)
