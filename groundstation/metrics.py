"""Run metrics (DESIGN.md, "Metrics"): the same code for in-process, SITL and sweep runs.

Tracking error (27)-(29): E(i) = || z_load(t0 + i Delta t) - z~_load(t0 + i Delta t) || on the
payload's planar position against its reference way-point for that instant, E_mean its mean,
E_max its maximum. Everything else is read off the time series recorded at the inner rate.
"""

from __future__ import annotations

import math
from dataclasses import asdict, dataclass

import numpy as np

from common.frames import tilt_rad
from common.validation import check_range
from groundstation.run_series import RunSeries

METRIC_KEYS = (
    "completed",
    "failure_reason",
    "e_mean_m",
    "e_max_m",
    "min_zone_clearance_m",
    "min_uav_separation_m",
    "max_wire_tension_n",
    "max_tilt_deg",
    "max_wire_length_error_m",
    "slack_time_s",
    "mpc_soft_steps",
    "mpc_fallback_steps",
    "sim_time_s",
    "wall_time_s",
)


@dataclass(frozen=True)
class CompletionCriteria:
    """What "mission completed" means (the paper leaves it open; DESIGN.md lists the parts)."""

    goal_radius_m: float = 1.0  # the payload ends within this planar distance of the goal
    time_limit_s: float = 300.0
    max_tilt_deg: float = 30.0
    max_wire_tension_n: float = 30.0
    separation_margin_m: float = 0.0  # UAV centres at least 2 d_UAV + this apart
    stall_window_s: float = 20.0  # the reference must approach the goal by ...
    stall_min_progress_m: float = 0.5  # ... this much in every such window, or it stalled
    settle_s: float = 3.0  # after the reference's end, time allowed for the payload to arrive

    def __post_init__(self) -> None:
        check_range("completion.goal_radius_m", self.goal_radius_m, 0.0, 100.0, lo_open=True)
        check_range("completion.time_limit_s", self.time_limit_s, 1.0, 1e5)
        check_range("completion.max_tilt_deg", self.max_tilt_deg, 1.0, 90.0)
        check_range("completion.max_wire_tension_n", self.max_wire_tension_n, 0.0, 1e4,
                    lo_open=True)
        check_range("completion.separation_margin_m", self.separation_margin_m, 0.0, 100.0)
        check_range("completion.stall_window_s", self.stall_window_s, 1.0, 1e4)
        check_range("completion.stall_min_progress_m", self.stall_min_progress_m, 0.0, 100.0)
        check_range("completion.settle_s", self.settle_s, 0.0, 1e4)


@dataclass(frozen=True)
class Zone:
    """A circular no-fly zone for the metrics: centre NE (m) and radius (m)."""

    centre_ne_m: tuple[float, float]
    radius_m: float


def tracking_errors_m(payload_ne_m: np.ndarray, reference_ne_m: np.ndarray) -> np.ndarray:
    """E(i) of (27) for samples (K, 2) of the payload and its reference at the same instants."""
    return np.linalg.norm(np.asarray(payload_ne_m) - np.asarray(reference_ne_m), axis=1)


def zone_clearances_m(uav_ne_m: np.ndarray, zones: list[Zone], uav_radius_m: float) -> np.ndarray:
    """Clearance (T, M, Z) from each UAV's edge to each zone's edge; < 0 means inside."""
    if not zones:
        return np.full(uav_ne_m.shape[:2] + (0,), np.inf)
    c = np.array([z.centre_ne_m for z in zones])
    r = np.array([z.radius_m for z in zones])
    dist = np.linalg.norm(uav_ne_m[:, :, None, :] - c[None, None, :, :], axis=-1)
    return dist - r[None, None, :] - uav_radius_m


def min_pair_distance_m(uav_pos_m: np.ndarray) -> np.ndarray:
    """Minimum distance (T,) between any two UAV centres at each sample of (T, M, 3)."""
    m = uav_pos_m.shape[1]
    if m < 2:
        return np.full(uav_pos_m.shape[0], np.inf)
    d = np.linalg.norm(uav_pos_m[:, :, None, :] - uav_pos_m[:, None, :, :], axis=-1)
    iu = np.triu_indices(m, 1)
    return d[:, iu[0], iu[1]].min(axis=1)


@dataclass(frozen=True)
class RunMetrics:
    completed: bool
    failure_reason: str | None
    e_mean_m: float
    e_max_m: float
    min_zone_clearance_m: float | None
    min_uav_separation_m: float | None
    max_wire_tension_n: float
    max_tilt_deg: float
    max_wire_length_error_m: float
    slack_time_s: list[float]
    mpc_soft_steps: int
    mpc_fallback_steps: int
    sim_time_s: float
    wall_time_s: float

    def as_dict(self) -> dict:
        d = asdict(self)
        return {k: _jsonable(d[k]) for k in METRIC_KEYS}


