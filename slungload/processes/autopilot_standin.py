"""Stand-in autopilots inside the physics process: each UAV flown by its own velocity and
attitude loops and answering over MAVLink as ArduPilot (Copter) or PX4 would, so that the
onboard's real-autopilot path is exercised end to end here. ``StandinAutopilot`` is the
autopilot's logic only, a pure object stepped by the simulation clock and by the messages it
takes (already decoded); the physics process is its shell (sockets, encoding, the loops).

What each one does, and where the firmware does it (the closing note of issue 17 lists them
again). Every behaviour that a test switches is a ``StandinBehaviour`` field and a
``--standin-...`` flag of ``slungload physics`` / ``sitl``:

- Starts landed on its pad and disarmed (``start_landed``; the world starts
  ``takeoff_m`` below the mission altitude, and while landed the stand-in holds the vehicle
  where it is, as the ground would). ``start_landed=False``: hovering at the mission altitude,
  armed, in its hold mode (LOITER / PX4 AUTO LOITER), as a vehicle a pilot flew up.
- Its own clock (``boot_s``: time_boot_ms = simulation time + boot_s) and EKF origin
  (``ekf_offset_ned_m``); no EKF origin, so no LOCAL_POSITION_NED and no GPS_GLOBAL_ORIGIN,
  before ``origin_after_s`` (ArduPilot: AP_AHRS has no origin before the EKF has a GPS fix).
- Pre-arm checks fail for ``prearm_fail_s`` (and while it has no origin): SYS_STATUS's
  MAV_SYS_STATUS_PREARM_CHECK is enabled, not healthy (ArduPilot GCS.cpp
  ``update_sensor_status_flags``; PX4 mavlink SYS_STATUS from ``health_report.can_arm_mode_flags``),
  and an ARM is refused with a "PreArm: ..." / "Preflight Fail: ..." STATUSTEXT before the
  COMMAND_ACK: ArduPilot MAV_RESULT_FAILED (GCS_Common.cpp
  ``handle_command_component_arm_disarm``: arm() false -> FAILED), PX4
  TEMPORARILY_REJECTED (Commander.cpp ``handle_command``, VEHICLE_CMD_COMPONENT_ARM_DISARM:
  TRANSITION_DENIED -> TEMPORARILY_REJECTED). ``arm_check_text``: a check at arm time that
  fails although the pre-arm checks pass (ArduPilot ``AP_Arming_Copter::arm_checks``, "Arm: ...").
- ArduPilot GUIDED (ArduCopter mode_guided.cpp): entering it starts the velocity controller
  (``ModeGuided::init`` -> ``velaccel_control_start``); NAV_TAKEOFF (GCS_Mavlink.cpp
  ``handle_command_long_packet`` -> ``Mode::do_user_takeoff``) is FAILED unless armed, landed
  ("can't takeoff again") and above the vehicle ("can't takeoff downwards"); accepted, the
  vehicle leaves the ground ``spool_s`` later and climbs at ``takeoff_speed_m_s`` to the
  target (``ModeGuided::takeoff_run``); EXTENDED_SYS_STATE says ON_GROUND, TAKEOFF, IN_AIR
  (``GCS_MAVLINK_Copter::landed_state``). A velocity setpoint replaces the take-off
  (``set_velaccel`` -> ``velaccel_control_start``); still landed, ``velaccel_control_run`` ->
  ``is_disarmed_or_landed`` -> ``make_safe_ground_handling``: it never climbs. Setpoints stop
  counting after ``guided_timeout_s`` (GUID_TIMEOUT, 3 s: zero velocity).
  ``old_mask_handling``: ArduCopter 4.0's handler took no velocity + acceleration mask ("input is
  not valid so stop": ``mode_guided.init(true)``, zero velocity).
- Auto-disarm: ArduPilot disarms after ``disarm_delay_s`` landed, armed and idle
  (DISARM_DELAY 10 s, motors.cpp ``Copter::auto_disarm_check``); PX4 after ``disarm_delay_s``
  armed without a take-off (COM_DISARM_PRFLT 10 s, Commander).
- PX4 OFFBOARD: the mode and arming in it need an offboard signal, the newest setpoint under
  ``offboard_loss_s`` old (COM_OF_LOSS_T 1 s, offboardCheck.cpp ``checkAndReport``), else
  TEMPORARILY_REJECTED; a take-off starts only on a setpoint climbing (vz < 0, mc_pos_control
  ``want_takeoff``); without setpoints for ``offboard_loss_s`` it leaves OFFBOARD for Hold.
- A pilot's RC mode switch ``rc_switch_after_s`` after its onboard's setpoints first flew it
  (mid-flight, whenever the pre-flight ended): ArduPilot to LOITER, PX4 to POSCTL, whatever the
  onboard streams.
- Its heading: a setpoint's yaw held; none given, ArduPilot turns the nose to the direction of
  travel (WP_YAW_BEHAVIOR 2, ``AutoYaw`` look-ahead), PX4 keeps its heading. AUTOPILOT_VERSION
  says ArduCopter 4.5.7 (4.0.7 with ``old_mask_handling``) or PX4 1.14.3.
- SET_MESSAGE_INTERVAL sets each stream's rate (``StreamRates``; LOCAL_POSITION_NED and
  ATTITUDE_QUATERNION only once asked for); HEARTBEAT too.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from enum import Enum, StrEnum

import numpy as np

from mavlink_fleet.contract import mavlink

ARDUPILOT_GUIDED, ARDUPILOT_LOITER = 4, 5
PX4_MAIN_POSCTL, PX4_MAIN_AUTO, PX4_MAIN_OFFBOARD = 3, 4, 6
PX4_SUB_AUTO_LOITER = 3
PX4_FORCE_MAGIC = 21196  # param2 of a forced arm / disarm (both firmwares)
PREARM_DISPLAY_S = 30.0  # ArduPilot says its failing pre-arm check this often (disarmed)
TAKEOFF_SLOWING_1_S = 1.0  # ArduPilot's take-off slows into its target (m/s per m left)
TAKEOFF_DONE_M = 0.01  # ... and is complete this close to it
LOOK_AHEAD_MIN_SPEED_M_S = 1.0  # ArduPilot, yaw not commanded: the nose turns to the travel
# the firmware each says it is (AUTOPILOT_VERSION.flight_sw_version: major, minor, patch, type
# 255 official): ArduCopter 4.5.7 (4.0.7 with old_mask_handling), PX4 1.14.3
VERSIONS = {"ardupilot": (4, 5, 7), "ardupilot-old": (4, 0, 7), "px4": (1, 14, 3)}


def px4_custom_mode(main: int, sub: int = 0) -> int:
    return (main << 16) | (sub << 24)


class Flavour(StrEnum):
    """Which autopilot a stand-in answers as (a str: the stats JSON and the flags say it)."""

    ARDUPILOT = "ardupilot"
    PX4 = "px4"


STANDIN_FLAVOURS = ("ardupilot", "px4", "mixed")  # mixed: odd UAVs ArduPilot, even PX4


def standin_flavour(choice: str, uav_id: int) -> Flavour:
    """UAV ``uav_id``'s (1-based) stand-in for a ``--autopilot-standin`` choice."""
    if choice == "mixed":
        return Flavour.ARDUPILOT if uav_id % 2 else Flavour.PX4
    return Flavour(choice)


