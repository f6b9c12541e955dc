"""Missions as TOML files: every choice of a run in one place, validated field by field.

A mission file has the sections below; every key is a field of the dataclass named beside it,
with its unit in its name. A missing key takes the default; an unknown key, or a value out of
range, is refused with a message naming the file, the line, the field and the allowed range.

    name, seed                  the mission's name and random seed
    [world]                     vehicle_sim.params.WorldConfig (n_uavs, physics_rate_hz, ...)
    [vehicle] [payload] [wires] vehicle_sim.params.VehicleParams / PayloadParams / WireParams
    [atmosphere]                vehicle_sim.atmosphere.AtmosphereConfig, with
      [atmosphere.turbulence]   ... TurbulenceConfig (w20_m_s, ...)
      [atmosphere.gust]         ... GustConfig (amplitude_ned_m_s, start_s, length_m)
    [flight]                    FlightParams: altitude, start, initial l
    [formation]                 groundstation.formation.FormationParams (l_min_m, l_max_m, ...)
    [mpc] [inner]               onboard MpcParams / InnerLoopParams
    [planner]                   groundstation.planner.PlannerParams (goal, V_cruise, beta, ...)
    [[zones]]                   no-fly zones: centre_ne_m, radius_m
    [trajectory]                a given payload trajectory instead of the planner
    [completion]                groundstation.metrics.CompletionCriteria
    [failsafe]                  common.failsafe_params.FailsafeParams: peer time-outs, hold,
                                landing, the physics' command time-out
    [origin]                    common.geodetic.GeodeticOrigin: lat_deg, lon_deg, alt_amsl_m of
                                NED (0, 0, 0) (default: PX4's SITL home, Zurich)

Derived, not repeated (a file may not set them): formation.n_uavs, formation.uav_radius_m and
formation.wire_length_m come from [world], [vehicle] and [wires]; planner.dt_s and
planner.horizon_n from [mpc]. Derived unless set: formation.safety_distance_m (delta, from the
onboard tube: ``delta_from_tube``), the planner's region Z (the position part of the onboard
X^ = X - eps), inner.payload_share_kg (m_l / M).

A formation that cannot hold the payload at rest at the start is refused, naming
formation.angles_rad: every gap between consecutive angles must be at most pi. The check is
the world's own equilibrium solve of the start (``hover_start``, what make_world builds from).

What the zones, the region and the formation decide before any flight is refused at load too,
naming the field and its line: world.n_uavs outside [2, 64]; the payload's start inside a zone,
or a UAV's start inside a zone grown by d_UAV (and delta, with a planner: the planner would hold
it there); with a planner, a goal within completion.goal_radius_m of the start (complete at
t = 0), inside a zone, or walled off by the zones inside the planner's region
(``groundstation.free_space`` says how that is decided, and at what resolution).
"""

from __future__ import annotations

import dataclasses
import difflib
import re
import tomllib
import types
import typing
from dataclasses import dataclass, field
from importlib import resources
from pathlib import Path
from typing import Any

import numpy as np

from common.airframe import VehicleParams
from common.failsafe_params import FailsafeParams
from common.geodetic import GeodeticOrigin
from common.toml_io import toml_value
from common.validation import check_positive, check_range, check_vector
from groundstation.formation import FormationParams
from groundstation.metrics import CompletionCriteria
from groundstation.obstacles import NoFlyZone, delta_from_tube
from groundstation.planner_params import PlannerParams
from groundstation.trajectory import CircleTrajectory
from onboard.inner_loop import InnerLoopParams
from onboard.mpc_params import MpcParams
from vehicle_sim.atmosphere import AtmosphereConfig
from vehicle_sim.params import PayloadParams, WireParams, WorldConfig
from vehicle_sim.world import InitialState, equilibrium_hover, formation_initial_state

BUILTIN = ("paper-obstacles", "klausen-circle")


