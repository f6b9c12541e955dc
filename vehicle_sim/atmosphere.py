"""Wind for the physics: mean wind + Von Karman turbulence + MIL-F-8785C 1-cosine gust.

Frame: NED everywhere (x north, y east, z down). Wind is the velocity of the air over the
ground, in m/s. The air rate is the angular velocity of the air in rad/s, in NED: rotational
aerodynamic damping acts on (body rate - air rate).

Data flow
---------
::

    AtmosphereConfig --Atmosphere(config, duration_s=, seed=)--> table (n, 6), scalars (K,)
    physics RK4 (njit) --air_at(table, scalars, t_s, px, py, pz, out)--> out = wind NED, air rate NED

``Atmosphere`` is built once per run; all the work (FFT synthesis) happens there. ``air_at`` is a
numba function with no allocation, callable from other njit code, evaluated by the integrator
at every RK4 stage for every body.

Sources of the formulas
-----------------------
MIL-F-8785C (5 Nov 1980) section 3.7, as restated in the MathWorks Aerospace Blockset
documentation of the "Von Karman Wind Turbulence Model (Continuous)" and "Discrete Wind Gust
Model" blocks:

* Low altitude (h < 1000 ft), h in feet, clamped to h >= 10 ft::

      L_w = h,  L_u = L_v = h / (0.177 + 0.000823 h)^1.2
      sigma_w = 0.1 W20,  sigma_u = sigma_v = sigma_w / (0.177 + 0.000823 h)^0.4

  W20 is the wind speed at 20 ft (6.1 m). The scale lengths are converted to metres; the
  intensities are in the unit of W20 (m/s here). At low altitude the turbulence axes are the
  mean wind's: u along the horizontal mean wind, w vertical, v completing the triad.

* Von Karman one-sided spatial spectra (Omega in rad/m, sigma^2 = integral_0^inf Phi dOmega)::

      Phi_u = sigma_u^2 (2 L_u / pi) / (1 + (1.339 L_u Omega)^2)^(5/6)
      Phi_v = sigma_v^2 (L_v / pi) (1 + 8/3 (1.339 L_v Omega)^2) / (1 + (1.339 L_v Omega)^2)^(11/6)
      Phi_w = the same as Phi_v with L_w, sigma_w
      Phi_p = (sigma_w^2 / L_w) 0.8 (pi L_w / (4 b))^(1/3) / (1 + (4 b Omega / pi)^2)
      Phi_q = Omega^2 / (1 + (4 b Omega / pi)^2) Phi_w
      Phi_r = Omega^2 / (1 + (3 b Omega / pi)^2) Phi_v

  b is the span (``TurbulenceConfig.span_m``). Temporal spectra at speed V:
  Phi(omega) = Phi(Omega = omega / V) / V (``von_karman_psd``).

* Discrete gust, per component of the amplitude vector V_m, x the distance into the gust::

      v(x) = 0 (x < 0);  (V_m / 2)(1 - cos(pi x / d_m)) (0 <= x <= d_m);  V_m (x > d_m)

Design choices (what the paper leaves open)
-------------------------------------------
*One frozen field for all bodies (Taylor's hypothesis).* The turbulence is a 1-D random field
along the convection direction e (unit horizontal vector: the horizontal mean wind's
direction, north when the mean wind is zero). It is synthesised once per run from the seed and
moves past at the convection speed V_c. A body at NED position p at time t samples the field
at the coordinate ``s = V_c t - p.e``; a body displaced by delta along e sees at time
t + delta / V_c what the first saw at t. Vehicles a few metres apart see correlated,
time-shifted wind. The field does not vary across e: bodies side by side across the wind see
the same turbulence (lateral coherence is overestimated; the spanwise gradient at the vehicle
scale is represented by the roll component p only).

*Slow flight.* The MIL-F-8785C forming filters use the airspeed V; a hovering multicopter has
V ~ 0, for which the temporal spectra degenerate. Here the field is frozen in space and
convected at ``V_c = max(|horizontal mean wind|, min_convection_speed_m_s)`` (floor 2.0 m/s by
default). So the turbulence still evolves in time when both the wind and the vehicle are still,
at the encounter frequencies of a 2 m/s convection. A vehicle moving at ground velocity v_g
samples the field at ds/dt = V_c - v_g.e: its own motion along the wind changes the encounter
frequency as Taylor's hypothesis says; motion across the wind does not.

*Synthesis.* FFT spectral synthesis of the spatial spectra on a periodic grid of n points at
spacing ds (``sample_spacing_m``), period n ds >= V_c duration_s + 2 extent_m. Each Fourier
bin k (Omega_k = 2 pi k / (n ds)) gets a complex Gaussian coefficient whose variance is the
spectrum integrated over the bin (Gauss-Legendre, 6 points), the zero bin [0, dOmega/2]
included: the variance of the synthesised field is the integral of the spectrum from 0 to the
Nyquist wavenumber pi / ds, exactly in expectation. Only the part above pi / ds is lost
(at h = 10 m, ds = 0.1 m: 0.4 % of sigma_u^2, 1.7 % of sigma_w^2, 2.7 % of sigma_p^2, and
10-12 % of sigma_q^2, sigma_r^2, whose spectra decay slowly; those are sub-span scales).
u, v, w and p are independent fields. q and r are derived from w and v, which makes them
consistent with the velocities and gives exactly the spectra above::

      q_air =  d/ds w filtered by 1 / sqrt(1 + (4 b Omega / pi)^2)   (= -dw/dx_e, smoothed)
      r_air = -d/ds v filtered by 1 / sqrt(1 + (3 b Omega / pi)^2)   (= +dv/dx_e, smoothed)

with x_e the distance along e (d/dx_e = -d/ds). The span filters are zero-phase (magnitude
only): space has no causality, and |H|^2 is the MIL-F-8785C factor. Signs (Etkin's
convention for the air's rotation, axes x_e = e, y_e = e rotated 90 deg clockwise seen from
above, z down): p_air = dw/dy_e, q_air = -dw/dx_e, r_air = dv/dx_e; a power spectrum does not
fix them, the physics of "damping on body rate minus air rate" does.

The field is stored per unit W20 (``_unit_table``, W20 = 1 m/s); ``table`` is that times W20, so
``with_turbulence`` rescales exactly and keeps the realisation. Outside one period the field
repeats (indices wrap), so there is no edge and no discontinuity anywhere.

*Interpolation.* Catmull-Rom cubic Hermite on the periodic table (C1 in s, hence in t and p),
because the RK4 integrator evaluates the wind at sub-step times and halving the step must
change trajectories by < 1 mm.

*Gust.* Frozen and convected like the turbulence: the distance into the gust for a body at p
is ``x = V_c (t - start_s) - (p - reference_ned_m).e``. The gust changes the wind only (no air
rate). MIL-F-8785C asks for several d_m, each tuned to a natural frequency of the vehicle
(d_m = pi V / omega_n, a half-wave of the 1-cosine per half-period); the default
``length_m = 20 m`` tunes it to the slung-load pendulum (omega ~ sqrt(g / 6 m) ~ 1.3 rad/s) at
a convection of ~8 m/s; at the 2 m/s floor it is a slow 10 s ramp. ``start_s = 20 s`` leaves the
formation time to settle before the gust arrives.

*Reproducibility.* ``numpy.random.default_rng(seed)`` draws all the coefficients at once: same
seed and config, bitwise identical table.
"""

