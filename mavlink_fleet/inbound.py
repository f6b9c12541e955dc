"""What an onboard and the physics take in, and from whom: the contract's source rules and the
range of every field, in one place (the ground station and the web view read through
``mavlink_fleet.events``, which holds the same rules for telemetry).

    receiver     message                          only from          checked
    onboard i    ODOMETRY                         i.1                finite, |q| ~ 1, stamp in
                                                                     the clock's window
                 SET_POSITION_TARGET_LOCAL_NED    250.190, to i.191  way-point mask, finite,
                                                                     inside the fence
                 COMMAND_LONG, HEARTBEAT          250.190            (its commands: onboard_node)
    physics      HIL_ACTUATOR_CONTROLS            i.191, i in 1..M   finite, in [0, 1], stamped
                                                                     at or before the step
                 PARAM_SET, COMMAND_LONG          250.190 (GCS),     (their ranges: the world)
                                                  250.191 (web view)
                 PARAM_REQUEST_READ               anyone (a read)
    GCS          telemetry (events.decode)        the physics        stamp in the fleet clock's
                                                                     window (StampWindow), in
                                                                     its stream (TelemetryGate)
                 HEARTBEAT i.191 (its address)    onboard i          unsigned: the address it
                                                                     keeps (OnboardAddresses)

Every function here takes a decoded message object (``mavlink_fleet.codec`` or pymavlink) and
never raises, whatever its fields hold (a field of the wrong type, a huge integer, NaN): a
message it cannot vouch for is None. Why a stamp has a window: one forged state or command
stamped far ahead made every later real one look old (the receivers keep the newest), so a
stamp is taken only near the receiver's own clock. No sockets, no I/O.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

from mavlink_fleet import contract, events

# a motor command is normalised to [0, 1]; the float32 of the wire carries 1 within this
MOTOR_TOL = 1e-6


def source(msg) -> tuple[int, int]:
    """(system, component) of a message."""
    return msg.get_srcSystem(), msg.get_srcComponent()


def from_gcs(msg) -> bool:
    return source(msg) == (contract.SYS_GCS, contract.COMP_GCS)


def from_world_controller(msg) -> bool:
    """The ground station or the web view: the peers that may set the wind, a gust, a pause."""
    return source(msg) in ((contract.SYS_GCS, contract.COMP_GCS), (contract.SYS_GCS, contract.COMP_WEB))


# the field guards are the decoder's (one wording of "a number of its MAVLink type")
_uint = events.guard_uint
_finite = events.guard_finite


@dataclass(frozen=True)
class MotorCommand:
    """UAV ``uav``'s (1-based) normalised motor commands for the state stamped ``time_s``."""

    uav: int
    time_s: float
    controls: tuple[float, float, float, float]


def motor_command(msg, n_uavs: int, now_s: float) -> MotorCommand | None:
    """HIL_ACTUATOR_CONTROLS from onboard i (i.191, 1 <= i <= n_uavs) answering a state the
    physics has sent (stamped at or before ``now_s``, its clock), the four motor commands
    finite and in [0, 1]; else None."""
    system, component = source(msg)
    if component != contract.COMP_ONBOARD or not 1 <= system <= n_uavs:
        return None
    t_us = _uint(getattr(msg, "time_usec", None), 64)
    if t_us is None or t_us * 1e-6 > now_s + 1e-6:
        return None
    try:
        raw = msg.controls[:4]
    except (TypeError, AttributeError):
        return None
    controls = tuple(_finite(c) for c in raw)
    if len(controls) != 4 or None in controls:
        return None
    if not all(-MOTOR_TOL <= c <= 1.0 + MOTOR_TOL for c in controls):
        return None
    return MotorCommand(system, t_us * 1e-6, controls)  # type: ignore[arg-type]


