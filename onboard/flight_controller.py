"""One UAV's outer loop, free of I/O, run every Delta t by ``onboard.control_loop`` (the one
loop the onboard process, the in-process runner and the tests call), which evaluates the ramp
below at every inner step and runs the inner loop (``onboard.inner_loop``) in between.

    way-point buffer (N) ─► reference layer (19)-(20) ─► tube MPC (21)-(26) ─► a = u_t
    a ─► velocity reference V_ref(t + tau) = v_t + a tau,  tau in [0, Delta t)   (integration rule)
    V_ref, a ─► inner loop (velocity PIDs, attitude, altitude, mixer) ─► motor commands

Integration rule: the velocity reference is the running integral of the MPC's acceleration,
V_ref(t_k + tau) = V_ref(t_k) + u_k tau (forward Euler inside the step is exact: u is held), and
u_k is fed forward to the inner loop. The integral carries over from one outer step to the next,
so the inner velocity loop (with its integral action) makes the vehicle's velocity follow the
integral of u: the plant the MPC sees is the double integrator (18) with a small w, and steady
forces such as the wire's pull are rejected by the inner loop, not left to the slow ancillary
gain K. Were V_ref re-started from the measured velocity every step, a drift within a step would
never be corrected by the inner loop. If the vehicle cannot follow (|V_ref - V| > reanchor), the
integral is re-anchored at the measured velocity (counted in ``reanchors``).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from onboard.inner_loop import VehicleMeasurement
from onboard.mpc_params import MpcParams
from onboard.reference_layer import ReferenceLayer
from onboard.tube_mpc import MpcStep, TubeMpc


@dataclass(frozen=True)
class OuterResult:
    """What one outer step decided (for logs, telemetry and the web view)."""

    time_s: float
    accel_ne_m_s2: np.ndarray  # (2,) u_t of (26)
    mpc: MpcStep
    reference_states: np.ndarray  # (N+1, 4) x~
    waypoints_ne_m: np.ndarray  # (N, 2)


def planar_state(meas: VehicleMeasurement) -> np.ndarray:
    """The MPC's state x = [north, v_north, east, v_east] of a measurement."""
    p, v = meas.position_ned_m, meas.velocity_ned_m_s
    return np.array([p[0], v[0], p[1], v[1]])


class OuterLoop:
    """Reference layer + tube MPC + the velocity-reference integration rule of one UAV."""

    def __init__(self, mpc: MpcParams) -> None:
        self.mpc_params = mpc
        self.reference = ReferenceLayer(mpc)
        self.mpc = TubeMpc(mpc)
        self._started = False
        # (t_k, V_ref(t_k), u_k), replaced as one tuple: a thread may read it while another
        # thread's outer step writes it (the free-running onboard solves in the background)
        self._ramp: tuple[float, np.ndarray, np.ndarray] = (0.0, np.zeros(2), np.zeros(2))
        self._started_ref = False
        self.reanchor_m_s = mpc.reanchor_m_s
        self.reanchors = 0
        self.last: OuterResult | None = None

    def outer_step(self, time_s: float, meas: VehicleMeasurement,
                   waypoints_ne_m: np.ndarray) -> OuterResult:
        """Run the reference layer and the MPC on the N way-points for time_s onwards."""
        x = planar_state(meas)
        if not self._started:
            self.reference.reset(x)
            self._started = True
        ref = self.reference.step(np.asarray(waypoints_ne_m, dtype=float))
        step = self.mpc.step(x, ref)
        accel = np.asarray(step.input_ne_m_s2, dtype=float)
        if not np.all(np.isfinite(accel)):  # the MPC never returns this; belt and braces
            accel = np.zeros(2)
        v_now = x[[1, 3]]
        t0, v0, a0 = self._ramp
        v_ref = v0 + a0 * (time_s - t0) if self._started_ref else v_now
        if float(np.linalg.norm(v_ref - v_now)) > self.reanchor_m_s:
            v_ref = v_now
            self.reanchors += 1
        self._started_ref = True
        self._ramp = (time_s, v_ref, accel)
        self.last = OuterResult(time_s, accel, step, ref.states, np.array(waypoints_ne_m))
        return self.last

    @property
    def ramp(self) -> tuple[float, np.ndarray, np.ndarray]:
        """(t_k, V_ref(t_k), u_k): V_ref(t) = V_ref(t_k) + u_k (t - t_k) until the next step."""
        return self._ramp