from __future__ import annotations

import dataclasses
import math
from dataclasses import dataclass, field

import numba
import numpy as np
import scipy.fft

from common.validation import check_number, check_vector

__all__ = [
    "AtmosphereConfig",
    "Atmosphere",
    "GustConfig",
    "TurbulenceConfig",
    "air_at",
    "mil_f_8785c_low_altitude",
    "von_karman_psd",
]

FT_M = 0.3048
"""One foot in metres."""
LOW_ALTITUDE_LIMIT_M = 1000.0 * FT_M
"""Top of the MIL-F-8785C low-altitude model (1000 ft)."""
MIN_SCALE_ALTITUDE_FT = 10.0
"""The low-altitude formulas are evaluated at h >= 10 ft."""
MAX_TABLE_ROWS = 2**23
"""Largest field table (rows); 8.4 M rows of 6 float64 are 400 MB."""
TURBULENCE_COMPONENTS = ("u", "v", "w", "p", "q", "r")

# ---- packed scalars for air_at: index of each entry in Atmosphere.scalars -----------------------
SC_S0_M = 0  # field coordinate s of table row 0 (m)
SC_DS_M = 1  # table spacing ds (m)
SC_INV_DS_PER_M = 2  # 1 / ds
SC_PERIOD_M = 3  # n ds, the field's period (m)
SC_CONVECTION_SPEED_M_S = 4  # V_c
SC_DIR_N = 5  # convection direction e, north component
SC_DIR_E = 6  # convection direction e, east component
SC_MEAN_WIND_N_M_S = 7  # mean wind north; east and down follow (8, 9)
SC_TURBULENCE_ON = 10  # 1.0 when W20 > 0, else 0.0 (table skipped)
SC_GUST_ON = 11  # 1.0 when the gust amplitude is non-zero, else 0.0
SC_GUST_AMPLITUDE_N_M_S = 12  # gust amplitude north; east and down follow (13, 14)
SC_GUST_START_S = 15  # gust start time (s)
SC_GUST_INV_LENGTH_PER_M = 16  # 1 / d_m
SC_GUST_REF_N_M = 17  # gust reference point north; east and down follow (18, 19)
SC_AIR_DENSITY_KG_M3 = 20  # air density, for the physics' drag terms
N_SCALARS = 21

