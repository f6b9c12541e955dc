"""What one UAV does when its ground station goes silent, free of I/O.

    MISSION --GCS lost--> HOLD (the formation slot where the loss was declared: every UAV holds
                                its own position, so the formation keeps its shape and the
                                payload hangs where it was)
    HOLD --gcs_loss_land_s of flight time--> LAND (descend at land_speed_m_s to
                                land_altitude_m, still holding the slot: the formation comes
                                down together, wires taut)
    HOLD / LAND --GCS back and way-points for now--> MISSION (from where the UAV is: the MPC's
                                window is the way-points again)
    MISSION --the GCS pauses the mission (another UAV lost)--> PAUSED (hold, no landing);
    PAUSED --way-points for now--> MISSION; PAUSED --GCS lost--> HOLD
    MISSION / PAUSED / HOLD --the GCS lands the fleet (NAV_LAND)--> LAND, commanded: no
                                way-points undo it (the mission is over), only the disarm

Times are the flight's (simulation) time; when the loss is declared is the caller's business
(``mavlink_fleet.liveness``, on the wall clock).
"""

from __future__ import annotations

import enum

import numpy as np

from common.failsafe_params import FailsafeParams


class FlightMode(enum.Enum):
    MISSION = "mission"
    PAUSED = "paused"
    HOLD = "hold"
    LAND = "land"


class GcsLossFailsafe:
    def __init__(self, params: FailsafeParams, cruise_altitude_m: float) -> None:
        self.params = params
        self.cruise_altitude_m = cruise_altitude_m
        self.mode = FlightMode.MISSION
        self.hold_ne_m: np.ndarray | None = None
        self.altitude_ref_m = cruise_altitude_m
        self._since_s = 0.0
        self._last_t: float | None = None
        self.commanded = False  # a landing the ground station ordered (not a failsafe)

    def gcs_lost(self, time_s: float, position_ne_m: np.ndarray) -> bool:
        """The GCS was declared lost at flight time time_s, the UAV at position_ne_m: hold
        there. True if this changed the mode."""
        if self.mode not in (FlightMode.MISSION, FlightMode.PAUSED):
            return False
        if self.mode is FlightMode.MISSION:
            self.hold_ne_m = np.array(position_ne_m, dtype=float).reshape(2)
        self.mode = FlightMode.HOLD  # paused: where it holds already
        self._since_s = time_s
        return True

    def pause(self, position_ne_m: np.ndarray) -> bool:
        """The ground station holds the mission: hold at position_ne_m until its way-points
        cover now again (no landing: the ground station is there). True if this changed
        the mode."""
        if self.mode is not FlightMode.MISSION:
            return False
        self.mode = FlightMode.PAUSED
        self.hold_ne_m = np.array(position_ne_m, dtype=float).reshape(2)
        return True

    def land(self, position_ne_m: np.ndarray) -> bool:
        """The ground station lands the fleet: descend where the UAV is (or where it holds
        already) at land_speed_m_s to land_altitude_m, every UAV holding its slot so that the
        formation comes down together with the payload. True if this changed the mode."""
        if self.commanded:
            return False
        if self.mode is FlightMode.MISSION or self.hold_ne_m is None:
            self.hold_ne_m = np.array(position_ne_m, dtype=float).reshape(2)
        self.mode = FlightMode.LAND
        self.commanded = True
        return True

    def resume(self) -> bool:
        """The GCS is back and its way-points cover now: fly the mission again, at the cruise
        altitude (not after a commanded landing). True if this changed the mode."""
        if self.mode is FlightMode.MISSION or self.commanded:
            return False
        self.mode = FlightMode.MISSION
        self.hold_ne_m = None
        self.altitude_ref_m = self.cruise_altitude_m
        return True

    def update(self, time_s: float) -> bool:
        """Advance to flight time time_s (HOLD -> LAND after gcs_loss_land_s; the descent);
        True if the mode changed."""
        dt = 0.0 if self._last_t is None else max(time_s - self._last_t, 0.0)
        self._last_t = time_s
        changed = False
        if self.mode is FlightMode.HOLD and time_s - self._since_s >= self.params.gcs_loss_land_s:
            self.mode = FlightMode.LAND
            changed = True
        if self.mode is FlightMode.LAND:
            self.altitude_ref_m = max(self.altitude_ref_m - self.params.land_speed_m_s * dt,
                                      self.params.land_altitude_m)
        return changed

    @property
    def landed(self) -> bool:
        """Down to the landing altitude (the descent is over)."""
        return (self.mode is FlightMode.LAND
                and self.altitude_ref_m <= self.params.land_altitude_m + 1e-9)
