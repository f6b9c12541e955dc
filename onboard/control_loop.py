"""The onboard control loop, once: what every UAV runs at each inner step, free of I/O.

The onboard process runs it for its one UAV (n = 1), the in-process runner for all M at once
(n = M, one compiled inner kernel over the fleet) and the closed-loop tests for a lone UAV; all
three call ``ControlLoop.step`` and nothing else, so there is one loop to read and to fix.

Time is counted in inner steps ("ticks": t = tick * Delta t_inner, 0.01 s) so that every caller
evaluates the velocity-reference ramp at the same instants bit for bit:

    tick with tick // n_inner > the last outer step's index      (n_inner = Delta t / Delta t_inner)
        outer step of every UAV: way-point window (N) -> reference layer (19)-(20)
                                 -> tube MPC (21)-(26) -> u_k; ramp (t_k, V_ref(t_k), u_k)
    every tick
        V_ref(t) = V_ref(t_k) + u_k tau,  tau = clamp(t - t_k, 0, Delta t)    (integration rule,
                                                              ``onboard.flight_controller``)
        inner loop (velocity PIDs, attitude, altitude, mixer) -> motor commands (n, 4)

A UAV told to hold a point (``hold_position``: the ground station lost, or the mission paused)
flies a position hold instead of the ramp, as an autopilot's position controller does
(ArduPilot's PSC_POSXY_P = 1, PX4's MPC_XY_P ~ 1): V_ref = K (hold - p), at most
HOLD_SPEED_M_S, reached from the velocity it had with at most HOLD_DECEL_M_S2 (the MPC's
R = 180 I2 brakes gently: 1.1 m past the point from cruise speed); its MPC goes on solving for
a window of N copies of the point, so its state is current when the hold ends.

In line (``background=False``: lockstep SITL, the in-process runner) the outer step runs at its
tick before that tick's command. In the background (free-running SITL, a real autopilot: the
clock does not wait for the solver) the tick is answered with the ramp as it stands and the
solve goes to ``onboard.outer_worker``; its input applies when it is done.
"""

from __future__ import annotations

import time
from dataclasses import dataclass

import numpy as np

from common.airframe import GRAVITY_M_S2, VehicleParams
from onboard.flight_controller import OuterLoop, OuterResult
from onboard.inner_loop import InnerLoopBank, InnerLoopParams, VehicleMeasurement
from onboard.mpc_params import MpcParams
from onboard.outer_worker import OuterWorker
from onboard.waypoint_buffer import WaypointBuffer

HOLD_GAIN_1_S = 1.0  # position hold: m/s of V_ref per m from the held point
HOLD_SPEED_M_S = 1.0  # ... at most this fast back to it
HOLD_DECEL_M_S2 = 4.0  # V_ref slews at most this much per second (a tilt of ~22 degrees)


@dataclass(frozen=True)
class ControlStep:
    """What one tick decided for the n UAVs. The arrays are the loop's own buffers (no copy
    per tick): valid until the next ``step``."""

    tick: int  # inner step index: t = tick * Delta t_inner
    velocity_ref_ne_m_s: np.ndarray  # (n, 2) V_ref at this tick
    accel_ne_m_s2: np.ndarray  # (n, 2) u of the ramp in force, or the hold's slew (the inner
    # loop's feed-forward)
    motor_commands: np.ndarray | None  # (n, 4) normalised; None when asked for no inner loop
    outer: tuple[OuterResult, ...] = ()  # the outer steps solved in line at this tick


@dataclass
class LoopTimers:
    """Wall seconds spent in the two loops (for the runner's breakdown)."""

    outer_s: float = 0.0
    inner_s: float = 0.0


