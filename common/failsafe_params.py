"""When a process declares a peer lost and what the vehicle then does: the mission's
``[failsafe]`` section, shared by the ground station, the onboards and the physics.

Anchors (defaults chosen in their range): MAVLink's HEARTBEAT liveness (1 Hz; a peer is lost
after a few missed beats, 3-5 s); PX4 offboard loss COM_OF_LOSS_T = 1 s and data-link loss
COM_DL_LOSS_T = 10 s; ArduPilot GUIDED's velocity-setpoint time-out of 3 s -> stop.
"""

from __future__ import annotations

from dataclasses import dataclass

from common.validation import check_range


@dataclass(frozen=True)
class FailsafeParams:
    # wall clock: a peer whose HEARTBEAT (or, for the physics, state stream) has not been heard
    # for this long is lost (5 missed beats at 1 Hz: a cold start on a busy host stalls a
    # process for seconds, and 3 s once took a live physics for dead)
    heartbeat_timeout_s: float = 5.0
    # wall clock: the physics' state stream (100 Hz flying; re-sent every 0.2 s while the
    # lockstep clock waits, every 0.5 s while paused) silent this long: the physics is lost,
    # the onboards (which have nothing to fly) exit and the ground station ends the run
    # (PX4's offboard loss COM_OF_LOSS_T is 1 s; 2 s is four of the slowest re-sends)
    state_timeout_s: float = 2.0
    # onboard, GCS lost: hold the formation slot, then after this much more wall time land
    gcs_loss_land_s: float = 60.0
    # landing: descent rate, and the UAV altitude it ends at (4 m: the payload ~0.7 m above the
    # ground at l = 5 m on 6 m wires; the simulation has no ground contact yet)
    land_speed_m_s: float = 0.5
    land_altitude_m: float = 4.0
    # physics: a UAV whose motor commands stopped this long (simulation time) is flown by the
    # simulated autopilot's failsafe: hold for command_hold_s (a restarted onboard finds it
    # where it was), then descend at land_speed_m_s
    command_timeout_s: float = 0.5
    command_hold_s: float = 5.0
    # physics, lockstep: a UAV whose command for a step has not come after this much wall time
    # is dropped from lockstep (flown by the failsafe) so that the others fly on
    lockstep_wait_s: float = 10.0
    # ground station: an onboard lost this long (wall) without rejoining ends the mission
    # (the other UAVs then hold on their last way-points, then their own GCS-loss failsafe)
    rejoin_window_s: float = 30.0

    def __post_init__(self) -> None:
        check_range("failsafe.heartbeat_timeout_s", self.heartbeat_timeout_s, 0.5, 60.0)
        check_range("failsafe.state_timeout_s", self.state_timeout_s, 0.2, 60.0)
        check_range("failsafe.gcs_loss_land_s", self.gcs_loss_land_s, 0.0, 3600.0)
        check_range("failsafe.land_speed_m_s", self.land_speed_m_s, 0.05, 3.0)
        check_range("failsafe.land_altitude_m", self.land_altitude_m, 0.0, 300.0)
        check_range("failsafe.command_timeout_s", self.command_timeout_s, 0.02, 10.0)
        check_range("failsafe.command_hold_s", self.command_hold_s, 0.0, 600.0)
        check_range("failsafe.lockstep_wait_s", self.lockstep_wait_s, 0.5, 600.0)
        check_range("failsafe.rejoin_window_s", self.rejoin_window_s, 0.0, 3600.0)
        if self.lockstep_wait_s <= self.heartbeat_timeout_s:
            # the ground station must have paused the others (it declares the onboard lost
            # after heartbeat_timeout_s) before the clock runs on without that UAV
            raise ValueError(
                f"failsafe.lockstep_wait_s = {self.lockstep_wait_s:g} must be > "
                f"failsafe.heartbeat_timeout_s = {self.heartbeat_timeout_s:g}")
