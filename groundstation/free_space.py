"""Can the formation get from its start to its goal at all? A load-time check of the free space
the planner (11)-(15) flies in, so that a goal walled off by no-fly zones is refused before a
flight that could only stall.

What the planner keeps clear: every UAV way-point z_i = z_load + l u_i stays inside the box Z of
(12b) (``region_lo_ne_m`` .. ``region_hi_ne_m``) and outside every zone's polytope (14)-(15),
which contains the disc of radius d = R + d_UAV + delta around the zone's centre
(``obstacles.zone_polytopes``). So each UAV's own path is a path of a point in the free set
F = Z minus those polytopes, from its start to where it is when the mission is complete (the
payload within ``goal_radius_m`` of the goal, l anywhere in [l_min, l_max]). If, for some UAV, no
path in F joins the two, the mission cannot be flown: the zones, with the edges of Z, wall the
goal off (a row of overlapping zones from one edge of Z to the other, a ring round the goal).

How it is decided, and its resolution: F is rasterised on a grid over Z whose cells are at most
``max(MIN_CELL_M, longest side of Z / MAX_CELLS)`` a side (0.107 m for the paper's Z). A cell is
blocked only when it lies wholly inside one zone's disc of radius d (its centre within
d - half its diagonal of the zone's centre), so every point of F lies in a free cell and a path
in F runs through 8-connected free cells: the free cells are labelled into 8-connected
components (``scipy.ndimage.label``), and a UAV whose start cell and goal cells share no
component has no path. The check only refuses what it proves: the zones are taken as their
inscribed discs (smaller than the polytopes the planner uses), so a wall whose zones overlap
by less than about two cells, or that only the polytopes' corners close, passes it, and the
flight finds out. Each UAV is checked on its own (a necessary condition): a gap that one UAV fits
through but the whole formation does not is not found here either.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np
from numpy.typing import ArrayLike, NDArray

from groundstation.formation import FormationParams
from groundstation.obstacles import NoFlyZone

MIN_CELL_M = 0.1
"""The finest grid cell (m): finer gains nothing against a 0.1 m goal radius."""
MAX_CELLS = 1000
"""The most cells along the longest side of Z (at most 10^6 cells: ~50 ms a mission)."""


@dataclass(frozen=True)
class Reach:
    """The verdict of ``reach``.

    Fields:
        kind: "ok" (every UAV has a path, as far as the grid tells), "outside" (UAV ``uav``
            cannot be inside Z with the payload at the goal), "blocked" (wherever UAV ``uav``
            is with the payload at the goal, it is in a zone grown by d_UAV + delta), or
            "walled" (no path from UAV ``uav``'s start to its goal positions).
        uav: the first UAV (1..M) that fails, None when kind is "ok".
        all_uavs: every checked UAV fails the same way.
        zones: the zones (indices) in the way: for "blocked", those covering the UAV's goal
            positions; for "walled", those that border both its start's side and the goal's.
        cell_m: the grid's cell side (m), the resolution of the verdict.
    """

    kind: str
    uav: int | None = None
    all_uavs: bool = False
    zones: tuple[int, ...] = ()
    cell_m: float = 0.0


@dataclass(frozen=True)
class _Grid:
    """Cell centres of the grid over Z: ``north`` (n,) and ``east`` (m,), with cell sides."""

    lo: NDArray[np.float64]
    cell: NDArray[np.float64]
    north: NDArray[np.float64]
    east: NDArray[np.float64]

    @classmethod
    def over(cls, lo: NDArray[np.float64], hi: NDArray[np.float64]) -> _Grid:
        side = max(MIN_CELL_M, float(np.max(hi - lo)) / MAX_CELLS)
        n = np.maximum(1, np.ceil((hi - lo) / side).astype(int))
        cell = (hi - lo) / n
        north = lo[0] + (np.arange(n[0]) + 0.5) * cell[0]
        east = lo[1] + (np.arange(n[1]) + 0.5) * cell[1]
        return cls(lo, cell, north, east)

    @property
    def half_diagonal_m(self) -> float:
        return 0.5 * float(np.hypot(*self.cell))

    def index(self, point_ne: NDArray[np.float64]) -> tuple[int, int] | None:
        """The cell holding a point of Z, None outside Z."""
        k = np.floor((point_ne - self.lo) / self.cell).astype(int)
        shape = (self.north.size, self.east.size)
        if not (0 <= k[0] < shape[0] and 0 <= k[1] < shape[1]):
            # a point on Z's upper edge belongs to the last cell
            edge = np.isclose(point_ne, self.lo + self.cell * np.array(shape))
            k = np.where(edge, np.array(shape) - 1, k)
            if not (0 <= k[0] < shape[0] and 0 <= k[1] < shape[1]):
                return None
        return int(k[0]), int(k[1])

    def near(self, centre: NDArray[np.float64], radius_m: float) -> tuple[slice, slice]:
        """The index window of the cells whose centres may lie within radius_m of centre."""
        lo = np.floor((centre - radius_m - self.lo) / self.cell).astype(int)
        hi = np.ceil((centre + radius_m - self.lo) / self.cell).astype(int) + 1
        return (slice(max(0, lo[0]), max(0, min(self.north.size, hi[0]))),
                slice(max(0, lo[1]), max(0, min(self.east.size, hi[1]))))


def _zone_masks(grid: _Grid, zones: Sequence[NoFlyZone],
                margin_m: float) -> list[tuple[tuple[slice, slice], NDArray[np.bool_]]]:
    """Per zone, its window and the cells there wholly inside its disc of radius R + margin."""
    out = []
    for zone in zones:
        c = np.asarray(zone.centre_ne_m, dtype=float)
        r = zone.radius_m + margin_m - grid.half_diagonal_m
        win = grid.near(c, max(r, 0.0))
        dn = grid.north[win[0]][:, None] - c[0]
        de = grid.east[win[1]][None, :] - c[1]
        out.append((win, (dn * dn + de * de <= r * r) if r > 0 else np.zeros_like(dn * de, bool)))
    return out


def _goal_cells(grid: _Grid, goal: NDArray[np.float64], u: NDArray[np.float64],
                l_range: tuple[float, float], radius_m: float) -> NDArray[np.bool_]:
    """The cells that may hold a point within radius_m of the segment goal + l u, l in l_range:
    where the UAV of direction u may be when the payload is within radius_m of the goal."""
    a, b = goal + l_range[0] * u, goal + l_range[1] * u
    reach = radius_m + grid.half_diagonal_m
    win = grid.near(0.5 * (a + b), 0.5 * float(np.linalg.norm(b - a)) + reach)
    mask = np.zeros((grid.north.size, grid.east.size), bool)
    pn = grid.north[win[0]][:, None]
    pe = grid.east[win[1]][None, :]
    seg = b - a
    s = np.clip(((pn - a[0]) * seg[0] + (pe - a[1]) * seg[1]) / max(float(seg @ seg), 1e-12),
                0.0, 1.0)
    dist = np.hypot(pn - (a[0] + s * seg[0]), pe - (a[1] + s * seg[1]))
    mask[win] = dist <= reach
    return mask


def reach(zones: Sequence[NoFlyZone], formation: FormationParams, *, start_ne_m: ArrayLike,
          start_l_m: float, goal_ne_m: ArrayLike, goal_radius_m: float,
          region_lo_ne_m: ArrayLike, region_hi_ne_m: ArrayLike) -> Reach:
    """Whether every UAV has a path in the planner's free space from its start (the payload at
    start_ne_m, the formation at start_l_m) to where it is with the payload within
    goal_radius_m of goal_ne_m; see the module docstring for how and at what resolution."""
    from scipy import ndimage

    lo = np.asarray(region_lo_ne_m, dtype=float)
    hi = np.asarray(region_hi_ne_m, dtype=float)
    grid = _Grid.over(lo, hi)
    masks = _zone_masks(grid, zones, formation.uav_radius_m + formation.safety_distance_m)
    blocked = np.zeros((grid.north.size, grid.east.size), bool)
    for win, m in masks:
        blocked[win] |= m
    labels, _ = ndimage.label(~blocked, structure=np.ones((3, 3), int))
    start = np.asarray(start_ne_m, dtype=float)
    goal = np.asarray(goal_ne_m, dtype=float)
    l_range = (formation.l_min_m, formation.l_max_m)
    failures: list[Reach] = []
    checked = 0
    for i, u in enumerate(formation.directions_ne, start=1):
        cell = grid.index(start + start_l_m * u)
        if cell is None or labels[cell] == 0:
            continue  # a start outside Z, or in a zone: not this check's to judge
        checked += 1
        goal_cells = _goal_cells(grid, goal, u, l_range, goal_radius_m)
        verdict = _verdict(i, labels, labels[cell], goal_cells, masks)
        if verdict is not None:
            failures.append(verdict)
    if not failures:
        return Reach("ok", cell_m=float(np.max(grid.cell)))
    first = failures[0]
    same = len(failures) == checked and all(f.kind == first.kind for f in failures)
    return Reach(first.kind, first.uav, same, first.zones, float(np.max(grid.cell)))


def _verdict(uav: int, labels: NDArray[np.int32], start_label: int,
             goal_cells: NDArray[np.bool_],
             masks: list[tuple[tuple[slice, slice], NDArray[np.bool_]]]) -> Reach | None:
    """None if the UAV's start component holds one of its goal cells, else why not."""
    if not goal_cells.any():
        return Reach("outside", uav)
    goal_labels = set(np.unique(labels[goal_cells]).tolist()) - {0}
    if not goal_labels:
        covering = tuple(h for h, (win, m) in enumerate(masks) if (m & goal_cells[win]).any())
        return Reach("blocked", uav, zones=covering)
    if start_label in goal_labels:
        return None
    return Reach("walled", uav, zones=_wall(labels, start_label, goal_labels, masks))


