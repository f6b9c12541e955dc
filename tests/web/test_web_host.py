"""Where the web view says it listens: the address it really binds, with a warning beyond
loopback (issue 13: `--host 0.0.0.0` printed an http://127.0.0.1 URL)."""

from __future__ import annotations

import subprocess
import sys
import time

import pytest

from mavlink_fleet import transport

DEADLINE_S = 300.0


def _announced(host: str) -> tuple[str, str]:
    """(the stdout line "web view: ...", stderr so far) of `slungload web --host HOST`."""
    offset = transport.free_port_offset(4)
    proc = subprocess.Popen([sys.executable, "-m", "slungload.cli", "web", "--host", host,
                             "--port", "0", "--port-offset", str(offset)],
                            stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    try:
        deadline = time.monotonic() + DEADLINE_S
        line = ""
        while not line.startswith("web view: "):
            assert time.monotonic() < deadline and proc.poll() is None, proc.stderr.read()
            line = proc.stdout.readline().strip()
    finally:
        proc.terminate()
        try:
            _, err = proc.communicate(timeout=60)
        except subprocess.TimeoutExpired:
            proc.kill()
            _, err = proc.communicate()
    return line, err


@pytest.mark.parametrize(("host", "warned"), [("0.0.0.0", True), ("127.0.0.1", False)])
def test_the_web_view_says_where_it_listens_and_warns_beyond_loopback(host, warned):
    line, err = _announced(host)
    assert line.startswith(f"web view: http://{host}:")
    assert ("WARNING: listening on every network interface" in err) is warned
    if warned:
        assert "reachable from the network" in err and "http://127.0.0.1:" in err
