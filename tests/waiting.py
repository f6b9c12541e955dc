"""Waiting on a condition with a deadline, never on a sleep that assumes a speed (shared by the
SITL and browser test helpers; ``tests`` is on pytest's path, pyproject.toml)."""

from __future__ import annotations

import time


def wait_until(condition, timeout_s: float, what, *, poll_s: float = 0.1):
    """Poll ``condition()`` until it returns something truthy (returned) or ``timeout_s``
    passes: AssertionError saying ``what`` (a text, or a function giving it then)."""
    deadline = time.monotonic() + timeout_s
    while True:
        if result := condition():
            return result
        if time.monotonic() >= deadline:
            raise AssertionError(f"{what() if callable(what) else what} (waited {timeout_s} s)")
        time.sleep(poll_s)
