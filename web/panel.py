"""The panels: on the right the mission state, the time, (at the end) the outcome, then the
controls (added by web.app) and the live numbers; on the left the legend and the charts.

At 1600 x 1000 the right panel's first screen holds the state, the time and the controls: they
come first (``ORDER_*``), the numbers after. Text lines have fixed prefixes ("sim time",
"mission state", "scene:") that the browser tests read back from the page.
"""

from __future__ import annotations

import re
from html import escape

import numpy as np
import viser

from common.mpc_status import MpcStatus
from web.frame import Frame, SceneInfo
from web.geometry import tension_colours, uav_colour
from web.legend import legend_html
from web.outcome import Outcome

CHART_POINTS = 400
# display order in the right panel (viser sorts by it): state first, then the controls
ORDER_STATUS = 0.0
ORDER_CONTROLS = 10.0
ORDER_VIEW = 20.0
ORDER_NUMBERS = 30.0
RIGHT_WIDTH_PX = 370
LEFT_WIDTH_PX = 290
# a chart's top padding (px): room for the top tick label, which uPlot otherwise clips
CHART_PADDING = (12, 16, 0, 0)
_OUTCOME_STYLE = {"completed": ("#2f9e44", "#ebfbee"), "failed": ("#e03131", "#fff5f5")}
_GOING_ON = ("waiting", "flying", "returning", "landing", "no ground station yet")


def _fmt(value: float | None, unit: str, digits: int = 2) -> str:
    return "–" if value is None or not np.isfinite(value) else f"{value:.{digits}f} {unit}"


def _decimate(n: int) -> np.ndarray:
    return np.unique(np.linspace(0, n - 1, min(n, CHART_POINTS)).astype(int))


def _css(rgb) -> str:
    return f"rgb({rgb[0]}, {rgb[1]}, {rgb[2]})"


def md_text(text: str) -> str:
    """Plain text for markdown (a reason naming d_UAV stays d_UAV, not an emphasis)."""
    return re.sub(r"([\\`*_\[\]<>#~|])", r"\\\1", text)


def state_line(frame: Frame, outcome: Outcome | None) -> str:
    """The panel's "mission state: ..." line (markdown)."""
    state = frame.mission_state
    if outcome is not None:
        why = f" — {md_text(outcome.reason)}" if outcome.reason else ""
        return f"mission state: **{outcome.state}**{why}"
    if frame.paused and state in _GOING_ON:
        return (f"mission state: **paused** — the clock stands ({state}); "
                "Resume lets it run")
    detail = f" — {md_text(frame.mission_detail)}" if frame.mission_detail else ""
    if state in ("waiting", "flying") and not frame.uav_known.any():
        detail += " — no telemetry from the fleet yet"
    return f"mission state: **{state}**{detail}"


def outcome_html(outcome: Outcome) -> str:
    """The end of the flight: its outcome, the run folder and how to replay it."""
    line, background = _OUTCOME_STYLE.get(outcome.state, ("#868e96", "#f8f9fa"))
    rows = "".join(
        f'<div style="margin:2px 0;{"font-family:monospace" if ln.startswith("replay:") else ""}'
        f'">{escape(ln)}</div>' for ln in outcome.lines)
    return (f'<div style="margin:0 0.75em 0.5em;padding:0.4em 0.6em;border-radius:4px;'
            f'border-left:4px solid {line};background:{background};font-size:0.85em;'
            f'overflow-wrap:anywhere"><b>{escape(outcome.intro)}</b>{rows}</div>')


