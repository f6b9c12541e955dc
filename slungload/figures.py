"""Figures of a run, in the spirit of the paper's Figures 6-10, drawn from ``timeseries.npz``
(so ``slungload report`` redraws them without flying again).

Each figure has a builder (``paths_figure``, ``separation_figure``...) that returns the
matplotlib Figure, so a test can read what was drawn; ``draw_run`` saves them all.

Colours: UAV i (and its wire) has one colour in every figure, from ``UAV_COLOURS``, a palette
without red, black or grey; red is the no-fly zones', black the payload's and every limit
line's, grey the closest-pair band's and magenta the payload reference's. A data curve then
never shares its colour with a limit or a zone (issue 16: "UAV 4" and "2 d_UAV" were both red).
"""

from __future__ import annotations

from itertools import combinations
from pathlib import Path

import numpy as np
from matplotlib.axes import Axes
from matplotlib.figure import Figure
from matplotlib.patches import Circle

from common.frames import euler_from_quat
from groundstation.metrics import min_pair_distance_m, tracking_errors_m
from groundstation.run_series import RunSeries
from slungload import atomic_file

UAV_COLOURS = ("tab:blue", "tab:orange", "tab:green", "tab:purple", "tab:brown", "tab:pink",
               "tab:olive", "tab:cyan")
UAV_LINESTYLES = ("-", "--", "-.", ":")  # the palette's 2nd, 3rd, 4th round (M > 8)
ZONE_COLOUR = "tab:red"
LIMIT_COLOUR = "black"
PAYLOAD_COLOUR = "black"
REFERENCE_COLOUR = "magenta"
ENVELOPE_COLOUR = "0.6"  # grey
# Up to this many pairs (M <= 5) the separation figure shows every pair; beyond, each UAV's
# nearest neighbour: M = 16 has 120 pairs, which no legend or eye can tell apart, and the
# nearest neighbour is the distance that can break the separation limit.
MAX_PAIR_CURVES = 10


