"""The panel: mission state, live numbers, wire tensions with their colour scale, small charts.

Text lines have fixed prefixes ("sim time", "mission state", "scene:") that the browser tests
read back from the page.
"""

from __future__ import annotations

import numpy as np
import viser

from common.mpc_status import MpcStatus
from web.frame import Frame, SceneInfo
from web.geometry import tension_colours, tension_scale_css, uav_colour

CHART_POINTS = 400


def _fmt(value: float | None, unit: str, digits: int = 2) -> str:
    return "–" if value is None or not np.isfinite(value) else f"{value:.{digits}f} {unit}"


def _decimate(n: int) -> np.ndarray:
    return np.unique(np.linspace(0, n - 1, min(n, CHART_POINTS)).astype(int))


def _css(rgb) -> str:
    return f"rgb({rgb[0]}, {rgb[1]}, {rgb[2]})"


class Panel:
    def __init__(self, server: viser.ViserServer, info: SceneInfo, *, source: str) -> None:
        gui = server.gui
        self.info = info
        gui.add_markdown(f"**{info.mission_name}** · {info.n_uavs} UAVs · {source}")
        self.state_md = gui.add_markdown("mission state: –")
        self.stats_md = gui.add_markdown("sim time –")
        with gui.add_folder("Wire tensions"):
            self.tension_html = gui.add_html("")
            scale = info.tension_scale_max_n
            gui.add_html(
                f'<div style="padding:0 0.75em 0.5em 0.75em;font-size:0.8em">'
                f'<div style="height:0.7em;border-radius:3px;background:{tension_scale_css()}">'
                f'</div><div style="display:flex;justify-content:space-between">'
                f'<span>0 N</span><span>{scale / 2:.2f}</span><span>{scale:.2f} N</span></div>'
                f'<div>grey: slack · limit {info.max_tension_n:g} N · static share '
                f'{info.static_tension_n:.2f} N</div></div>')
        with gui.add_folder("Charts"):
            self.e_plot = gui.add_uplot(
                (np.zeros(2), np.zeros(2)),
                ({"label": "t (s)"}, {"label": "E (m)", "stroke": "#d62728", "width": 1.5}),
                title="tracking error E(i)", scales={"x": {"time": False}}, aspect=2.2)
            if info.n_uavs <= 8:
                series = tuple({"label": f"{i}", "stroke": _css(uav_colour(i)), "width": 1.2}
                               for i in range(1, info.n_uavs + 1))
            else:
                series = tuple({"label": k, "stroke": c, "width": 1.2} for k, c in
                               (("min", "#1f77b4"), ("mean", "#2ca02c"), ("max", "#d62728")))
            self._per_wire = info.n_uavs <= 8
            self.t_plot = gui.add_uplot(
                tuple(np.zeros(2) for _ in range(len(series) + 1)),
                ({"label": "t (s)"}, *series), title="wire tensions (N)",
                scales={"x": {"time": False}}, aspect=2.2)
        self.scene_md = gui.add_markdown("scene: –")

    def render_text(self, frame: Frame, *, scene_summary: str, speed_label: str) -> None:
        detail = f" — {frame.mission_detail}" if frame.mission_detail else ""
        self.state_md.content = f"mission state: **{frame.mission_state}**{detail}"
        speed = "–" if frame.speed is None else f"x{frame.speed:.2f}"
        w20 = _fmt(frame.turbulence_w20_m_s, "m/s", 1)
        mpc = frame.mpc_status
        mpc_text = ("–" if not np.isfinite(mpc).any() else
                    ", ".join(f"{int(np.sum(mpc == s))} {s.name.lower()}" for s in MpcStatus))
        rows = [
            ("sim time", f"{frame.time_s:.2f} s"), (speed_label, speed),
            ("E", _fmt(frame.e_m, "m", 3)), ("E_mean", _fmt(frame.e_mean_m, "m", 3)),
            ("E_max", _fmt(frame.e_max_m, "m", 3)),
            ("min zone clearance", _fmt(frame.min_zone_clearance_m, "m")
             if self.info.zones else "no zones"),
            ("min UAV separation", _fmt(frame.min_uav_separation_m, "m")),
            ("turbulence W20", w20), ("MPC", mpc_text),
        ]
        if frame.processes_heard:  # liveness: a process silent for a heartbeat time-out
            rows.append(("processes", "lost: " + ", ".join(frame.lost_processes)
                         if frame.lost_processes else f"{frame.processes_heard} alive"))
        if frame.late_commands is not None:  # only a free-running physics counts them
            rows.append(("late motor commands", str(frame.late_commands)))
        self.stats_md.content = "\n".join(f"- {k} **{v}**" if k != "sim time"
                                          else f"- sim time {v}" for k, v in rows)
        self.scene_md.content = scene_summary
        t = frame.wire_tension_n
        rgb = tension_colours(t, self.info.tension_scale_max_n)
        cells = "".join(
            f'<span style="display:inline-block;min-width:4.2em;margin:1px 2px">'
            f'<span style="display:inline-block;width:0.7em;height:0.7em;border-radius:2px;'
            f'background:{_css(rgb[i])}"></span> {i + 1}: '
            f'{"–" if not np.isfinite(t[i]) else f"{t[i]:.2f}"}</span>'
            for i in range(len(t)))
        self.tension_html.content = f'<div style="padding:0 0.5em;font-size:0.8em">{cells}</div>'

    def render_charts(self, frame: Frame) -> None:
        h = frame.history
        if len(h.e_time_s) >= 2:
            k = _decimate(len(h.e_time_s))
            self.e_plot.data = (h.e_time_s[k], h.e_m[k])
        if len(h.time_s) >= 2:
            k = _decimate(len(h.time_s))
            ten = np.nan_to_num(h.wire_tension_n[k])
            if self._per_wire:
                ys = tuple(ten[:, i] for i in range(ten.shape[1]))
            else:
                ys = (ten.min(axis=1), ten.mean(axis=1), ten.max(axis=1))
            self.t_plot.data = (h.time_s[k], *ys)

