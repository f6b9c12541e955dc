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
from dataclasses import dataclass

import numpy as np
import viser

from web.control_access import ControlAccess
from web.frame import Frame, SceneInfo
from web.geometry import ned_to_enu
from web.panel import Panel
from web.scene import FleetScene

RATE_HZ = 25.0
TEXT_PERIOD_S = 0.2
SLOW_PERIOD_S = 0.5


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


class FleetView:
    def __init__(self, server: viser.ViserServer, info: SceneInfo, *, source: str,
                 speed_label: str = "speed (sim s per wall s)",
                 marker_scale: float = 3.0) -> None:
        self.server = server
        self.info = info
        self.speed_label = speed_label
        server.gui.configure_theme(control_width="medium", show_share_button=False)
        self.scene = FleetScene(server, info, marker_scale=marker_scale)
        self.panel = Panel(server, info, source=source)
        server.initial_camera.look_at = tuple(self.scene.look_at_enu)
        server.initial_camera.position = tuple(self.scene.look_at_enu
                                               + self.scene.camera_offset_enu)
        with server.gui.add_folder("View"):
            self.follow = server.gui.add_checkbox("Follow payload", False,
                                                  hint="keep the camera on the payload")
            scale = server.gui.add_slider("Marker scale", 1.0, 6.0, 0.5, marker_scale,
                                          hint="UAVs and payload drawn this many times their size")
        scale.on_update(lambda _: self.scene.set_marker_scale(scale.value))
        self._cam_ready: set[int] = set()
        self._follow_last: dict[int, np.ndarray] = {}
        server.on_client_connect(self._on_connect)
        server.on_client_disconnect(lambda c: self._cam_ready.discard(c.client_id))
        self._last_text = -np.inf
        self._last_slow = -np.inf
        self._slow_version = -1
        self.frame_times_s: deque[float] = deque(maxlen=500)  # render cost per tick
        self.ticks = 0
        self.control_md = None

    def _on_connect(self, client: viser.ClientHandle) -> None:
        client.camera.on_update(lambda cam: self._cam_ready.add(cam.client.client_id))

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
        self._paused = False
        self._sent_w20 = float(np.clip(initial_w20_m_s, 0.0, 15.0))
        self._client_controls: dict[int, _ClientControls] = {}
        self._controls_lock = threading.Lock()  # one folder context at a time (viser's rule)
        gui = self.server.gui
        with gui.add_folder("Disturb the formation") as folder:
            if not access.open:
                gui.add_markdown(f"controls: {access.describe()}")
            self.control_md = gui.add_markdown("physics: –")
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
            pause = gui.add_button("Resume" if self._paused else "Pause", disabled=not allowed,
                                   hint="stands the clock (not with --lockstep, as fast as "
                                        "possible)")
            w20 = gui.add_slider("Turbulence W20", 0.0, 15.0, 0.5, self._sent_w20,
                                 disabled=not allowed,
                                 hint="Von Karman W20 (m/s), sent as PARAM_SET TURB_W20")
            gust = gui.add_vector3("Gust NED (m/s)", (0.0, 4.0, 0.0), step=0.5,
                                   disabled=not allowed)
            gust_length = gui.add_number("Gust length (m)", 20.0, min=1.0, max=200.0,
                                         disabled=not allowed)
            gust_button = gui.add_button("Trigger gust", disabled=not allowed)
        self._client_controls[client.client_id] = _ClientControls(allowed, pause, w20)
        who = "with" if allowed else "without"
        print(f"[web] browser {client.client_id} connected {who} the controls", file=sys.stderr,
              flush=True)

        @pause.on_click
        def _(event) -> None:
            if not self._refused(event, "pause"):
                self._paused = not self._paused
                self._listener.set_paused(self._paused)
                for c in tuple(self._client_controls.values()):
                    c.pause.label = "Resume" if self._paused else "Pause"

        @w20.on_update
        def _(event) -> None:
            if self._refused(event, "turbulence"):
                return
            if w20.value != self._sent_w20:
                self._sent_w20 = w20.value
                self._listener.set_turbulence(w20.value)
                for cid, c in tuple(self._client_controls.items()):
                    if cid != client.client_id:
                        c.w20.value = w20.value

        @gust_button.on_click
        def _(event) -> None:
            if not self._refused(event, "gust"):
                self._listener.trigger_gust(gust.value, gust_length.value)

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
        with gui.add_folder("Replay"):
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
                self.panel.render_text(frame, scene_summary=self.scene.summary(),
                                       speed_label=self.speed_label)
                if self.control_md is not None and frame.control_text:
                    self.control_md.content = frame.control_text
            if self.follow.value and frame.payload_known:
                self._follow(ned_to_enu(frame.payload_position_ned_m))
            elif self._follow_last:
                self._follow_last.clear()
        self.frame_times_s.append(time.perf_counter() - start)
        self.ticks += 1

    def _follow(self, payload_enu: np.ndarray) -> None:
        for cid, client in self.server.get_clients().items():
            if cid not in self._cam_ready:
                continue
            cam = client.camera
            last = self._follow_last.get(cid)
            if last is not None:
                cam.position = cam.position + (payload_enu - last)  # look_at moves with it
            cam.look_at = payload_enu
            self._follow_last[cid] = payload_enu.copy()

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
