"""The 3D scene: NED shown upright (viser is z-up; positions through ``ned_to_enu``).

Scene tree (names are stable: tests and the browser's scene tree refer to them):

    /ground                       grid over the mission area
    /zones/<k>/cylinder           no-fly zone k (radius R), ground to above the flight altitude
    /zones/<k>/safety             its safety circle R + d_UAV + delta at the flight altitude
    /zones/<k>/polytope           the r-gon of (14)-(15) circumscribing the safety circle
    /zones/active_edges           each UAV's active edge per zone (UAV colour)
    /goal, /goal/ring, /goal/label
    /given_path                   the given payload trajectory (circle missions)
    /fleet/uav<i>                 UAV i position;  /body its quadrotor mesh (attitude), /label
    /payload                      the payload
    /formation                    a frame at the payload; /wires the UAV-payload wires in it,
                                  coloured by tension
    /reference                    payload reference path (from the way-points)
    /trail                        payload's actual path
    /waypoints, /waypoint_lines   each UAV's way-point buffer (last N received)
"""

from __future__ import annotations

import numpy as np
import viser

from web.frame import Frame, SceneInfo
from web.geometry import (
    circle_ne,
    ned_to_enu,
    polyline_segments,
    quadrotor_mesh,
    quat_ned_to_enu,
    tension_colours,
    uav_colour,
)

REFERENCE_RGB = (255, 120, 0)
TRAIL_RGB = (20, 20, 20)
PAYLOAD_RGB = (200, 30, 200)
ZONE_RGB = (220, 50, 50)
SAFETY_RGB = (150, 20, 20)  # dark red: the zone's own, apart from the orange reference
POLYTOPE_RGB = (120, 120, 120)
GOAL_RGB = (40, 170, 60)
GIVEN_PATH_RGB = (170, 170, 170)
LABEL_SCREEN_SCALE = 0.8  # "UAV i": 12 CSS px x this, whatever the distance
LABEL_HEIGHT_M = 1.2  # "UAV i" stands this far above its UAV (its bottom centre)


def _ne_to_enu(ne: np.ndarray, down_m: float) -> np.ndarray:
    ne = np.asarray(ne, dtype=float).reshape(-1, 2)
    return ned_to_enu(np.column_stack([ne, np.full(len(ne), down_m)]))