def parse_ekf_offsets(text: str, n_uavs: int) -> list[tuple[float, float, float]]:
    """``--standin-ekf-origins``: "N,E,D;N,E,D;..." metres from the mission's origin, one per
    UAV (or one for all); ValueError naming what is wrong."""
    parts = [p for p in text.split(";") if p.strip()]
    if len(parts) not in (1, n_uavs):
        raise ValueError(f"--standin-ekf-origins = {text!r}: give 1 or {n_uavs} (one per UAV) "
                         "N,E,D offsets in metres, separated by ';'")
    out = []
    for k, part in enumerate(parts, 1):
        try:
            ned = tuple(float(x) for x in part.split(","))
        except ValueError:
            ned = ()
        if len(ned) != 3 or not all(abs(x) <= 10_000.0 for x in ned):
            raise ValueError(f"--standin-ekf-origins: offset {k} = {part!r} is not N,E,D "
                             "metres, each finite and within [-10000, 10000]")
        out.append(ned)
    return out * n_uavs if len(out) == 1 else out


def parse_per_uav(text: str, n_uavs: int, flag: str, lo: float, hi: float) -> list[float]:
    """A flag of one number for all UAVs or one per UAV ("S" or "S,S,S,S"), each in [lo, hi];
    ValueError naming the flag."""
    try:
        values = [float(x) for x in text.split(",")]
    except ValueError:
        values = []
    if len(values) not in (1, n_uavs) or not all(lo <= v <= hi for v in values):
        raise ValueError(f"{flag} = {text!r}: give 1 or {n_uavs} (one per UAV) numbers in "
                         f"[{lo:g}, {hi:g}], separated by ','")
    return values * n_uavs if len(values) == 1 else values


