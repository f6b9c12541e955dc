"""The outer loop (reference layer + tube MPC) in a background thread, for an onboard that runs
on a clock it does not hold up (free-running SITL, a real autopilot).

The inner loop has a deadline every Delta t_inner; the MPC solve takes about a millisecond on its
own and several when many onboards share a few cores, and all of a fleet's solves fall on the
same outer instant. Solved in line, they delay the answers to the next inner steps of every UAV
on the host; in a thread at a lower OS priority (nice +10 on Linux, per thread), the inner loop
keeps answering each state as it comes and the solve uses what CPU is left. Clarabel releases
the GIL while it solves; a process that runs a worker should shorten its GIL switch interval to
0.2 ms (``shorten_gil_switch_interval``, the onboard process does), so that the Python part of
a solve (reference layer, problem data) hands the GIL to a woken inner loop after about that
long instead of Python's default 5 ms. Constructing a worker changes no process-wide setting.

The solve uses the state of its instant t_k; its input u_k takes effect when the solve is done
(``OuterLoop`` swaps its velocity-reference ramp as one tuple, so the inner loop reads either the
old ramp or the new one, never a mix). Lockstep runs do not use this: there the outer step runs
in line, at its instant exactly, as in the in-process runner.
"""

from __future__ import annotations

import os
import queue
import sys
import threading

import numpy as np

from onboard.flight_controller import OuterLoop, OuterResult
from onboard.inner_loop import VehicleMeasurement

SOLVER_NICE = 10  # per-thread nice value of the solver: the inner loop has ~10x its CPU weight
SWITCH_INTERVAL_S = 2e-4


def shorten_gil_switch_interval(interval_s: float = SWITCH_INTERVAL_S) -> float:
    """Process-wide: the GIL switch interval at most ``interval_s``; returns the one in force.
    For the process that runs an OuterWorker (see the module docstring)."""
    sys.setswitchinterval(min(sys.getswitchinterval(), interval_s))
    return sys.getswitchinterval()


class OuterWorker:
    """Runs ``outer.outer_step`` for submitted instants, one at a time, in its own thread.

    ``submit`` hands over an instant (refused, and counted in ``skipped``, while an earlier one is
    still waiting to start); ``results`` returns the finished steps in order."""

    def __init__(self, outer: OuterLoop, *, nice: int = SOLVER_NICE) -> None:
        self.outer = outer
        self.nice = nice
        self.skipped = 0
        self.errors: list[str] = []
        self.lowered = False  # the solver thread runs at the lower priority
        self._todo: queue.Queue = queue.Queue(maxsize=1)
        self._done: queue.Queue = queue.Queue()
        self._pending = 0  # submitted and not yet solved
        self._cond = threading.Condition()
        self._thread = threading.Thread(target=self._run, name="outer-loop", daemon=True)
        self._thread.start()

    def submit(self, time_s: float, meas: VehicleMeasurement, waypoints_ne_m: np.ndarray) -> bool:
        with self._cond:
            self._pending += 1
        try:
            self._todo.put_nowait((time_s, meas, np.array(waypoints_ne_m, dtype=float)))
        except queue.Full:
            self._finished()
            self.skipped += 1
            return False
        return True

    def _finished(self) -> None:
        with self._cond:
            self._pending -= 1
            if self._pending == 0:
                self._cond.notify_all()

    def results(self) -> list[OuterResult]:
        out = []
        while True:
            try:
                out.append(self._done.get_nowait())
            except queue.Empty:
                return out

    @property
    def busy(self) -> bool:
        """A submitted instant is waiting or being solved."""
        return self._pending > 0

    def wait(self, timeout_s: float) -> bool:
        """Wait until every submitted instant is solved; False on time-out."""
        with self._cond:
            return self._cond.wait_for(lambda: self._pending == 0, timeout_s)

    def close(self, timeout_s: float = 2.0) -> None:
        self._todo.put(None)
        self._thread.join(timeout_s)

    def _run(self) -> None:
        if hasattr(os, "setpriority"):
            try:  # on Linux a thread's nice value is its own (PRIO_PROCESS with its thread id)
                os.setpriority(os.PRIO_PROCESS, threading.get_native_id(), self.nice)
                self.lowered = True
            except OSError:
                pass
        while (job := self._todo.get()) is not None:
            try:
                self._done.put(self.outer.outer_step(*job))
            except Exception as exc:  # noqa: BLE001 - keep solving later instants; reported
                self.errors.append(f"t = {job[0]:.2f} s: {exc!r}")
            self._finished()
