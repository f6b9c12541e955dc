"""The live model: MAVLink messages in (``feed``), Frames out (``snapshot``). No sockets.

``feed`` runs on the listener thread at the telemetry rate, ``snapshot`` on the render thread
at the frame rate; one lock guards both. What is read from which message (each decoded into
its event by mavlink_fleet.events, which drops anything else):

    i.1      LOCAL_POSITION_NED, ATTITUDE_QUATERNION     UAV i position, attitude
    100.1    LOCAL_POSITION_NED                          payload; closes one telemetry instant
    100.1    NAMED_VALUE_FLOAT tens<i>, turb_w20         wire tensions, turbulence W20
             (free-running: late_cmds)                   late motor commands so far
    100.1    PARAM_VALUE TURB_W20, COMMAND_ACK           answers to the view's controls
    i.191    NAMED_VALUE_FLOAT mpc_stat                  MPC status of UAV i
    i.191    DEBUG_FLOAT_ARRAY mpc_nom                   MPC nominal prediction of UAV i
    250.190  SET_POSITION_TARGET_LOCAL_NED (way-point)   UAV way-points by target time
    250.190  STATUSTEXT "mission: <state>[: reason]"     mission state

The payload reference for a target time is recovered from the M UAV way-points of that time by
inverting (9) (``SceneInfo.payload_reference``); E(i) of (27) is the payload's planar distance
from it at the outer instants t0 + i Delta t. Clearances and separations use the same functions
as the run metrics (groundstation.metrics).
"""

from __future__ import annotations

import threading
import time
from collections import deque

import numpy as np

from groundstation.metrics import Zone, min_pair_distance_m, zone_clearances_m
from mavlink_fleet import contract, events
from mavlink_fleet.contract import mavlink
from mavlink_fleet.liveness import Liveness
from web.frame import Frame, History, SceneInfo

TRAIL_PERIOD_S = 0.1  # the trail and the charts keep one sample per this much sim time
TRAIL_MAX = 6000
SLOW_REBUILD_S = 0.25  # the paths, buffers and chart series are rebuilt at most this often