class Panel:
    def __init__(self, server: viser.ViserServer, info: SceneInfo, *, source: str) -> None:
        gui = server.gui
        self.info = info
        gui.add_markdown(f"**{info.mission_name}** · {info.n_uavs} UAVs · {source}",
                         order=ORDER_STATUS)
        self.state_md = gui.add_markdown("mission state: –", order=ORDER_STATUS + 1)
        self.time_md = gui.add_markdown("sim time –", order=ORDER_STATUS + 2)
        self.outcome_html = gui.add_html("", order=ORDER_STATUS + 3, visible=False)
        with gui.add_folder("Numbers", order=ORDER_NUMBERS):
            self.stats_md = gui.add_markdown("–")
        with gui.add_folder("Wire tensions (N)", order=ORDER_NUMBERS + 1):
            self.tension_html = gui.add_html("")
        self.scene_md = gui.add_markdown("scene: –", order=ORDER_NUMBERS + 2)
        self.side = gui.add_panel()
        with self.side.add_tab("Legend"):
            gui.add_html(legend_html(info))
            self._add_charts(gui)
        self._outcome: Outcome | None = None

    def _add_charts(self, gui) -> None:
        info = self.info
        with gui.add_folder("Charts"):
            self.e_plot = gui.add_uplot(
                (np.zeros(2), np.zeros(2)),
                ({"label": "t (s)"}, {"label": "E (m)", "stroke": "#d62728", "width": 1.5}),
                title="tracking error E (m) over t (s)", scales={"x": {"time": False}},
                legend={"show": False}, padding=CHART_PADDING, aspect=2.0)
            if info.n_uavs <= 8:
                series = tuple({"label": f"{i}", "stroke": _css(uav_colour(i)), "width": 1.2}
                               for i in range(1, info.n_uavs + 1))
            else:
                series = tuple({"label": k, "stroke": c, "width": 1.2} for k, c in
                               (("min", "#1f77b4"), ("mean", "#2ca02c"), ("max", "#d62728")))
            self._per_wire = info.n_uavs <= 8
            # the legend names the wires (no values: "live" legends read "--" until hovered)
            self.t_plot = gui.add_uplot(
                tuple(np.zeros(2) for _ in range(len(series) + 1)),
                ({"label": "t (s)"}, *series), title="wire tensions (N) over t (s)",
                scales={"x": {"time": False}}, legend={"live": False},
                padding=CHART_PADDING, aspect=2.0)

    def dock(self, server: viser.ViserServer) -> None:
        """The state and controls on the right, the legend and charts on the left, the canvas
        between (docked, the panels cover none of it)."""
        main = server.gui.main_panel
        main.dock_right()
        main.set_width(RIGHT_WIDTH_PX)
        self.side.dock_left()
        self.side.set_width(LEFT_WIDTH_PX)

    def render_text(self, frame: Frame, *, scene_summary: str, speed_label: str,
                    outcome: Outcome | None = None) -> None:
        self.state_md.content = state_line(frame, outcome)
        speed = "–" if frame.speed is None else f"x{frame.speed:.2f}"
        self.time_md.content = f"sim time {frame.time_s:.2f} s · {speed_label} **{speed}**"
        if outcome != self._outcome:
            self._outcome = outcome
            if outcome is not None:
                self.outcome_html.content = outcome_html(outcome)
            self.outcome_html.visible = outcome is not None
        w20 = _fmt(frame.turbulence_w20_m_s, "m/s", 1)
        mpc = frame.mpc_status
        mpc_text = ("–" if not np.isfinite(mpc).any() else
                    ", ".join(f"{int(np.sum(mpc == s))} {s.name.lower()}" for s in MpcStatus))
        rows = [
            ("E", _fmt(frame.e_m, "m", 3)), ("E_mean", _fmt(frame.e_mean_m, "m", 3)),
            ("E_max", _fmt(frame.e_max_m, "m", 3)),
            ("min zone clearance", _fmt(frame.min_zone_clearance_m, "m")
             if self.info.zones else "no zones"),
            ("min UAV separation", _fmt(frame.min_uav_separation_m, "m")),
            ("turbulence W20", w20), ("MPC", mpc_text),
        ]
        if frame.processes_heard:  # liveness: a process silent for a heartbeat time-out
            lost = ", ".join(frame.lost_processes)
            rows.append(("processes", f"{frame.processes_heard} alive" if not lost else
                         f"ended: {lost}" if outcome is not None else f"lost: {lost}"))
        if frame.late_commands is not None:  # only a free-running physics counts them
            rows.append(("late motor commands", str(frame.late_commands)))
        self.stats_md.content = "\n".join(f"- {k} **{v}**" for k, v in rows)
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