def parse_rc_switches(items: list[str], n_uavs: int) -> dict[int, float]:
    """``--standin-rc-switch UAV@T_S`` (repeatable): {UAV (1-based): simulation time s}."""
    out = {}
    for item in items:
        uav, _, t = item.partition("@")
        try:
            i, t_s = int(uav), float(t)
        except ValueError:
            i, t_s = 0, math.nan
        if not (1 <= i <= n_uavs and 0.0 <= t_s < 1e6):
            raise ValueError(f"--standin-rc-switch = {item!r}: give UAV@SECONDS, UAV in 1..{n_uavs}"
                             ", the simulation time >= 0")
        out[i] = t_s
    return out


@dataclass(frozen=True)
class StandinBehaviour:
    """What a stand-in does, firmware-like by default (module docstring: each with its source).
    Times are the simulation clock since the stand-in booted (simulation time 0)."""

    start_landed: bool = True
    takeoff_m: float = 2.0  # its pad is this far below the mission altitude (start_landed)
    prearm_fail_s: float = 5.0  # its pre-arm checks fail this long
    arm_check_text: str | None = None  # an arm-time check that fails ("Arm: " + this)
    origin_after_s: float = 1.0  # no EKF origin (no local position) before
    boot_s: float = 0.0  # its time_boot_ms at simulation time 0, s
    disarm_delay_s: float = 10.0  # DISARM_DELAY / COM_DISARM_PRFLT (0: never)
    takeoff_speed_m_s: float = 1.0  # ArduPilot's take-off climb (WPNAV_SPEED_UP, slung load)
    spool_s: float = 0.5  # ArduPilot: NAV_TAKEOFF to off the ground (spool-up)
    guided_timeout_s: float = 3.0  # ArduPilot GUID_TIMEOUT
    offboard_loss_s: float = 1.0  # PX4 COM_OF_LOSS_T
    rc_switch_after_s: float | None = None  # a pilot's RC mode switch, after first flown
    old_mask_handling: bool = False  # ArduCopter 4.0: no velocity + acceleration mask

    def __post_init__(self) -> None:
        for name in ("takeoff_m", "prearm_fail_s", "origin_after_s", "disarm_delay_s",
                     "spool_s"):
            if not getattr(self, name) >= 0.0:
                raise ValueError(f"StandinBehaviour.{name} = {getattr(self, name)} must be >= 0")
        for name in ("takeoff_speed_m_s", "guided_timeout_s", "offboard_loss_s"):
            if not 0.0 < getattr(self, name) < math.inf:
                raise ValueError(f"StandinBehaviour.{name} = {getattr(self, name)} must be > 0")
        if not 0.0 <= self.boot_s < 4e6:  # time_boot_ms is 32 bits: 49 days
            raise ValueError(f"StandinBehaviour.boot_s = {self.boot_s} must be in [0, 4e6)")


class GuidedSub(Enum):
    """The ArduCopter GUIDED sub-modes a velocity-flown copter goes through (ModeGuided::SubMode)."""

    TAKEOFF = "take-off"
    VELACCEL = "velocity"


# what a stand-in sends before anyone asks (s between two; inf: not before asked): HEARTBEAT
# on the wall clock, the others on the simulation clock
DEFAULT_INTERVALS_S = {"HEARTBEAT": 1.0, "SYS_STATUS": 1.0, "EXTENDED_SYS_STATE": 1.0,
                       "GLOBAL_POSITION_INT": 1.0, "SYSTEM_TIME": 1.0,
                       "LOCAL_POSITION_NED": math.inf, "ATTITUDE_QUATERNION": math.inf}


class StreamRates:
    """Each stream's interval (s), as SET_MESSAGE_INTERVAL sets it (interval_us -1: off, 0: the
    default, else microseconds, at least ``min_interval_s``), and which are due at a time."""

    def __init__(self, min_interval_s: float) -> None:
        self.min_interval_s = min_interval_s
        self.interval_s = dict(DEFAULT_INTERVALS_S)
        self._next_s: dict[str, float] = dict.fromkeys(self.interval_s, -math.inf)

    def set_interval(self, msg_id: float, interval_us: float) -> int:
        cls = mavlink.mavlink_map.get(int(msg_id)) if math.isfinite(msg_id) else None
        name = None if cls is None else cls.msgname
        if name not in self.interval_s:
            return mavlink.MAV_RESULT_UNSUPPORTED
        if interval_us == -1:
            every = math.inf
        elif interval_us == 0:
            every = DEFAULT_INTERVALS_S[name]
        elif interval_us > 0 and math.isfinite(interval_us):
            every = max(interval_us * 1e-6, self.min_interval_s)
        else:
            return mavlink.MAV_RESULT_DENIED
        self.interval_s[name] = every
        self._next_s[name] = -math.inf
        return mavlink.MAV_RESULT_ACCEPTED

    def due(self, name: str, t_s: float) -> bool:
        """Whether ``name`` is due at t_s (then not again before its interval)."""
        every = self.interval_s[name]
        if not math.isfinite(every) or t_s < self._next_s[name]:
            return False
        # on the step grid: an interval of 2 steps is every second step, never drifting by one
        self._next_s[name] = max(self._next_s[name] + every, t_s + every - 1e-6)
        return True


