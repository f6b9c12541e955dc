"""Figures of a run, in the spirit of the paper's Figures 6-10, drawn from ``timeseries.npz``
(so ``slungload report`` redraws them without flying again)."""

from __future__ import annotations

from pathlib import Path

import numpy as np
from matplotlib.figure import Figure
from matplotlib.patches import Circle

from common.frames import euler_from_quat
from groundstation.metrics import min_pair_distance_m, tracking_errors_m
from groundstation.run_series import RunSeries
from slungload import atomic_file

COLOURS = ("tab:blue", "tab:orange", "tab:green", "tab:red", "tab:purple", "tab:brown",
           "tab:pink", "tab:gray")


def _zones(meta: dict) -> list[tuple[np.ndarray, float]]:
    c = np.asarray(meta.get("zone_centre_ne_m", np.zeros((0, 2)))).reshape(-1, 2)
    r = np.asarray(meta.get("zone_radius_m", np.zeros(0))).reshape(-1)
    return list(zip(c, r, strict=True))


def _draw_zones(ax, zones, d_uav: float, delta: float) -> None:
    for k, (c, r) in enumerate(zones):
        # axes: east to the right, north up (a map)
        ax.add_patch(Circle((c[1], c[0]), r, color="tab:red", alpha=0.35))
        ax.add_patch(Circle((c[1], c[0]), r + d_uav + delta, fill=False, ls="--",
                                color="tab:red", lw=0.8))
        ax.text(c[1], c[0], f"{k + 1}", ha="center", va="center", fontsize=9)


def draw_run(series: RunSeries, meta: dict, out_dir: Path) -> list[Path]:
    """Write the run's PNG figures into out_dir; return their paths."""
    out_dir = Path(out_dir)
    out_dir.mkdir(parents=True, exist_ok=True)
    t = series.time_s
    uav = series.uav_position_ned_m
    load = series.payload_position_ned_m
    ot = series.outer_time_s
    ref = series.outer_reference_ne_m
    m = series.n_uavs
    zones = _zones(meta)
    d_uav = float(meta.get("uav_radius_m", 0.3))
    delta = float(meta.get("safety_distance_m", 0.0))
    paths = []

    fig, ax = _subplots(figsize=(7, 7))
    _draw_zones(ax, zones, d_uav, delta)
    ax.plot(ref[:, 1], ref[:, 0], "k--", lw=1.2, label="payload reference")
    ax.plot(load[:, 1], load[:, 0], "k", lw=1.5, label="payload")
    for i in range(m):
        ax.plot(uav[:, i, 1], uav[:, i, 0], color=COLOURS[i % 8], lw=0.8, label=f"UAV {i + 1}")
    if "goal_ne_m" in meta:
        g = np.asarray(meta["goal_ne_m"])
        ax.plot(g[1], g[0], "k*", ms=12, label="goal")
    ax.set_xlabel("east (m)")
    ax.set_ylabel("north (m)")
    ax.set_aspect("equal")
    ax.grid(alpha=0.3)
    ax.legend(fontsize=8, loc="best")
    ax.set_title(f"{meta.get('mission', '')}: paths (payload reference vs actual)")
    paths.append(_save(fig, out_dir / "paths.png"))

    fig, ax = _subplots(figsize=(8, 3.5))
    e = tracking_errors_m(series.outer_payload_ne_m, ref)
    ax.plot(ot, e, "k")
    ax.set_xlabel("time (s)")
    ax.set_ylabel("E(i) (m)")
    ax.set_title(f"payload tracking error (27): E_mean = {e.mean():.3f} m, E_max = {e.max():.3f} m")
    ax.grid(alpha=0.3)
    paths.append(_save(fig, out_dir / "tracking_error.png"))

    if zones:
        fig, axes = _subplots(len(zones), 1, figsize=(8, 2.2 * len(zones)), sharex=True)
        axes = np.atleast_1d(axes)
        for h, (c, r) in enumerate(zones):
            ax = axes[h]
            dist = np.linalg.norm(uav[:, :, :2] - c[None, None, :], axis=-1)
            for i in range(m):
                ax.plot(t, dist[:, i], color=COLOURS[i % 8], lw=0.8, label=f"UAV {i + 1}")
            ax.axhline(r + d_uav, color="tab:red", lw=1.0, label="R + d_UAV")
            ax.axhline(r + d_uav + delta, color="tab:red", ls="--", lw=0.8,
                       label="R + d_UAV + delta")
            ax.set_ylabel(f"to zone {h + 1} (m)")
            ax.set_ylim(0, max(30.0, r + d_uav + delta + 5))
            ax.grid(alpha=0.3)
        axes[0].legend(fontsize=7, ncol=3)
        axes[-1].set_xlabel("time (s)")
        paths.append(_save(fig, out_dir / "zone_distances.png"))

    fig, ax = _subplots(figsize=(8, 3.5))
    for i in range(1, m):
        ax.plot(t, np.linalg.norm(uav[:, i] - uav[:, 0], axis=1), color=COLOURS[i % 8],
                lw=0.8, label=f"UAV 1 to UAV {i + 1}")
    ax.plot(t, min_pair_distance_m(uav), "k", lw=1.0, label="closest pair")
    ax.axhline(2 * d_uav, color="tab:red", lw=1.0, label="2 d_UAV")
    ax.set_xlabel("time (s)")
    ax.set_ylabel("distance (m)")
    ax.legend(fontsize=7, ncol=2)
    ax.grid(alpha=0.3)
    ax.set_title("UAV separation")
    paths.append(_save(fig, out_dir / "separation.png"))

    fig, ax = _subplots(figsize=(8, 3.5))
    for i in range(m):
        ax.plot(t, series.wire_tension_n[:, i], color=COLOURS[i % 8], lw=0.8,
                label=f"wire {i + 1}")
    ax.set_xlabel("time (s)")
    ax.set_ylabel("tension (N)")
    ax.legend(fontsize=7, ncol=4)
    ax.grid(alpha=0.3)
    ax.set_title("wire tensions")
    paths.append(_save(fig, out_dir / "wire_tensions.png"))

    fig, ax = _subplots(figsize=(8, 3.5))
    eul = np.degrees(euler_from_quat(series.uav_quat_wxyz[:, 0]))
    for k, name in enumerate(("roll", "pitch", "yaw")):
        ax.plot(t, eul[:, k], lw=0.8, label=name)
    ax.set_xlabel("time (s)")
    ax.set_ylabel("angle (deg)")
    ax.legend(fontsize=8)
    ax.grid(alpha=0.3)
    ax.set_title("attitude of UAV 1")
    paths.append(_save(fig, out_dir / "attitude_uav1.png"))
    return paths


