"""A simple battery for each simulated vehicle, so that a ground station has a voltage, a current
and a remaining charge to show (MAVLink SYS_STATUS / BATTERY_STATUS); it does not feed back on
the flight (the rotors never run short of voltage).

Power drawn: each rotor's ideal induced power by momentum theory, P_k = T_k^1.5 / sqrt(2 rho A)
(T_k = kf w_k^2 its thrust, A = pi r_prop^2 its disk), divided by one efficiency for the
propeller's profile losses, the motor and the ESC together (``efficiency``, 0.5: a figure of merit
~0.7 times motor-ESC ~0.7). The pack: ``cells`` Li-ion/LiPo cells in series, open-circuit
voltage linear in the state of charge from ``cell_empty_v`` (0 %) to ``cell_full_v`` (100 %),
an internal resistance; current I = P / V solved with the sag V = V_oc - I R (the smaller root of
R I^2 - V_oc I + P = 0). Charge is integrated from the current: remaining = 1 - used / capacity.
For the paper's 1.4 kg quadrotor plus its 0.1 kg payload share, hover draws ~200 W (12 A at
16.3 V): the default 5 Ah 4S pack falls ~7 % in 100 s and lasts ~24 min, longer than any
mission here.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from common.validation import check_positive, check_range

AIR_DENSITY_KG_M3 = 1.225


@dataclass(frozen=True)
class BatteryParams:
    capacity_mah: float = 5000.0
    cells: int = 4
    cell_full_v: float = 4.2
    cell_empty_v: float = 3.3
    internal_resistance_ohm: float = 0.02
    efficiency: float = 0.5
    prop_radius_m: float = 0.1016  # 8" propellers

    def __post_init__(self) -> None:
        check_positive("battery.capacity_mah", self.capacity_mah)
        check_range("battery.cells", self.cells, 1, 14)
        check_range("battery.cell_empty_v", self.cell_empty_v, 2.5, 4.0)
        check_range("battery.cell_full_v", self.cell_full_v, self.cell_empty_v, 4.5,
                    lo_open=True)
        check_range("battery.internal_resistance_ohm", self.internal_resistance_ohm, 0.0, 1.0)
        check_range("battery.efficiency", self.efficiency, 0.05, 1.0)
        check_positive("battery.prop_radius_m", self.prop_radius_m)


@dataclass(frozen=True)
class BatteryReading:
    voltage_v: float
    current_a: float
    remaining_frac: float  # 0..1
    consumed_mah: float


class Batteries:
    """M packs, one per vehicle; ``draw(thrust_n, dt_s)`` advances them by dt."""

    def __init__(self, params: BatteryParams, m: int) -> None:
        self.params = params
        self.used_c = np.zeros(m)  # coulombs drawn so far
        self.current_a = np.zeros(m)
        self.voltage_v = np.full(m, self._open_circuit_v(np.ones(m)))

    def _open_circuit_v(self, soc: np.ndarray) -> np.ndarray:
        p = self.params
        return p.cells * (p.cell_empty_v + (p.cell_full_v - p.cell_empty_v) * soc)

    @property
    def soc(self) -> np.ndarray:
        return np.clip(1.0 - self.used_c / (self.params.capacity_mah * 3.6), 0.0, 1.0)

    def power_w(self, rotor_thrust_n: np.ndarray) -> np.ndarray:
        """Electrical power of each vehicle (W), rotor thrusts (M, 4) in N."""
        p = self.params
        disk = math.pi * p.prop_radius_m ** 2
        t = np.clip(np.asarray(rotor_thrust_n, dtype=float), 0.0, None)
        return (t ** 1.5).sum(axis=1) / math.sqrt(2.0 * AIR_DENSITY_KG_M3 * disk) / p.efficiency

    def draw(self, rotor_thrust_n: np.ndarray, dt_s: float) -> None:
        power = self.power_w(rotor_thrust_n)
        v_oc = self._open_circuit_v(self.soc)
        r = self.params.internal_resistance_ohm
        if r > 0:  # I from P = (V_oc - I R) I; past the pack's maximum power, the maximum
            disc = np.clip(v_oc ** 2 - 4.0 * r * power, 0.0, None)
            current = (v_oc - np.sqrt(disc)) / (2.0 * r)
        else:
            current = power / v_oc
        self.current_a = current
        self.voltage_v = v_oc - current * r
        self.used_c = self.used_c + current * dt_s

    def reading(self, i: int) -> BatteryReading:
        return BatteryReading(float(self.voltage_v[i]), float(self.current_a[i]),
                              float(self.soc[i]), float(self.used_c[i] / 3.6))
