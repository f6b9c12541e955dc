"""A finished run as Frames: ``Recording.from_run_dir`` (timeseries.npz, metrics.json,
mission.toml) or ``Recording.from_tlog`` (the ground station's flight.tlog, read with the same
meaning as the live listener), then ``frame_at(t)`` for any time t of the flight."""

from __future__ import annotations

import dataclasses
import json
import os
import threading
import time
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from groundstation.metrics import Zone, min_pair_distance_m, zone_clearances_m
from web.frame import Frame, History, SceneInfo
from web.state import TRAIL_PERIOD_S

TIME_TOL_S = 1e-6  # instants this close are one (telemetry times are whole ms)


@dataclass(frozen=True)
class Recording:
    info: SceneInfo
    time_s: np.ndarray  # (T,)
    uav_position_ned_m: np.ndarray  # (T, M, 3)
    uav_quat_wxyz: np.ndarray  # (T, M, 4)
    payload_position_ned_m: np.ndarray  # (T, 3)
    wire_tension_n: np.ndarray  # (T, M)
    waypoint_time_s: np.ndarray  # (K,) target times
    waypoint_uav_ne_m: np.ndarray  # (K, M, 2)
    reference_ne_m: np.ndarray  # (K, 2) payload reference of each target time
    reference_l_m: np.ndarray  # (K,)
    e_time_s: np.ndarray  # (J,)
    e_m: np.ndarray  # (J,)
    status: tuple[tuple[float, str, str], ...]  # (sim time, state, detail), in time order

    def __post_init__(self) -> None:
        if len(self.time_s) == 0:
            raise ValueError("the run holds no telemetry (time_s is empty)")
        info = self.info
        zones = [Zone(tuple(z.centre_ne_m), z.radius_m) for z in info.zones]
        pos = self.uav_position_ned_m
        clear = (np.minimum.accumulate(zone_clearances_m(pos[:, :, :2], zones, info.uav_radius_m)
                                       .min(axis=(1, 2))) if zones else None)
        sep = np.minimum.accumulate(min_pair_distance_m(pos)) if info.n_uavs > 1 else None
        grid = np.floor(self.time_s / TRAIL_PERIOD_S + 1e-9)
        trail_idx = np.flatnonzero(np.diff(grid, prepend=-1.0) > 0)
        object.__setattr__(self, "_clear", clear)
        object.__setattr__(self, "_sep", sep)
        object.__setattr__(self, "_trail_idx", trail_idx)
        object.__setattr__(self, "_e_cum_max", np.maximum.accumulate(self.e_m)
                           if len(self.e_m) else self.e_m)
        object.__setattr__(self, "_e_cum_sum", np.cumsum(self.e_m))

    @property
    def t0_s(self) -> float:
        return float(self.time_s[0])

    @property
    def t1_s(self) -> float:
        return float(self.time_s[-1])

    # -- loading ----------------------------------------------------------------------------
    @classmethod
    def from_run_dir(cls, run_dir: Path, *, mission_file: Path | None = None) -> Recording:
        from groundstation.metrics import tracking_errors_m
        from slungload.run_folder import load_series

        run_dir = Path(run_dir)
        series, _meta = load_series(run_dir)
        info = SceneInfo.from_mission(_load_mission(mission_file or run_dir / "mission.toml"))
        if series.n_uavs != info.n_uavs:
            raise ValueError(f"{run_dir}: the time series hold {series.n_uavs} UAVs, the "
                             f"mission {info.n_uavs}")
        end_state = _end_state(run_dir / "metrics.json")
        t = series.time_s
        ot = series.outer_time_s
        e = tracking_errors_m(series.outer_payload_ne_m, series.outer_reference_ne_m)
        status = [(float(t[0]), "flying", "")] + ([(float(t[-1]), *end_state)] if end_state
                                                  else [])
        return cls(info, t, series.uav_position_ned_m, series.uav_quat_wxyz,
                   series.payload_position_ned_m, series.wire_tension_n,
                   ot, series.outer_uav_reference_ne_m, series.outer_reference_ne_m,
                   series.outer_l_m, ot, e, tuple(status))

    @classmethod
    def from_tlog(cls, tlog: Path, *, mission_file: Path | None = None) -> Recording:
        os.environ.setdefault("MAVLINK20", "1")
        from pymavlink import mavutil

        from mavlink_fleet import events
        from slungload.processes.gcs_node import FleetRecorder

        tlog = Path(tlog)
        info = SceneInfo.from_mission(_load_mission(mission_file or tlog.parent / "mission.toml"))
        m = info.n_uavs
        rec = FleetRecorder(m)
        wps: dict[int, np.ndarray] = {}
        status: list[tuple[float, str, str]] = []
        now_ms = 0
        log = mavutil.mavlink_connection(str(tlog))
        while (msg := log.recv_match()) is not None:
            match events.decode(msg, m):
                case events.PayloadPosition(time_ms=t_ms, position_ned_m=p):
                    rec.payload(t_ms, np.array(p))
                    now_ms = max(now_ms, t_ms)
                case events.VehiclePosition(uav=i, time_ms=t_ms, position_ned_m=p):
                    rec.vehicle_position(i - 1, t_ms, np.array(p))
                case events.VehicleAttitude(uav=i, time_ms=t_ms, quat_wxyz=q):
                    rec.vehicle_attitude(i - 1, t_ms, np.array(q))
                case events.WireTension(wire=i, time_ms=t_ms, tension_n=value):
                    rec.wire_tension(i - 1, t_ms, value)
                case events.WaypointSent(uav=i, target_time_ms=t_ms, ne_m=ne):
                    row = wps.setdefault(t_ms, np.full((m, 2), np.nan))
                    row[i - 1] = ne
                case events.MissionStatus(state=state, detail=detail):
                    if not status or status[-1][1:] != (state, detail):
                        status.append((now_ms * 1e-3, state, detail))
        s = rec.series()
        if s.n_samples == 0:
            raise ValueError(f"{tlog} holds no complete telemetry instant")
        keys = sorted(k for k, row in wps.items() if np.isfinite(row).all())
        wp = np.array([wps[k] for k in keys]).reshape(-1, m, 2)
        refs = [info.payload_reference(row) for row in wp]
        ref_ne = np.array([r[0] for r in refs]).reshape(-1, 2)
        ref_l = np.array([r[1] for r in refs])
        # E(i) at the outer instants the payload was seen at
        t_ms = np.round(s.time_s * 1e3).astype(int)
        at = {int(k): j for j, k in enumerate(t_ms)}
        e_t, e = [], []
        for k, ne in zip(keys, ref_ne, strict=True):
            if k in at:
                e_t.append(k * 1e-3)
                e.append(float(np.linalg.norm(s.payload_position_ned_m[at[k], :2] - ne)))
        return cls(info, s.time_s, s.uav_position_ned_m, s.uav_quat_wxyz,
                   s.payload_position_ned_m, s.wire_tension_n,
                   np.array(keys, dtype=float) * 1e-3, wp, ref_ne, ref_l,
                   np.array(e_t), np.array(e), tuple(status))

    @classmethod
    def load(cls, path: Path, *, mission_file: Path | None = None) -> Recording:
        """A run folder or a .tlog."""
        path = Path(path)
        if not path.exists():
            raise ValueError(f"{path}: no such folder (nor a .tlog file)")
        if path.is_dir():
            if (path / "timeseries.npz").is_file():
                return cls.from_run_dir(path, mission_file=mission_file)
            if (path / "flight.tlog").is_file():
                return cls.from_tlog(path / "flight.tlog", mission_file=mission_file)
            raise ValueError(f"{path} holds neither timeseries.npz nor flight.tlog")
        if path.suffix == ".tlog" and path.is_file():
            return cls.from_tlog(path, mission_file=mission_file)
        raise ValueError(f"{path} is neither a run folder nor a .tlog file")

    # -- frames -----------------------------------------------------------------------------
    def frame_at(self, t_s: float) -> Frame:
        info = self.info
        # the telemetry instant at or before t_s; the times are whole milliseconds held as
        # floats (15200 ms * 1e-3 = 15.200000000000001), so an instant within TIME_TOL_S of
        # t_s is t_s's own (the slider's 15.2 s shows the 15.20 s sample, not 15.18 s)
        j = int(np.clip(np.searchsorted(self.time_s, t_s + TIME_TOL_S, side="right") - 1, 0,
                        len(self.time_s) - 1))
        t = float(self.time_s[j])
        # way-points the UAVs held at t: the ground station sends k + N - 1 at k Delta t
        limit = np.floor(t / info.dt_s + 1e-9) * info.dt_s + (info.horizon_n - 1) * info.dt_s
        nk = int(np.searchsorted(self.waypoint_time_s, limit + 1e-6, side="right"))
        wps = np.full((info.n_uavs, info.horizon_n, 2), np.nan)
        held = self.waypoint_uav_ne_m[max(0, nk - info.horizon_n):nk]
        wps[:, :len(held)] = held.transpose(1, 0, 2)
        ref = np.column_stack([self.reference_ne_m[:nk],
                               [info.payload_down_m(l) for l in self.reference_l_m[:nk]]]
                              ).reshape(-1, 3)
        tr = self._trail_idx[self._trail_idx <= j]
        ne = int(np.searchsorted(self.e_time_s, t + 1e-6, side="right"))
        state, detail = "waiting", ""
        for ts, st, de in self.status:
            if ts <= t + 1e-9:
                state, detail = st, de
        return Frame(
            time_s=t, uav_position_ned_m=self.uav_position_ned_m[j],
            uav_quat_wxyz=self.uav_quat_wxyz[j],
            payload_position_ned_m=self.payload_position_ned_m[j],
            wire_tension_n=self.wire_tension_n[j], mission_state=state, mission_detail=detail,
            speed=None, turbulence_w20_m_s=None,
            e_m=float(self.e_m[ne - 1]) if ne else None,
            e_mean_m=float(self._e_cum_sum[ne - 1] / ne) if ne else None,
            e_max_m=float(self._e_cum_max[ne - 1]) if ne else None,
            min_zone_clearance_m=None if self._clear is None else float(self._clear[j]),
            min_uav_separation_m=None if self._sep is None else float(self._sep[j]),
            mpc_status=np.full(info.n_uavs, np.nan), waypoints_ne_m=wps, reference_ned_m=ref,
            trail_ned_m=np.vstack([self.payload_position_ned_m[tr],
                                   self.payload_position_ned_m[j][None]]),
            history=History(self.time_s[tr], self.wire_tension_n[tr], self.e_time_s[:ne],
                            self.e_m[:ne]),
            version=j)


