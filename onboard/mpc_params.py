"""Configuration of the outer loop (reference layer + tube MPC), one frozen dataclass.

Defaults are the paper's (section 6) where it fixes them; the rest are ours and are marked.
Vectors follow the state layout of ``onboard.nominal_model``:
x = [north_m, north_m_s, east_m, east_m_s], u = [a_north_m_s2, a_east_m_s2].
Every field is validated in ``__post_init__``; a bad value raises ``ValueError`` naming the
field, its value and the allowed range, e.g. ``mpc.horizon = 1 is out of range [2, 100]``.
NaN and infinities are refused everywhere.
"""

from __future__ import annotations

from dataclasses import dataclass

from common.validation import check_int, check_number, check_vector

REFERENCE_LAYERS = ("feedforward", "paper")


@dataclass(frozen=True)
class MpcParams:
    """Outer-loop settings of one UAV (all UAVs use the same, as in the paper)."""

    # Outer-loop sampling time Δt (paper: 0.5 s). Range (0, 10] s.
    dt_s: float = 0.5
    # Prediction horizon N of (21) (paper: 10). Also the way-point buffer length. Range [2, 100].
    horizon: int = 10
    # Diagonal of Q in (21), per state (paper: Q = I4). Range (0, 1e6].
    q_weights: tuple[float, float, float, float] = (1.0, 1.0, 1.0, 1.0)
    # Diagonal of R in (21), per input (paper: R = 180 I2). Range (0, 1e9].
    r_weights: tuple[float, float] = (180.0, 180.0)
    # Half-widths of the disturbance box W per state, m and m/s (paper: W = C^4(0.01)).
    w_half_width: tuple[float, float, float, float] = (0.01, 0.01, 0.01, 0.01)
    # Half-widths of Δ_z in (22d), north and east, m (paper: Δ_z = C^2(0.001)). Range (0, 1e6].
    delta_z_half_width_m: tuple[float, float] = (0.001, 0.001)
    # κ of (22e): the terminal set is κ ε (paper: 1e5). Range (0, 1e12].
    kappa: float = 1e5
    # The state box X, per state, m and m/s (paper: [0,110]x[-5,5]x[0,110]x[-5,5]).
    state_lower: tuple[float, float, float, float] = (0.0, -5.0, 0.0, -5.0)
    state_upper: tuple[float, float, float, float] = (110.0, 5.0, 110.0, 5.0)
    # Diagonal of Q̃ for the gain K̃ of (20), state [x̃; ẽ] (paper: Q̃ = I6). Range (0, 1e6].
    ref_q_weights: tuple[float, float, float, float, float, float] = (1.0,) * 6
    # Diagonal of R̃ for K̃ (paper: R̃ = 2000 I2). Range (0, 1e9].
    ref_r_weights: tuple[float, float] = (2000.0, 2000.0)
    # "feedforward" (ours, default): finite-difference feed-forward from the way-points with
    # (19)-(20) acting on its deviation. "paper": (19)-(20) literally (lags ramps, see
    # onboard.reference_layer).
    reference_layer: str = "feedforward"
    # Ours: weight ρ of the L1 penalty on the slacks of the softened problem. Exact penalty: ρ
    # must exceed the multipliers of the hard problem; measured up to 1.5e6 on feasible states
    # 2 m / 4 m/s off the reference (see onboard.tube_mpc). Range [1, 1e12].
    soft_penalty: float = 1e8
    # Ours: precision of the outer approximation of the minimal RPI set, m (the ε of Rakovic
    # et al. 2005, Algorithm 1: F(α,s) ⊆ F_∞ ⊕ B_∞(precision)). Range (0, 1].
    rpi_precision_m: float = 0.02
    # Ours: how ε is represented in the MPC. 0: exactly F(α,s) (4s facets per axis, 132 for the
    # defaults); m in [8, 1024]: an RPI polygon with m facets per axis that contains F(α,s)
    # (see onboard.sets; m = 48 is at most 3.8 % larger and makes the MPC step ~2x faster).
    rpi_facets_per_axis: int = 48
    # Ours: iteration cap of the interior-point solver per solve. Range [5, 1000].
    solver_max_iter: int = 100
    # Ours: the velocity reference ramp restarts from the measured velocity when the two differ
    # by more than this at an outer step (after a shove or a held fallback), m/s. Range (0, 100].
    reanchor_m_s: float = 1.0

    def __post_init__(self) -> None:
        s = object.__setattr__
        s(self, "dt_s", check_number("mpc.dt_s", self.dt_s, 0.0, 10.0, lo_open=True))
        s(self, "horizon", check_int("mpc.horizon", self.horizon, 2, 100))
        s(
            self,
            "q_weights",
            check_vector("mpc.q_weights", self.q_weights, 4, 0.0, 1e6, lo_open=True),
        )
        s(
            self,
            "r_weights",
            check_vector("mpc.r_weights", self.r_weights, 2, 0.0, 1e9, lo_open=True),
        )
        s(
            self,
            "w_half_width",
            check_vector("mpc.w_half_width", self.w_half_width, 4, 0.0, 10.0, lo_open=True),
        )
        s(
            self,
            "delta_z_half_width_m",
            check_vector(
                "mpc.delta_z_half_width_m", self.delta_z_half_width_m, 2, 0.0, 1e6, lo_open=True
            ),
        )
        s(self, "kappa", check_number("mpc.kappa", self.kappa, 0.0, 1e12, lo_open=True))
        lower = check_vector("mpc.state_lower", self.state_lower, 4, -1e7, 1e7)
        upper = check_vector("mpc.state_upper", self.state_upper, 4, -1e7, 1e7)
        for k, (lo, hi) in enumerate(zip(lower, upper, strict=True)):
            if not hi > lo:
                raise ValueError(
                    f"mpc.state_upper[{k}] = {hi!r} is out of range "
                    f"(mpc.state_lower[{k}] = {lo!r}, 1e+07]"
                )
        s(self, "state_lower", lower)
        s(self, "state_upper", upper)
        s(
            self,
            "ref_q_weights",
            check_vector("mpc.ref_q_weights", self.ref_q_weights, 6, 0.0, 1e6, lo_open=True),
        )
        s(
            self,
            "ref_r_weights",
            check_vector("mpc.ref_r_weights", self.ref_r_weights, 2, 0.0, 1e9, lo_open=True),
        )
        if self.reference_layer not in REFERENCE_LAYERS:
            raise ValueError(
                f"mpc.reference_layer = {self.reference_layer!r} is not one of {REFERENCE_LAYERS}"
            )
        s(self, "soft_penalty", check_number("mpc.soft_penalty", self.soft_penalty, 1.0, 1e12))
        s(
            self,
            "rpi_precision_m",
            check_number("mpc.rpi_precision_m", self.rpi_precision_m, 0.0, 1.0, lo_open=True),
        )
        facets = check_int("mpc.rpi_facets_per_axis", self.rpi_facets_per_axis, 0, 1024)
        if 0 < facets < 8:
            raise ValueError(
                f"mpc.rpi_facets_per_axis = {facets!r} is out of range: 0 (exact) or [8, 1024]"
            )
        s(self, "rpi_facets_per_axis", facets)
        s(self, "solver_max_iter", check_int("mpc.solver_max_iter", self.solver_max_iter, 5, 1000))
        s(self, "reanchor_m_s",
          check_number("mpc.reanchor_m_s", self.reanchor_m_s, 0.0, 100.0, lo_open=True))
