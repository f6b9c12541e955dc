"""The time series of one run, as one typed value: ``RunSeries``.

    in-process runner (slungload.runner.Recorder)  \\
                                                     -> RunSeries -> metrics.evaluate, figures,
    ground station (gcs_node.FleetRecorder)        /               run folder (timeseries.npz),
                                                                    web replay

Both recorders sample the outer-rate part with the same ``OuterRecorder``. ``to_arrays`` and
``from_arrays`` are the timeseries.npz layout: one array per field, keyed by the field name (the
keys run folders have always held), optional series absent.

Shapes: T inner-rate samples, K outer instants, M UAVs. Positions are NED (m); the outer
series are planar (north, east).
"""

from __future__ import annotations

import math
from collections.abc import Mapping
from dataclasses import dataclass, fields
from typing import Protocol

import numpy as np

# field -> its shape in symbols (T, M, K) and fixed sizes; the order of the fields below
_SHAPES: dict[str, tuple[str | int, ...]] = {
    "time_s": ("T",),
    "uav_position_ned_m": ("T", "M", 3),
    "uav_velocity_ned_m_s": ("T", "M", 3),
    "uav_quat_wxyz": ("T", "M", 4),
    "payload_position_ned_m": ("T", 3),
    "payload_velocity_ned_m_s": ("T", 3),
    "wire_tension_n": ("T", "M"),
    "outer_time_s": ("K",),
    "outer_payload_ne_m": ("K", 2),
    "outer_reference_ne_m": ("K", 2),
    "outer_l_m": ("K",),
    "outer_uav_reference_ne_m": ("K", "M", 2),
    "outer_uav_ne_m": ("K", "M", 2),
    "mpc_status": ("K", "M"),
    "mpc_solve_time_s": ("K", "M"),
}
OPTIONAL = ("uav_velocity_ned_m_s", "payload_velocity_ned_m_s", "mpc_status", "mpc_solve_time_s")