# ---- table columns -------------------------------------------------------------------------------
COL_WIND_N, COL_WIND_E, COL_WIND_D, COL_RATE_N, COL_RATE_E, COL_RATE_D = range(6)


# ---- configuration -------------------------------------------------------------------------------
def _checked_float(
    where: str, value: object, lo: float, hi: float, *, lo_open: bool = False
) -> float:
    """``value`` as a float in [lo, hi] (or (lo, hi]); the one wording of common.validation."""
    return check_number(where, value, lo, hi, lo_open=lo_open)


def _checked_vector(where: str, value: object, lo: float, hi: float) -> tuple[float, float, float]:
    """``value`` as a 3-tuple (N, E, D) of floats, each in [lo, hi]."""
    return check_vector(where, value, 3, lo, hi)  # type: ignore[return-value]


@dataclass(frozen=True)
class TurbulenceConfig:
    """Von Karman turbulence, MIL-F-8785C low altitude."""

    w20_m_s: float = 0.0
    """Wind speed at 20 ft, [0, 30] m/s; 0 disables turbulence. MIL-F-8785C: light 7.7,
    moderate 15.4, severe 23.2 m/s (15, 30, 45 kt)."""
    altitude_m: float = 10.0
    """Altitude for the scale lengths and intensities, [0, 304.8] m (below 1000 ft); values
    below 10 ft are evaluated at 10 ft."""
    span_m: float = 0.6
    """b for the angular components, (0.01, 20] m: the vehicle's rotor-tip to rotor-tip span."""
    min_convection_speed_m_s: float = 2.0
    """Floor of the convection speed V_c of the frozen field (and gust), (0, 50] m/s."""
    sample_spacing_m: float = 0.1
    """Spacing ds of the synthesised field, (0.001, 1] m; the Nyquist wavenumber is pi / ds."""

    def __post_init__(self) -> None:
        checks = {
            "w20_m_s": (0.0, 30.0, False),
            "altitude_m": (0.0, LOW_ALTITUDE_LIMIT_M, False),
            "span_m": (0.01, 20.0, True),
            "min_convection_speed_m_s": (0.0, 50.0, True),
            "sample_spacing_m": (0.001, 1.0, True),
        }
        for name, (lo, hi, lo_open) in checks.items():
            v = _checked_float(f"turbulence.{name}", getattr(self, name), lo, hi, lo_open=lo_open)
            object.__setattr__(self, name, v)