def uav_style(i: int) -> dict:
    """Colour and line style of UAV i (0-based), distinct for up to 32 UAVs."""
    n = len(UAV_COLOURS)
    return {"color": UAV_COLOURS[i % n], "ls": UAV_LINESTYLES[(i // n) % len(UAV_LINESTYLES)]}


def _zones(meta: dict) -> list[tuple[np.ndarray, float]]:
    c = np.asarray(meta.get("zone_centre_ne_m", np.zeros((0, 2)))).reshape(-1, 2)
    r = np.asarray(meta.get("zone_radius_m", np.zeros(0))).reshape(-1)
    return list(zip(c, r, strict=True))


def _draw_zones(ax: Axes, zones, d_uav_m: float, delta_m: float) -> None:
    for k, (c, r) in enumerate(zones):
        # axes: east to the right, north up (a map)
        ax.add_patch(Circle((c[1], c[0]), r, color=ZONE_COLOUR, alpha=0.35))
        ax.add_patch(Circle((c[1], c[0]), r + d_uav_m + delta_m, fill=False, ls="--",
                            color=ZONE_COLOUR, lw=0.8))
        ax.text(c[1], c[0], f"{k + 1}", ha="center", va="center", fontsize=9)


def _radii_m(meta: dict) -> tuple[float, float]:
    """(d_UAV, delta): the UAV radius and the safety distance (m)."""
    return float(meta.get("uav_radius_m", 0.3)), float(meta.get("safety_distance_m", 0.0))


def paths_figure(series: RunSeries, meta: dict) -> Figure:
    """The payload, its reference and every UAV over the zones, seen from above."""
    fig, ax = _subplots(figsize=(9, 7), legend_right_in=2.0)
    _draw_zones(ax, _zones(meta), *_radii_m(meta))
    uav, load, ref = series.uav_position_ned_m, series.payload_position_ned_m, \
        series.outer_reference_ne_m
    for i in range(series.n_uavs):
        ax.plot(uav[:, i, 1], uav[:, i, 0], lw=0.8, label=f"UAV {i + 1}", zorder=2,
                **uav_style(i))
    ax.plot(load[:, 1], load[:, 0], color=PAYLOAD_COLOUR, lw=2.2, label="payload (flown)",
            zorder=3)
    # on top of the payload's line, which it mostly lies on: thinner and dashed, the payload's
    # black shows between the dashes and the two read apart where the payload strays
    ax.plot(ref[:, 1], ref[:, 0], color=REFERENCE_COLOUR, ls="--", lw=1.3,
            label="payload reference (planned)", zorder=4)
    if "goal_ne_m" in meta:
        g = np.asarray(meta["goal_ne_m"])
        ax.plot(g[1], g[0], "*", color=PAYLOAD_COLOUR, ms=12, label="goal", zorder=5)
    ax.set_xlabel("east (m)")
    ax.set_ylabel("north (m)")
    ax.set_aspect("equal")
    ax.grid(alpha=0.3)
    _legend_right(ax)
    ax.set_title(f"{meta.get('mission', '')}: paths seen from above (payload reference vs flown)")
    return fig


def tracking_error_figure(series: RunSeries, meta: dict) -> Figure:
    """E(i), the payload's horizontal distance from its reference way-point, with its mean
    and maximum."""
    e_m = tracking_errors_m(series.outer_payload_ne_m, series.outer_reference_ne_m)
    t_s = series.outer_time_s
    fig, ax = _subplots(figsize=(8, 3.5))
    ax.plot(t_s, e_m, color=PAYLOAD_COLOUR, lw=1.2, label="error")
    if e_m.size:
        ax.axhline(e_m.mean(), color="tab:blue", ls=":", lw=1.2,
                   label=f"mean {e_m.mean():.3f} m")
        k = int(np.argmax(e_m))
        ax.plot(t_s[k], e_m[k], "v", color="tab:orange", label=f"max {e_m[k]:.3f} m")
    ax.set_xlabel("time (s)")
    ax.set_ylabel("tracking error (m)")
    ax.set_ylim(bottom=0)
    ax.legend(fontsize=8, loc="upper right")
    ax.grid(alpha=0.3)
    ax.set_title("payload tracking error: its horizontal distance from the reference (eq. 27)")
    return fig


def zone_distances_figure(series: RunSeries, meta: dict) -> Figure | None:
    """Each UAV's distance to each zone's centre, one panel a zone, against the distance at
    which it touches the zone and the safety margin; None without zones."""
    zones = _zones(meta)
    if not zones:
        return None
    d_uav, delta = _radii_m(meta)
    uav_ne = series.uav_position_ned_m[:, :, :2]
    # tall enough for the legend (M UAVs, two limits, a two-line title) beside the panels
    legend_in = 0.16 * (series.n_uavs + 4)
    fig, axes = _subplots(len(zones), 1, sharex=True, legend_right_in=2.3,
                          figsize=(10, max(2.2 * len(zones) + 0.3, legend_in + 0.95)))
    axes = np.atleast_1d(axes)
    for h, (c, r) in enumerate(zones):
        ax = axes[h]
        dist_m = np.linalg.norm(uav_ne - c[None, None, :], axis=-1)
        for i in range(series.n_uavs):
            ax.plot(series.time_s, dist_m[:, i], lw=0.8, label=f"UAV {i + 1}", **uav_style(i))
        ax.axhline(r + d_uav, color=LIMIT_COLOUR, lw=1.2,
                   label="R + d_UAV: the UAV touches the zone")
        ax.axhline(r + d_uav + delta, color=LIMIT_COLOUR, ls="--", lw=1.0,
                   label="R + d_UAV + delta: the safety margin")
        ax.set_ylabel(f"to zone {h + 1} (m)")
        ax.set_ylim(0, max(30.0, r + d_uav + delta + 5))
        ax.grid(alpha=0.3)
    axes[0].set_title("distance from each UAV's centre to each no-fly zone's centre")
    _legend_right(axes[0], title="R: zone radius, d_UAV: UAV radius,\ndelta: safety distance")
    axes[-1].set_xlabel("time (s)")
    return fig


def pair_distances_m(uav_pos_m: np.ndarray) -> dict[tuple[int, int], np.ndarray]:
    """{(i, j): (T,) distance between UAV i and UAV j's centres} for every pair i < j."""
    return {(i, j): np.linalg.norm(uav_pos_m[:, i] - uav_pos_m[:, j], axis=1)
            for i, j in combinations(range(uav_pos_m.shape[1]), 2)}


def nearest_neighbour_m(uav_pos_m: np.ndarray) -> np.ndarray:
    """(T, M) each UAV's distance to its nearest other UAV (centre to centre)."""
    m = uav_pos_m.shape[1]
    d = np.linalg.norm(uav_pos_m[:, :, None, :] - uav_pos_m[:, None, :, :], axis=-1)
    d[:, np.arange(m), np.arange(m)] = np.inf  # a UAV is not its own neighbour
    return d.min(axis=2)


def _closest_label(t_s: np.ndarray, pairs: dict[tuple[int, int], np.ndarray]) -> str:
    """The closest-pair band's legend: when, which two UAVs and how close at the closest."""
    (i, j), d = min(pairs.items(), key=lambda kv: kv[1].min())
    k = int(np.argmin(d))
    return f"closest two UAVs (least {d[k]:.2f} m:\nUAV {i + 1} and {j + 1} at t = {t_s[k]:.1f} s)"


def separation_figure(series: RunSeries, meta: dict) -> Figure:
    """The closest pair's distance as a grey band, the limit 2 d_UAV, and either every pair's
    distance (up to ``MAX_PAIR_CURVES`` pairs) or, above, each UAV's nearest neighbour's as a
    map over time, a row a UAV."""
    d_uav, _ = _radii_m(meta)
    uav, t_s = series.uav_position_ned_m, series.time_s
    pairs = pair_distances_m(uav)
    every_pair = len(pairs) <= MAX_PAIR_CURVES
    if every_pair:
        fig, ax = _subplots(figsize=(10, 3.5), legend_right_in=2.3)
        ax.set_title("UAV separation: distance between every two UAVs (centre to centre)")
        for k, ((i, j), d_m) in enumerate(pairs.items()):
            # earlier pairs wider: pairs at equal distances (a symmetric formation) lie on one
            # another, and each still shows as a coloured edge of the one above it
            lw = 0.9 + 0.45 * (len(pairs) - 1 - k)
            ax.plot(t_s, d_m, lw=lw, label=f"UAV {i + 1} to UAV {j + 1}", zorder=2,
                    **uav_style(k))
    else:
        fig, (ax_map, ax) = _subplots(2, 1, figsize=(10, 6.5), sharex=True,
                                      legend_right_in=2.3, height_ratios=(2, 1))
        _nearest_map(fig, ax_map, t_s, nearest_neighbour_m(uav), d_uav)
    # beneath the curves and wide: a band where a curve is the closest pair, hiding none
    ax.plot(t_s, min_pair_distance_m(uav), color=ENVELOPE_COLOUR, lw=6, alpha=0.6, solid_capstyle="butt",
            label=_closest_label(t_s, pairs) if pairs else "closest two UAVs", zorder=1)
    ax.axhline(2 * d_uav, color=LIMIT_COLOUR, ls="--", lw=1.2, zorder=3,
               label=f"limit 2 d_UAV = {2 * d_uav:.2f} m")
    ax.set_xlabel("time (s)")
    ax.set_ylabel("distance (m)")
    ax.set_ylim(bottom=0)
    ax.grid(alpha=0.3)
    _legend_right(ax)
    return fig


def _nearest_map(fig: Figure, ax: Axes, t_s: np.ndarray, nearest_m: np.ndarray,
                 d_uav_m: float) -> None:
    """Each UAV's nearest-neighbour distance as colour, a row a UAV, over time."""
    # resampled to at most 2000 even columns: imshow needs even steps, and a row of every
    # inner sample would cost render time for pixels no screen has
    grid_s = np.linspace(t_s[0], t_s[-1], min(len(t_s), 2000)) if len(t_s) else t_s
    rows = np.stack([np.interp(grid_s, t_s, nearest_m[:, i]) for i in range(nearest_m.shape[1])])
    m = rows.shape[0]
    image = ax.imshow(rows, aspect="auto", interpolation="nearest", cmap="viridis",
                      extent=(grid_s[0], grid_s[-1], m + 0.5, 0.5), vmin=2 * d_uav_m)
    ax.set_yticks(range(1, m + 1, max(1, m // 8)))
    ax.set_ylabel("UAV")
    ax.set_title("UAV separation: each UAV's distance to its nearest neighbour (centre to "
                 "centre)")
    # in the legend margin, so the map keeps the width of the panel of curves below it
    bar = fig.colorbar(image, cax=ax.inset_axes((1.02, 0.0, 0.025, 1.0)))
    bar.set_label("to its nearest (m);\ndarkest: the limit 2 d_UAV", fontsize=8)


def wire_tensions_figure(series: RunSeries, meta: dict) -> Figure:
    """Each wire's tension; wire i hangs from UAV i and has its colour."""
    fig, ax = _subplots(figsize=(8, 3.5))
    for i in range(series.n_uavs):
        ax.plot(series.time_s, series.wire_tension_n[:, i], lw=0.8, label=f"wire {i + 1}",
                **uav_style(i))
    ax.set_xlabel("time (s)")
    ax.set_ylabel("tension (N)")
    ax.legend(fontsize=7, ncol=4)
    ax.grid(alpha=0.3)
    ax.set_title("wire tensions")
    return fig


def attitude_figure(series: RunSeries, meta: dict) -> Figure:
    """UAV 1's roll, pitch and yaw."""
    fig, ax = _subplots(figsize=(8, 3.5))
    eul_deg = np.degrees(euler_from_quat(series.uav_quat_wxyz[:, 0]))
    for k, name in enumerate(("roll", "pitch", "yaw")):
        ax.plot(series.time_s, eul_deg[:, k], lw=0.8, label=name)
    ax.set_xlabel("time (s)")
    ax.set_ylabel("angle (deg)")
    ax.legend(fontsize=8)
    ax.grid(alpha=0.3)
    ax.set_title("attitude of UAV 1")
    return fig


_BUILDERS = {"paths.png": paths_figure, "tracking_error.png": tracking_error_figure,
             "zone_distances.png": zone_distances_figure, "separation.png": separation_figure,
             "wire_tensions.png": wire_tensions_figure, "attitude_uav1.png": attitude_figure}
FIGURE_NAMES = tuple(_BUILDERS)  # what draw_run may write (zone_distances.png only with zones)


def draw_run(series: RunSeries, meta: dict, out_dir: Path) -> list[Path]:
    """Write the run's PNG figures into out_dir; return their paths."""
    out_dir = Path(out_dir)
    out_dir.mkdir(parents=True, exist_ok=True)
    paths = []
    for name, build in _BUILDERS.items():
        fig = build(series, meta)
        if fig is not None:
            paths.append(save_figure(fig, out_dir / name))
    return paths


def _legend_right(ax: Axes, title: str | None = None) -> None:
    """The legend in the right margin, where it hides no curve."""
    ax.legend(fontsize=7, title=title, title_fontsize=7, loc="upper left",
              bbox_to_anchor=(1.01, 1.0), borderaxespad=0.0)


def _subplots(*args, figsize: tuple[float, float], legend_right_in: float = 0.0, **kwargs):
    """(figure, axes) as pyplot.subplots gives them, but a figure of its own: no backend is
    chosen and no global state kept (Figure.savefig renders with Agg), freed with its last
    reference. ``legend_right_in``: inches kept free right of the axes for a legend."""
    fig = Figure(figsize=figsize)
    axes = fig.subplots(*args, **kwargs)
    # Fixed margins in inches, not tight_layout: measuring every label cost 0.4 of the 1.0 s
    # the six figures took, seconds a ground station whose physics died must exit within
    # (issue 12); the labels here are short and of known size.
    w, h = figsize
    fig.subplots_adjust(left=0.8 / w, right=1 - (0.2 + legend_right_in) / w, bottom=0.55 / h,
                        top=1 - 0.4 / h,
                        hspace=0.35 / (h / max(1, len(np.atleast_1d(axes)))))
    return fig, axes


def save_figure(fig: Figure, path: Path) -> Path:
    """Write ``fig`` to ``path`` (its suffix the format); return the path."""
    path = Path(path)
    with atomic_file.replacing(path) as tmp:  # a figure is whole or absent, never truncated
        fig.savefig(tmp, dpi=110, format=path.suffix.lstrip(".") or "png")
    return path


BETA_MEANING = ("beta: the planner's weight on heading for the goal;\n"
                "1 - beta: its weight on keeping the formation at full size")


def reference_paths_figure(paths: dict[str, np.ndarray], zones, d_uav_m: float,
                           delta_m: float, title: str, legend_title: str | None = None) -> Figure:
    """Several payload reference paths over the zones on one figure."""
    fig, ax = _subplots(figsize=(7, 7))
    _draw_zones(ax, zones, d_uav_m, delta_m)
    for k, (label, p) in enumerate(paths.items()):
        ax.plot(p[:, 1], p[:, 0], lw=1.5, label=label, **uav_style(k))
    ax.set_xlabel("east (m)")
    ax.set_ylabel("north (m)")
    ax.set_aspect("equal")
    ax.grid(alpha=0.3)
    ax.legend(title=legend_title, fontsize=9, title_fontsize=8, loc="best")
    ax.set_title(title, fontsize=10)
    return fig
