"""An autopilot's boot clock on the mission clock, from its SYSTEM_TIME messages.

Each SYSTEM_TIME carries two stamps of one instant of the autopilot: its GPS-disciplined
wall time (time_unix_usec) and its time since boot (time_boot_ms). Their difference, less the
mission's epoch, is where its boot lies on the mission clock: ``offset_s`` (mission time =
time_boot_ms / 1000 + offset_s). No link delay enters it (both stamps are the autopilot's), but
each sample is rounded to the millisecond of time_boot_ms and taken when the autopilot's loop
got to it, and a GPS time can step (a first fix after a dead-reckoned start, a corrected leap
second). So:

- the offset is the median of the last ``window`` samples (one wild sample moves nothing);
- a sample more than ``step_s`` from it is a step, taken only when ``confirm`` samples in a row
  agree on the new offset (within ``agree_s``): a step is a fact, one stray stamp is not;
- time_boot_ms going backwards is a reboot of the autopilot: its old samples are void, and
  the first new one is taken at once.

Pure: no I/O, no clock of its own; the onboard's link feeds it.
"""

from __future__ import annotations

import statistics
from collections import deque
from dataclasses import dataclass


@dataclass(frozen=True)
class ClockChange:
    """What one sample changed, for the log: the offset before (None: the first) and after."""

    offset_s: float
    before_s: float | None
    why: str  # "first", "step", "reboot"


class BootClock:
    """The offset (s) of one autopilot's boot on the mission clock (module docstring)."""

    def __init__(self, *, window: int = 9, step_s: float = 0.05, confirm: int = 3,
                 agree_s: float = 0.01) -> None:
        if window < 1 or confirm < 1:
            raise ValueError("window and confirm must be >= 1")
        self.window, self.step_s, self.confirm, self.agree_s = window, step_s, confirm, agree_s
        self._samples: deque[float] = deque(maxlen=window)
        self._candidates: list[float] = []  # samples off the offset, newest last
        self._newest_boot_s = -1.0
        self.offset_s: float | None = None
        self.rejected = 0  # samples left out (strays, and the start of steps not yet confirmed)

    @property
    def known(self) -> bool:
        return self.offset_s is not None

    def take(self, unix_s: float, boot_s: float, epoch_unix_s: float) -> ClockChange | None:
        """One SYSTEM_TIME (its GPS time, its time since boot, s) against the mission's epoch
        (unix s of the mission clock's 0); the change it made, if any worth a line."""
        sample = (unix_s - epoch_unix_s) - boot_s
        if boot_s < self._newest_boot_s:  # its clock went back: it rebooted
            before = self.offset_s
            self._restart(sample, boot_s)
            return ClockChange(sample, before, "reboot")
        self._newest_boot_s = boot_s
        if self.offset_s is None:
            self._restart(sample, boot_s)
            return ClockChange(sample, None, "first")
        if abs(sample - self.offset_s) <= self.step_s:
            self._candidates.clear()
            self._samples.append(sample)
            self.offset_s = statistics.median(self._samples)
            return None
        self.rejected += 1
        if self._candidates and abs(sample - self._candidates[-1]) > self.agree_s:
            self._candidates.clear()  # not the same step as the samples before it
        self._candidates.append(sample)
        if len(self._candidates) < self.confirm:
            return None
        before = self.offset_s
        self._samples.clear()
        self._samples.extend(self._candidates)
        self._candidates.clear()
        self.offset_s = statistics.median(self._samples)
        return ClockChange(self.offset_s, before, "step")

    def _restart(self, sample: float, boot_s: float) -> None:
        self._samples.clear()
        self._candidates.clear()
        self._samples.append(sample)
        self._newest_boot_s = boot_s
        self.offset_s = sample