@dataclass(frozen=True)
class GustConfig:
    """MIL-F-8785C discrete 1-cosine gust, frozen and convected at V_c like the turbulence."""

    amplitude_ned_m_s: tuple[float, float, float] = (0.0, 0.0, 0.0)
    """V_m per NED component, each in [-30, 30] m/s (the paper's Table 1: (1..3, 1..3, 0))."""
    start_s: float = 20.0
    """Time at which the gust front reaches ``reference_ned_m``, [0, 1e6] s."""
    length_m: float = 20.0
    """d_m, the distance over which the gust builds up, (0, 1e4] m."""
    reference_ned_m: tuple[float, float, float] = (0.0, 0.0, 0.0)
    """Point p_ref reached by the gust front at ``start_s``, each component in [-1e6, 1e6] m."""

    def __post_init__(self) -> None:
        object.__setattr__(
            self,
            "amplitude_ned_m_s",
            _checked_vector("gust.amplitude_ned_m_s", self.amplitude_ned_m_s, -30.0, 30.0),
        )
        object.__setattr__(self, "start_s", _checked_float("gust.start_s", self.start_s, 0.0, 1e6))
        object.__setattr__(
            self, "length_m", _checked_float("gust.length_m", self.length_m, 0.0, 1e4, lo_open=True)
        )
        object.__setattr__(
            self,
            "reference_ned_m",
            _checked_vector("gust.reference_ned_m", self.reference_ned_m, -1e6, 1e6),
        )


@dataclass(frozen=True)
class AtmosphereConfig:
    """Everything the atmosphere needs besides the run's duration and seed."""

    mean_wind_ned_m_s: tuple[float, float, float] = (0.0, 0.0, 0.0)
    """Constant mean wind (velocity of the air), each component in [-50, 50] m/s."""
    turbulence: TurbulenceConfig = field(default_factory=TurbulenceConfig)
    gust: GustConfig = field(default_factory=GustConfig)
    air_density_kg_m3: float = 1.225
    """Air density, (0, 2] kg/m^3 (ISA sea level 1.225)."""

    def __post_init__(self) -> None:
        object.__setattr__(
            self,
            "mean_wind_ned_m_s",
            _checked_vector("atmosphere.mean_wind_ned_m_s", self.mean_wind_ned_m_s, -50.0, 50.0),
        )
        if not isinstance(self.turbulence, TurbulenceConfig):
            raise TypeError(
                f"atmosphere.turbulence = {self.turbulence!r} is not a TurbulenceConfig"
            )
        if not isinstance(self.gust, GustConfig):
            raise TypeError(f"atmosphere.gust = {self.gust!r} is not a GustConfig")
        object.__setattr__(
            self,
            "air_density_kg_m3",
            _checked_float(
                "atmosphere.air_density_kg_m3", self.air_density_kg_m3, 0.0, 2.0, lo_open=True
            ),
        )


# ---- MIL-F-8785C spectra -------------------------------------------------------------------------
def mil_f_8785c_low_altitude(
    w20_m_s: float, altitude_m: float
) -> tuple[float, float, float, float, float, float]:
    """(L_u, L_v, L_w, sigma_u, sigma_v, sigma_w) in m and m/s, MIL-F-8785C low altitude.

    h is evaluated in feet and clamped to >= 10 ft; the formulas are those of the module
    docstring. The intensities are proportional to ``w20_m_s``, the lengths do not depend on it.
    """
    h_ft = max(float(altitude_m) / FT_M, MIN_SCALE_ALTITUDE_FT)
    base = 0.177 + 0.000823 * h_ft
    l_w = h_ft * FT_M
    l_uv = h_ft / base**1.2 * FT_M
    sigma_w = 0.1 * float(w20_m_s)
    sigma_uv = sigma_w / base**0.4
    return l_uv, l_uv, l_w, sigma_uv, sigma_uv, sigma_w


def _longitudinal_psd(omega: np.ndarray, sigma: float, length: float) -> np.ndarray:
    return (
        sigma**2 * (2.0 * length / math.pi) / (1.0 + (1.339 * length * omega) ** 2) ** (5.0 / 6.0)
    )