@dataclass(frozen=True)
class FlightParams:
    """Where and how high the formation flies (the paper leaves the altitude open)."""

    altitude_m: float = 10.0
    start_ne_m: tuple[float, float] = (5.0, 5.0)  # the payload's start
    start_l_m: float = 5.0  # UAV-payload planar distance at the start
    # with a clock that already runs (a real fleet), way-point 0 is this far ahead of "now"
    start_ahead_s: float = 2.0
    # a real autopilot holds the altitude by a climb-rate setpoint: this much per metre of
    # error, at most max_climb_m_s
    autopilot_climb_gain_1_s: float = 1.0
    autopilot_max_climb_m_s: float = 1.0

    def __post_init__(self) -> None:
        check_range("flight.altitude_m", self.altitude_m, 1.0, 300.0)
        check_vector("flight.start_ne_m", self.start_ne_m, 2)
        check_positive("flight.start_l_m", self.start_l_m)
        check_range("flight.start_ahead_s", self.start_ahead_s, 0.0, 600.0)
        check_range("flight.autopilot_climb_gain_1_s", self.autopilot_climb_gain_1_s, 0.0, 10.0,
                    lo_open=True)
        check_range("flight.autopilot_max_climb_m_s", self.autopilot_max_climb_m_s, 0.0, 10.0,
                    lo_open=True)


@dataclass(frozen=True)
class Mission:
    name: str
    seed: int
    world: WorldConfig
    atmosphere: AtmosphereConfig
    flight: FlightParams
    formation: FormationParams
    mpc: MpcParams
    inner: InnerLoopParams
    completion: CompletionCriteria
    failsafe: FailsafeParams = field(default_factory=FailsafeParams)
    # where NED (0, 0, 0) is on the Earth (common.geodetic): the map position of every vehicle
    origin: GeodeticOrigin = field(default_factory=GeodeticOrigin)
    zones: tuple[NoFlyZone, ...] = ()
    planner: PlannerParams | None = None
    trajectory: CircleTrajectory | None = None
    source_path: str | None = field(default=None, compare=False)

    @property
    def goal_ne_m(self) -> np.ndarray:
        if self.trajectory is not None:
            return self.trajectory.end_ne_m
        return np.asarray(self.planner.goal_ne_m, dtype=float)

    @property
    def air_duration_s(self) -> float:
        """How long the atmosphere's turbulence is tabulated: the time limit and 10 s more, so
        that a run that ends at the limit never reads past the table."""
        return self.completion.time_limit_s + 10.0

    @property
    def physics_time_limit_s(self) -> float:
        """When a physics process stops by itself: a minute after the mission's time limit (the
        ground station ends the run first; this only bounds a run whose ground station died)."""
        return self.completion.time_limit_s + 60.0


class MissionError(ValueError):
    """A mission that cannot be loaded; the message names file, line and field."""


# -- building dataclasses from TOML tables ------------------------------------------------------
def _field_types(cls: type) -> dict[str, Any]:
    return typing.get_type_hints(cls)


def _convert(value: Any, hint: Any) -> Any:
    """TOML value -> the field's type (lists to tuples, nested dataclasses recursively)."""
    origin = typing.get_origin(hint)
    if dataclasses.is_dataclass(hint) and isinstance(value, dict):
        return value  # handled by the caller (needs the section path)
    if origin in (typing.Union, types.UnionType):
        args = [a for a in typing.get_args(hint) if a is not type(None)]
        return _convert(value, args[0]) if args else value
    if isinstance(value, list):
        if origin is tuple or hint is tuple:
            return tuple(_convert(v, typing.Any) for v in value)
        if getattr(hint, "__name__", "") == "ndarray" or "NDArray" in str(hint):
            return np.asarray(value, dtype=float)
        return tuple(value)
    if hint is float and isinstance(value, int) and not isinstance(value, bool):
        return float(value)
    return value


def _build(cls: type, table: dict, where: str, ctx: _Context, *, fixed: dict | None = None):
    hints = _field_types(cls)
    names = [f.name for f in dataclasses.fields(cls) if f.init]
    kwargs: dict[str, Any] = {}
    fixed = fixed or {}
    for key, value in table.items():
        if key not in names or key in fixed:
            allowed = ", ".join(n for n in names if n not in fixed)
            why = "is derived and may not be set" if key in fixed else "is not a known field"
            raise ctx.error(where, key, f"{where}.{key} {why} (fields: {allowed})")
        hint = hints[key]
        if dataclasses.is_dataclass(hint) and isinstance(value, dict):
            kwargs[key] = _build(hint, value, f"{where}.{key}", ctx)
        else:
            kwargs[key] = _convert(value, hint)
    kwargs.update(fixed)
    try:
        return cls(**kwargs)
    except (ValueError, TypeError) as exc:
        key = _field_in_message(str(exc), names)
        raise ctx.error(where, key, str(exc)) from None