def _subplots(*args, figsize: tuple[float, float], **kwargs):
    """(figure, axes) as pyplot.subplots gives them, but a figure of its own: no backend is
    chosen and no global state kept (Figure.savefig renders with Agg), freed with its last
    reference."""
    fig = Figure(figsize=figsize)
    axes = fig.subplots(*args, **kwargs)
    # Fixed margins in inches, not tight_layout: measuring every label cost 0.4 of the 1.0 s
    # the six figures took, seconds a ground station whose physics died must exit within
    # (issue 12); the labels here are short and of known size.
    w, h = figsize
    fig.subplots_adjust(left=0.8 / w, right=1 - 0.2 / w, bottom=0.55 / h, top=1 - 0.4 / h,
                        hspace=0.35 / (h / max(1, len(np.atleast_1d(axes)))))
    return fig, axes


def _save(fig, path: Path) -> Path:
    path = Path(path)
    with atomic_file.replacing(path) as tmp:  # a figure is whole or absent, never truncated
        fig.savefig(tmp, dpi=110, format=path.suffix.lstrip(".") or "png")
    return path


def draw_reference_paths(paths: dict[str, np.ndarray], zones, d_uav: float, delta: float,
                         out: Path, title: str) -> Path:
    """Several payload reference paths over the zones on one figure (the beta study, Fig. 7)."""
    fig, ax = _subplots(figsize=(7, 7))
    _draw_zones(ax, zones, d_uav, delta)
    for k, (label, p) in enumerate(paths.items()):
        ax.plot(p[:, 1], p[:, 0], color=COLOURS[k % 8], lw=1.5, label=label)
    ax.set_xlabel("east (m)")
    ax.set_ylabel("north (m)")
    ax.set_aspect("equal")
    ax.grid(alpha=0.3)
    ax.legend()
    ax.set_title(title)
    return _save(fig, Path(out))