@dataclass(frozen=True)
class StandinCommand:
    """What the stand-in's loops fly now: a velocity (NE, m/s) with its acceleration
    feed-forward (m/s^2), an altitude (m, up, the mission's frame) and a heading (rad)."""

    velocity_ne_m_s: np.ndarray
    accel_ne_m_s2: np.ndarray
    altitude_m: float
    yaw_rad: float = 0.0


ZERO2 = np.zeros(2)


@dataclass
class StandinCounts:
    """What a stand-in took and did, for the physics' stats."""

    setpoints: int = 0  # taken and flown on
    setpoints_ignored: int = 0  # not in its velocity mode, or a mask it drops
    setpoints_with_yaw: int = 0  # a heading commanded
    setpoints_after_rc_switch: int = 0
    # ... of them, those sent while it was out of its velocity mode (before a take-back)
    setpoints_switched_away: int = 0
    last_setpoint_switched_away_s: float | None = None
    back_in_velocity_mode_s: float | None = None  # a take-back after the switch: when
    first_flown_s: float | None = None  # when its onboard's setpoints first flew it
    rc_switched_at_s: float | None = None
    last_setpoint_s: float = -math.inf
    commands: dict[int, int] = field(default_factory=dict)  # MAV_CMD -> how many
    arm_refusals: int = 0
    mode_changes: int = 0
    auto_disarms: int = 0
    takeoffs: int = 0
    takeoffs_cancelled: int = 0


