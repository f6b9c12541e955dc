"""What the view shows: SceneInfo (fixed by the mission) and Frame (one instant of a flight).

A Frame comes either from the live listener (``state.LiveState.snapshot``) or from a finished
run (``replay.Recording.frame_at``); the app renders both the same way. Positions are NED (m),
quaternions body(FRD)-to-NED ``wxyz``; the app converts to viser's z-up frame.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np

MISSION_STATES = ("waiting", "flying", "landing", "completed", "failed")


@dataclass(frozen=True)
class ZoneGeometry:
    """A no-fly zone as drawn: centre NE (m), radius R (m), safety radius R + d_UAV + delta (m),
    and the r-gon circumscribing the safety circle (outward unit normals, offsets b_k)."""

    name: str
    centre_ne_m: np.ndarray
    radius_m: float
    safety_radius_m: float
    normals_ne: np.ndarray  # (r, 2)
    offsets_m: np.ndarray  # (r,)

    def active_edges(self, previous_waypoints_ne_m: np.ndarray) -> np.ndarray:
        """Index of the active edge for each of (M, 2) previous way-points (15)."""
        rho = previous_waypoints_ne_m @ self.normals_ne.T - self.offsets_m
        return np.argmax(rho, axis=1)

    def edge_ends_ne_m(self, edge: int) -> np.ndarray:
        """(2, 2) end points of edge ``edge`` of the r-gon."""
        n = self.normals_ne[edge]
        r = self.normals_ne.shape[0]
        half = self.safety_radius_m * math.tan(math.pi / r)
        mid = self.centre_ne_m + self.safety_radius_m * n
        t = np.array([-n[1], n[0]])
        return np.stack([mid - half * t, mid + half * t])


@dataclass(frozen=True)
class SceneInfo:
    """Everything the mission fixes that the view needs (no sockets, no solver)."""

    mission_name: str
    n_uavs: int
    horizon_n: int
    dt_s: float
    altitude_m: float
    wire_length_m: float
    max_tension_n: float
    static_tension_n: float  # payload weight / M: the colour scale is set from it
    uav_radius_m: float
    safety_distance_m: float
    directions_ne: np.ndarray  # (M, 2) formation directions [cos a_i, sin a_i]
    zones: tuple[ZoneGeometry, ...]
    goal_ne_m: np.ndarray
    goal_radius_m: float
    start_ne_m: np.ndarray
    given_path_ne_m: np.ndarray | None = None  # a given payload trajectory (circle missions)
    given_path_l_m: float = 0.0  # its formation size l
    heartbeat_timeout_s: float = 3.0  # a process silent this long is shown lost
    start_l_m: float = 0.0  # the formation size l at the start (the camera frames it)
    _pinv: np.ndarray = field(init=False, repr=False, compare=False)

    def __post_init__(self) -> None:
        if self.n_uavs < 1:
            raise ValueError(f"SceneInfo.n_uavs = {self.n_uavs} must be >= 1")
        if self.directions_ne.shape != (self.n_uavs, 2):
            raise ValueError(f"SceneInfo.directions_ne has shape {self.directions_ne.shape}, "
                             f"expected ({self.n_uavs}, 2)")
        # (9): z_i = z_load + l u_i, stacked as A [z_load; l] = z; A has full column rank
        a = np.zeros((self.n_uavs, 2, 3))
        a[:, 0, 0] = a[:, 1, 1] = 1.0
        a[:, :, 2] = self.directions_ne
        object.__setattr__(self, "_pinv", np.linalg.pinv(a.reshape(-1, 3)))

    @property
    def tension_scale_max_n(self) -> float:
        """Top of the wire colour scale: 2.5 x the static share, at most the tension limit."""
        return float(min(self.max_tension_n, 2.5 * self.static_tension_n))

    def payload_reference(self, uav_waypoints_ne_m: np.ndarray) -> tuple[np.ndarray, float]:
        """(payload NE, l) of one set of M UAV way-points, inverting (9) by least squares."""
        x = self._pinv @ np.asarray(uav_waypoints_ne_m, dtype=float).reshape(-1)
        return x[:2], float(x[2])

    def payload_down_m(self, l_m: float) -> float:
        """NED down of a payload hanging below a formation of size l at the flight altitude."""
        hang = math.sqrt(max(self.wire_length_m ** 2 - l_m ** 2, 0.0))
        return -self.altitude_m + hang

    @classmethod
    def from_mission(cls, mission) -> SceneInfo:
        from groundstation.obstacles import zone_polytopes

        f = mission.formation
        edges = mission.planner.n_edges if mission.planner is not None else 16
        zones = tuple(
            ZoneGeometry(p.zone.name, np.array(p.zone.centre_ne_m, dtype=float),
                         p.zone.radius_m, p.inflated_radius_m, np.array(p.normals_ne),
                         np.array(p.offsets_m))
            for p in zone_polytopes(mission.zones, f, n_edges=edges))
        given = None
        if mission.trajectory is not None:
            tr = mission.trajectory
            ts = np.linspace(0.0, tr.duration_s, 400)
            given = np.array([tr.position_ne_m(t) for t in ts])
        world = mission.world
        return cls(
            mission_name=mission.name, n_uavs=world.n_uavs, horizon_n=mission.mpc.horizon,
            dt_s=mission.mpc.dt_s, altitude_m=mission.flight.altitude_m,
            wire_length_m=world.wires.length_m,
            max_tension_n=min(world.wires.max_tension_n,
                              mission.completion.max_wire_tension_n),
            static_tension_n=world.payload.mass_kg * world.gravity_m_s2 / world.n_uavs,
            uav_radius_m=f.uav_radius_m, safety_distance_m=f.safety_distance_m,
            directions_ne=np.array(f.directions_ne), zones=zones,
            goal_ne_m=np.array(mission.goal_ne_m, dtype=float),
            goal_radius_m=mission.completion.goal_radius_m,
            start_ne_m=np.array(mission.flight.start_ne_m, dtype=float),
            heartbeat_timeout_s=mission.failsafe.heartbeat_timeout_s,
            start_l_m=mission.flight.start_l_m,
            given_path_ne_m=given,
            given_path_l_m=mission.trajectory.l_m if mission.trajectory is not None else 0.0)


@dataclass(frozen=True)
class History:
    """What the live charts show, up to the frame's time."""

    time_s: np.ndarray  # (H,)
    wire_tension_n: np.ndarray  # (H, M)
    e_time_s: np.ndarray  # (J,) outer instants t0 + i Delta t
    e_m: np.ndarray  # (J,) E(i) of (27)