@dataclass(frozen=True)
class Fence:
    """Where a way-point may lie: north and east within the box (m), and outside every circle
    (centre north, east; radius m: a no-fly zone grown by the UAV's radius)."""

    north_m: tuple[float, float]
    east_m: tuple[float, float]
    circles: tuple[tuple[float, float, float], ...] = ()

    def why_not(self, north_m: float, east_m: float) -> str | None:
        """None when (north, east) is inside the fence, else why not."""
        if not (self.north_m[0] <= north_m <= self.north_m[1]
                and self.east_m[0] <= east_m <= self.east_m[1]):
            return (f"outside the mission's region (north {self.north_m[0]:g}..{self.north_m[1]:g}"
                    f" m, east {self.east_m[0]:g}..{self.east_m[1]:g} m)")
        for k, (cn, ce, r) in enumerate(self.circles):
            if math.hypot(north_m - cn, east_m - ce) < r:
                return f"inside no-fly zone {k + 1}'s safety circle ({r:g} m)"
        return None


@dataclass(frozen=True)
class Waypoint:
    time_s: float  # target time on the flight's clock
    north_m: float
    east_m: float


def waypoint(msg, uav_id: int) -> Waypoint | None:
    """A ground-station way-point (250.190 SET_POSITION_TARGET_LOCAL_NED with the way-point
    mask, to uav_id.191), its position finite; else None. The fence and the time window are
    the receiver's (it knows its clock and mission)."""
    if not from_gcs(msg):
        return None
    if (getattr(msg, "target_system", None) != uav_id
            or getattr(msg, "target_component", None) not in (contract.COMP_ONBOARD, 0)
            or getattr(msg, "type_mask", None) != contract.WAYPOINT_TYPE_MASK):
        return None
    t_ms = _uint(getattr(msg, "time_boot_ms", None), 32)
    north, east = _finite(getattr(msg, "x", None)), _finite(getattr(msg, "y", None))
    if t_ms is None or north is None or east is None:
        return None
    return Waypoint(t_ms * 1e-3, north, east)


def odometry_from(msg, uav_id: int) -> bool:
    """An ODOMETRY from UAV uav_id's autopilot or the physics speaking for it (uav_id.1)."""
    return source(msg) == (uav_id, contract.COMP_AUTOPILOT)


@dataclass(frozen=True)
class GcsCommand:
    command: int  # MAV_CMD
    param1: float


def gcs_command(msg, uav_id: int) -> GcsCommand | None:
    """A COMMAND_LONG from the ground station to uav_id.191, its param1 finite; else None."""
    if not from_gcs(msg):
        return None
    if (getattr(msg, "target_system", None) != uav_id
            or getattr(msg, "target_component", None) not in (contract.COMP_ONBOARD, 0)):
        return None
    command = _uint(getattr(msg, "command", None), 16)
    param1 = _finite(getattr(msg, "param1", None))
    if command is None or param1 is None:
        return None
    return GcsCommand(command, param1)


class StampWindow:
    """Which stamps of a stream (a state, telemetry) are taken: at most ``max_s``, and after
    the first no further ahead of the newest taken than ``jump_s`` plus ``max_speed`` x the
    wall seconds since it was taken (a receiver held up by a busy host catches up; lockstep
    runs at 10-20x). Older and equal stamps pass (the receiver's own rules drop or repeat
    them). One stamp forged far ahead is refused instead of making the real stream look old."""

    def __init__(self, max_s: float, jump_s: float = 1.0, max_speed: float = 100.0) -> None:
        self.max_s = max_s
        self.jump_s = jump_s
        self.max_speed = max_speed
        self.newest_s = -math.inf
        self._taken_wall_s: float | None = None

    def admits(self, t_s: float, wall_s: float) -> bool:
        if not 0.0 <= t_s <= self.max_s:
            return False
        if self._taken_wall_s is None or t_s <= self.newest_s:
            return True
        return t_s - self.newest_s <= self.jump_s + self.max_speed * (wall_s - self._taken_wall_s)

    def take(self, t_s: float, wall_s: float) -> None:
        """``t_s`` was taken at wall time ``wall_s``."""
        if t_s >= self.newest_s:
            self.newest_s = t_s
            self._taken_wall_s = wall_s