def _field_in_message(message: str, names: list[str]) -> str | None:
    for token in re.findall(r"[A-Za-z_][A-Za-z0-9_]*", message):
        if token in names:
            return token
    return None


@dataclass
class _Context:
    path: str
    text: str

    def line_of(self, where: str, key: str | None) -> int | None:
        """The line of `key = ...` inside the table `where` (e.g. mission.vehicle, or
        mission.zones[2] for the third [[zones]]); None if it cannot be found."""
        lines = self.text.splitlines()
        if where == "mission" and key and (n := self._header_line(lines, key)):
            return n
        section = where.split(".", 1)[1] if "." in where else None
        index = 0
        if section is not None and (m := re.fullmatch(r"(.+)\[(\d+)\]", section)):
            section, index = m.group(1), int(m.group(2))
        in_section = section is None
        seen = -1
        for n, line in enumerate(lines, 1):
            s = line.strip()
            if s.startswith("["):
                name = s.strip("[]").strip()
                if section is not None and name == section:
                    seen += 1
                    in_section = seen == index
                else:
                    in_section = False
                continue
            if in_section and key and re.match(rf"{re.escape(key)}\s*=", s):
                return n
        return None

    @staticmethod
    def _header_line(lines: list[str], key: str) -> int | None:
        """The line of the first header ``[key]``, ``[[key]]`` or ``[key.sub]``: a top-level
        key written as a section (a mistyped ``[fligth]``)."""
        for n, line in enumerate(lines, 1):
            s = line.strip()
            if s.startswith("[") and re.split(r"[.\]]", s.lstrip("[").strip())[0] == key:
                return n
        return None

    def error(self, where: str, key: str | None, message: str) -> MissionError:
        line = self.line_of(where, key)
        loc = f"{self.path}:{line}" if line else self.path
        return MissionError(f"{loc}: {message}")

    def error_at(self, places: list[tuple[str, str]], message: str) -> MissionError:
        """``error`` at the first of (where, key) that the file writes (a field left to its
        default has no line: the next place, e.g. the zone in the way, gives it)."""
        for where, key in places:
            if (line := self.line_of(where, key)) is not None:
                return MissionError(f"{self.path}:{line}: {message}")
        return MissionError(f"{self.path}: {message}")

    def zone_line(self, index: int) -> str:
        """"line N" of the index-th [[zones]] (its centre), or "" when it cannot be found."""
        line = self.line_of(f"mission.zones[{index}]", "centre_ne_m")
        return f"line {line}" if line else ""


SECTIONS = ("world", "vehicle", "payload", "wires", "atmosphere", "flight", "formation", "mpc",
            "inner", "planner", "zones", "trajectory", "completion", "failsafe", "origin")


def tube_geometry(mpc: MpcParams) -> tuple[float, np.ndarray, np.ndarray]:
    """(position extent of eps (m), lower and upper NE corner of the position part of X^)."""
    from onboard.sets import build_tube_sets, position_extent_m

    sets = build_tube_sets(mpc)
    lo, hi = sets.x_hat.bounding_box()
    return position_extent_m(sets.epsilon), np.array([lo[0], lo[2]]), np.array([hi[0], hi[2]])


def start_state(world: WorldConfig, flight: FlightParams,
                formation: FormationParams) -> InitialState:
    """The bodies at a mission's start, before their hover attitude: the payload at
    flight.start_ne_m, the UAVs level at flight.altitude_m around it at the formation's angles,
    flight.start_l_m away horizontally, wires taut."""
    return formation_initial_state(
        world, payload_ne_m=flight.start_ne_m, altitude_m=flight.altitude_m,
        radius_m=flight.start_l_m, angles_rad=np.array(formation.angles_rad))


def hover_start(world: WorldConfig, flight: FlightParams,
                formation: FormationParams) -> InitialState:
    """``start_state`` at rest in static equilibrium: what every run's world starts from.
    ValueError if the formation cannot hold the payload there."""
    return equilibrium_hover(world, start_state(world, flight, formation))