@dataclass(frozen=True, kw_only=True, eq=False)
class RunSeries:
    """A run's time series: the truth (in-process) or the telemetry (ground station) at the
    inner rate, and what was planned and where the payload was at every outer instant.

    The field order is the order of the arrays in timeseries.npz. The arrays are held as
    given (not copied; float64, mpc_status int8, converted if they are not), and frozen is
    the fields, not their contents.
    """

    # -- inner rate: T samples from mission time 0 -------------------------------------------
    time_s: np.ndarray
    """(T,) mission time of each sample (s)."""
    uav_position_ned_m: np.ndarray
    """(T, M, 3) UAV centres, NED (m)."""
    uav_velocity_ned_m_s: np.ndarray | None = None
    """(T, M, 3) UAV velocities, NED (m/s); in-process runs only (the ground station does not
    record them)."""
    uav_quat_wxyz: np.ndarray
    """(T, M, 4) UAV attitudes, body FRD to NED, scalar first."""
    payload_position_ned_m: np.ndarray
    """(T, 3) payload position, NED (m)."""
    payload_velocity_ned_m_s: np.ndarray | None = None
    """(T, 3) payload velocity, NED (m/s); in-process runs only."""
    wire_tension_n: np.ndarray
    """(T, M) wire tensions (N); 0 when slack."""
    # -- outer rate: K instants k Delta t ------------------------------------------------------
    outer_time_s: np.ndarray
    """(K,) mission time at which each outer instant was sampled (s)."""
    outer_payload_ne_m: np.ndarray
    """(K, 2) payload north, east at the instant (m)."""
    outer_reference_ne_m: np.ndarray
    """(K, 2) the payload's reference way-point for the instant (m)."""
    outer_l_m: np.ndarray
    """(K,) the formation radius l of that way-point (m)."""
    outer_uav_reference_ne_m: np.ndarray
    """(K, M, 2) each UAV's way-point for the instant (m)."""
    outer_uav_ne_m: np.ndarray
    """(K, M, 2) each UAV's north, east at the instant (m); NaN for a UAV not heard yet."""
    mpc_status: np.ndarray | None = None
    """(K, M) int8 MpcStatus code of each UAV's MPC solve at the instant; in-process only."""
    mpc_solve_time_s: np.ndarray | None = None
    """(K, M) wall time of each of those solves (s); in-process only."""

    def __post_init__(self) -> None:
        sizes: dict[str, int] = {}
        for name, dims in _SHAPES.items():
            value = getattr(self, name)
            if value is None:
                if name not in OPTIONAL:
                    raise ValueError(f"RunSeries.{name} is None; only {', '.join(OPTIONAL)} "
                                     "may be left out")
                continue
            arr = np.asarray(value, dtype=np.int8 if name == "mpc_status" else np.float64)
            object.__setattr__(self, name, arr)
            _check_shape(name, arr, dims, sizes)

    # -- sizes ---------------------------------------------------------------------------------
    @property
    def n_uavs(self) -> int:
        """M."""
        return self.uav_position_ned_m.shape[1]

    @property
    def n_samples(self) -> int:
        """T, the inner-rate samples."""
        return self.time_s.shape[0]

    @property
    def n_outer(self) -> int:
        """K, the outer instants."""
        return self.outer_time_s.shape[0]

    @property
    def duration_s(self) -> float:
        """Mission time of the last sample (0 for none)."""
        return float(self.time_s[-1]) if self.n_samples else 0.0

    # -- derived series ------------------------------------------------------------------------
    def sampled_slack_time_s(self, after_s: float = 0.0,
                             until_s: float = math.inf) -> np.ndarray:
        """(M,) time each wire was slack over (after_s, until_s] as the samples see it: each
        sample whose tension is <= 0 stands for the time since the previous sample (the
        first, since t = 0), and the part of that interval inside (after_s, until_s] counts
        (so the counts of two windows that meet add up to the count over both).

        The in-process runner does not use this: its world accumulates slack at the physics
        step (WorldState.slack_time_s), which the SITL physics reports to the ground station
        ("slack<i>"; ``groundstation.slack_time``). The ground station uses the samples only
        where those reports are missing (and says so): at 50 Hz the two differ by up to a
        sample interval per slack episode (4.02 s against 3.72 s on one wire, issue 15)."""
        t = self.time_s
        dt = np.clip(np.minimum(t, until_s) - np.maximum(np.concatenate(([0.0], t[:-1])),
                                                         after_s), 0.0, None)
        return ((self.wire_tension_n <= 0.0) * dt[:, None]).sum(axis=0)

    # -- timeseries.npz ------------------------------------------------------------------------
    def to_arrays(self) -> dict[str, np.ndarray]:
        """{field name: array} in field order for ``np.savez``; a series left out (None) has
        no key."""
        return {f.name: getattr(self, f.name) for f in fields(self)
                if getattr(self, f.name) is not None}

    @classmethod
    def from_arrays(cls, arrays: Mapping[str, np.ndarray]) -> RunSeries:
        """The inverse of ``to_arrays``, for any run folder's timeseries.npz: keys of an
        optional series that an older file lacks load as None, keys that are no field
        (``meta_*``) are ignored, and an empty series saved without its trailing dimensions
        (an older ground station's (0,)) gets them back."""
        missing = [n for n in _SHAPES if n not in OPTIONAL and n not in arrays]
        if missing:
            raise ValueError(f"not a run's time series: no {', '.join(missing)}")
        pos = np.asarray(arrays["uav_position_ned_m"])
        m = pos.shape[1] if pos.ndim == 3 else 0
        values = {}
        for name, dims in _SHAPES.items():
            if name not in arrays:
                continue
            arr = np.asarray(arrays[name])
            if arr.size == 0 and arr.ndim != len(dims):
                arr = arr.reshape((0,) + tuple(m if d == "M" else d for d in dims[1:]))
            values[name] = arr
        return cls(**values)