def _transverse_psd(omega: np.ndarray, sigma: float, length: float) -> np.ndarray:
    x2 = (1.339 * length * omega) ** 2
    return sigma**2 * (length / math.pi) * (1.0 + 8.0 / 3.0 * x2) / (1.0 + x2) ** (11.0 / 6.0)


def _roll_psd(omega: np.ndarray, sigma_w: float, length_w: float, span: float) -> np.ndarray:
    level = sigma_w**2 / length_w * 0.8 * (math.pi * length_w / (4.0 * span)) ** (1.0 / 3.0)
    return level / (1.0 + (4.0 * span * omega / math.pi) ** 2)


def _spatial_psd(
    component: str, omega: np.ndarray, config: TurbulenceConfig, w20_m_s: float
) -> np.ndarray:
    """One-sided spatial PSD of ``component`` at wavenumbers ``omega`` (rad/m)."""
    l_u, l_v, l_w, s_u, s_v, s_w = mil_f_8785c_low_altitude(w20_m_s, config.altitude_m)
    b = config.span_m
    omega = np.asarray(omega, dtype=np.float64)
    if component == "u":
        return _longitudinal_psd(omega, s_u, l_u)
    if component == "v":
        return _transverse_psd(omega, s_v, l_v)
    if component == "w":
        return _transverse_psd(omega, s_w, l_w)
    if component == "p":
        return _roll_psd(omega, s_w, l_w, b)
    if component == "q":
        return (
            omega**2 / (1.0 + (4.0 * b * omega / math.pi) ** 2) * _transverse_psd(omega, s_w, l_w)
        )
    if component == "r":
        return (
            omega**2 / (1.0 + (3.0 * b * omega / math.pi) ** 2) * _transverse_psd(omega, s_v, l_v)
        )
    raise ValueError(f"component = {component!r} is not one of {TURBULENCE_COMPONENTS}")


def von_karman_psd(
    component: str, omega_rad_s: np.ndarray, config: TurbulenceConfig, airspeed_m_s: float
) -> np.ndarray:
    """Temporal one-sided PSD Phi(omega) = Phi(omega / V) / V of a Von Karman component.

    ``component`` is one of "u", "v", "w" ((m/s)^2 per rad/s) or "p", "q", "r" ((rad/s)^2 per
    rad/s); ``omega_rad_s`` the circular frequencies; ``airspeed_m_s`` the speed V at which the
    frozen field is crossed (``Atmosphere.convection_speed_m_s`` for a body at rest). With
    ``airspeed_m_s = 1`` the values are the spatial PSD per rad/m. sigma^2 is the integral over
    omega from 0 to infinity.
    """
    v = _checked_float("airspeed_m_s", airspeed_m_s, 0.0, 1e4, lo_open=True)
    omega = np.asarray(omega_rad_s, dtype=np.float64)
    return _spatial_psd(component, omega / v, config, config.w20_m_s) / v


def _bin_variances(psd, n: int, ds: float, chunk: int = 1 << 17) -> np.ndarray:
    """Integral of ``psd`` over each rfft bin of an n-point grid at spacing ds.

    Bin k covers [(k - 1/2) dOmega, (k + 1/2) dOmega] clipped at 0; the Nyquist bin (n even) is
    set to zero, so the field's variance is the integral of psd over [0, (n/2 - 1/2) dOmega].
    """
    m = n // 2 + 1
    d_omega = 2.0 * math.pi / (n * ds)
    nodes, weights = np.polynomial.legendre.leggauss(6)
    out = np.empty(m)
    for start in range(0, m, chunk):
        k = np.arange(start, min(start + chunk, m), dtype=np.float64)
        lo = np.maximum(k - 0.5, 0.0) * d_omega
        hi = (k + 0.5) * d_omega
        mid = 0.5 * (lo + hi)
        half = 0.5 * (hi - lo)
        omega = mid[:, None] + half[:, None] * nodes[None, :]
        out[start : start + k.size] = half * (psd(omega) @ weights)
    out[-1] = 0.0  # Nyquist bin (n is even)
    return out