def _check_hover(ctx: _Context, world: WorldConfig, flight: FlightParams,
                 formation: FormationParams) -> None:
    """Refuse a start the payload cannot hang at rest in, by the same two steps as
    ``hover_start`` (the world's own equilibrium solve), so that load and run never disagree."""
    try:
        start = start_state(world, flight, formation)
    except ValueError as exc:
        raise ctx.error("mission.flight", "start_l_m", f"flight.start_l_m: {exc}") from None
    try:
        equilibrium_hover(world, start)
    except ValueError as exc:
        raise ctx.error(
            "mission.formation", "angles_rad",
            f"formation.angles_rad = {formation.angles_rad!r} cannot hold the payload in hover "
            f"at the start: every gap between consecutive formation angles must be at most pi "
            f"(the largest here is {formation.max_angular_gap_rad:.4g} rad), i.e. the payload "
            f"below the formation's centre must lie in the convex hull of the UAVs; the "
            f"world's equilibrium solve says: {exc}") from None


# a formation has at least two UAVs (FormationParams); the world holds at most 64 (WorldConfig)
N_UAVS_RANGE = (2, 64)


def _check_n_uavs(ctx: _Context, world_table: dict) -> None:
    """world.n_uavs in N_UAVS_RANGE, refused with one message (and its line) for any value out
    of it, before the world and the formation each judge it with their own ranges."""
    n = world_table.get("n_uavs", WorldConfig.n_uavs)
    lo, hi = N_UAVS_RANGE
    if isinstance(n, bool) or not isinstance(n, int) or not lo <= n <= hi:
        raise ctx.error("mission.world", "n_uavs",
                        f"world.n_uavs = {n!r} must be an integer in [{lo}, {hi}] (a formation "
                        f"needs at least {lo} UAVs)")


def _ne(v: Any, digits: int = 6) -> str:
    """A point as the messages write it: [40, 45.5]."""
    return "[" + ", ".join(f"{float(x):.{digits}g}" for x in np.ravel(v)) + "]"


def _zone_text(ctx: _Context, zones: tuple[NoFlyZone, ...], h: int) -> str:
    """"zone 2 (centre [40, 24.5], radius_m = 5, line 55)"."""
    z, line = zones[h], ctx.zone_line(h)
    return (f"{z.name} (centre {_ne(z.centre_ne_m)}, radius_m = {z.radius_m:g}"
            + (f", {line})" if line else ")"))


def _zones_text(ctx: _Context, zones: tuple[NoFlyZone, ...], which: tuple[int, ...]) -> str:
    """A few zones each in full; a long row by its ends."""
    if not which:
        return "the zones"
    if len(which) <= 3:
        return ", ".join(_zone_text(ctx, zones, h) for h in which)
    return (f"{len(which)} zones from {_zone_text(ctx, zones, which[0])} to "
            f"{_zone_text(ctx, zones, which[-1])}")


def _check_where_it_flies(ctx: _Context, flight: FlightParams, formation: FormationParams,
                          zones: tuple[NoFlyZone, ...], planner: PlannerParams | None,
                          completion: CompletionCriteria) -> None:
    """What the zones, the region and the formation decide before any flight: the start out of
    every zone, and (with a planner) a goal away from the start, out of the zones and
    reachable (``groundstation.free_space``)."""
    _check_start(ctx, flight, formation, zones, planner is not None)
    if planner is None:
        return
    _check_goal_not_start(ctx, flight, planner, completion)
    _check_goal_in_zone(ctx, zones, planner)
    _check_reach(ctx, flight, formation, zones, planner, completion)


def _check_start(ctx: _Context, flight: FlightParams, formation: FormationParams,
                 zones: tuple[NoFlyZone, ...], planned: bool) -> None:
    """The payload's start outside every zone, and every UAV's start outside every zone grown
    by d_UAV (a zone entry at t = 0) and, with a planner, by delta as well (the planner keeps
    every way-point that far out and would hold the start for ever)."""
    from groundstation.free_space import first_inside

    places = [("mission.flight", "start_ne_m"), ("mission.trajectory", "centre_ne_m")]
    start = np.asarray(flight.start_ne_m, dtype=float)
    hit = first_inside(start, zones, [z.radius_m for z in zones])
    if hit is not None:
        raise ctx.error_at(places + [(f"mission.zones[{hit[1]}]", "centre_ne_m")],
                           f"flight.start_ne_m = {_ne(start)} is inside "
                           f"{_zone_text(ctx, zones, hit[1])}: the payload would start in a "
                           "no-fly zone; move the start or the zone")
    margin = formation.uav_radius_m + (formation.safety_distance_m if planned else 0.0)
    uavs = formation.uav_waypoints_ne(start, flight.start_l_m)
    hit = first_inside(uavs, zones, [z.radius_m + margin for z in zones])
    if hit is not None:
        i, h = hit
        grown = ("d_UAV + delta = " if planned else "d_UAV = ") + f"{margin:.3g} m"
        why = ("the planner keeps every UAV way-point out of it, so the formation could "
               "never leave" if planned else "a zone entry at t = 0")
        raise ctx.error_at(places + [(f"mission.zones[{h}]", "centre_ne_m")],
                           f"flight.start_ne_m = {_ne(start)} with flight.start_l_m = "
                           f"{flight.start_l_m:g} puts UAV {i + 1} at {_ne(uavs[i])}, inside "
                           f"{_zone_text(ctx, zones, h)} grown by {grown} ({why}); move the "
                           "start or the zone")


