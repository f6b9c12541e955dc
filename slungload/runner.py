"""The whole system in one process: physics + reference source + M onboard controllers, the same
library code that the SITL processes run. Deterministic for a given mission and seed.

    every Delta t (outer step k, t = k Delta t):
        source.next()                  -> way-point of index k + N - 1 (to every UAV's buffer)
        controller_i.outer_step(...)   -> MPC acceleration, velocity reference
        Delta t / Delta t_inner times: controller_i.inner_step(...) -> motors; world.step(...)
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
from onboard.flight_controller import OuterLoop
from onboard.inner_loop import InnerLoopBank, VehicleMeasurement
from onboard.waypoint_buffer import WaypointBuffer
from slungload.mission import Mission
from slungload.mission_end import MissionJudge
from vehicle_sim import dynamics as dyn
from vehicle_sim.atmosphere import Atmosphere
from vehicle_sim.world import World, equilibrium_hover, formation_initial_state


def make_source(mission: Mission):
    if mission.trajectory is not None:
        return TrajectorySource(mission.trajectory, mission.formation, dt_s=mission.mpc.dt_s,
                                horizon_n=mission.mpc.horizon)
    planner = ReferencePlanner(mission.planner, mission.formation, mission.zones,
                               start_ne_m=mission.flight.start_ne_m,
                               start_l_m=mission.flight.start_l_m)
    return PlannerSource(planner)


def make_world(mission: Mission) -> World:
    cfg = mission.world
    init = formation_initial_state(
        cfg, payload_ne_m=mission.flight.start_ne_m, altitude_m=mission.flight.altitude_m,
        radius_m=mission.flight.start_l_m, angles_rad=np.array(mission.formation.angles_rad))
    air = Atmosphere(mission.atmosphere, duration_s=mission.air_duration_s,
                     seed=mission.seed)
    return World(cfg, equilibrium_hover(cfg, init), atmosphere=air)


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
    dt, n_horizon = mission.mpc.dt_s, mission.mpc.horizon
    inner_dt = mission.inner.dt_s
    n_inner = round(dt / inner_dt)
    if abs(n_inner * inner_dt - dt) > 1e-9:
        raise ValueError(f"mpc.dt_s = {dt} is not a multiple of inner.dt_s = {inner_dt}")
    controllers = [OuterLoop(mission.mpc) for _ in range(m)]
    inner = InnerLoopBank(mission.inner, mission.world.vehicle, m,
                          gravity_m_s2=mission.world.gravity_m_s2)
    alt_ref = np.full(m, mission.flight.altitude_m)
    yaw_ref = np.zeros(m)
    buffers = [WaypointBuffer(n_horizon, dt) for _ in range(m)]
    for wp in source.initial():
        for i in range(m):
            buffers[i].put(wp.time_s, wp.uav_ne_m[i])
    limit = mission.completion.time_limit_s
    rec = Recorder(world, int(round(limit / inner_dt)) + n_inner)
    rec.inner()
    pos, vel, quat, rate = world.uav_views()
    lo = dyn.UAV_STRIDE * m
    judge = MissionJudge(mission, source)
    next_progress = progress_every_s
    v0 = np.zeros((m, 2))
    acc = np.zeros((m, 2))
    v_ref = np.zeros((m, 2))
    k = 0
    while True:  # the judge ends it (goal, stall or time limit)
        t = k * dt
        t0 = time.perf_counter()
        wp_new = source.next()
        timers["planner"] += time.perf_counter() - t0
        for i in range(m):
            buffers[i].put(wp_new.time_s, wp_new.uav_ne_m[i])
        ref_now = source.at(k)
        load_ne = world._y[lo : lo + 2].copy()
        rec.outer.record(t, load_ne, ref_now, pos[:, :2])
        statuses, solves = [], []
        t0 = time.perf_counter()
        for i in range(m):
            meas = VehicleMeasurement(pos[i], vel[i], quat[i], rate[i])
            res = controllers[i].outer_step(t, meas, buffers[i].window(t))
            statuses.append(int(res.mpc.status))
            solves.append(res.mpc.solve_time_s)
            _, v0[i], acc[i] = controllers[i].ramp
        timers["mpc"] += time.perf_counter() - t0
        rec.outer.record_mpc(statuses, solves)
        if judge.over(k, t, load_ne):
            break
        for j in range(n_inner):
            t0 = time.perf_counter()
            np.add(v0, acc * (j * inner_dt), out=v_ref)
            cmds = inner.step(pos, vel, quat, rate, v_ref, acc, alt_ref, yaw_ref)
            t1 = time.perf_counter()
            world.step(cmds, inner_dt)
            timers["inner"] += t1 - t0
            timers["physics"] += time.perf_counter() - t1
            rec.inner()
        k += 1
        if progress is not None and world.time_s >= next_progress:
            next_progress += progress_every_s
            d = np.linalg.norm(world._y[lo : lo + 2] - source.goal_ne_m)
            progress(f"t = {world.time_s:6.1f} s  payload {d:6.1f} m from goal  "
                     f"(wall {time.perf_counter() - wall0:5.1f} s)")
    series = rec.series()
    soft = sum(c.mpc.soft_steps for c in controllers)
    fallback = sum(c.mpc.fallback_steps for c in controllers)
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