@dataclass(frozen=True)
class Frame:
    """One instant of a flight, as the view shows it. NaN marks what is not known yet."""

    time_s: float
    uav_position_ned_m: np.ndarray  # (M, 3)
    uav_quat_wxyz: np.ndarray  # (M, 4)
    payload_position_ned_m: np.ndarray  # (3,)
    wire_tension_n: np.ndarray  # (M,)
    mission_state: str  # one of MISSION_STATES, or "no ground station yet"
    mission_detail: str  # the failure reason, if any
    speed: float | None  # simulated seconds per wall second
    turbulence_w20_m_s: float | None
    e_m: float | None  # E(i) at the latest outer instant
    e_mean_m: float | None
    e_max_m: float | None
    min_zone_clearance_m: float | None  # UAV edge to zone edge, minimum so far
    min_uav_separation_m: float | None  # UAV centre to centre, minimum so far
    mpc_status: np.ndarray  # (M,) 0 optimal, 1 soft, 2 fallback, NaN unknown
    waypoints_ne_m: np.ndarray  # (M, N, 2), oldest first, NaN-padded
    reference_ned_m: np.ndarray  # (K, 3) payload reference path
    trail_ned_m: np.ndarray  # (L, 3) payload's actual path
    history: History
    control_text: str = ""  # the physics' latest answer to a control
    version: int = 0  # changes when the slow parts (paths, way-points, charts) change
    mpc_prediction_ne_m: np.ndarray | None = None  # (M, K, 2) MPC nominal x^, NaN-padded
    late_commands: int | None = None  # free-running physics: late motor commands so far
    lost_processes: tuple[str, ...] = ()  # heard, then silent for a heartbeat time-out
    processes_heard: int = 0  # fleet processes heard so far (physics, onboards, GCS)
    paused: bool = False  # the physics acknowledged the view's pause (its clock stands)
    pause_wanted: bool = False  # the view's last request was to pause

    @property
    def uav_known(self) -> np.ndarray:
        return np.isfinite(self.uav_position_ned_m).all(axis=1)

    @property
    def payload_known(self) -> bool:
        return bool(np.isfinite(self.payload_position_ned_m).all())
