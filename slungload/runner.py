"""The whole system in one process: physics + reference source + M onboard controllers, the same
library code that the SITL processes run. Deterministic for a given mission and seed.

    every Delta t (outer step k, t = k Delta t):
        source.next()                  -> way-point of index k + N - 1 (to every UAV's buffer)
    every Delta t_inner (tick):
        control.step(tick, state)      -> the onboard loop of all M UAVs (onboard.control_loop:
                                          the outer step at outer instants), motor commands
        world.step(...)
"""

from __future__ import annotations

import sys
import time
from collections.abc import Callable
from dataclasses import dataclass

import numpy as np

from groundstation.metrics import RunMetrics, Zone, evaluate
from groundstation.planner import ReferencePlanner
from groundstation.reference_source import PlannerSource, TrajectorySource
from groundstation.run_series import OuterRecorder, RunSeries
from onboard.control_loop import ControlLoop
from slungload.mission import Mission, hover_start
from slungload.mission_end import MissionJudge
from vehicle_sim import dynamics as dyn
from vehicle_sim.atmosphere import Atmosphere
from vehicle_sim.world import World


def make_source(mission: Mission):
    if mission.trajectory is not None:
        return TrajectorySource(mission.trajectory, mission.formation, dt_s=mission.mpc.dt_s,
                                horizon_n=mission.mpc.horizon)
    planner = ReferencePlanner(mission.planner, mission.formation, mission.zones,
                               start_ne_m=mission.flight.start_ne_m,
                               start_l_m=mission.flight.start_l_m)
    return PlannerSource(planner)


def make_world(mission: Mission) -> World:
    # hover_start is the same solve parse_mission checked the formation by
    init = hover_start(mission.world, mission.flight, mission.formation)
    air = Atmosphere(mission.atmosphere, duration_s=mission.air_duration_s,
                     seed=mission.seed)
    return World(mission.world, init, atmosphere=air)


class Recorder:
    """Time series of a run: inner-rate truth (the raw state vector, preallocated) and the
    outer-rate samples (``outer``); ``series()`` gives them as a RunSeries."""

    def __init__(self, world: World, max_inner_steps: int) -> None:
        self.world = world
        n = max_inner_steps + 1
        self._y = np.empty((n, world.state_vector.size))
        self._tension = np.empty((n, world.config.n_uavs))
        self._t = np.empty(n)
        self._k = 0
        self.outer = OuterRecorder(world.config.n_uavs)

    def inner(self) -> None:
        w = self.world
        self._y[self._k] = w._y
        self._tension[self._k] = w.wire_tension_n
        self._t[self._k] = w.time_s
        self._k += 1

    def series(self) -> RunSeries:
        m = self.world.config.n_uavs
        y = self._y[: self._k]
        u = y[:, : dyn.UAV_STRIDE * m].reshape(-1, m, dyn.UAV_STRIDE)
        lo = dyn.UAV_STRIDE * m
        return RunSeries(
            time_s=self._t[: self._k].copy(),
            uav_position_ned_m=u[:, :, 0:3].copy(),
            uav_velocity_ned_m_s=u[:, :, 3:6].copy(),
            uav_quat_wxyz=u[:, :, 6:10].copy(),
            payload_position_ned_m=y[:, lo : lo + 3].copy(),
            payload_velocity_ned_m_s=y[:, lo + 3 : lo + 6].copy(),
            wire_tension_n=self._tension[: self._k].copy(),
            **self.outer.fields(),
        )


@dataclass(frozen=True)
class RunResult:
    mission: Mission
    metrics: RunMetrics
    series: RunSeries
    breakdown_s: dict[str, float]
    planner_held_steps: int


def run_mission(mission: Mission, *, progress: Callable[[str], None] | None = None,
                progress_every_s: float = 10.0) -> RunResult:
    """Fly a mission in-process until the payload reaches the goal or the time limit."""
    wall0 = time.perf_counter()
    timers = {"physics": 0.0, "inner": 0.0, "mpc": 0.0, "planner": 0.0}
    world = make_world(mission)
    source = make_source(mission)
    m = mission.world.n_uavs
    dt = mission.mpc.dt_s
    control = ControlLoop(mission.mpc, mission.inner, mission.world.vehicle, m,
                          altitude_m=mission.flight.altitude_m,
                          gravity_m_s2=mission.world.gravity_m_s2)
    n_inner, inner_dt = control.n_inner, control.inner_dt_s
    for wp in source.initial():
        for i in range(m):
            control.put_waypoint(i, wp.time_s, wp.uav_ne_m[i])
    limit = mission.completion.time_limit_s
    rec = Recorder(world, int(round(limit / inner_dt)) + n_inner)
    rec.inner()
    pos, vel, quat, rate = world.uav_views()
    lo = dyn.UAV_STRIDE * m
    judge = MissionJudge(mission, source)
    next_progress = progress_every_s
    tick = 0
    while True:  # the judge ends it (goal, stall or time limit)
        k, j = divmod(tick, n_inner)
        if j == 0:  # an outer instant: the planner's next way-point, the samples of (27)
            t = k * dt
            t0 = time.perf_counter()
            wp_new = source.next()
            timers["planner"] += time.perf_counter() - t0
            for i in range(m):
                control.put_waypoint(i, wp_new.time_s, wp_new.uav_ne_m[i])
            ref_now = source.at(k)
            load_ne = world._y[lo : lo + 2].copy()
            rec.outer.record(t, load_ne, ref_now, pos[:, :2])
        out = control.step(tick, pos, vel, quat, rate)
        if out.outer:
            rec.outer.record_mpc([int(r.mpc.status) for r in out.outer],
                                 [r.mpc.solve_time_s for r in out.outer])
            if judge.over(k, t, load_ne):
                break
        t1 = time.perf_counter()
        world.step(out.motor_commands, inner_dt)
        timers["physics"] += time.perf_counter() - t1
        rec.inner()
        tick += 1
        if progress is not None and tick % n_inner == 0 and world.time_s >= next_progress:
            next_progress += progress_every_s
            d = np.linalg.norm(world._y[lo : lo + 2] - source.goal_ne_m)
            progress(f"t = {world.time_s:6.1f} s  payload {d:6.1f} m from goal  "
                     f"(wall {time.perf_counter() - wall0:5.1f} s)")
    timers["mpc"], timers["inner"] = control.timers.outer_s, control.timers.inner_s
    series = rec.series()
    soft, fallback = control.soft_steps, control.fallback_steps
    zones = [Zone(tuple(z.centre_ne_m), z.radius_m) for z in mission.zones]
    metrics = evaluate(
        series, wire_length_m=mission.world.wires.length_m,
        slack_time_s=world.state().slack_time_s, zones=zones,
        uav_radius_m=mission.world.vehicle.radius_m, goal_ne_m=source.goal_ne_m,
        criteria=mission.completion, finished=judge.finished, stall_reason=judge.stall_reason,
        mpc_soft_steps=soft, mpc_fallback_steps=fallback,
        wall_time_s=time.perf_counter() - wall0)
    return RunResult(mission, metrics, series, timers, source.held_steps)


def stderr_progress(line: str) -> None:
    print(line, file=sys.stderr, flush=True)