def _synthesise_unit_field(
    config: TurbulenceConfig, n: int, direction_ne: tuple[float, float], seed: int
) -> np.ndarray:
    """(n, 6) NED wind and air rate per unit W20 (1 m/s), one period of the frozen field."""
    ds = config.sample_spacing_m
    m = n // 2 + 1
    omega = np.arange(m) * (2.0 * math.pi / (n * ds))
    b = config.span_m

    def coefficients(component: str, z: np.ndarray) -> np.ndarray:
        var = _bin_variances(lambda o: _spatial_psd(component, o, config, 1.0), n, ds)
        c = (0.5 * n) * np.sqrt(var) * (z[0] + 1j * z[1])
        c[0] = n * math.sqrt(var[0]) * z[0, 0]  # zero wavenumber: a real offset of variance var[0]
        return c

    z = np.random.default_rng(seed).standard_normal((4, 2, m))
    c_u = coefficients("u", z[0])
    c_v = coefficients("v", z[1])
    c_w = coefficients("w", z[2])
    c_p = coefficients("p", z[3])
    # q_air = +dw/ds and r_air = -dv/ds (d/dx_e = -d/ds), span-filtered with zero phase.
    c_q = (1j * omega / np.sqrt(1.0 + (4.0 * b * omega / math.pi) ** 2)) * c_w
    c_r = (-1j * omega / np.sqrt(1.0 + (3.0 * b * omega / math.pi) ** 2)) * c_v
    u, v, w, p, q, r = (scipy.fft.irfft(c, n) for c in (c_u, c_v, c_w, c_p, c_q, c_r))
    e_n, e_e = direction_ne
    table = np.empty((n, 6))
    # along e, across e (e rotated 90 deg clockwise seen from above: (-e_e, e_n)), down
    table[:, COL_WIND_N] = u * e_n - v * e_e
    table[:, COL_WIND_E] = u * e_e + v * e_n
    table[:, COL_WIND_D] = w
    table[:, COL_RATE_N] = p * e_n - q * e_e
    table[:, COL_RATE_E] = p * e_e + q * e_n
    table[:, COL_RATE_D] = r
    return table


def _convection(config: AtmosphereConfig) -> tuple[tuple[float, float], float]:
    """(direction e (north, east), speed V_c) of the frozen field."""
    w_n, w_e, _ = config.mean_wind_ned_m_s
    horizontal = math.hypot(w_n, w_e)
    direction = (w_n / horizontal, w_e / horizontal) if horizontal > 1e-9 else (1.0, 0.0)
    return direction, max(horizontal, config.turbulence.min_convection_speed_m_s)


def _readonly(a: np.ndarray) -> np.ndarray:
    a.flags.writeable = False
    return a


