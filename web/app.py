"""The Viser app: scene + panel + controls, rendered from Frames at a fixed rate (no sockets).

``FleetView.run(next_frame)`` renders at ``rate_hz`` (25 Hz) whatever the telemetry rate: each
tick takes one Frame, moves the UAVs, payload and wires inside one ``server.atomic()`` batch,
rewrites the panel text at 5 Hz and the slow parts (paths, way-point buffers, charts) at most at
2 Hz and only when they changed. With M = 16 a tick sends about 2 M + 5 small messages.
"""

from __future__ import annotations

import sys
import threading
import time
from collections import deque
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
import viser

from web.camera import (
    FOV_RAD,
    bounding_sphere_enu,
    expected_formation_enu,
    framing_distance_m,
    framing_pose_enu,
    view_direction_enu,
)
from web.control_access import ControlAccess
from web.frame import Frame, SceneInfo
from web.geometry import ned_to_enu
from web.outcome import FINAL_STATES, Outcome, RunFolderWatch
from web.panel import ORDER_CONTROLS, ORDER_VIEW, Panel
from web.scene import FleetScene

RATE_HZ = 25.0
TEXT_PERIOD_S = 0.2
SLOW_PERIOD_S = 0.5
# A browser reports its camera some frames after the server moved it, and may report a move
# half applied (the new position, the old look-at): a reported position within POSE_TOL_M of
# one of the last FOLLOW_ECHO_N the follow camera sent (2 s at 25 Hz) is its echo. Adding the
# formation's step to a reported position, or taking the offset of every report, drifted the
# camera away from the formation (or into it) over a paper-obstacles flight.
POSE_TOL_M = 0.01
FOLLOW_ECHO_N = 50
CAMERA_SETTLE_S = 3.0  # a browser that never reports the view's fov is followed after this


@dataclass
class _Follow:
    """The follow camera of one browser: its offset from the formation's centre (m), and the
    positions it sent lately (their echoes are not the user's)."""

    offset_m: np.ndarray
    radius_m: float  # the formation's sphere it was framed for
    aspect: float  # the canvas it was framed for
    fov_rad: float  # the field of view it was framed for
    user_moved: bool = False  # the user orbited or zoomed since
    sent: deque = field(default_factory=lambda: deque(maxlen=FOLLOW_ECHO_N))


@dataclass(frozen=True)
class _ClientControls:
    """One browser's control widgets (viser handles) and whether it may use them."""

    allowed: bool
    pause: object
    w20: object


def websocket_path(server: viser.ViserServer, client_id: int) -> str | None:
    """The request path (with query) of a browser's websocket, where its token travels.

    Viser 1.1 keeps the connection in a private table; None if that ever changes (the browser
    test ``tests/web/test_web_control_token.py`` would then fail: nobody gets the controls).
    """
    try:
        return server._websock_server._live_connections[client_id].request.path
    except (AttributeError, KeyError):
        return None


def formation_points_enu(frame: Frame) -> np.ndarray:
    """(K, 3) the known UAVs and the payload of ``frame`` (what the camera frames)."""
    pts = ned_to_enu(frame.uav_position_ned_m[frame.uav_known])
    if frame.payload_known:
        pts = np.vstack([pts, ned_to_enu(frame.payload_position_ned_m)[None]])
    return pts


