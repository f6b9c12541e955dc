"""Each wire's slack time over a SITL mission, counted as the in-process runner counts it.

The in-process runner takes the world's count (accumulated at the physics step). In SITL the
physics process owns the world and reports that count for every wire at every outer instant
(contract "slack<i>", since the physics' t = 0); the ground station's figure over the mission
[t0, end] is the difference of two reports:

    slack(t0, end] = R(t_b) - R(t_a) + sampled(t0, t_a] + sampled(t_b, end]

with t_a the first report at or after t0 and t_b the newest at or before end. In lockstep both
ends are reported (t0 and the mission's last instant are outer instants): the sampled terms
are empty and the figure is the physics' count to the step. A report lost at an end moves that
end to the next report in, and the telemetry samples (50 Hz) count the piece between; a wire
never reported, or whose reports cannot be one physics' count (one going down, or up by more
than the time between them: a physics restarted from t = 0, or a forged value on an unsigned
link), is counted from the samples alone (``RunSeries.sampled_slack_time_s``). How each wire
was counted is said (``SlackCount.how``).

The reports travel as float32, each rounded by half a spacing at most (0.24 ms below 8192 s of
physics time, 0.49 ms below 16384 s): the difference of two is good to a 1 ms physics step for
4.5 hours. The consistency checks allow that rounding.
"""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass

import numpy as np

from groundstation.run_series import RunSeries

REPORTED = "reported"  # SlackCount.how of a wire counted from the physics' reports alone


@dataclass(frozen=True)
class SlackCount:
    """Each wire's slack time over the mission and how it was counted."""

    slack_time_s: np.ndarray
    """(M,) seconds."""
    how: tuple[str, ...]
    """Per wire: REPORTED, or what else counted it and why."""

    @property
    def reported(self) -> bool:
        """Every wire counted by the physics' reports alone (exact to its step)."""
        return all(h == REPORTED for h in self.how)


def _f32_spacing(x: float) -> float:
    return float(np.spacing(np.float32(abs(x))))


def count_slack(reports: Mapping[int, np.ndarray], series: RunSeries, *, t0_ms: int,
                end_ms: int) -> SlackCount:
    """The slack time of every wire over the mission from ``t0_ms`` to ``end_ms`` (physics
    time, ms). ``reports``: physics time (ms) -> (M,) the reported counts, NaN for a wire whose
    report did not come; ``series``: the telemetry, its times from t0 (mission time)."""
    m = series.n_uavs
    rows = {t: np.asarray(r, dtype=float).reshape(m) for t, r in reports.items()
            if t0_ms <= t <= end_ms}
    heard = (np.any([np.isfinite(r) for r in rows.values()], axis=0) if rows
             else np.zeros(m, dtype=bool))
    if t0_ms == 0:  # every physics counts from 0 at its t = 0, reported or not
        rows[0] = np.where(np.isfinite(rows[0]), rows[0], 0.0) if 0 in rows else np.zeros(m)
    stamps = np.array(sorted(rows), dtype=np.int64)
    values = np.array([rows[t] for t in stamps]).reshape(-1, m)
    mission_end_s = (end_ms - t0_ms) * 1e-3
    sampled_all = series.sampled_slack_time_s(0.0, mission_end_s)
    out = np.empty(m)
    how = []
    for i in range(m):
        have = np.isfinite(values[:, i])
        t_ms, r = stamps[have], values[have, i]
        if not heard[i]:
            out[i] = sampled_all[i]
            how.append("sampled: no report of the physics' count")
            continue
        dt_s = np.diff(t_ms) * 1e-3
        dr = np.diff(r)
        tol = np.array([_f32_spacing(a) + _f32_spacing(b) for a, b in zip(r[:-1], r[1:],
                                                                          strict=True)])
        if np.any(dr < -tol) or np.any(dr > dt_s + tol):
            out[i] = sampled_all[i]
            how.append("sampled: the reports are not one physics' count (one goes down, or "
                       "up by more than the time between them)")
            continue
        a_s, b_s = (t_ms[0] - t0_ms) * 1e-3, (t_ms[-1] - t0_ms) * 1e-3
        # float32 rounding can leave a few microseconds below 0 on a wire never slack
        reported = max(float(r[-1] - r[0]), 0.0)
        out[i] = (reported + series.sampled_slack_time_s(0.0, a_s)[i]
                  + series.sampled_slack_time_s(b_s, mission_end_s)[i])
        parts = []
        if t_ms[0] != t0_ms:
            parts.append(f"sampled from the start to t = {a_s:g} s (no report at the start)")
        if t_ms[-1] != end_ms:
            parts.append(f"sampled after t = {b_s:g} s (no report at the end, t = "
                         f"{mission_end_s:g} s)")
        how.append(REPORTED if not parts else "reported, " + " and ".join(parts))
    return SlackCount(out, tuple(how))