def _check_shape(name: str, arr: np.ndarray, dims: tuple[str | int, ...],
                 sizes: dict[str, int]) -> None:
    """Check arr against dims; the first field to use a symbol (T, M, K) fixes its size."""
    want = "(" + ", ".join(str(d) for d in dims) + ("," if len(dims) == 1 else "") + ")"
    if arr.ndim != len(dims):
        raise ValueError(f"RunSeries.{name} has shape {arr.shape}, expected {want}")
    for axis, (d, n) in enumerate(zip(dims, arr.shape, strict=True)):
        expected = sizes.setdefault(d, n) if isinstance(d, str) else d
        if n != expected:
            known = ", ".join(f"{k} = {v}" for k, v in sizes.items())
            raise ValueError(f"RunSeries.{name} has shape {arr.shape}, expected {want} "
                             f"({known}): axis {axis} is {n}, not {expected}")


class OuterReference(Protocol):
    """What OuterRecorder reads off a reference way-point (reference_source.Waypoint; a
    protocol so that the mission file, which needs the metrics, loads without the planner)."""

    load_ne_m: np.ndarray  # (2,)
    l_m: float
    uav_ne_m: np.ndarray  # (M, 2)


class OuterRecorder:
    """The outer-rate part of a RunSeries, one row per outer instant, the same for the runner
    and the ground station: at instant k, ``record`` the sample time, the payload's north,
    east, the reference way-point ``source.at(k)`` and the UAVs' north, east; where the MPC
    solves are known, ``record_mpc`` their statuses and solve times."""

    def __init__(self, n_uavs: int) -> None:
        self.n_uavs = n_uavs
        self._t: list[float] = []
        self._payload: list[np.ndarray] = []
        self._reference: list[np.ndarray] = []
        self._l: list[float] = []
        self._uav_reference: list[np.ndarray] = []
        self._uav: list[np.ndarray] = []
        self._status: list[list[int]] = []
        self._solve: list[list[float]] = []

    def __len__(self) -> int:
        return len(self._t)

    def record(self, time_s: float, payload_ne_m: np.ndarray, reference: OuterReference,
               uav_ne_m: np.ndarray) -> None:
        """One outer instant: payload_ne_m (2,) and uav_ne_m (M, 2) are copied."""
        self._t.append(time_s)
        self._payload.append(np.array(payload_ne_m, dtype=float))
        self._reference.append(reference.load_ne_m)
        self._l.append(reference.l_m)
        self._uav_reference.append(reference.uav_ne_m)
        self._uav.append(np.array(uav_ne_m, dtype=float))

    def record_mpc(self, status: list[int], solve_time_s: list[float]) -> None:
        """The M MPC solves of the instant last recorded."""
        self._status.append(status)
        self._solve.append(solve_time_s)

    def fields(self) -> dict[str, np.ndarray]:
        """The outer_* fields of a RunSeries and, if any were recorded, mpc_*."""
        m = self.n_uavs
        out = {
            "outer_time_s": np.array(self._t, dtype=float),
            "outer_payload_ne_m": np.array(self._payload, dtype=float).reshape(-1, 2),
            "outer_reference_ne_m": np.array(self._reference, dtype=float).reshape(-1, 2),
            "outer_l_m": np.array(self._l, dtype=float),
            "outer_uav_reference_ne_m": np.array(self._uav_reference, dtype=float)
            .reshape(-1, m, 2),
            "outer_uav_ne_m": np.array(self._uav, dtype=float).reshape(-1, m, 2),
        }
        if self._status:
            if len(self._status) != len(self._t):
                raise ValueError(f"{len(self._status)} instants of MPC solves recorded for "
                                 f"{len(self._t)} outer instants")
            out["mpc_status"] = np.array(self._status, dtype=np.int8).reshape(-1, m)
            out["mpc_solve_time_s"] = np.array(self._solve, dtype=float).reshape(-1, m)
        return out