def _jsonable(v):
    if isinstance(v, float) and not math.isfinite(v):
        return None
    return v


def evaluate(
    series: RunSeries,
    *,
    wire_length_m: float,
    slack_time_s: np.ndarray,
    zones: list[Zone],
    uav_radius_m: float,
    goal_ne_m: np.ndarray,
    criteria: CompletionCriteria,
    finished: bool,
    stall_reason: str | None,
    mpc_soft_steps: int,
    mpc_fallback_steps: int,
    wall_time_s: float,
    interrupted: bool = False,
) -> RunMetrics:
    """Metrics and the completion verdict of a run from its time series.

    The inner-rate series give everything but E (27)-(29), which comes from the outer
    samples. ``slack_time_s`` (M,) is the caller's: the in-process runner's is the world's
    (accumulated at the physics step), the ground station's the same count as the SITL physics
    reports it (``groundstation.slack_time.count_slack``; the samples only where reports are
    missing).
    ``finished``: the reference reached its goal/end before the time limit. ``interrupted``:
    the run was stopped from outside (a signal) before it ended by itself; an unfinished run
    then says "interrupted", not "time limit".
    """
    time_s = series.time_s
    uav_pos_m = series.uav_position_ned_m
    payload_pos_m = series.payload_position_ned_m
    wire_tension_n = series.wire_tension_n
    e = tracking_errors_m(series.outer_payload_ne_m, series.outer_reference_ne_m)
    clear = zone_clearances_m(uav_pos_m[:, :, :2], zones, uav_radius_m)
    min_clear = float(clear.min()) if clear.size else None
    sep = min_pair_distance_m(uav_pos_m)
    min_sep = float(sep.min()) if np.isfinite(sep).all() else None
    tilt = np.degrees(tilt_rad(series.uav_quat_wxyz))
    lengths = np.linalg.norm(uav_pos_m - payload_pos_m[:, None, :], axis=-1)
    taut = wire_tension_n > 0
    len_err = float(np.max(np.abs(lengths[taut] - wire_length_m))) if taut.any() else 0.0
    max_tension = float(wire_tension_n.max())
    max_tilt = float(tilt.max())
    goal_dist = float(np.linalg.norm(payload_pos_m[-1, :2] - np.asarray(goal_ne_m)))

    reasons = []
    if stall_reason:
        reasons.append(stall_reason)
    if not finished and not stall_reason and interrupted:
        reasons.append("interrupted before the goal")  # the time is sim_time_s
    elif not finished and not stall_reason:
        reasons.append(f"time limit {criteria.time_limit_s:g} s reached before the goal")
    elif goal_dist > criteria.goal_radius_m:
        reasons.append(f"payload ended {goal_dist:.2f} m from the goal "
                       f"(limit {criteria.goal_radius_m:g} m)")
    if min_clear is not None and min_clear < 0:
        t_bad = float(time_s[np.argmax(clear.min(axis=(1, 2)) < 0)])
        reasons.append(f"a UAV entered a no-fly zone at t={t_bad:.1f} s "
                       f"(clearance {min_clear:.2f} m)")
    sep_limit = 2 * uav_radius_m + criteria.separation_margin_m
    if min_sep is not None and min_sep < sep_limit:
        reasons.append(f"UAVs came {min_sep:.2f} m apart (limit {sep_limit:.2f} m)")
    if max_tension > criteria.max_wire_tension_n:
        reasons.append(f"wire tension {max_tension:.1f} N over {criteria.max_wire_tension_n:g} N")
    if max_tilt > criteria.max_tilt_deg:
        reasons.append(f"tilt {max_tilt:.1f} deg over {criteria.max_tilt_deg:g} deg")
    return RunMetrics(
        completed=not reasons,
        failure_reason="; ".join(reasons) if reasons else None,
        e_mean_m=float(e.mean()) if e.size else math.nan,
        e_max_m=float(e.max()) if e.size else math.nan,
        min_zone_clearance_m=min_clear,
        min_uav_separation_m=min_sep,
        max_wire_tension_n=max_tension,
        max_tilt_deg=max_tilt,
        max_wire_length_error_m=len_err,
        slack_time_s=[float(s) for s in slack_time_s],
        mpc_soft_steps=int(mpc_soft_steps),
        mpc_fallback_steps=int(mpc_fallback_steps),
        sim_time_s=float(time_s[-1]) if time_s.size else 0.0,
        wall_time_s=float(wall_time_s),
    )
