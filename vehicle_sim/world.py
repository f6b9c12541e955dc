"""The physical world as a library object: build from a config, step with motor commands, read
the state. No sockets here; the in-process runner and the physics process both use this class.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from vehicle_sim import dynamics as dyn
from vehicle_sim.atmosphere import Atmosphere, AtmosphereConfig
from vehicle_sim.params import WorldConfig
from vehicle_sim.statics import StaticTensions, least_squares_tensions, solve_static_tensions


@dataclass(frozen=True)
class WorldState:
    """A snapshot of the world at ``time_s`` (arrays are copies)."""

    time_s: float
    uav_position_ned_m: np.ndarray  # (M, 3)
    uav_velocity_ned_m_s: np.ndarray  # (M, 3)
    uav_quat_wxyz: np.ndarray  # (M, 4) body FRD -> NED
    uav_rate_frd_rad_s: np.ndarray  # (M, 3)
    rotor_speed_rad_s: np.ndarray  # (M, 4)
    payload_position_ned_m: np.ndarray  # (3,)
    payload_velocity_ned_m_s: np.ndarray  # (3,)
    wire_tension_n: np.ndarray  # (M,)
    wire_taut: np.ndarray  # (M,) bool
    slack_time_s: np.ndarray  # (M,) accumulated time each wire was slack

    @property
    def wire_length_m(self) -> np.ndarray:
        return np.linalg.norm(self.uav_position_ned_m - self.payload_position_ned_m, axis=1)


@dataclass(frozen=True)
class InitialState:
    """Where the bodies start (arrays as in WorldState). None: zero velocities and body rates,
    level attitude, rotors at hover speed, no slack time.

    ``wire_taut`` and ``wire_tension_n`` given together mark a settled snapshot
    (``InitialState.of(world.state())``): ``World.reset`` takes it as it is, bit for bit.
    Without them reset settles the state itself: the wires at their length are taut, projected
    to it, and their tensions computed.
    """

    uav_position_ned_m: np.ndarray  # (M, 3)
    payload_position_ned_m: np.ndarray  # (3,)
    uav_velocity_ned_m_s: np.ndarray | None = None  # (M, 3)
    payload_velocity_ned_m_s: np.ndarray | None = None  # (3,)
    uav_quat_wxyz: np.ndarray | None = None  # (M, 4) body FRD -> NED
    rotor_speed_rad_s: np.ndarray | None = None  # (M, 4)
    uav_rate_frd_rad_s: np.ndarray | None = None  # (M, 3)
    time_s: float = 0.0  # a whole number of physics steps
    slack_time_s: np.ndarray | None = None  # (M,)
    wire_taut: np.ndarray | None = None  # (M,) bool
    wire_tension_n: np.ndarray | None = None  # (M,)

    @classmethod
    def of(cls, state: WorldState) -> InitialState:
        """All of a snapshot (copies), for ``World.reset`` to restore it exactly."""
        return cls(
            uav_position_ned_m=state.uav_position_ned_m.copy(),
            payload_position_ned_m=state.payload_position_ned_m.copy(),
            uav_velocity_ned_m_s=state.uav_velocity_ned_m_s.copy(),
            payload_velocity_ned_m_s=state.payload_velocity_ned_m_s.copy(),
            uav_quat_wxyz=state.uav_quat_wxyz.copy(),
            rotor_speed_rad_s=state.rotor_speed_rad_s.copy(),
            uav_rate_frd_rad_s=state.uav_rate_frd_rad_s.copy(),
            time_s=state.time_s,
            slack_time_s=state.slack_time_s.copy(),
            wire_taut=state.wire_taut.copy(),
            wire_tension_n=state.wire_tension_n.copy(),
        )


def formation_initial_state(
    config: WorldConfig,
    *,
    payload_ne_m: tuple[float, float] = (0.0, 0.0),
    altitude_m: float = 10.0,
    radius_m: float = 5.0,
    angles_rad: np.ndarray | None = None,
) -> InitialState:
    """UAVs level at ``altitude_m`` on a circle of ``radius_m`` (angles alpha_i = i 2pi/M, the
    paper's i pi/2 for M = 4) around the payload, which hangs below on taut wires."""
    m = config.n_uavs
    if angles_rad is None:
        angles_rad = 2.0 * np.pi * np.arange(1, m + 1) / m
    d = config.wires.length_m
    if not 0.0 <= radius_m < d:
        raise ValueError(f"formation radius_m = {radius_m} is out of range [0, {d}) (wire length)")
    drop = math.sqrt(d * d - radius_m * radius_m)
    uav = np.zeros((m, 3))
    uav[:, 0] = payload_ne_m[0] + radius_m * np.cos(angles_rad)
    uav[:, 1] = payload_ne_m[1] + radius_m * np.sin(angles_rad)
    uav[:, 2] = -altitude_m
    load = np.array([payload_ne_m[0], payload_ne_m[1], -altitude_m + drop])
    return InitialState(uav_position_ned_m=uav, payload_position_ned_m=load)


class World:
    """M multicopters, one payload, M wires and the air around them.

    ``step(motor_commands, duration_s)`` holds the commands for ``duration_s`` (a whole number
    of physics steps) and integrates. Motor commands are normalised rotor-speed commands in
    [0, 1] (rotor speed = command * rotor_speed_max), one row per UAV in PX4 quad-X order.
    Non-finite commands keep the previous command; out-of-range ones are clipped; both are
    counted in ``bad_commands``.
    """

    def __init__(
        self,
        config: WorldConfig,
        initial: InitialState,
        *,
        atmosphere: Atmosphere | None = None,
        duration_s: float = 600.0,
        seed: int = 0,
    ) -> None:
        self.config = config
        m = config.n_uavs
        self.atmosphere = atmosphere or Atmosphere(
            AtmosphereConfig(), duration_s=duration_s, seed=seed
        )
        self._vp = config.vehicle.pack()
        self._ws = np.zeros(dyn.WS_SIZE)
        self._ws[dyn.WS_LOAD_MASS] = config.payload.mass_kg
        self._ws[dyn.WS_LOAD_CDA] = config.payload.drag_area_m2
        self._ws[dyn.WS_WIRE_LEN] = config.wires.length_m
        self._ws[dyn.WS_GRAVITY] = config.gravity_m_s2
        self._ws[dyn.WS_RHO] = self.atmosphere.config.air_density_kg_m3
        self._ws[dyn.WS_HAS_LOAD] = 1.0 if config.has_payload else 0.0
        self.external_force_ned_n = np.zeros((m, 3))
        self.bad_commands = 0
        self._steps_of: dict[float, int] = {}
        self._y = np.zeros(dyn.state_size(m))
        self._taut = np.zeros(m, dtype=np.bool_)
        self._slack = np.zeros(m)
        self._tension = np.zeros(m)
        self._cmd = np.zeros((m, 4))
        self._t = 0.0
        self._n_steps = 0
        self.reset(initial)

    # -- set-up -------------------------------------------------------------------------
    def reset(self, initial: InitialState) -> None:
        """Put the bodies where ``initial`` says (see InitialState: a settled snapshot is taken
        as it is, anything else is settled here)."""
        m = self.config.n_uavs
        pos = _checked(initial.uav_position_ned_m, (m, 3), "initial.uav_position_ned_m")
        load = _checked(initial.payload_position_ned_m, (3,), "initial.payload_position_ned_m")
        rotor = _checked(initial.rotor_speed_rad_s, (m, 4), "initial.rotor_speed_rad_s")
        if initial.rotor_speed_rad_s is None:
            rotor[:] = self.config.hover_rotor_speed_rad_s()
        lengths = np.linalg.norm(pos - load, axis=1)
        d = self.config.wires.length_m
        if self.config.has_payload and np.any(lengths > d * (1 + 1e-6)):
            i = int(np.argmax(lengths))
            raise ValueError(
                f"initial state: wire {i + 1} is {lengths[i]:.6f} m long, longer than "
                f"wires.length_m = {d} m"
            )
        snapshot = _settled_wires(initial, lengths, d, self.config.has_payload)
        n_steps = self._whole_steps(initial.time_s)
        slack = _checked(initial.slack_time_s, (m,), "initial.slack_time_s")
        if np.any(slack < 0.0):
            raise ValueError("initial.slack_time_s has negative values")
        self._write_bodies(initial, pos, load, rotor)  # checks its inputs before writing
        self._n_steps = n_steps
        self._t = n_steps * self.config.dt_s
        self._slack[:] = slack
        self._cmd[:] = rotor  # hold the rotors at their speed until commanded
        if snapshot is not None:
            # settled already: settle is not idempotent to the last bit (its Gauss-Newton
            # projection moves positions by ~1e-16 m), so settling again would not restore it
            self._taut[:], self._tension[:] = snapshot
            return
        self._taut[:] = _at_length(lengths, d) & self.config.has_payload
        # project the wires to length and compute the tensions of the initial state
        dyn.settle_now(self._y, self._t, self._cmd, self._vp, self._ws, self.external_force_ned_n,
                       self._taut, self._slack, self._tension, self.atmosphere.table,
                       self.atmosphere.scalars)

    def _whole_steps(self, time_s: float) -> int:
        """time_s (s) as a count of physics steps; it must be a whole number of them."""
        rate = self.config.physics_rate_hz
        if not (math.isfinite(time_s) and time_s >= 0.0):
            raise ValueError(f"initial.time_s = {time_s!r} must be finite and >= 0")
        n = round(time_s * rate)
        if abs(n - time_s * rate) > 1e-6:
            raise ValueError(f"initial.time_s = {time_s!r} is not a whole number of physics "
                             f"steps of {self.config.dt_s} s")
        return n

    def _write_bodies(self, initial: InitialState, pos: np.ndarray, load: np.ndarray,
                      rotor: np.ndarray) -> None:
        """The bodies' positions, velocities, attitudes, rates and rotor speeds into the state
        vector."""
        m = self.config.n_uavs
        vel = _checked(initial.uav_velocity_ned_m_s, (m, 3), "initial.uav_velocity_ned_m_s")
        lvel = _checked(initial.payload_velocity_ned_m_s, (3,), "initial.payload_velocity_ned_m_s")
        quat = _checked(initial.uav_quat_wxyz, (m, 4), "initial.uav_quat_wxyz")
        if initial.uav_quat_wxyz is None:
            quat[:, 0] = 1.0
        quat = _unit_quaternions(quat)
        rate = _checked(initial.uav_rate_frd_rad_s, (m, 3), "initial.uav_rate_frd_rad_s")
        u = self._y[: dyn.UAV_STRIDE * m].reshape(m, dyn.UAV_STRIDE)
        u[:, dyn.OFF_POS : dyn.OFF_POS + 3] = pos
        u[:, dyn.OFF_VEL : dyn.OFF_VEL + 3] = vel
        u[:, dyn.OFF_QUAT : dyn.OFF_QUAT + 4] = quat
        u[:, dyn.OFF_RATE : dyn.OFF_RATE + 3] = rate
        u[:, dyn.OFF_ROTOR : dyn.OFF_ROTOR + 4] = rotor
        lo = dyn.UAV_STRIDE * m
        self._y[lo : lo + 3] = load
        self._y[lo + 3 : lo + 6] = lvel

    def set_atmosphere(self, atmosphere: Atmosphere) -> None:
        """Swap the air (e.g. a user changed W20 while flying); the state is kept."""
        self.atmosphere = atmosphere
        self._ws[dyn.WS_RHO] = atmosphere.config.air_density_kg_m3

    # -- stepping -----------------------------------------------------------------------
    @property
    def time_s(self) -> float:
        return self._t

    def steps_for(self, duration_s: float) -> int:
        n = round(duration_s * self.config.physics_rate_hz)
        if n < 1 or abs(n - duration_s * self.config.physics_rate_hz) > 1e-6:
            raise ValueError(
                f"duration_s = {duration_s} is not a whole number of physics steps of "
                f"{self.config.dt_s} s"
            )
        return n

    def step(self, motor_commands: np.ndarray, duration_s: float) -> None:
        """Hold normalised motor commands (M, 4) for duration_s and integrate."""
        n = self._steps_of.get(duration_s)
        if n is None:
            n = self._steps_of[duration_s] = self.steps_for(duration_s)
        cmd = np.asarray(motor_commands, dtype=float).reshape(self.config.n_uavs, 4)
        self.bad_commands += dyn.clamp_commands(cmd, self.config.vehicle.rotor_speed_max_rad_s,
                                                self._cmd)
        self._advance(n)

    def step_rotor_speeds(self, rotor_speed_rad_s: np.ndarray, n_steps: int) -> None:
        """Integrate n_steps with commanded rotor speeds (rad/s) held; for tests and tools."""
        self._cmd[:] = np.clip(rotor_speed_rad_s, 0.0, self.config.vehicle.rotor_speed_max_rad_s)
        self._advance(n_steps)

    def _advance(self, n: int) -> None:
        dt = self.config.dt_s
        t0 = self._n_steps * dt  # time from the step count: no drift from repeated additions
        dyn.advance(self._y, t0, dt, n, self._cmd, self._vp, self._ws,
                    self.external_force_ned_n, self._taut, self._slack, self._tension,
                    self.atmosphere.table, self.atmosphere.scalars)
        self._n_steps += n
        self._t = self._n_steps * dt
        if not dyn.all_finite(self._y):
            raise FloatingPointError(f"the physics diverged (non-finite state) by t = {self._t} s")

    # -- reading ------------------------------------------------------------------------
    @property
    def state_vector(self) -> np.ndarray:
        return self._y.copy()

    def uav_views(self) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
        """Live read-only views (no copy) of the UAV positions (M, 3), velocities (M, 3),
        quaternions (M, 4) and body rates (M, 3); they change as the world steps."""
        m = self.config.n_uavs
        u = self._y[: dyn.UAV_STRIDE * m].reshape(m, dyn.UAV_STRIDE)
        out = (u[:, 0:3], u[:, 3:6], u[:, 6:10], u[:, 10:13])
        for a in out:
            a.flags.writeable = False
        return out

    @property
    def wire_tension_n(self) -> np.ndarray:
        """Live read-only view of the wire tensions (M,)."""
        v = self._tension.view()
        v.flags.writeable = False
        return v

    def state(self) -> WorldState:
        m = self.config.n_uavs
        u = self._y[: dyn.UAV_STRIDE * m].reshape(m, dyn.UAV_STRIDE)
        lo = dyn.UAV_STRIDE * m
        return WorldState(
            time_s=self._t,
            uav_position_ned_m=u[:, 0:3].copy(),
            uav_velocity_ned_m_s=u[:, 3:6].copy(),
            uav_quat_wxyz=u[:, 6:10].copy(),
            uav_rate_frd_rad_s=u[:, 10:13].copy(),
            rotor_speed_rad_s=u[:, 13:17].copy(),
            payload_position_ned_m=self._y[lo : lo + 3].copy(),
            payload_velocity_ned_m_s=self._y[lo + 3 : lo + 6].copy(),
            wire_tension_n=self._tension.copy(),
            wire_taut=self._taut.copy(),
            slack_time_s=self._slack.copy(),
        )


def _checked(value: np.ndarray | None, shape: tuple[int, ...], name: str) -> np.ndarray:
    if value is None:
        return np.zeros(shape)
    arr = np.array(value, dtype=float)
    if arr.shape != shape:
        raise ValueError(f"{name} has shape {arr.shape}, expected {shape}")
    if not np.all(np.isfinite(arr)):
        raise ValueError(f"{name} has non-finite values")
    return arr


def _unit_quaternions(quat: np.ndarray) -> np.ndarray:
    """Rows of quat (M, 4) scaled to unit length; rows already unit to 1e-12 are kept as they
    are, because a snapshot's quaternions are unit to rounding and dividing them by a norm of
    1 +- 1 ulp would change their last bits."""
    norms = np.linalg.norm(quat, axis=1)
    if np.any(norms < 1e-9):
        raise ValueError("initial.uav_quat_wxyz has a zero quaternion")
    off = np.abs(norms - 1.0) > 1e-12
    quat[off] /= norms[off, None]
    return quat


def _at_length(lengths_m: np.ndarray, wire_length_m: float) -> np.ndarray:
    """(M,) bool: the wires long enough to be taut (to 1e-9 relative, the rounding of a
    position built from d by a square root)."""
    return lengths_m >= wire_length_m * (1 - 1e-9)


def _settled_wires(initial: InitialState, lengths_m: np.ndarray, wire_length_m: float,
                   has_payload: bool) -> tuple[np.ndarray, np.ndarray] | None:
    """(taut (M,) bool, tension (M,) N) of a settled snapshot, checked; None if ``initial``
    is not one (neither given)."""
    taut, tension = initial.wire_taut, initial.wire_tension_n
    if taut is None and tension is None:
        return None
    if taut is None or tension is None:
        raise ValueError("initial.wire_taut and initial.wire_tension_n go together (a settled "
                         "snapshot, InitialState.of): give both or neither")
    m = lengths_m.shape[0]
    taut = np.asarray(taut)
    if taut.shape != (m,) or taut.dtype != np.bool_:
        raise ValueError(f"initial.wire_taut must be (M,) = ({m},) bool, not {taut.dtype} "
                         f"{taut.shape}")
    tension = _checked(tension, (m,), "initial.wire_tension_n")
    if np.any(tension < 0.0) or np.any(tension[~taut] != 0.0):
        raise ValueError("initial.wire_tension_n must be >= 0, and 0 on every slack wire")
    if not has_payload and np.any(taut):
        raise ValueError("initial.wire_taut: a world without a payload has no taut wire")
    short = taut & (np.abs(lengths_m - wire_length_m) > 1e-6 * wire_length_m)
    if np.any(short):
        i = int(np.argmax(short))
        raise ValueError(f"initial.wire_taut: wire {i + 1} is marked taut but is "
                         f"{lengths_m[i]:.6f} m long, not wires.length_m = {wire_length_m} m")
    return taut.copy(), tension


def _wire_directions(initial: InitialState) -> tuple[np.ndarray, np.ndarray]:
    """Unit vectors (M, 3) from the payload to each UAV, and the wire lengths (M,) m."""
    lvec = np.asarray(initial.uav_position_ned_m, dtype=float) - np.asarray(
        initial.payload_position_ned_m, dtype=float)
    lengths = np.linalg.norm(lvec, axis=1)
    return lvec / lengths[:, None], lengths


def static_tensions(config: WorldConfig, initial: InitialState) -> StaticTensions:
    """The least-norm non-negative tensions (M,) N that hold the payload at rest under gravity,
    sum_i T_i Lhat_i + m_l g e_z = 0, and the net force (3,) N NED they leave on it (zero to
    rounding at an equilibrium; ``vehicle_sim.statics``). Only wires at their length can pull.

    For the paper's symmetric formation T = m_l g d_wire / (M h), h the payload's drop below
    the UAVs. Without a payload: zeros, nothing left over.
    """
    m = config.n_uavs
    if not config.has_payload:
        return StaticTensions(np.zeros(m), np.zeros(3))
    lhat, lengths = _wire_directions(initial)
    pulls = _at_length(lengths, config.wires.length_m)
    weight = np.array([0.0, 0.0, config.payload.mass_kg * config.gravity_m_s2])
    sol = solve_static_tensions(lhat[pulls], weight)
    tension = np.zeros(m)
    tension[pulls] = sol.tension_n
    return StaticTensions(tension, sol.residual_ned_n)


def static_wire_tensions_n(config: WorldConfig, initial: InitialState) -> np.ndarray:
    """``static_tensions``' tensions (M,) N; ValueError, saying why, if they leave more than
    ``statics.RESIDUAL_TOL_N`` unbalanced (the state is no static equilibrium)."""
    sol = static_tensions(config, initial)
    if not sol.is_equilibrium:
        raise ValueError(_no_equilibrium_message(config, initial, sol))
    return sol.tension_n


def _no_equilibrium_message(config: WorldConfig, initial: InitialState,
                            sol: StaticTensions) -> str:
    lhat, lengths = _wire_directions(initial)
    pulls = _at_length(lengths, config.wires.length_m)
    weight_n = config.payload.mass_kg * config.gravity_m_s2
    why = [f"not a static equilibrium: no non-negative wire tensions hold the payload's "
           f"{weight_n:.4g} N weight, {sol.residual_n:.4g} N stays unbalanced (net force "
           f"{np.array2string(sol.residual_ned_n, precision=4)} N NED on the payload)"]
    if not np.all(pulls):
        why.append(f"wires {[int(i) + 1 for i in np.flatnonzero(~pulls)]} are shorter than "
                   f"wires.length_m and cannot pull")
    if np.any(pulls):
        a = lhat[pulls].T
        b = np.array([0.0, 0.0, -weight_n])
        t_ls = least_squares_tensions(a, b)
        k = int(np.argmin(t_ls))
        if t_ls[k] < 0.0:
            wire = int(np.flatnonzero(pulls)[k]) + 1
            why.append(f"least squares would need wire {wire} to push ({t_ls[k]:.4g} N)")
        else:
            left = float(np.linalg.norm(a @ t_ls - b))
            why.append(f"no tensions, not even pushing ones, balance it (least squares "
                       f"leaves {left:.4g} N)")
    why.append("the payload's horizontal position must lie inside the convex hull of the "
               "UAVs' horizontal positions")
    return "; ".join(why)


def equilibrium_hover(config: WorldConfig, initial: InitialState) -> InitialState:
    """The same bodies at rest in exact static equilibrium: each UAV tilted so that its thrust
    balances its weight plus its wire's pull, rotors at the speed that gives that thrust.
    ValueError if no non-negative tensions can hold the payload there (static_wire_tensions_n).
    """
    m = config.n_uavs
    tensions = static_wire_tensions_n(config, initial)
    lhat, _ = _wire_directions(initial)
    quats = np.zeros((m, 4))
    rotors = np.zeros((m, 4))
    weight = np.array([0.0, 0.0, config.vehicle.mass_kg * config.gravity_m_s2])
    for i in range(m):
        # thrust + weight + wire pull (-T Lhat) = 0
        thrust_vec = -weight + tensions[i] * lhat[i]
        f = float(np.linalg.norm(thrust_vec))
        body_z = -thrust_vec / f  # thrust acts along -z_body
        quats[i] = _quat_between(np.array([0.0, 0.0, 1.0]), body_z)
        rotors[i] = math.sqrt(f / (4.0 * config.vehicle.thrust_coefficient_n_s2))
    return InitialState(
        uav_position_ned_m=np.array(initial.uav_position_ned_m, dtype=float),
        payload_position_ned_m=np.array(initial.payload_position_ned_m, dtype=float),
        uav_quat_wxyz=quats,
        rotor_speed_rad_s=rotors,
    )


def _quat_between(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """The shortest rotation (w, x, y, z) taking unit vector a to unit vector b."""
    axis = np.cross(a, b)
    w = 1.0 + float(np.dot(a, b))
    if w < 1e-12:  # opposite: any perpendicular axis
        return np.array([0.0, 1.0, 0.0, 0.0])
    q = np.array([w, axis[0], axis[1], axis[2]])
    return q / np.linalg.norm(q)
