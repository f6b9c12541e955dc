"""The end of a flight as the page tells it: the outcome in the terminal's words, the run folder
and the command that replays it.

The ground station says "mission: failed: <reason>" in a STATUSTEXT, whose text MAVLink cuts at
50 bytes; the whole reason is in the run folder's metrics.json, which the ground station writes
(whole or not at all) when it ends. ``RunFolderWatch`` reads it once it is there.
"""

from __future__ import annotations

import json
import time
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path

FINAL_STATES = ("completed", "failed")
STATUSTEXT_BYTES = 50  # MAVLink's STATUSTEXT.text
POLL_S = 0.5  # metrics.json is looked for at most this often


@dataclass(frozen=True)
class Outcome:
    """What the page says once the flight is over."""

    state: str  # "completed" or "failed"
    intro: str  # what the page says first
    reason: str  # the failure reason, whole when ``metrics`` is known ("" when completed)
    lines: tuple[str, ...]  # the terminal's outcome lines (slungload sitl), or what is known
    metrics: dict | None  # the run's metrics.json, None until it is written


def status_text_cut(state: str, detail: str) -> bool:
    """Whether the ground station's "mission: <state>: <detail>" filled the STATUSTEXT (so
    its end was cut)."""
    return len(f"mission: {state}: {detail}".encode()) >= STATUSTEXT_BYTES


def outcome_lines(metrics: dict, run_dir: Path) -> list[str]:
    """The terminal's words for the end of the flight (``slungload sitl`` prints the same)."""
    from slungload.cli import outcome_lines as terminal_lines

    return terminal_lines(metrics, run_dir)


class RunFolderWatch:
    """The outcome of a flight whose run folder is ``run_folder`` (None: this view was not
    told where the ground station writes)."""

    def __init__(self, run_folder: Path | None, *, live: bool = True,
                 clock: Callable[[], float] = time.monotonic) -> None:
        """``live``: a flight watched as it flies (False: a replay, which needs no replay
        command)."""
        self.run_folder = None if run_folder is None else Path(run_folder)
        self.live = live
        self.intro = ("The flight is over; this page keeps showing its last state." if live
                      else "The recorded flight ends here.")
        self._clock = clock
        self._metrics: dict | None = None
        self._last_look = -float("inf")

    def _look(self) -> dict | None:
        if self._metrics is not None or self.run_folder is None:
            return self._metrics
        now = self._clock()
        if now - self._last_look < POLL_S:
            return None
        self._last_look = now
        try:
            self._metrics = json.loads((self.run_folder / "metrics.json").read_text())
        except (OSError, ValueError):  # not written yet (it appears whole: atomic rename)
            return None
        return self._metrics

    def look_now(self) -> None:
        """Look for metrics.json at the next ``outcome`` whenever the last look was."""
        self._last_look = -float("inf")

    def outcome(self, state: str, detail: str) -> Outcome | None:
        """The outcome once ``state`` (the ground station's) is final, else None."""
        if state not in FINAL_STATES:
            return None
        metrics = self._look()
        folder = self.run_folder
        if metrics is not None and folder is not None:
            lines = outcome_lines(metrics, folder)
            if not self.live:
                lines = [ln for ln in lines if not ln.startswith("replay:")]
            reason = "" if metrics.get("completed") else str(metrics.get("failure_reason") or "")
            return Outcome(state, self.intro, reason, tuple(lines), metrics)
        cut = state == "failed" and status_text_cut(state, detail)
        reason = detail + ("…" if cut else "")
        head = "COMPLETED" if state == "completed" else f"FAILED: {reason}"
        if folder is None:
            lines = (head, "run folder: where the ground station writes (its --out; start the "
                           "view with --run-folder to see it here)",
                     "replay: slungload replay RUN_FOLDER")
        else:
            lines = (head, f"run folder {folder}: the ground station is writing it…",
                     f"replay: slungload replay {folder}")
        return Outcome(state, self.intro, reason, lines, None)