class ControlLoop:
    """The onboard control of n UAVs: per UAV a way-point buffer and an outer loop (reference
    layer + tube MPC), one inner-loop bank over all n."""

    def __init__(self, mpc: MpcParams, inner: InnerLoopParams, vehicle: VehicleParams,
                 n: int = 1, *, altitude_m: float | np.ndarray,
                 gravity_m_s2: float = GRAVITY_M_S2, background: bool = False) -> None:
        n_inner = round(mpc.dt_s / inner.dt_s)
        if n_inner < 1 or abs(n_inner * inner.dt_s - mpc.dt_s) > 1e-9:
            raise ValueError(f"mpc.dt_s = {mpc.dt_s} is not a multiple of "
                             f"inner.dt_s = {inner.dt_s}")
        self.mpc_params = mpc
        self.n = n
        self.n_inner = n_inner
        self.inner_dt_s = inner.dt_s
        self.outer = [OuterLoop(mpc) for _ in range(n)]
        self.buffers = [WaypointBuffer(mpc.horizon, mpc.dt_s) for _ in range(n)]
        self.inner = InnerLoopBank(inner, vehicle, n, gravity_m_s2=gravity_m_s2)
        self.altitude_m = np.broadcast_to(np.asarray(altitude_m, dtype=float), (n,)).copy()
        self.yaw_rad = np.zeros(n)
        self.workers = [OuterWorker(o) for o in self.outer] if background else None
        self.last_outer_k = -1
        self.timers = LoopTimers()
        # failsafe: a UAV whose way-points stopped holds a point (its window is N copies of it)
        self._hold_ne: list[np.ndarray | None] = [None] * n
        self._hold_v: list[np.ndarray | None] = [None] * n  # the hold's V_ref (slew state)
        self._holding = False  # any of them
        self._acc = np.zeros((n, 2))  # feed-forward out while a UAV holds
        # the ramps gathered (the feed-forward u as an array for the compiled inner loop)
        self._ramp_acc = np.zeros((n, 2))
        self._ramp_py = [(0, 0.0, 0.0, 0.0, 0.0)] * n  # (tick_k, V_ref(t_k), u_k) per UAV
        self._ramps: list[tuple | None] = [None] * n
        self._v_ref = np.zeros((n, 2))
        self._zeros = np.zeros((n, 2))

    # -- way-points ---------------------------------------------------------------------------
    def put_waypoint(self, i: int, time_s: float, ne_m: np.ndarray) -> bool:
        """Way-point of UAV i (0-based) for target time time_s; False if stale or duplicate."""
        return self.buffers[i].put(time_s, ne_m)

    def hold_position(self, i: int, ne_m: np.ndarray | None) -> None:
        """From the next tick UAV i (0-based) flies to and holds ne_m by the position hold (its
        MPC window is N copies of it); None: back to its way-points and the MPC's ramp."""
        if ne_m is None or self._hold_ne[i] is None:
            self._hold_v[i] = None  # a new hold starts from the measured velocity
        self._hold_ne[i] = None if ne_m is None else np.array(ne_m, dtype=float).reshape(2)
        self._holding = any(h is not None for h in self._hold_ne)

    def holding(self, i: int) -> bool:
        return self._hold_ne[i] is not None

    def _window(self, i: int, t: float) -> np.ndarray:
        hold = self._hold_ne[i]
        if hold is not None:
            return np.tile(hold, (self.mpc_params.horizon, 1))
        return self.buffers[i].window(t)

    def tick_of(self, time_s: float) -> int:
        """The inner step index of a time (a measurement's stamp)."""
        return int(round(time_s / self.inner_dt_s))

    def outer_due(self, tick: int) -> bool:
        """An outer step is due at the first tick at or after its instant (an onboard that fell
        behind may never see the instant itself)."""
        return tick // self.n_inner > self.last_outer_k

    def last_waypoint_time_s(self, tick: int) -> float:
        """Target time of the newest way-point the window of tick's outer step holds (index
        k + N - 1): in line, the caller may wait for it to arrive."""
        return (tick * self.inner_dt_s) + (self.mpc_params.horizon - 1) * self.mpc_params.dt_s

    # -- the loop -------------------------------------------------------------------------------
    def step(self, tick: int, pos: np.ndarray, vel: np.ndarray, quat: np.ndarray,
             rate: np.ndarray, *, motors: bool = True) -> ControlStep:
        """One tick for the measured states (pos, vel (n, 3) NED; quat (n, 4) wxyz; rate (n, 3)
        FRD): the outer step when one is due, then the velocity reference and (``motors``) the
        inner loop's motor commands. ``motors=False``: a real autopilot flies the reference."""
        due = self.outer_due(tick)
        k = tick // self.n_inner
        # at the instant itself its time is k Delta t exactly (as the way-points are stamped)
        t = k * self.mpc_params.dt_s if tick == k * self.n_inner else tick * self.inner_dt_s
        results: tuple[OuterResult, ...] = ()
        if due and self.workers is None:
            t0 = time.perf_counter()
            results = tuple(self.outer[i].outer_step(t, self._measurement(i, pos, vel, quat,
                                                                          rate),
                                                     self._window(i, t))
                            for i in range(self.n))
            self.timers.outer_s += time.perf_counter() - t0
            self.last_outer_k = k
        v_ref, acc = self._reference(tick, refresh=due or self.workers is not None)
        if self._holding:
            acc = self._position_hold(pos, vel, v_ref, acc)
        cmd = None
        if motors:
            t0 = time.perf_counter()
            cmd = self.inner.step(pos, vel, quat, rate, v_ref, acc, self.altitude_m, self.yaw_rad)
            self.timers.inner_s += time.perf_counter() - t0
        if due and self.workers is not None:
            # answered with the ramp as it stood; the solves go to the background (M onboards'
            # solves all fall on the same instant and would make the next ticks' commands late)
            self.last_outer_k = k
            for i, worker in enumerate(self.workers):
                worker.submit(t, self._measurement(i, pos, vel, quat, rate),
                              self._window(i, t))
        return ControlStep(tick, v_ref, acc, cmd, results)

    def zero_reference_commands(self, pos: np.ndarray, vel: np.ndarray, quat: np.ndarray, rate: np.ndarray,
             ) -> np.ndarray:
        """Motor commands that hold the UAVs where they are (zero velocity reference): before
        the mission's first instant."""
        return self.inner.step(pos, vel, quat, rate, self._zeros, self._zeros, self.altitude_m,
                               self.yaw_rad)

    def background_results(self) -> list[OuterResult]:
        """The outer steps the background workers finished since the last call, in order."""
        if self.workers is None:
            return []
        return [r for w in self.workers for r in w.results()]

    def close(self) -> None:
        for w in self.workers or ():
            w.close()

    # -- MPC counters -----------------------------------------------------------------------------
    @property
    def soft_steps(self) -> int:
        return sum(o.mpc.soft_steps for o in self.outer)

    @property
    def fallback_steps(self) -> int:
        return sum(o.mpc.fallback_steps for o in self.outer)

    # -- internals --------------------------------------------------------------------------------
    @staticmethod
    def _measurement(i: int, pos, vel, quat, rate) -> VehicleMeasurement:
        return VehicleMeasurement(pos[i], vel[i], quat[i], rate[i])

    def _position_hold(self, pos: np.ndarray, vel: np.ndarray, v_ref: np.ndarray,
                       acc: np.ndarray) -> np.ndarray:
        """Rows of the holding UAVs of v_ref (in place) and of the feed-forward (returned: the
        ramp's own u is not to be overwritten) by the position hold law."""
        np.copyto(self._acc, acc)
        dv_max = HOLD_DECEL_M_S2 * self.inner_dt_s
        for i, hold in enumerate(self._hold_ne):
            if hold is None:
                continue
            if self._hold_v[i] is None:
                self._hold_v[i] = np.array(vel[i, :2], dtype=float)
            want = HOLD_GAIN_1_S * (hold - pos[i, :2])
            speed = float(np.hypot(*want))
            if speed > HOLD_SPEED_M_S:
                want *= HOLD_SPEED_M_S / speed
            dv = want - self._hold_v[i]
            step = float(np.hypot(*dv))
            if step > dv_max:
                dv *= dv_max / step
            self._hold_v[i] += dv
            v_ref[i] = self._hold_v[i]
            self._acc[i] = dv / self.inner_dt_s
        return self._acc

    def _reference(self, tick: int, *, refresh: bool) -> tuple[np.ndarray, np.ndarray]:
        """(V_ref (n, 2), u (n, 2)) at tick by the integration rule, tau clamped to [0, Delta t]
        (a ramp is followed for one outer step; a late solve does not extrapolate it). The ramps
        change only at outer steps (``refresh``: one ran, or may have, in the background)."""
        for i, outer in enumerate(self.outer if refresh else ()):
            ramp = outer.ramp  # replaced as one tuple by the outer step (maybe in a thread)
            if ramp is not self._ramps[i]:
                self._ramps[i] = ramp
                t_k, v_k, u_k = ramp
                self._ramp_acc[i] = u_k
                # as Python floats: one tick must cost little (an onboard steps 100 times a
                # second, M of them on one host; numpy on (n, 2) arrays cost 30 us a tick)
                self._ramp_py[i] = (round(t_k / self.inner_dt_s), float(v_k[0]), float(v_k[1]),
                                    float(u_k[0]), float(u_k[1]))
        v_ref, n_inner, dt = self._v_ref, self.n_inner, self.inner_dt_s
        for i, (tick_k, v0n, v0e, an, ae) in enumerate(self._ramp_py):
            d = tick - tick_k  # tau = clamp(tick - tick_k, 0, n_inner) Delta t_inner
            tau = (0 if d < 0 else n_inner if d > n_inner else d) * dt
            v_ref[i, 0] = v0n + an * tau
            v_ref[i, 1] = v0e + ae * tau
        return self._v_ref, self._ramp_acc
