"""The Viser app: scene + panel + controls, rendered from Frames at a fixed rate (no sockets).

``FleetView.run(next_frame)`` renders at ``rate_hz`` (25 Hz) whatever the telemetry rate: each
tick takes one Frame, moves the UAVs, payload and wires inside one ``server.atomic()`` batch,
rewrites the panel text at 5 Hz and the slow parts (paths, way-point buffers, charts) at most at
2 Hz and only when they changed. With M = 16 a tick sends about 2 M + 5 small messages.
"""

from __future__ import annotations

import threading
import time
from collections import deque
from collections.abc import Callable

import numpy as np
import viser

from web.frame import Frame, SceneInfo
from web.geometry import ned_to_enu
from web.panel import Panel
from web.scene import FleetScene

RATE_HZ = 25.0
TEXT_PERIOD_S = 0.2
SLOW_PERIOD_S = 0.5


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
    def add_live_controls(self, listener, *, initial_w20_m_s: float) -> None:
        """Pause/resume, turbulence W20 and gust, sent to the physics through ``listener``."""
        gui = self.server.gui
        with gui.add_folder("Disturb the formation"):
            self.pause_button = gui.add_button("Pause", hint="stands the clock (not with --lockstep, as fast as possible)")
            self.w20 = gui.add_slider("Turbulence W20", 0.0, 15.0, 0.5,
                                      float(np.clip(initial_w20_m_s, 0.0, 15.0)),
                                      hint="Von Karman W20 (m/s), sent as PARAM_SET TURB_W20")
            self.gust = gui.add_vector3("Gust NED (m/s)", (0.0, 4.0, 0.0), step=0.5)
            self.gust_length = gui.add_number("Gust length (m)", 20.0, min=1.0, max=200.0)
            self.gust_button = gui.add_button("Trigger gust")
            self.control_md = gui.add_markdown("physics: –")
        self._paused = False
        self._sent_w20 = self.w20.value

        @self.pause_button.on_click
        def _(_event) -> None:
            self._paused = not self._paused
            listener.set_paused(self._paused)
            self.pause_button.label = "Resume" if self._paused else "Pause"

        @self.w20.on_update
        def _(_event) -> None:
            if self.w20.value != self._sent_w20:
                self._sent_w20 = self.w20.value
                listener.set_turbulence(self.w20.value)

        @self.gust_button.on_click
        def _(_event) -> None:
            listener.trigger_gust(self.gust.value, self.gust_length.value)

        listener.request_turbulence()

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