class FleetView:
    def __init__(self, server: viser.ViserServer, info: SceneInfo, *, source: str,
                 speed_label: str = "speed (sim s per wall s)",
                 marker_scale: float = 2.0, run_folder: Path | None = None,
                 live: bool = True) -> None:
        """``run_folder``: where the ground station writes the run (the page shows its outcome,
        the folder and the replay command at the end; None: not known to this view);
        ``live``: False for a replay."""
        self.server = server
        self.info = info
        self.speed_label = speed_label
        server.gui.configure_theme(control_width="medium", show_share_button=False)
        self.scene = FleetScene(server, info, marker_scale=marker_scale)
        self.panel = Panel(server, info, source=source)
        self.panel.dock(server)
        self.run_folder = RunFolderWatch(run_folder, live=live)
        # before any telemetry, the camera frames the formation where the mission starts it
        position, look_at = framing_pose_enu(expected_formation_enu(
            info.start_ne_m, info.directions_ne, info.start_l_m, info.altitude_m,
            info.wire_length_m))
        server.initial_camera.fov = FOV_RAD
        server.initial_camera.position = tuple(position)
        server.initial_camera.look_at = tuple(look_at)
        with server.gui.add_folder("View", order=ORDER_VIEW):
            self.follow = server.gui.add_checkbox(
                "Follow the formation", True,
                hint="keep the UAVs and the payload framed (turned on: zoom to them)")
            whole = server.gui.add_button("Show the whole mission",
                                          hint="the mission area from afar (stops following)")
            scale = server.gui.add_slider("Marker scale", 1.0, 6.0, 0.5, marker_scale,
                                          hint="UAVs and payload drawn this many times their size")
        scale.on_update(lambda _: self.scene.set_marker_scale(scale.value))
        whole.on_click(self._show_whole_mission)
        self._cam_ready: set[int] = set()  # browsers whose camera the view may move
        self._cam_first_report: dict[int, float] = {}
        self._follows: dict[int, _Follow] = {}  # per browser, while following
        server.on_client_connect(self._on_connect)
        server.on_client_disconnect(self._on_disconnect)
        self._last_text = -np.inf
        self._last_slow = -np.inf
        self._slow_version = -1
        self.frame_times_s: deque[float] = deque(maxlen=500)  # render cost per tick
        self.ticks = 0
        self.control_md = None
        self.mission_state = "–"  # the latest frame's, for the controls' refusals
        self.outcome: Outcome | None = None

    def _show_whole_mission(self, event) -> None:
        self.follow.value = False
        if event.client is not None:
            cam = event.client.camera
            cam.position = tuple(self.scene.look_at_enu + self.scene.camera_offset_enu)
            cam.look_at = tuple(self.scene.look_at_enu)

    def _on_connect(self, client: viser.ClientHandle) -> None:
        client.camera.on_update(self._on_camera)

    def _on_disconnect(self, client: viser.ClientHandle) -> None:
        self._cam_ready.discard(client.client_id)
        self._cam_first_report.pop(client.client_id, None)
        self._follows.pop(client.client_id, None)

    def _on_camera(self, cam: viser.CameraHandle) -> None:
        """A browser's camera report: one the follow camera sent (late, or half applied), or
        the user's own orbit or zoom, whose offset the follow camera keeps from then on."""
        cid = cam.client.client_id
        if cid not in self._cam_ready:
            # the browser's first reports come before it has taken the initial camera (its own
            # fov, pose): following from them, that pose arriving later looked like the user's
            first = self._cam_first_report.setdefault(cid, time.monotonic())
            if abs(cam.fov - FOV_RAD) < 0.01 or time.monotonic() - first > CAMERA_SETTLE_S:
                self._cam_ready.add(cid)
            return
        follow = self._follows.get(cid)
        if follow is None:
            return
        position = np.asarray(cam.position)
        if not any(np.allclose(position, p, atol=POSE_TOL_M) for p in tuple(follow.sent)):
            follow.offset_m = position - np.asarray(cam.look_at)
            follow.user_moved = True
        elif not follow.user_moved and (abs(cam.aspect - follow.aspect) > 0.02
                                        or abs(cam.fov - follow.fov_rad) > 0.01):
            # the canvas changed (the panels docked, the view's fov came after the first
            # report): framed anew
            follow.aspect, follow.fov_rad = cam.aspect, cam.fov
            follow.offset_m = framing_distance_m(follow.radius_m, cam.fov, cam.aspect) \
                * view_direction_enu()

    # -- controls ---------------------------------------------------------------------------
    def add_live_controls(self, listener, *, initial_w20_m_s: float,
                          access: ControlAccess | None = None) -> None:
        """Pause/resume, turbulence W20 and gust, sent to the physics through ``listener``.

        Each browser gets its own widgets when it connects, enabled only if ``access`` allows
        its websocket (``web.control_access``); every handler checks again, so a click forged
        past a greyed-out widget changes nothing either.
        """
        access = access or ControlAccess(open=True)
        self._access = access
        self._listener = listener
        self._seen_pause_wanted = False  # the model's, when the buttons were last labelled
        self._sent_w20 = float(np.clip(initial_w20_m_s, 0.0, 15.0))
        self._client_controls: dict[int, _ClientControls] = {}
        self._controls_lock = threading.Lock()  # one folder context at a time (viser's rule)
        gui = self.server.gui
        with gui.add_folder("Disturb the formation", order=ORDER_CONTROLS) as folder:
            if not access.open:
                gui.add_markdown(f"controls: {access.describe()}", order=0.0)
            # under the Pause button, above the slider: the slider's value tooltip covers
            # this line while it is dragged, not the button
            self.control_md = gui.add_markdown("physics: –", order=2.0)
        self._controls_folder = folder
        self.server.on_client_connect(self._add_client_controls)
        self.server.on_client_disconnect(
            lambda c: self._client_controls.pop(c.client_id, None))
        listener.request_turbulence()

    def _allowed(self, client: viser.ClientHandle | None) -> bool:
        return client is not None and client.client_id in self._client_controls \
            and self._client_controls[client.client_id].allowed

    def _add_client_controls(self, client: viser.ClientHandle) -> None:
        allowed = self._access.allows(websocket_path(self.server, client.client_id))
        with self._controls_lock, self._controls_folder:
            gui = client.gui
            paused = self._listener.state.pause_wanted
            pause = gui.add_button("Resume" if paused else "Pause", disabled=not allowed,
                                   order=1.0, hint="stands the clock (not with --lockstep, as "
                                                   "fast as possible)")
            w20 = gui.add_slider("Turbulence W20", 0.0, 15.0, 0.5, self._sent_w20,
                                 disabled=not allowed, order=3.0,
                                 hint="Von Karman W20 (m/s), sent as PARAM_SET TURB_W20")
            gust = gui.add_vector3("Gust NED (m/s)", (0.0, 4.0, 0.0), step=0.5,
                                   disabled=not allowed, order=4.0)
            gust_length = gui.add_number("Gust length (m)", 20.0, min=1.0, max=200.0,
                                         disabled=not allowed, order=5.0)
            gust_button = gui.add_button("Trigger gust", disabled=not allowed, order=6.0)
        self._client_controls[client.client_id] = _ClientControls(allowed, pause, w20)
        who = "with" if allowed else "without"
        print(f"[web] browser {client.client_id} connected {who} the controls", file=sys.stderr,
              flush=True)

        @pause.on_click
        def _(event) -> None:
            if not self._refused(event, "pause") and not self._over("pause"):
                wanted = not self._listener.state.pause_wanted
                self._listener.set_paused(wanted)
                self._label_pause(wanted)

        @w20.on_update
        def _(event) -> None:
            if self._refused(event, "turbulence") or self._over("turbulence"):
                return
            if w20.value != self._sent_w20:
                self._sent_w20 = w20.value
                self._listener.set_turbulence(w20.value)
                for cid, c in tuple(self._client_controls.items()):
                    if cid != client.client_id:
                        c.w20.value = w20.value

        @gust_button.on_click
        def _(event) -> None:
            if not self._refused(event, "gust") and not self._over("gust"):
                self._listener.trigger_gust(gust.value, gust_length.value)

    def _label_pause(self, paused: bool) -> None:
        for c in tuple(self._client_controls.values()):
            c.pause.label = "Resume" if paused else "Pause"

    def _over(self, what: str) -> bool:
        """Refuse a control once the flight is over (the page says why; nothing is sent)."""
        state = self.mission_state
        if state not in FINAL_STATES:
            return False
        self._listener.state.note_control(
            f"{what} refused: the flight is over ({state}), there is nothing left to "
            f"{'pause' if what == 'pause' else 'disturb'}")
        print(f"[web] refused {what}: the flight is over ({state})", file=sys.stderr,
              flush=True)
        return True

    def _refused(self, event, what: str) -> bool:
        if self._allowed(event.client):
            return False
        cid = None if event.client is None else event.client.client_id
        print(f"[web] refused {what} from browser {cid}: no control token", file=sys.stderr,
              flush=True)
        return True

    def add_replay_controls(self, t0_s: float, t1_s: float, on_time: Callable[[float], None],
                            *, step_s: float = 0.1) -> viser.GuiInputHandle:
        """A time slider (starting at the final frame) and a play checkbox."""
        gui = self.server.gui
        with gui.add_folder("Replay", order=ORDER_CONTROLS):
            slider = gui.add_slider("Time (s)", float(t0_s), float(t1_s), step_s, float(t1_s))
            self.play = gui.add_checkbox("Play", False, hint="advance at real time, loop")

        @slider.on_update
        def _(event) -> None:
            if event.client is not None:  # a user moved it (not the player following time)
                on_time(slider.value)

        return slider

    # -- rendering --------------------------------------------------------------------------
    def render(self, frame: Frame, *, force_slow: bool = False) -> None:
        now = time.monotonic()
        start = time.perf_counter()
        with self.server.atomic():
            self.scene.render_fast(frame)
            changed = frame.version != self._slow_version
            if force_slow or (changed and now - self._last_slow >= SLOW_PERIOD_S):
                self._last_slow = now
                self._slow_version = frame.version
                self.scene.render_slow(frame)
                self.panel.render_charts(frame)
            if force_slow or now - self._last_text >= TEXT_PERIOD_S:
                self._last_text = now
                self.mission_state = frame.mission_state
                self.outcome = self.run_folder.outcome(frame.mission_state,
                                                       frame.mission_detail)
                self.panel.render_text(frame, scene_summary=self.scene.summary(),
                                       speed_label=self.speed_label, outcome=self.outcome)
                if self.control_md is not None:
                    if frame.control_text:
                        self.control_md.content = frame.control_text
                    if frame.pause_wanted != self._seen_pause_wanted:
                        # a click, or the physics refused one: the buttons say what is next
                        self._seen_pause_wanted = frame.pause_wanted
                        self._label_pause(frame.pause_wanted)
            # framed once the whole formation is known (its first telemetry comes UAV by UAV:
            # framing two of four would leave the camera too close for the whole)
            if self.follow.value and frame.payload_known and frame.uav_known.all():
                self._follow(formation_points_enu(frame))
            elif self._follows:
                self._follows.clear()
        self.frame_times_s.append(time.perf_counter() - start)
        self.ticks += 1

    def render_last(self, frame: Frame, *, send_s: float = 0.3) -> None:
        """One last redraw as the view stops, the outcome read afresh from the run folder: a
        browser whose server is gone keeps showing (dimmed) what it was sent last."""
        self.run_folder.look_now()
        self.render(frame, force_slow=True)
        self.server.flush()
        time.sleep(send_s)  # viser's flush only wakes its sender; give it the time to send

    def _follow(self, points_enu: np.ndarray) -> None:
        """Keep each browser's camera on the formation: the first time (just turned on, a new
        browser) at the distance that frames it, then at the same offset from it, which only
        the user changes (orbit, zoom: ``_on_camera``)."""
        centre, radius = bounding_sphere_enu(points_enu)
        for cid, client in self.server.get_clients().items():
            if cid not in self._cam_ready:
                continue
            cam = client.camera
            follow = self._follows.get(cid)
            if follow is None:
                d = framing_distance_m(radius, cam.fov, cam.aspect)
                follow = self._follows[cid] = _Follow(d * view_direction_enu(), radius,
                                                      cam.aspect, cam.fov)
                print(f"[web] browser {cid}: the camera frames the formation (radius "
                      f"{radius:.1f} m) from {d:.1f} m (fov {np.degrees(cam.fov):.0f} deg, "
                      f"aspect {cam.aspect:.2f})", file=sys.stderr, flush=True)
            position = centre + follow.offset_m
            follow.sent.append(position)
            cam.position = position
            cam.look_at = centre

    def run(self, next_frame: Callable[[], Frame], *, stop: threading.Event,
            rate_hz: float = RATE_HZ) -> None:
        """Render ``next_frame()`` at a fixed rate until ``stop`` is set."""
        period = 1.0 / rate_hz
        deadline = time.monotonic()
        while not stop.is_set():
            self.render(next_frame())
            deadline += period
            delay = deadline - time.monotonic()
            if delay < -period:  # fell behind (a slow tick): drop ticks, never queue them
                deadline = time.monotonic()
            elif delay > 0:
                stop.wait(delay)