class StandinAutopilot:
    """One UAV's stand-in autopilot: modes, arming, take-off, failsafes (the loops are the
    physics'). ``t`` is always the simulation time (s)."""

    def __init__(self, flavour: Flavour | str, system_id: int,
                 ekf_offset_ned_m: tuple[float, float, float] = (0.0, 0.0, 0.0),
                 behaviour: StandinBehaviour | None = None, *, start_altitude_m: float = 10.0,
                 step_s: float = 0.01) -> None:
        self.flavour = Flavour(flavour)
        self.system_id = system_id
        self.b = behaviour or StandinBehaviour()
        # its EKF origin in the mission frame (m): its local positions are p - this
        self.ekf_offset_ned_m = np.asarray(ekf_offset_ned_m, dtype=float).reshape(3)
        self.rates = StreamRates(step_s)
        self.counts = StandinCounts()
        self.texts: list[tuple[int, str]] = []  # STATUSTEXT to send (severity, text)
        self.origin_asked = False  # a REQUEST_MESSAGE GPS_GLOBAL_ORIGIN to answer
        self.version_asked = False  # ... AUTOPILOT_VERSION
        self.landed = self.b.start_landed
        self.armed = not self.b.start_landed
        self.custom_mode = self._hold_mode
        # home, where it armed: its pad, or (started in the air) the pad it flew up from
        self.home_alt_m = start_altitude_m - (0.0 if self.b.start_landed else self.b.takeoff_m)
        self.alt_ref_m = start_altitude_m
        self.sub = GuidedSub.VELACCEL
        self.takeoff_at_s: float | None = None
        self.takeoff_target_m = start_altitude_m
        self.taken_off = not self.b.start_landed  # PX4: since arming
        self.armed_at_s = 0.0
        self._idle_since_s: float | None = None  # landed, armed and idle since
        self.rc_switched = False
        self._v = ZERO2
        self._a = ZERO2
        self._climb_m_s = 0.0
        self._setpoint_at_s = -math.inf  # arrival (simulation time) of the newest setpoint
        self._yaw_sp: float | None = None  # the newest setpoint's heading (None: not given)
        self.yaw_ref_rad: float | None = None  # the heading its loops hold (None: as it is)
        self._prearm_said_s = -math.inf

    # -- what it is -----------------------------------------------------------------------------
    @property
    def autopilot_type(self) -> int:
        return (mavlink.MAV_AUTOPILOT_ARDUPILOTMEGA if self.flavour is Flavour.ARDUPILOT
                else mavlink.MAV_AUTOPILOT_PX4)

    @property
    def base_mode(self) -> int:
        armed = mavlink.MAV_MODE_FLAG_SAFETY_ARMED if self.armed else 0
        return mavlink.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED | armed

    @property
    def custom_mode_now(self) -> int:
        return self.custom_mode

    @property
    def flight_sw_version(self) -> int:
        """AUTOPILOT_VERSION.flight_sw_version: major << 24 | minor << 16 | patch << 8 | 255."""
        key = ("ardupilot-old" if self.b.old_mask_handling else "ardupilot") \
            if self.flavour is Flavour.ARDUPILOT else "px4"
        major, minor, patch = VERSIONS[key]
        return (major << 24) | (minor << 16) | (patch << 8) | 255

    @property
    def streams_origin(self) -> bool:
        """PX4 streams GPS_GLOBAL_ORIGIN; ArduPilot sends it when asked."""
        return self.flavour is Flavour.PX4

    @property
    def _hold_mode(self) -> int:
        return (ARDUPILOT_LOITER if self.flavour is Flavour.ARDUPILOT
                else px4_custom_mode(PX4_MAIN_AUTO, PX4_SUB_AUTO_LOITER))

    @property
    def _velocity_mode(self) -> int:
        return (ARDUPILOT_GUIDED if self.flavour is Flavour.ARDUPILOT
                else px4_custom_mode(PX4_MAIN_OFFBOARD))

    @property
    def in_velocity_mode(self) -> bool:
        return self.custom_mode == self._velocity_mode

    def has_origin(self, t: float) -> bool:
        return t >= self.b.origin_after_s

    def prearm_ok(self, t: float) -> bool:
        return t >= self.b.prearm_fail_s and self.has_origin(t)

    def prearm_status(self, t: float) -> tuple[bool, bool]:
        """SYS_STATUS's MAV_SYS_STATUS_PREARM_CHECK: (enabled, healthy): healthy when armed or
        the checks pass."""
        return True, self.armed or self.prearm_ok(t)

    def boot_ms(self, t: float) -> int:
        """Its time_boot_ms at simulation time t."""
        return int(round((t + self.b.boot_s) * 1e3)) & 0xFFFFFFFF

    def sim_time_of(self, boot_ms: int) -> float:
        """The simulation time of one of its own time_boot_ms (a setpoint echoing a state's)."""
        return boot_ms * 1e-3 - self.b.boot_s

    def landed_state(self) -> int:
        if self.landed:
            return mavlink.MAV_LANDED_STATE_ON_GROUND
        if (self.flavour is Flavour.ARDUPILOT and self.in_velocity_mode
                and self.sub is GuidedSub.TAKEOFF and self.alt_ref_m < self.takeoff_target_m):
            return mavlink.MAV_LANDED_STATE_TAKEOFF
        return mavlink.MAV_LANDED_STATE_IN_AIR

    def flown_by_setpoints(self, t: float) -> bool:
        """Whether its onboard's setpoints fly it now (the lockstep clock then waits for them);
        otherwise it flies itself (on the ground, taking off, holding)."""
        if not (self.armed and self.in_velocity_mode):
            return False
        if self.flavour is Flavour.ARDUPILOT:
            return self.sub is GuidedSub.VELACCEL and not self.landed
        return t - self._setpoint_at_s <= self.b.offboard_loss_s

    # -- inputs ---------------------------------------------------------------------------------
    def setpoint(self, t: float, v_ne_m_s: np.ndarray, vz_m_s: float,
                 accel_ne_m_s2: np.ndarray | None = None, yaw_rad: float | None = None) -> bool:
        """A velocity setpoint (NED; a heading to hold or None) taken at t; returns whether it
        flies on it."""
        c = self.counts
        if self.rc_switched:
            c.setpoints_after_rc_switch += 1
            if not self.in_velocity_mode:
                c.setpoints_switched_away += 1
                c.last_setpoint_switched_away_s = t
        if self.flavour is Flavour.ARDUPILOT:
            if not self.in_velocity_mode:  # GCS_Mavlink: "exit if vehicle is not in Guided mode"
                c.setpoints_ignored += 1
                return False
            if accel_ne_m_s2 is not None and self.b.old_mask_handling:
                # ArduCopter 4.0: velocity + acceleration is no case it knows: stop
                c.setpoints_ignored += 1
                self._guided_init()
                return False
            if self.sub is GuidedSub.TAKEOFF:  # set_velaccel -> velaccel_control_start
                self.sub = GuidedSub.VELACCEL
                c.takeoffs_cancelled += int(self.landed)
        self._setpoint_at_s = t
        self._v = np.asarray(v_ne_m_s, dtype=float).copy()
        self._a = ZERO2 if accel_ne_m_s2 is None else np.asarray(accel_ne_m_s2, float).copy()
        self._climb_m_s = -float(vz_m_s)
        self._yaw_sp = None if yaw_rad is None or not math.isfinite(yaw_rad) else float(yaw_rad)
        c.setpoints_with_yaw += self._yaw_sp is not None
        c.setpoints += 1
        c.last_setpoint_s = t
        return True

    def _guided_init(self) -> None:
        """ModeGuided::init: the velocity controller with zero targets."""
        self.sub = GuidedSub.VELACCEL
        self._v, self._a, self._climb_m_s = ZERO2, ZERO2, 0.0

    def set_mode(self, t: float, custom_mode: int) -> int:
        """A mode change request (SET_MODE or DO_SET_MODE); returns the MAV_RESULT."""
        known = ({ARDUPILOT_GUIDED, ARDUPILOT_LOITER} if self.flavour is Flavour.ARDUPILOT else
                 {px4_custom_mode(PX4_MAIN_OFFBOARD), px4_custom_mode(PX4_MAIN_POSCTL),
                  px4_custom_mode(PX4_MAIN_AUTO, PX4_SUB_AUTO_LOITER)})
        if custom_mode not in known:
            return mavlink.MAV_RESULT_UNSUPPORTED
        if custom_mode == self.custom_mode:
            return mavlink.MAV_RESULT_ACCEPTED
        if custom_mode == self._velocity_mode:
            if self.flavour is Flavour.ARDUPILOT and not self.has_origin(t):
                self.say(mavlink.MAV_SEVERITY_WARNING, "Mode change to GUIDED failed: requires "
                         "position")
                return mavlink.MAV_RESULT_FAILED
            if self.flavour is Flavour.PX4 and not self._offboard_signal(t):
                self.say(mavlink.MAV_SEVERITY_CRITICAL, "Switching to Offboard is currently "
                         "not available")
                return mavlink.MAV_RESULT_TEMPORARILY_REJECTED
        self._enter_mode(custom_mode)
        if self.rc_switched and custom_mode == self._velocity_mode:
            self.counts.back_in_velocity_mode_s = t  # taken back after its pilot's switch
        return mavlink.MAV_RESULT_ACCEPTED

    def _enter_mode(self, custom_mode: int) -> None:
        self.custom_mode = custom_mode
        self.counts.mode_changes += 1
        if self.flavour is Flavour.ARDUPILOT and custom_mode == ARDUPILOT_GUIDED:
            self._guided_init()

    def _offboard_signal(self, t: float) -> bool:
        return t - self._setpoint_at_s < self.b.offboard_loss_s

    def command(self, t: float, command: int, params: tuple[float, ...],
                altitude_m: float) -> int:
        """A COMMAND_LONG (its MAV_CMD, its 7 parameters) at t, the vehicle at altitude_m (m up,
        the mission's frame); returns the MAV_RESULT (texts queued in ``texts``)."""
        c = self.counts
        c.commands[command] = c.commands.get(command, 0) + 1
        p = tuple(params) + (0.0,) * (7 - len(params))
        if command == mavlink.MAV_CMD_COMPONENT_ARM_DISARM:
            return self._arm(t, p) if p[0] > 0.5 else self._disarm(t, p)
        if command == mavlink.MAV_CMD_DO_SET_MODE:
            mode = int(p[1]) if self.flavour is Flavour.ARDUPILOT else px4_custom_mode(
                int(p[1]), int(p[2]))
            return self.set_mode(t, mode)
        if command == mavlink.MAV_CMD_NAV_TAKEOFF:
            return self._takeoff(t, p[6], altitude_m)
        if command == mavlink.MAV_CMD_SET_MESSAGE_INTERVAL:
            return self.rates.set_interval(p[0], p[1])
        if command == mavlink.MAV_CMD_REQUEST_MESSAGE:
            if p[0] == mavlink.MAVLINK_MSG_ID_GPS_GLOBAL_ORIGIN:
                self.origin_asked = self.has_origin(t)  # none yet: nothing to send
                return mavlink.MAV_RESULT_ACCEPTED
            if p[0] == mavlink.MAVLINK_MSG_ID_AUTOPILOT_VERSION:
                self.version_asked = True
                return mavlink.MAV_RESULT_ACCEPTED
        return mavlink.MAV_RESULT_UNSUPPORTED

    def _refuse_arm(self, text: str) -> int:
        self.counts.arm_refusals += 1
        self.say(mavlink.MAV_SEVERITY_CRITICAL, text)
        return (mavlink.MAV_RESULT_FAILED if self.flavour is Flavour.ARDUPILOT
                else mavlink.MAV_RESULT_TEMPORARILY_REJECTED)

    def _prearm_text(self, t: float) -> str:
        why = "Need Position Estimate" if not self.has_origin(t) else "Gyros inconsistent"
        return ("PreArm: " if self.flavour is Flavour.ARDUPILOT else "Preflight Fail: ") + why

    def _arm(self, t: float, p: tuple[float, ...]) -> int:
        if self.armed:
            return mavlink.MAV_RESULT_ACCEPTED
        forced = round(p[1]) == PX4_FORCE_MAGIC
        if not forced:
            if not self.prearm_ok(t):
                return self._refuse_arm(self._prearm_text(t))
            if self.b.arm_check_text:
                return self._refuse_arm("Arm: " + self.b.arm_check_text)
            if (self.flavour is Flavour.PX4 and self.in_velocity_mode
                    and not self._offboard_signal(t)):
                return self._refuse_arm("Arming denied: no offboard signal")
        self.armed, self.armed_at_s = True, t
        self.taken_off = not self.landed
        self.home_alt_m = self.alt_ref_m  # both set home where they arm
        self._idle_since_s = None
        self.say(mavlink.MAV_SEVERITY_INFO, "Arming motors" if self.flavour is Flavour.ARDUPILOT
                 else "Armed by external command")
        return mavlink.MAV_RESULT_ACCEPTED

    def _disarm(self, t: float, p: tuple[float, ...]) -> int:
        if not self.armed:
            return mavlink.MAV_RESULT_ACCEPTED
        if not self.landed and round(p[1]) != PX4_FORCE_MAGIC:  # not in the air, unforced
            self.say(mavlink.MAV_SEVERITY_CRITICAL, "Disarming denied: not landed")
            return (mavlink.MAV_RESULT_FAILED if self.flavour is Flavour.ARDUPILOT
                    else mavlink.MAV_RESULT_TEMPORARILY_REJECTED)
        self._disarmed("Disarming motors" if self.flavour is Flavour.ARDUPILOT
                       else "Disarmed by external command")
        return mavlink.MAV_RESULT_ACCEPTED

    def _disarmed(self, text: str) -> None:
        self.armed = False
        self.say(mavlink.MAV_SEVERITY_INFO, text)

    def _takeoff(self, t: float, alt_above_home_m: float, altitude_m: float) -> int:
        if self.flavour is Flavour.PX4:
            return mavlink.MAV_RESULT_UNSUPPORTED  # PX4's AUTO TAKEOFF is not modelled
        if not (self.armed and self.in_velocity_mode and self.landed):
            return mavlink.MAV_RESULT_FAILED  # not armed, not GUIDED, or "can't takeoff again"
        if not math.isfinite(alt_above_home_m) or alt_above_home_m <= altitude_m - self.home_alt_m:
            return mavlink.MAV_RESULT_FAILED  # "can't takeoff downwards"
        self.sub = GuidedSub.TAKEOFF
        self.takeoff_at_s = t
        self.takeoff_target_m = self.home_alt_m + alt_above_home_m
        self.counts.takeoffs += 1
        return mavlink.MAV_RESULT_ACCEPTED

    def say(self, severity: int, text: str) -> None:
        self.texts.append((severity, text[:50]))

    # -- what the loops fly ---------------------------------------------------------------------
    def step(self, t: float, dt: float, altitude_m: float,
             yaw_now_rad: float = 0.0) -> StandinCommand:
        """Its state machine at t (the vehicle at altitude_m, heading yaw_now_rad) and what its
        loops fly until t + dt."""
        b = self.b
        if self.yaw_ref_rad is None:
            self.yaw_ref_rad = yaw_now_rad
        c = self.counts
        if c.first_flown_s is None and self.flown_by_setpoints(t):
            c.first_flown_s = t
        if (b.rc_switch_after_s is not None and not self.rc_switched
                and c.first_flown_s is not None and t >= c.first_flown_s + b.rc_switch_after_s):
            self.rc_switched = True
            c.rc_switched_at_s = t
            self._enter_mode(ARDUPILOT_LOITER if self.flavour is Flavour.ARDUPILOT
                             else px4_custom_mode(PX4_MAIN_POSCTL))
        if (self.flavour is Flavour.PX4 and self.in_velocity_mode
                and not self._offboard_signal(t)):
            self._enter_mode(px4_custom_mode(PX4_MAIN_AUTO, PX4_SUB_AUTO_LOITER))  # failsafe
            self.say(mavlink.MAV_SEVERITY_CRITICAL, "Failsafe: offboard signal lost, Hold")
        if (self.flavour is Flavour.ARDUPILOT and not self.armed and not self.prearm_ok(t)
                and t - self._prearm_said_s >= PREARM_DISPLAY_S):
            self._prearm_said_s = t  # AP_Arming::update: the failing check, every 30 s
            self.say(mavlink.MAV_SEVERITY_CRITICAL, self._prearm_text(t))
        v, a, climb = ZERO2, ZERO2, 0.0
        fresh = t - self._setpoint_at_s <= (b.guided_timeout_s if self.flavour is
                                            Flavour.ARDUPILOT else b.offboard_loss_s)
        if self.armed and self.in_velocity_mode:
            if self.flavour is Flavour.ARDUPILOT and self.sub is GuidedSub.TAKEOFF:
                climb = self._takeoff_climb(t)
            elif fresh:
                if self.flavour is Flavour.PX4 and self.landed and self._climb_m_s > 0.0:
                    self.landed = False  # want_takeoff: a setpoint going up
                    self.taken_off = True
                if not self.landed:  # landed: ground handling, nothing moves
                    v, a, climb = self._v, self._a, self._climb_m_s
                    self._steer(v)
        self._auto_disarm(t)
        if self.landed:  # on its pad: nothing moves
            return StandinCommand(ZERO2, ZERO2, self.alt_ref_m, self.yaw_ref_rad)
        self.alt_ref_m += climb * dt
        if (self.flavour is Flavour.ARDUPILOT and self.sub is GuidedSub.TAKEOFF
                and self.alt_ref_m > self.takeoff_target_m - TAKEOFF_DONE_M):
            self.alt_ref_m = self.takeoff_target_m  # there (its take-off complete): it holds
        return StandinCommand(v, a, self.alt_ref_m, self.yaw_ref_rad)

    def _steer(self, v_ne_m_s: np.ndarray) -> None:
        """The heading flown on a setpoint: the one commanded; none commanded, ArduPilot turns
        the nose to the direction of travel (WP_YAW_BEHAVIOR's default, above 1 m/s), PX4 keeps
        the one it has."""
        if self._yaw_sp is not None:
            self.yaw_ref_rad = self._yaw_sp
        elif (self.flavour is Flavour.ARDUPILOT
              and math.hypot(v_ne_m_s[0], v_ne_m_s[1]) > LOOK_AHEAD_MIN_SPEED_M_S):
            self.yaw_ref_rad = math.atan2(v_ne_m_s[1], v_ne_m_s[0])

    def _takeoff_climb(self, t: float) -> float:
        """ArduPilot's take-off climb rate: off the ground after the spool-up, then up, slowing
        into the target altitude (its position controller's shaping: here 1 1/s of what is left,
        so that no step in the climb rate bounces the load)."""
        if self.landed:
            if t - self.takeoff_at_s < self.b.spool_s:
                return 0.0
            self.landed = False
        return min(self.b.takeoff_speed_m_s, TAKEOFF_SLOWING_1_S
                   * max(self.takeoff_target_m - self.alt_ref_m, 0.0))

    def _auto_disarm(self, t: float) -> None:
        b = self.b
        if not self.armed or b.disarm_delay_s <= 0.0:
            self._idle_since_s = None
            return
        if self.flavour is Flavour.PX4:
            if not self.taken_off and t - self.armed_at_s >= b.disarm_delay_s:
                self.counts.auto_disarms += 1
                self._disarmed("Disarmed by auto preflight disarming")
            return
        spooling = (self.sub is GuidedSub.TAKEOFF and self.in_velocity_mode
                    and self.takeoff_at_s is not None)
        if not self.landed or spooling:
            self._idle_since_s = None
            return
        if self._idle_since_s is None:
            self._idle_since_s = t
        elif t - self._idle_since_s >= b.disarm_delay_s:
            self.counts.auto_disarms += 1
            self._idle_since_s = None
            self._disarmed("Disarming motors")