def _wall(labels: NDArray[np.int32], start_label: int, goal_labels: set[int],
          masks: list[tuple[tuple[slice, slice], NDArray[np.bool_]]]) -> tuple[int, ...]:
    """The zones whose blocked cells touch both the start's component and a goal component."""
    from scipy import ndimage

    ring = np.ones((3, 3), bool)
    near_start = ndimage.binary_dilation(labels == start_label, structure=ring)
    near_goal = ndimage.binary_dilation(np.isin(labels, list(goal_labels)), structure=ring)
    return tuple(h for h, (win, m) in enumerate(masks)
                 if (m & near_start[win]).any() and (m & near_goal[win]).any())


def inflated_radius_m(zone: NoFlyZone, formation: FormationParams) -> float:
    """d = R + d_UAV + delta of (14): how far from a zone's centre the planner keeps a UAV."""
    return zone.radius_m + formation.uav_radius_m + formation.safety_distance_m


def first_inside(points_ne: ArrayLike, zones: Sequence[NoFlyZone],
                 radii_m: Sequence[float]) -> tuple[int, int] | None:
    """(point index, zone index) of the first point strictly inside a zone's circle of the
    given radius, or None."""
    pts = np.asarray(points_ne, dtype=float).reshape(-1, 2)
    for k, p in enumerate(pts):
        for h, (zone, r) in enumerate(zip(zones, radii_m, strict=True)):
            if math.dist(p, zone.centre_ne_m) < r:
                return k, h
    return None
