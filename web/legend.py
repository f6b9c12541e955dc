"""The legend: what each colour and line of the scene means, as HTML swatches drawn in the
scene's own colours (web.scene, web.geometry), and the wire tension colour scale."""

from __future__ import annotations

from web.frame import SceneInfo
from web.geometry import SLACK_RGB, tension_scale_css, uav_colour
from web.scene import (
    GIVEN_PATH_RGB,
    GOAL_RGB,
    PAYLOAD_RGB,
    POLYTOPE_RGB,
    REFERENCE_RGB,
    SAFETY_RGB,
    TRAIL_RGB,
    ZONE_RGB,
)


def _css(rgb) -> str:
    return f"rgb({rgb[0]}, {rgb[1]}, {rgb[2]})"


def _line(rgb, *, width_px: float = 3.0, style: str = "solid") -> str:
    return (f'<span style="display:inline-block;width:1.9em;height:0;vertical-align:middle;'
            f'border-top:{width_px:g}px {style} {_css(rgb)}"></span>')


def _dot(rgb, size_em: float = 0.7) -> str:
    return (f'<span style="display:inline-block;width:{size_em}em;height:{size_em}em;'
            f'border-radius:50%;vertical-align:middle;background:{_css(rgb)}"></span>')


def _ring(rgb) -> str:
    return (f'<span style="display:inline-block;width:0.8em;height:0.8em;border-radius:50%;'
            f'vertical-align:middle;border:2px solid {_css(rgb)}"></span>')


def _box(rgb, opacity: float = 0.45) -> str:
    return (f'<span style="display:inline-block;width:0.9em;height:0.8em;vertical-align:middle;'
            f'background:{_css(rgb)};opacity:{opacity}"></span>')


def _row(swatch: str, text: str) -> str:
    return (f'<div style="display:flex;align-items:center;gap:0.5em;margin:2px 0">'
            f'<span style="flex:0 0 2.4em;text-align:center;white-space:nowrap">{swatch}</span>'
            f'<span>{text}</span></div>')


def tension_scale_html(info: SceneInfo) -> str:
    """The wire colour scale: 0 N to the top of the scale, grey for a slack wire."""
    top = info.tension_scale_max_n
    return (f'<div style="height:0.7em;border-radius:3px;background:{tension_scale_css()}">'
            f'</div><div style="display:flex;justify-content:space-between">'
            f'<span>0 N</span><span>{top / 2:.2f}</span><span>{top:.2f} N</span></div>'
            f'<div>{_line(SLACK_RGB)} slack · limit {info.max_tension_n:g} N · static share '
            f'{info.static_tension_n:.2f} N</div>')


def legend_html(info: SceneInfo) -> str:
    """The legend of a mission's scene (zone rows only when it has zones)."""
    m = info.n_uavs
    uav_dots = "".join(_dot(uav_colour(i), 0.55) for i in range(1, min(m, 10) + 1))
    first = uav_colour(1)
    rows = [
        _row(f'<span style="letter-spacing:-2px">{uav_dots}</span>',
             f"UAV 1–{m} (lines in its colour are its own)"),
        _row(_dot(PAYLOAD_RGB), "payload"),
        _row(f'<span style="display:inline-block;width:1.9em;height:3px;vertical-align:middle;'
             f'background:{tension_scale_css()}"></span>',
             "wire, coloured by tension (scale below)"),
        _row(_line(REFERENCE_RGB), "payload reference (from the way-points)"),
        _row(_line(TRAIL_RGB, width_px=2), "payload trail (where it went)"),
    ]
    if info.given_path_ne_m is not None:
        rows.append(_row(_line(GIVEN_PATH_RGB, width_px=1.5), "given payload trajectory"))
    rows += [
        _row(f"{_dot(first, 0.45)}{_line(first, width_px=1.5)}",
             f"way-point buffer (the last N = {info.horizon_n} sent)"),
        _row(_line(first, width_px=2.5, style="dashed"), "MPC prediction over the horizon"),
    ]
    if info.zones:
        rows += [
            _row(_box(ZONE_RGB), "no-fly zone (radius R)"),
            _row(_ring(SAFETY_RGB), "safety circle R + d_UAV + δ at flight altitude"),
            _row(_line(POLYTOPE_RGB, width_px=1), "planner's polytope around it"),
            _row(_line(first, width_px=4), "a UAV's active polytope edge"),
        ]
    rows.append(_row(_ring(GOAL_RGB), f"goal (radius {info.goal_radius_m:g} m)"))
    return (f'<div style="padding:0 0.75em 0.5em 0.75em;font-size:0.8em">{"".join(rows)}'
            f'<div style="margin-top:0.5em">wire tension (N)</div>'
            f'{tension_scale_html(info)}</div>')