def _check_goal_not_start(ctx: _Context, flight: FlightParams, planner: PlannerParams,
                          completion: CompletionCriteria) -> None:
    """A goal within the completion radius of the start would "complete" at t = 0."""
    gap = float(np.linalg.norm(np.asarray(planner.goal_ne_m) - np.asarray(flight.start_ne_m)))
    if gap <= completion.goal_radius_m:
        raise ctx.error_at([("mission.planner", "goal_ne_m")],
                           f"planner.goal_ne_m = {_ne(planner.goal_ne_m)} is {gap:.3g} m from "
                           f"flight.start_ne_m = {_ne(flight.start_ne_m)}, within "
                           f"completion.goal_radius_m = {completion.goal_radius_m:g} m: the "
                           "mission would be complete before it starts; put the goal more than "
                           f"{completion.goal_radius_m:g} m from the start")


def _check_goal_in_zone(ctx: _Context, zones: tuple[NoFlyZone, ...],
                        planner: PlannerParams) -> None:
    from groundstation.free_space import first_inside

    hit = first_inside(planner.goal_ne_m, zones, [z.radius_m for z in zones])
    if hit is not None:
        raise ctx.error_at([("mission.planner", "goal_ne_m")],
                           f"planner.goal_ne_m = {_ne(planner.goal_ne_m)} is inside "
                           f"{_zone_text(ctx, zones, hit[1])}: the payload can never arrive; "
                           "move the goal or the zone")


def _check_reach(ctx: _Context, flight: FlightParams, formation: FormationParams,
                 zones: tuple[NoFlyZone, ...], planner: PlannerParams,
                 completion: CompletionCriteria) -> None:
    """The goal reachable in the planner's free space (``groundstation.free_space.reach``)."""
    from groundstation.free_space import reach

    r = reach(zones, formation, start_ne_m=flight.start_ne_m, start_l_m=flight.start_l_m,
              goal_ne_m=planner.goal_ne_m, goal_radius_m=completion.goal_radius_m,
              region_lo_ne_m=planner.region_lo_ne_m, region_hi_ne_m=planner.region_hi_ne_m)
    if r.kind == "ok":
        return
    can = "no UAV can" if r.all_uavs else f"UAV {r.uav} cannot"
    goal = f"planner.goal_ne_m = {_ne(planner.goal_ne_m)}"
    region = (f"the planner's region {_ne(planner.region_lo_ne_m, 4)} .. "
              f"{_ne(planner.region_hi_ne_m, 4)} m (planner.region_lo_ne_m, region_hi_ne_m)")
    ls = f"l in [{formation.l_min_m:g}, {formation.l_max_m:g}] m"
    grown = (f"grown by d_UAV + delta = "
             f"{formation.uav_radius_m + formation.safety_distance_m:.3g} m")
    zones_text = _zones_text(ctx, zones, r.zones)
    if r.kind == "outside":
        why = (f"with the payload within {completion.goal_radius_m:g} m of it, {can} be "
               f"inside {region}, for any {ls}")
    elif r.kind == "blocked":
        why = (f"with the payload within {completion.goal_radius_m:g} m of it, {can} be "
               f"out of {zones_text} {grown}, for any {ls}")
    else:
        why = (f"{zones_text}, {grown} as the planner keeps them, wall it off from "
               f"flight.start_ne_m = {_ne(flight.start_ne_m)} inside {region}: {can} get "
               "from its start to the goal")
    raise ctx.error_at([("mission.planner", "goal_ne_m")],
                       f"{goal} cannot be reached: {why} (decided on a {r.cell_m:.3g} m grid, "
                       "see groundstation/free_space.py)")