class LiveState:
    def __init__(self, info: SceneInfo, *, clock=time.monotonic) -> None:
        self.info = info
        self._clock = clock
        m = info.n_uavs
        self._lock = threading.Lock()
        self._uav_pos = np.full((m, 3), np.nan)
        self._uav_quat = np.tile([1.0, 0.0, 0.0, 0.0], (m, 1))
        self._payload = np.full(3, np.nan)
        self._tension = np.full(m, np.nan)
        self._mpc = np.full(m, np.nan)
        self._pred: list[np.ndarray] = [np.zeros((0, 2)) for _ in range(m)]
        self._time_s = 0.0
        self._state, self._detail = "no ground station yet", ""
        self._w20: float | None = None
        self._control = ""
        # pause: what the view last asked the physics for, and what the physics acknowledged
        self._pause_wanted = False
        self._paused = False
        self._zones = [Zone(tuple(z.centre_ne_m), z.radius_m) for z in info.zones]
        # way-points: target time (ms) -> (M, 2), NaN until that UAV's arrives
        self._wp: dict[int, np.ndarray] = {}
        self._wp_per_uav: list[deque[tuple[int, np.ndarray]]] = [
            deque(maxlen=info.horizon_n) for _ in range(m)]
        self._ref: dict[int, tuple[np.ndarray, float]] = {}
        self._e: dict[int, float] = {}
        self._e_sum, self._e_max = 0.0, None
        self._min_clear: float | None = None
        self._min_sep: float | None = None
        self._trail: list[np.ndarray] = []
        self._hist_t: list[float] = []
        self._hist_tension: list[np.ndarray] = []
        self._last_trail_t = -np.inf
        self._speed_samples: deque[tuple[float, float]] = deque(maxlen=400)
        self._late: int | None = None  # free-running physics: late motor commands so far
        self._liveness = Liveness(info.heartbeat_timeout_s)  # the fleet's processes
        self._version = 0
        self._cache_version = -1
        self._cache_built = -np.inf
        self._cache: dict[str, np.ndarray] = {}
        self.messages = 0

    # -- in ---------------------------------------------------------------------------------
    def feed(self, msg) -> None:
        """Take one MAVLink message (any message: what the view does not use is ignored)."""
        event = events.decode(msg, self.info.n_uavs)
        with self._lock:
            self.messages += 1
            if isinstance(event, events.Heartbeat):
                self._liveness.heard(_process_name(event), self._clock())
            match event:
                case events.PayloadPosition(time_ms=t_ms, position_ned_m=p):
                    self._on_payload(t_ms, np.array(p, dtype=float))
                case events.VehiclePosition(uav=i, position_ned_m=p):
                    self._uav_pos[i - 1] = p
                case events.VehicleAttitude(uav=i, quat_wxyz=q):
                    self._uav_quat[i - 1] = q
                case events.WireTension(wire=i, tension_n=value):
                    self._tension[i - 1] = value
                case events.Turbulence(w20_m_s=w20):
                    self._w20 = w20
                case events.LateCommands(count=count):
                    self._late = count
                case events.MpcStatusReport(uav=i, status=status):
                    self._mpc[i - 1] = float(status)
                case events.MpcPrediction(uav=i, nominal_ne_m=pts):
                    self._pred[i - 1] = np.array(pts, dtype=float).reshape(-1, 2)
                    self._version += 1
                case events.WaypointSent(uav=i, target_time_ms=t_ms, ne_m=ne):
                    self._on_waypoint(i - 1, t_ms, np.array(ne))
                case events.MissionStatus(state=state, detail=detail):
                    self._state, self._detail = state, detail
                case events.ParamValue(param_id=contract.PARAM_TURBULENCE, value=w20):
                    self._w20 = w20
                    self._control = f"physics: turbulence W20 = {self._w20:g} m/s"
                case events.CommandAck(system=contract.SYS_PAYLOAD, command=command,
                                       result=result):
                    self._control = _ack_text(command, result)
                    if command == mavlink.MAV_CMD_DO_PAUSE_CONTINUE:
                        if result == mavlink.MAV_RESULT_ACCEPTED:
                            self._paused = self._pause_wanted
                        else:  # refused: the clock is as it was
                            self._pause_wanted = self._paused

    # -- what the view itself did -------------------------------------------------------------
    @property
    def pause_wanted(self) -> bool:
        """Whether the view's last pause request asked for a standing clock."""
        with self._lock:
            return self._pause_wanted

    def note_pause_request(self, paused: bool) -> None:
        """The view asked the physics to pause (True) or resume (False)."""
        with self._lock:
            self._pause_wanted = paused

    def note_control(self, text: str) -> None:
        """The answer the panel shows to a control (a refusal of the view itself)."""
        with self._lock:
            self._control = text

    def _on_waypoint(self, i: int, t_ms: int, ne: np.ndarray) -> None:
        row = self._wp.get(t_ms)
        if row is None:
            row = self._wp[t_ms] = np.full((self.info.n_uavs, 2), np.nan)
        if np.isfinite(row[i]).all():
            return  # the ground station repeats the preloaded buffer until the UAVs start
        row[i] = ne
        buf = self._wp_per_uav[i]
        buf.append((t_ms, ne))
        if len(buf) > 1 and buf[-2][0] > t_ms:  # out of order (UDP): keep them sorted
            self._wp_per_uav[i] = deque(sorted(buf, key=lambda x: x[0]), maxlen=buf.maxlen)
        if np.isfinite(row).all():
            self._ref[t_ms] = self.info.payload_reference(row)
        self._version += 1

    def _on_payload(self, t_ms: int, p: np.ndarray) -> None:
        t = t_ms * 1e-3
        self._payload = p
        self._time_s = max(self._time_s, t)
        now = self._clock()
        if not self._speed_samples or now - self._speed_samples[-1][0] >= 0.05:
            self._speed_samples.append((now, self._time_s))
        dt_ms = int(round(self.info.dt_s * 1e3))
        if t_ms % dt_ms == 0 and t_ms in self._ref and t_ms not in self._e:
            e = float(np.linalg.norm(p[:2] - self._ref[t_ms][0]))
            self._e[t_ms] = e
            self._e_sum += e
            self._e_max = e if self._e_max is None else max(self._e_max, e)
            self._version += 1
        pos = self._uav_pos
        if np.isfinite(pos).all():  # the UAVs of this instant came just before the payload
            if self._zones:
                c = float(zone_clearances_m(pos[None, :, :2], self._zones,
                                            self.info.uav_radius_m).min())
                self._min_clear = c if self._min_clear is None else min(self._min_clear, c)
            if self.info.n_uavs > 1:
                s = float(min_pair_distance_m(pos[None])[0])
                self._min_sep = s if self._min_sep is None else min(self._min_sep, s)
        if t - self._last_trail_t >= TRAIL_PERIOD_S - 1e-9:
            self._last_trail_t = t
            self._trail.append(p.copy())
            self._hist_t.append(t)
            self._hist_tension.append(self._tension.copy())
            if len(self._trail) > TRAIL_MAX:  # keep the whole flight at half the density
                self._trail = self._trail[::2]
                self._hist_t = self._hist_t[::2]
                self._hist_tension = self._hist_tension[::2]
            self._version += 1

    # -- out --------------------------------------------------------------------------------
    def _lost_now(self) -> tuple[str, ...]:
        """The processes heard once and silent for longer than a heartbeat time-out now."""
        self._liveness.changes(self._clock())
        return tuple(sorted(self._liveness.lost))

    def _heard_count(self) -> int:
        return self._liveness.heard_count

    def _speed(self) -> float | None:
        """Simulated seconds per wall second over the last 3 s of wall time (0 when the
        telemetry stopped, None before there is enough of it)."""
        s = self._speed_samples
        if not s:
            return None
        now = self._clock()
        recent = [(w, t) for w, t in s if now - w <= 3.0]
        if len(recent) < 2:
            return 0.0 if now - s[-1][0] > 3.0 else None
        (w0, t0), (w1, t1) = recent[0], recent[-1]
        if w1 - w0 < 0.5:
            return None
        return (t1 - t0) / (now - w0) if now - w1 > 0.5 else (t1 - t0) / (w1 - w0)

    def _slow_parts(self) -> dict[str, np.ndarray]:
        now = self._clock()
        if self._cache_version == self._version or (self._cache and
                                                     now - self._cache_built < SLOW_REBUILD_S):
            return self._cache
        self._cache_built = now
        info = self.info
        n = info.horizon_n
        wps = np.full((info.n_uavs, n, 2), np.nan)
        for i, buf in enumerate(self._wp_per_uav):
            for j, (_, ne) in enumerate(buf):
                wps[i, j] = ne
        ref_keys = sorted(self._ref)
        ref = np.array([[*self._ref[k][0], info.payload_down_m(self._ref[k][1])]
                        for k in ref_keys]).reshape(-1, 3)
        e_keys = sorted(self._e)
        k = max((len(p) for p in self._pred), default=0)
        pred = np.full((info.n_uavs, k, 2), np.nan)
        for i, p in enumerate(self._pred):
            pred[i, :len(p)] = p
        self._cache = {
            "prediction": pred,
            "waypoints": wps, "reference": ref,
            "trail": np.array(self._trail).reshape(-1, 3),
            "hist_t": np.array(self._hist_t),
            "hist_tension": np.array(self._hist_tension).reshape(-1, info.n_uavs),
            "e_t": np.array(e_keys, dtype=float) * 1e-3,
            "e": np.array([self._e[k] for k in e_keys]),
        }
        self._cache_version = self._version
        return self._cache

    def snapshot(self) -> Frame:
        with self._lock:
            slow = self._slow_parts()
            n_e = len(self._e)
            last_e = self._e[max(self._e)] if n_e else None
            return Frame(
                time_s=self._time_s, uav_position_ned_m=self._uav_pos.copy(),
                uav_quat_wxyz=self._uav_quat.copy(), payload_position_ned_m=self._payload.copy(),
                wire_tension_n=self._tension.copy(), mission_state=self._state,
                mission_detail=self._detail, speed=self._speed(),
                turbulence_w20_m_s=self._w20, e_m=last_e,
                e_mean_m=self._e_sum / n_e if n_e else None, e_max_m=self._e_max,
                min_zone_clearance_m=self._min_clear, min_uav_separation_m=self._min_sep,
                mpc_status=self._mpc.copy(), waypoints_ne_m=slow["waypoints"],
                reference_ned_m=slow["reference"], trail_ned_m=slow["trail"],
                history=History(slow["hist_t"], slow["hist_tension"], slow["e_t"], slow["e"]),
                control_text=self._control, version=self._cache_version,
                mpc_prediction_ne_m=slow["prediction"], late_commands=self._late,
                lost_processes=self._lost_now(), processes_heard=self._heard_count(),
                paused=self._paused, pause_wanted=self._pause_wanted)


def _process_name(beat: events.Heartbeat) -> str:
    """The fleet process a HEARTBEAT stands for (the physics speaks for the vehicles, i.1)."""
    if beat.system == contract.SYS_GCS:
        return "ground station"
    if beat.component == contract.COMP_ONBOARD:
        return f"onboard {beat.system}"
    return "physics"


def _ack_text(command: int, result: int) -> str:
    what = {contract.CMD_TRIGGER_GUST: "gust", mavlink.MAV_CMD_DO_PAUSE_CONTINUE: "pause/resume"}
    res = {mavlink.MAV_RESULT_ACCEPTED: "accepted", mavlink.MAV_RESULT_DENIED: "denied",
           mavlink.MAV_RESULT_UNSUPPORTED: "unsupported (--lockstep runs as fast as possible)"}
    return f"physics: {what.get(command, f'command {command}')} {res.get(result, result)}"