# ---- the sampler ---------------------------------------------------------------------------------
@numba.njit(cache=True, nogil=True)
def air_at(table, scalars, t_s, px, py, pz, out):
    """Write wind NED (m/s) in out[0:3] and air rate NED (rad/s) in out[3:6] at (t_s, p).

    ``table`` and ``scalars`` are ``Atmosphere.table`` and ``Atmosphere.scalars``; ``out`` is a
    (6,) float64 array. No allocation; callable from other njit functions. NaN in, NaN out.
    """
    e_n = scalars[SC_DIR_N]
    e_e = scalars[SC_DIR_E]
    v_c = scalars[SC_CONVECTION_SPEED_M_S]
    out[0] = scalars[SC_MEAN_WIND_N_M_S]
    out[1] = scalars[SC_MEAN_WIND_N_M_S + 1]
    out[2] = scalars[SC_MEAN_WIND_N_M_S + 2]
    out[3] = 0.0
    out[4] = 0.0
    out[5] = 0.0
    if scalars[SC_TURBULENCE_ON] != 0.0:
        s = v_c * t_s - (px * e_n + py * e_e)
        x = (s - scalars[SC_S0_M]) * scalars[SC_INV_DS_PER_M]
        x_floor = math.floor(x)
        f = x - x_floor
        n = table.shape[0]
        k1 = int(x_floor) % n
        k0 = k1 - 1 if k1 > 0 else n - 1
        k2 = k1 + 1 if k1 < n - 1 else 0
        k3 = k2 + 1 if k2 < n - 1 else 0
        # Catmull-Rom weights (C1 cubic Hermite with central-difference slopes)
        f2 = f * f
        f3 = f2 * f
        w0 = -0.5 * f + f2 - 0.5 * f3
        w1 = 1.0 - 2.5 * f2 + 1.5 * f3
        w2 = 0.5 * f + 2.0 * f2 - 1.5 * f3
        w3 = -0.5 * f2 + 0.5 * f3
        for c in range(6):
            out[c] += w0 * table[k0, c] + w1 * table[k1, c] + w2 * table[k2, c] + w3 * table[k3, c]
    if scalars[SC_GUST_ON] != 0.0:
        along = (px - scalars[SC_GUST_REF_N_M]) * e_n + (py - scalars[SC_GUST_REF_N_M + 1]) * e_e
        xi = (v_c * (t_s - scalars[SC_GUST_START_S]) - along) * scalars[SC_GUST_INV_LENGTH_PER_M]
        if xi > 0.0:
            g = 1.0 if xi >= 1.0 else 0.5 * (1.0 - math.cos(math.pi * xi))
            out[0] += g * scalars[SC_GUST_AMPLITUDE_N_M_S]
            out[1] += g * scalars[SC_GUST_AMPLITUDE_N_M_S + 1]
            out[2] += g * scalars[SC_GUST_AMPLITUDE_N_M_S + 2]