class FleetScene:
    def __init__(self, server: viser.ViserServer, info: SceneInfo, *,
                 marker_scale: float = 2.0) -> None:
        self.server = server
        self.info = info
        scene = server.scene
        m = info.n_uavs
        self._add_static(scene)
        verts, faces = quadrotor_mesh(info.uav_radius_m)
        self.uav_nodes = []
        self.uav_bodies = []
        for i in range(1, m + 1):
            node = scene.add_frame(f"/fleet/uav{i}", show_axes=False, visible=False)
            body = scene.add_mesh_simple(f"/fleet/uav{i}/body", verts, faces,
                                         color=uav_colour(i), flat_shading=True,
                                         scale=marker_scale, cast_shadow=False)
            scene.add_label(f"/fleet/uav{i}/label", f"UAV {i}",
                            position=(0.0, 0.0, LABEL_HEIGHT_M), anchor="bottom-center",
                            font_screen_scale=LABEL_SCREEN_SCALE)
            self.uav_nodes.append(node)
            self.uav_bodies.append(body)
        self.payload = scene.add_icosphere("/payload", radius=0.12, color=PAYLOAD_RGB,
                                           subdivisions=2, scale=marker_scale, visible=False)
        dummy = np.zeros((1, 2, 3))
        # The wires hang from a frame moved to the payload at every frame: the browser moves a
        # node in the frame the message arrives (as it moves the UAVs and the payload) but
        # redraws a changed line a few frames later on a busy machine, and wires drawn in world
        # coordinates trailed metres behind a moving formation. In the frame, a late redraw
        # only shows the formation's shape a little late.
        self.formation = scene.add_frame("/formation", show_axes=False)
        self.wires = scene.add_line_segments("/formation/wires", dummy, (0, 0, 0), thickness=3.0,
                                             thickness_units="screen", visible=False)
        self.reference = scene.add_line_segments("/reference", dummy, REFERENCE_RGB,
                                                 thickness=3.0, thickness_units="screen",
                                                 visible=False)
        self.trail = scene.add_line_segments("/trail", dummy, TRAIL_RGB, thickness=2.0,
                                             thickness_units="screen", visible=False)
        self.wp_lines = scene.add_line_segments("/waypoint_lines", dummy, (0, 0, 0),
                                                thickness=1.5, thickness_units="screen",
                                                visible=False)
        self.waypoints = scene.add_point_cloud("/waypoints", np.zeros((1, 3)), (0, 0, 0),
                                               point_size=0.12, point_shape="circle",
                                               visible=False)
        self.active_edges = scene.add_line_segments("/zones/active_edges", dummy, (0, 0, 0),
                                                    thickness=4.0, thickness_units="screen",
                                                    visible=False)
        self.prediction = scene.add_line_segments("/mpc_prediction", dummy, (0, 0, 0),
                                                  thickness=2.5, thickness_units="screen",
                                                  visible=False)

    def _add_static(self, scene) -> None:
        info = self.info
        pts = [info.start_ne_m, info.goal_ne_m]
        pts += [z.centre_ne_m + s * z.safety_radius_m for z in info.zones for s in (-1, 1)]
        if info.given_path_ne_m is not None:
            pts += list(info.given_path_ne_m)
        pts = np.array(pts)
        lo, hi = pts.min(axis=0) - 10.0, pts.max(axis=0) + 10.0
        centre = (lo + hi) / 2
        size = float(max(hi - lo))
        scene.add_grid("/ground", width=size, height=size, cell_size=5.0, section_size=25.0,
                       position=tuple(_ne_to_enu(centre, 0.0)[0]), shadow_opacity=0.0)
        top = info.altitude_m + 3.0
        for k, z in enumerate(info.zones):
            c = _ne_to_enu(z.centre_ne_m, -top / 2)[0]
            scene.add_cylinder(f"/zones/{k}/cylinder", radius=z.radius_m, height=top,
                               color=ZONE_RGB, opacity=0.35, position=tuple(c),
                               cast_shadow=False, receive_shadow=False)
            ring = _ne_to_enu(circle_ne(z.centre_ne_m, z.safety_radius_m), -info.altitude_m)
            scene.add_line_segments(f"/zones/{k}/safety", polyline_segments(ring), SAFETY_RGB,
                                    thickness=2.0, thickness_units="screen")
            r = z.normals_ne.shape[0]
            corners = np.array([z.edge_ends_ne_m(e)[0] for e in range(r)] +
                               [z.edge_ends_ne_m(0)[0]])
            poly = _ne_to_enu(corners, -info.altitude_m)
            scene.add_line_segments(f"/zones/{k}/polytope", polyline_segments(poly),
                                    POLYTOPE_RGB, thickness=1.0, thickness_units="screen")
        g = _ne_to_enu(info.goal_ne_m, 0.0)[0]
        scene.add_cylinder("/goal", radius=0.6, height=0.1, color=GOAL_RGB,
                           position=tuple(g), cast_shadow=False)
        ring = _ne_to_enu(circle_ne(np.zeros(2), info.goal_radius_m), 0.0)
        scene.add_line_segments("/goal/ring", polyline_segments(ring), GOAL_RGB,
                                thickness=2.0, thickness_units="screen")
        scene.add_label("/goal/label", "goal", position=(0.0, 0.0, 0.5), anchor="bottom-center")
        if info.given_path_ne_m is not None:
            path = _ne_to_enu(info.given_path_ne_m, info.payload_down_m(info.given_path_l_m))
            scene.add_line_segments("/given_path", polyline_segments(path), GIVEN_PATH_RGB,
                                    thickness=1.5, thickness_units="screen")
        self.look_at_enu = _ne_to_enu(centre, -info.altitude_m / 2)[0]
        self.camera_offset_enu = size * np.array([-0.25, -0.75, 0.6])

    # -- per frame (fast) -------------------------------------------------------------------
    def set_marker_scale(self, scale: float) -> None:
        for b in self.uav_bodies:
            b.scale = scale
        self.payload.scale = scale

    def render_fast(self, frame: Frame) -> None:
        known = frame.uav_known
        pos_enu = ned_to_enu(frame.uav_position_ned_m)
        for i in np.flatnonzero(known):
            node = self.uav_nodes[i]
            node.position = pos_enu[i]
            self.uav_bodies[i].wxyz = quat_ned_to_enu(frame.uav_quat_wxyz[i])
            if not node.visible:
                node.visible = True
        if frame.payload_known:
            p = ned_to_enu(frame.payload_position_ned_m)
            self.payload.position = p
            self.payload.visible = True
            if known.any():
                seg = np.stack([pos_enu[known] - p, np.zeros((known.sum(), 3))], axis=1)
                rgb = tension_colours(frame.wire_tension_n[known], self.info.tension_scale_max_n)
                self.formation.position = p
                self.wires.points = seg.astype(np.float32)
                self.wires.colors = np.repeat(rgb[:, None, :], 2, axis=1)
                self.wires.visible = True

    # -- when the slow parts change ---------------------------------------------------------
    def render_slow(self, frame: Frame) -> None:
        info = self.info
        _set_lines(self.reference, polyline_segments(ned_to_enu(frame.reference_ned_m)))
        _set_lines(self.trail, polyline_segments(ned_to_enu(frame.trail_ned_m)))
        wps = frame.waypoints_ne_m  # (M, N, 2)
        pts, cols, segs, seg_cols = [], [], [], []
        for i in range(info.n_uavs):
            ok = np.isfinite(wps[i]).all(axis=1)
            if not ok.any():
                continue
            p = _ne_to_enu(wps[i][ok], -info.altitude_m)
            pts.append(p)
            cols.append(np.tile(uav_colour(i + 1), (len(p), 1)))
            s = polyline_segments(p)
            segs.append(s)
            seg_cols.append(np.tile(uav_colour(i + 1), (len(s), 2, 1)))
        if pts:
            self.waypoints.points = np.vstack(pts).astype(np.float32)
            self.waypoints.colors = np.vstack(cols).astype(np.uint8)
            self.waypoints.visible = True
            _set_lines(self.wp_lines, np.vstack(segs), np.vstack(seg_cols))
        self._render_active_edges(wps)
        self._render_prediction(frame.mpc_prediction_ne_m)

    def _render_prediction(self, pred: np.ndarray | None) -> None:
        """Each UAV's MPC nominal positions x^ over the horizon, in its colour, dashed look by
        drawing every other segment (the way-points are drawn solid)."""
        segs, cols = [], []
        for i in range(0 if pred is None else self.info.n_uavs):
            ok = np.isfinite(pred[i]).all(axis=1)
            if ok.sum() < 2:
                continue
            s = polyline_segments(_ne_to_enu(pred[i][ok], -self.info.altitude_m))[::2]
            segs.append(s)
            cols.append(np.tile(uav_colour(i + 1), (len(s), 2, 1)))
        _set_lines(self.prediction, np.vstack(segs) if segs else np.zeros((0, 2, 3)),
                   np.vstack(cols) if cols else None)

    def _render_active_edges(self, wps: np.ndarray) -> None:
        info = self.info
        if not info.zones:
            return
        # the planner constrains way-point k+N-1 by the edge its previous way-point is beyond
        prev = np.full((info.n_uavs, 2), np.nan)
        for i in range(info.n_uavs):
            ok = np.flatnonzero(np.isfinite(wps[i]).all(axis=1))
            if len(ok) >= 2:
                prev[i] = wps[i][ok[-2]]
        have = np.isfinite(prev).all(axis=1)
        if not have.any():
            return
        segs, cols = [], []
        for z in info.zones:
            edges = z.active_edges(prev[have])
            for i, e in zip(np.flatnonzero(have), edges, strict=True):
                segs.append(_ne_to_enu(z.edge_ends_ne_m(int(e)), -info.altitude_m))
                cols.append(np.tile(uav_colour(i + 1), (2, 1)))
        _set_lines(self.active_edges, np.array(segs), np.array(cols))

    def summary(self) -> str:
        """What the scene holds now, read back from the scene handles."""
        uavs = sum(1 for n in self.uav_nodes if n.visible)
        zones = f"{len(self.info.zones)} zones"
        if uavs == 0 and not self.payload.visible:
            return f"scene: {zones}; no telemetry from the fleet yet"
        wires = len(self.wires.points) if self.wires.visible else 0
        parts = [f"{uavs} UAVs", "payload" if self.payload.visible else "no payload",
                 f"{wires} wires", zones]
        return "scene: " + " · ".join(parts)


def _set_lines(handle, segments: np.ndarray, colours: np.ndarray | None = None) -> None:
    if len(segments) == 0:
        handle.visible = False
        return
    handle.points = np.asarray(segments, dtype=np.float32)
    if colours is not None:
        handle.colors = np.asarray(colours, dtype=np.uint8)
    handle.visible = True