class Refusals:
    """Messages refused, counted by reason (for the logs and the end-of-run summary)."""

    def __init__(self) -> None:
        self.by_reason: dict[str, int] = {}

    def note(self, why: str, detail: str = "") -> str | None:
        """Count one under ``why`` (a fixed wording: a flood of forgeries must not grow the
        table or the log by one line each); the line to log, with ``detail`` (this message's
        values), the first time for a reason and every 100th, else None."""
        n = self.by_reason.get(why, 0) + 1
        self.by_reason[why] = n
        if n == 1 or n % 100 == 0:
            return (f"refused {why}" + (f": {detail}" if detail else "")
                    + (f" ({n} so far)" if n > 1 else ""))
        return None

    @property
    def total(self) -> int:
        return sum(self.by_reason.values())


class TelemetryGate:
    """Which telemetry samples a ground station records, per stream (a vehicle's position, the
    payload's, an attitude): not older than the stream's newest by more than ``max_age_s`` (the
    physics sends each sample once, in order: an old stamp is a replay or a forgery, e.g. t = 0
    mid-flight), and a position within ``speed_m_s`` x the time since the newest plus
    ``slack_m`` of it (nothing flown here moves 50 m/s). The first sample of a stream seeds it.
    Signing is what tells a forger from the physics; this keeps a stray value out of the
    metrics when a link is unsigned."""

    def __init__(self, max_age_s: float = 1.0, speed_m_s: float = 50.0,
                 slack_m: float = 2.0) -> None:
        self.max_age_s = max_age_s
        self.speed_m_s = speed_m_s
        self.slack_m = slack_m
        self._newest: dict[object, tuple[float, tuple[float, ...] | None]] = {}

    def admits(self, stream: object, t_s: float,
               position_m: tuple[float, ...] | None = None) -> bool:
        """Whether to take the sample (and if so it is taken: the stream's newest moves on)."""
        last = self._newest.get(stream)
        if last is not None:
            t0, p0 = last
            if t_s < t0 - self.max_age_s:
                return False
            if position_m is not None and p0 is not None:
                reach = self.speed_m_s * abs(t_s - t0) + self.slack_m
                if math.dist(position_m, p0) > reach:
                    return False
            if t_s < t0:
                return True  # in the window, older: taken, the newest stays
        self._newest[stream] = (t_s, position_m)
        return True


class OnboardAddresses:
    """Where the ground station sends each onboard's way-points and commands: learnt from the
    onboard's HEARTBEATs (i.191), so that a restarted onboard is found at its new address.

    On a signed link a heartbeat proves who sent it and its address is taken. Unsigned, anyone
    can send "i.191" (issue 13: forged heartbeats to a ground station waiting for its fleet
    became its fleet, and one mid-flight would move a UAV's way-points to the forger), so an
    address is kept once heard, and another one is taken only if it is the contract's (the
    onboard's own port, ``contract_port(i)``) and the kept one is not, or if the kept one has
    been silent for ``timeout_s`` (the onboard restarted elsewhere). A heartbeat from an
    address not taken is refused whole (no state, no "restarted" from it). What is left
    unsigned: a forger can take the place of an onboard that has been silent for the time-out.
    """

    def __init__(self, timeout_s: float, *, authenticated: bool,
                 contract_port=lambda i: None) -> None:
        self.timeout_s = float(timeout_s)
        self.authenticated = authenticated
        self.contract_port = contract_port
        self.address: dict[int, tuple[str, int]] = {}
        self._heard_s: dict[int, float] = {}

    def heard(self, system: int, addr, now_s: float) -> bool:
        """A heartbeat of onboard ``system`` from ``addr`` at ``now_s`` (monotonic s): whether
        it is taken (and ``address[system]`` is then ``addr``)."""
        if addr is None:
            return False
        kept = self.address.get(system)
        port = self.contract_port(system)
        take = (self.authenticated or kept is None or kept == addr
                or (port is not None and addr[1] == port and kept[1] != port)
                or now_s - self._heard_s.get(system, -math.inf) >= self.timeout_s)
        if take:
            self.address[system] = addr
            self._heard_s[system] = now_s
        return take
