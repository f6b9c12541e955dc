"""What the soaks share: a launcher run to its end while a thread works beside it (a sender of
fuzz or forgeries), and the run's one-line JSON result."""

from __future__ import annotations

import json
import subprocess
import threading
from collections.abc import Callable


def communicate_while(proc: subprocess.Popen, work: Callable[[threading.Event], None], *,
                      timeout_s: float = 3600.0) -> tuple[str, str]:
    """(stdout, stderr) of ``proc`` once it exits, ``work(stop)`` running in a thread until
    then (``stop`` is set as ``proc`` ends; the thread is joined). A run past ``timeout_s`` is
    killed (and the TimeoutExpired raised)."""
    stop = threading.Event()
    worker = threading.Thread(target=work, args=(stop,), daemon=True)
    worker.start()
    try:
        return proc.communicate(timeout=timeout_s)
    finally:
        stop.set()
        worker.join()
        if proc.poll() is None:
            proc.kill()
            proc.wait()


def last_json(stdout: str | None) -> dict:
    """The JSON object on the last line of a ``--json`` run's stdout ({} when there is none)."""
    lines = (stdout or "").strip().splitlines()
    try:
        return json.loads(lines[-1]) if lines else {}
    except json.JSONDecodeError:
        return {}