def parse_mission(text: str, path: str = "<mission>") -> Mission:
    """Build a Mission from TOML text; raise MissionError naming the bad field."""
    ctx = _Context(path, text)
    try:
        doc = tomllib.loads(text)
    except tomllib.TOMLDecodeError as exc:
        raise MissionError(f"{path}: not valid TOML: {exc}") from None
    top = {"name", "seed", *SECTIONS}
    for key in doc:
        if key not in top:
            close = difflib.get_close_matches(key, sorted(top), n=1)
            hint = f"; did you mean {close[0]}?" if close else ""
            raise ctx.error("mission", key, f"mission.{key} is not a known section or field "
                            f"(known: {', '.join(sorted(top))}){hint}")
    name = doc.get("name", Path(path).stem)
    seed = doc.get("seed", 0)
    if not isinstance(seed, int) or isinstance(seed, bool) or seed < 0:
        raise ctx.error("mission", "seed", f"mission.seed = {seed!r} must be an integer >= 0")

    def table(key: str) -> dict:
        value = doc.get(key, {})
        if not isinstance(value, dict):
            raise ctx.error("mission", key, f"mission.{key} must be a table [{key}]")
        return value

    _check_n_uavs(ctx, table("world"))
    vehicle = _build(VehicleParams, table("vehicle"), "mission.vehicle", ctx)
    payload = _build(PayloadParams, table("payload"), "mission.payload", ctx)
    wires = _build(WireParams, table("wires"), "mission.wires", ctx)
    world = _build(WorldConfig, table("world"), "mission.world", ctx,
                   fixed={"vehicle": vehicle, "payload": payload, "wires": wires})
    atmosphere = _build(AtmosphereConfig, table("atmosphere"), "mission.atmosphere", ctx)
    trajectory = None
    flight_fixed = None
    if "trajectory" in doc:
        trajectory = _build(CircleTrajectory, table("trajectory"), "mission.trajectory", ctx)
        if "planner" in doc:
            raise ctx.error("mission", "planner",
                            "mission has both [planner] and [trajectory]; give one")
        start = trajectory.position_ne_m(0.0)
        flight_fixed = {"start_ne_m": (float(start[0]), float(start[1])),
                        "start_l_m": trajectory.l_m}
    flight = _build(FlightParams, table("flight"), "mission.flight", ctx, fixed=flight_fixed)
    mpc = _build(MpcParams, table("mpc"), "mission.mpc", ctx)
    inner_table = dict(table("inner"))
    inner_table.setdefault("payload_share_kg", payload.mass_kg / world.n_uavs)
    inner = _build(InnerLoopParams, inner_table, "mission.inner", ctx)
    completion = _build(CompletionCriteria, table("completion"), "mission.completion", ctx)
    failsafe = _build(FailsafeParams, table("failsafe"), "mission.failsafe", ctx)
    origin = _build(GeodeticOrigin, table("origin"), "mission.origin", ctx)

    form_table = dict(table("formation"))
    fixed_form = {"n_uavs": world.n_uavs, "uav_radius_m": vehicle.radius_m,
                  "wire_length_m": wires.length_m}
    extent, region_lo, region_hi = tube_geometry(mpc)
    if "safety_distance_m" not in form_table:
        form_table["safety_distance_m"] = delta_from_tube(
            extent, float(np.max(mpc.delta_z_half_width_m)))
    formation = _build(FormationParams, form_table, "mission.formation", ctx, fixed=fixed_form)
    _check_hover(ctx, world, flight, formation)

    zones_raw = doc.get("zones", [])
    if not isinstance(zones_raw, list):
        raise ctx.error("mission", "zones", "mission.zones must be an array of tables [[zones]]")
    zones = []
    for k, z in enumerate(zones_raw):
        if not isinstance(z, dict):
            raise ctx.error("mission", "zones", f"mission.zones[{k}] must be a table")
        zt = dict(z)
        zt.setdefault("name", f"zone {k + 1}")
        zones.append(_build(NoFlyZone, zt, f"mission.zones[{k}]", ctx))

    planner = None
    if trajectory is None:
        pt = dict(table("planner"))
        if "goal_ne_m" not in pt:
            raise ctx.error("mission.planner", None,
                            "mission.planner.goal_ne_m is required (the payload's goal, NE m)")
        pt.setdefault("region_lo_ne_m", region_lo)
        pt.setdefault("region_hi_ne_m", region_hi)
        planner = _build(PlannerParams, pt, "mission.planner", ctx,
                         fixed={"dt_s": mpc.dt_s, "horizon_n": mpc.horizon})
    for z in zones:  # wires vs zones: d > l_max / 2 (paper, section 4)
        d = z.radius_m + formation.uav_radius_m + formation.safety_distance_m
        if d <= formation.l_max_m / 2:
            raise ctx.error("mission.zones", "radius_m", f"{z.name}: d = {d:.3f} m must exceed "
                            f"l_max/2 = {formation.l_max_m / 2:.3f} m so wires clear the zone")
    _check_where_it_flies(ctx, flight, formation, tuple(zones), planner, completion)
    return Mission(name=str(name), seed=seed, world=world, atmosphere=atmosphere, flight=flight,
                   formation=formation, mpc=mpc, inner=inner, completion=completion,
                   failsafe=failsafe, origin=origin, zones=tuple(zones), planner=planner,
                   trajectory=trajectory, source_path=path)