def play(view, rec: Recording, *, stop: threading.Event, rate_hz: float = 25.0) -> None:
    """Serve ``rec`` in ``view`` (an app.FleetView) until ``stop``: a time slider that opens on
    the final frame, and "Play" that advances at real time (looping)."""
    current = {"t": rec.t1_s, "moved": True}

    def on_time(t: float) -> None:
        current["t"], current["moved"] = t, True

    slider = view.add_replay_controls(rec.t0_s, rec.t1_s, on_time)
    last = last_slider = time.monotonic()
    while not stop.is_set():
        now = time.monotonic()
        playing = view.play.value
        if playing:
            t = current["t"] + (now - last)
            current["t"] = rec.t0_s if t > rec.t1_s else t
            if now - last_slider > 0.25:  # the slider follows the time (not echoed back)
                last_slider = now
                slider.value = round(current["t"], 1)
        last = now
        moved, current["moved"] = current["moved"], False
        frame = rec.frame_at(current["t"])
        view.render(dataclasses.replace(frame, speed=1.0) if playing else frame,
                    force_slow=moved)
        stop.wait(1.0 / rate_hz)


def _load_mission(path: Path):
    from slungload.mission import load_mission

    if not Path(path).is_file():
        raise ValueError(f"no mission file at {path}: give --mission")
    return load_mission(str(path))


def _end_state(metrics_path: Path) -> tuple[str, str] | None:
    if not metrics_path.is_file():
        return None
    doc = json.loads(metrics_path.read_text())
    if doc.get("completed"):
        return "completed", ""
    return "failed", str(doc.get("failure_reason") or "")