# ---- the run's atmosphere ------------------------------------------------------------------------
class Atmosphere:
    """Built once per run: ``Atmosphere(config, *, duration_s, seed, extent_m=300.0)``.

    ``extent_m`` bounds |p.e| of the bodies (m): the field's period covers
    V_c duration_s + 2 extent_m without repeating. Beyond that it repeats smoothly.

    Attributes
    ----------
    table : (n, 6) float64, read-only
        u_n, u_e, u_d (m/s, NED, already rotated) and p, q, r (rad/s, NED) of the turbulence at
        s = s0 + k ds, k = 0..n-1 (one period).
    scalars : (N_SCALARS,) float64, read-only
        Packed scalars for ``air_at``; indices are the module's ``SC_*`` constants.
    """

    table: np.ndarray
    scalars: np.ndarray

    def __init__(
        self, config: AtmosphereConfig, *, duration_s: float, seed: int, extent_m: float = 300.0
    ) -> None:
        if not isinstance(config, AtmosphereConfig):
            raise TypeError(f"config = {config!r} is not an AtmosphereConfig")
        if isinstance(seed, bool) or not isinstance(seed, int | np.integer) or seed < 0:
            raise ValueError(f"seed = {seed!r} is not a non-negative integer")
        duration = _checked_float("duration_s", duration_s, 0.0, 1e6, lo_open=True)
        extent = _checked_float("extent_m", extent_m, 0.0, 1e6)
        direction, v_c = _convection(config)
        ds = config.turbulence.sample_spacing_m
        needed = int(math.ceil((v_c * duration + 2.0 * extent) / ds)) + 4
        n = scipy.fft.next_fast_len(max(needed, 64), real=True)
        while n % 2:
            n = scipy.fft.next_fast_len(n + 1, real=True)
        if n > MAX_TABLE_ROWS:
            raise ValueError(
                f"the turbulence field needs {n} rows (> {MAX_TABLE_ROWS}): V_c duration_s + "
                f"2 extent_m = {v_c * duration + 2 * extent:.0f} m at turbulence.sample_spacing_m"
                f" = {ds} m; shorten the run or coarsen the spacing"
            )
        self.duration_s = duration
        self.seed = int(seed)
        self.extent_m = extent
        self._unit_table = _readonly(
            _synthesise_unit_field(config.turbulence, n, direction, self.seed)
        )
        self._assemble(config, -extent)

    def _assemble(
        self, config: AtmosphereConfig, s0_m: float, table: np.ndarray | None = None
    ) -> None:
        """Set config, table and scalars from ``config`` and the shared unit field.

        ``table`` is reused when given (it must be the unit field times config's W20).
        """
        self.config = config
        direction, v_c = _convection(config)
        turbulence, gust = config.turbulence, config.gust
        self.table = _readonly(self._unit_table * turbulence.w20_m_s) if table is None else table
        n = self.table.shape[0]
        sc = np.zeros(N_SCALARS)
        sc[SC_S0_M] = s0_m
        sc[SC_DS_M] = turbulence.sample_spacing_m
        sc[SC_INV_DS_PER_M] = 1.0 / turbulence.sample_spacing_m
        sc[SC_PERIOD_M] = n * turbulence.sample_spacing_m
        sc[SC_CONVECTION_SPEED_M_S] = v_c
        sc[SC_DIR_N], sc[SC_DIR_E] = direction
        sc[SC_MEAN_WIND_N_M_S : SC_MEAN_WIND_N_M_S + 3] = config.mean_wind_ned_m_s
        sc[SC_TURBULENCE_ON] = 1.0 if turbulence.w20_m_s > 0.0 else 0.0
        sc[SC_GUST_ON] = 1.0 if any(a != 0.0 for a in gust.amplitude_ned_m_s) else 0.0
        sc[SC_GUST_AMPLITUDE_N_M_S : SC_GUST_AMPLITUDE_N_M_S + 3] = gust.amplitude_ned_m_s
        sc[SC_GUST_START_S] = gust.start_s
        sc[SC_GUST_INV_LENGTH_PER_M] = 1.0 / gust.length_m
        sc[SC_GUST_REF_N_M : SC_GUST_REF_N_M + 3] = gust.reference_ned_m
        sc[SC_AIR_DENSITY_KG_M3] = config.air_density_kg_m3
        self.scalars = _readonly(sc)

    def _derived(self, config: AtmosphereConfig, table: np.ndarray | None = None) -> Atmosphere:
        other = object.__new__(Atmosphere)
        other.duration_s, other.seed, other.extent_m = self.duration_s, self.seed, self.extent_m
        other._unit_table = self._unit_table
        other._assemble(config, float(self.scalars[SC_S0_M]), table)
        return other

    @property
    def convection_speed_m_s(self) -> float:
        """V_c, the speed at which the frozen field (and the gust) moves along e."""
        return float(self.scalars[SC_CONVECTION_SPEED_M_S])

    @property
    def convection_direction_ned(self) -> np.ndarray:
        """e, the unit horizontal direction in which the frozen field moves."""
        return np.array([self.scalars[SC_DIR_N], self.scalars[SC_DIR_E], 0.0])

    def sample(self, t_s: float, position_ned_m: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """(wind_ned_m_s (3,), air_rate_rad_s (3,)) = mean + turbulence + gust at (t_s, p).

        Python convenience wrapper around ``air_at``.
        """
        p = np.asarray(position_ned_m, dtype=np.float64)
        if p.shape != (3,):
            raise ValueError(f"position_ned_m has shape {p.shape}, expected (3,)")
        out = np.empty(6)
        air_at(self.table, self.scalars, float(t_s), p[0], p[1], p[2], out)
        return out[:3], out[3:]

    def with_turbulence(self, w20_m_s: float) -> Atmosphere:
        """The same run with turbulence W20 = ``w20_m_s``: same realisation, intensities rescaled."""
        turbulence = dataclasses.replace(self.config.turbulence, w20_m_s=w20_m_s)
        return self._derived(dataclasses.replace(self.config, turbulence=turbulence))

    def with_gust(self, gust: GustConfig) -> Atmosphere:
        """The same run with the gust replaced by ``gust`` (the turbulence table is shared)."""
        if not isinstance(gust, GustConfig):
            raise TypeError(f"gust = {gust!r} is not a GustConfig")
        return self._derived(dataclasses.replace(self.config, gust=gust), self.table)