def load_mission(name_or_path: str) -> Mission:
    """A built-in mission by name, or a mission file by path."""
    if name_or_path in BUILTIN:
        text = resources.files("slungload.missions").joinpath(f"{name_or_path}.toml")
        return parse_mission(text.read_text(), f"{name_or_path}.toml")
    path = Path(name_or_path)
    if not path.is_file():
        raise MissionError(f"no mission named {name_or_path!r} (built-in: "
                           f"{', '.join(BUILTIN)}) and no such file")
    return parse_mission(path.read_text(), str(path))


def builtin_missions() -> list[tuple[str, str]]:
    """(name, first comment line) of each built-in mission."""
    out = []
    for name in BUILTIN:
        text = resources.files("slungload.missions").joinpath(f"{name}.toml").read_text()
        first = next((ln.lstrip("# ").strip() for ln in text.splitlines()
                      if ln.startswith("#")), "")
        out.append((name, first))
    return out


# -- writing the resolved mission ---------------------------------------------------------------
def _table_lines(header: str, obj: Any, skip: tuple[str, ...] = ()) -> list[str]:
    lines = [f"[{header}]"]
    nested = []
    for f in dataclasses.fields(obj):
        if f.name in skip or not f.init:
            continue
        v = getattr(obj, f.name)
        if v is None:
            continue
        if dataclasses.is_dataclass(v):
            nested.append((f.name, v))
            continue
        lines.append(f"{f.name} = {toml_value(v)}")
    for name, v in nested:
        lines += [""] + _table_lines(f"{header}.{name}", v)
    return lines


def mission_to_toml(m: Mission) -> str:
    """The fully resolved mission: loading it gives an equal Mission."""
    out = [f"# resolved mission {m.name}", f"name = {toml_value(m.name)}",
           f"seed = {m.seed}", ""]
    out += _table_lines("world", m.world, skip=("vehicle", "payload", "wires")) + [""]
    out += _table_lines("vehicle", m.world.vehicle) + [""]
    out += _table_lines("payload", m.world.payload) + [""]
    out += _table_lines("wires", m.world.wires) + [""]
    out += _table_lines("atmosphere", m.atmosphere) + [""]
    out += _table_lines("flight", m.flight, skip=("start_ne_m", "start_l_m")
                        if m.trajectory is not None else ()) + [""]
    out += _table_lines("formation", m.formation,
                        skip=("n_uavs", "uav_radius_m", "wire_length_m")) + [""]
    out += _table_lines("mpc", m.mpc) + [""]
    out += _table_lines("inner", m.inner) + [""]
    if m.planner is not None:
        out += _table_lines("planner", m.planner, skip=("dt_s", "horizon_n")) + [""]
    if m.trajectory is not None:
        out += _table_lines("trajectory", m.trajectory) + [""]
    out += _table_lines("completion", m.completion) + [""]
    out += _table_lines("failsafe", m.failsafe) + [""]
    out += _table_lines("origin", m.origin) + [""]
    for z in m.zones:
        out += ["[[zones]]"] + _table_lines("x", z)[1:] + [""]
    return "\n".join(out)
