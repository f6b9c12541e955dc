"""A single UAV flying a way-point stream in the physics, for the closed-loop tests."""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass

import numpy as np

from onboard.control_loop import ControlLoop
from onboard.flight_controller import OuterLoop
from onboard.inner_loop import InnerLoopParams
from onboard.mpc_params import MpcParams
from vehicle_sim.params import WorldConfig
from vehicle_sim.world import InitialState, World, equilibrium_hover


@dataclass
class SoloRun:
    time_s: np.ndarray  # (K,) outer samples
    position_ne_m: np.ndarray  # (K, 2) measured at the outer samples
    reference_ne_m: np.ndarray  # (K, 2) way-point for that instant
    altitude_m: np.ndarray  # (T,) at the inner rate
    statuses: list
    outer: OuterLoop
    hold_ne_m: np.ndarray | None = None  # where hold_at_s held it


def fly_solo(path: Callable[[float], np.ndarray], duration_s: float, *, altitude_m: float = 10.0,
             start_ne_m=None, start_velocity_ne_m_s=(0.0, 0.0), mpc: MpcParams | None = None,
             inner: InnerLoopParams | None = None,
             push: Callable[[float], np.ndarray] | None = None,
             hold_at_s: float | None = None) -> SoloRun:
    """Fly one UAV (no payload) along way-points path(t) (NE, m) streamed every dt;
    push(t) is an external force (3,) N NED on the UAV (a shove), held over each inner step;
    from hold_at_s on it holds where it then is (``ControlLoop.hold_position``)."""
    mpc = mpc or MpcParams()
    inner = inner or InnerLoopParams(payload_share_kg=0.0)
    cfg = WorldConfig(n_uavs=1, has_payload=False)
    p0 = np.asarray(path(0.0) if start_ne_m is None else start_ne_m, dtype=float)
    init = InitialState(uav_position_ned_m=np.array([[p0[0], p0[1], -altitude_m]]),
                        payload_position_ned_m=np.array([p0[0], p0[1], -altitude_m + 5.0]))
    init = equilibrium_hover(cfg, init)
    v0 = np.array([[start_velocity_ne_m_s[0], start_velocity_ne_m_s[1], 0.0]])
    init = InitialState(init.uav_position_ned_m, init.payload_position_ned_m,
                        uav_velocity_ned_m_s=v0, payload_velocity_ned_m_s=v0[0],
                        uav_quat_wxyz=init.uav_quat_wxyz, rotor_speed_rad_s=init.rotor_speed_rad_s)
    world = World(cfg, init)
    control = ControlLoop(mpc, inner, cfg.vehicle, 1, altitude_m=altitude_m)
    for j in range(mpc.horizon - 1):
        control.put_waypoint(0, j * mpc.dt_s, path(j * mpc.dt_s))
    pos, vel, quat, rate = world.uav_views()
    ts, ps, rs, alts, statuses = [], [], [], [], []
    tick = 0
    hold = None
    while (tick // control.n_inner) * mpc.dt_s < duration_s:
        t = tick * inner.dt_s
        if tick % control.n_inner == 0:  # an outer instant: the next way-point, the samples
            t = (tick // control.n_inner) * mpc.dt_s
            tn = t + (mpc.horizon - 1) * mpc.dt_s
            control.put_waypoint(0, tn, path(tn))
            ts.append(t)
            ps.append(pos[0, :2].copy())
            rs.append(path(t))
        if push is not None:
            world.external_force_ned_n[0] = push(t)
        if hold is None and hold_at_s is not None and t >= hold_at_s - 1e-9:
            hold = pos[0, :2].copy()
            control.hold_position(0, hold)
        out = control.step(tick, pos, vel, quat, rate)
        statuses += [r.mpc.status for r in out.outer]
        world.step(out.motor_commands, inner.dt_s)
        alts.append(-pos[0, 2])
        tick += 1
    return SoloRun(np.array(ts), np.array(ps), np.array(rs), np.array(alts), statuses,
                   control.outer[0], hold)
