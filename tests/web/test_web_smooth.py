"""M = 16 at the full telemetry rate: the listener keeps up and the view keeps rendering at its
fixed rate, with a bounded cost per frame (server side; real UDP and a real Viser server).

On a busy host (two cores shared with other test runs) no thread here is sure of the CPU when it
wants it, so what is checked does not depend on how much of it this process gets: nothing is
lost, the view renders throughout the stream, and a frame's cost is the renderer thread's own
CPU time (the wall time of a tick also counts the time other processes and threads ran).
"""

from __future__ import annotations

import math
import threading
import time

import numpy as np
import viser
from waiting import wait_until

from common.frames import quat_from_euler
from groundstation.obstacles import zone_polytopes
from mavlink_fleet import contract, transport
from mavlink_fleet.contract import mavlink
from slungload.mission import load_mission
from web.app import RATE_HZ, FleetView
from web.frame import SceneInfo, ZoneGeometry
from web.listener import Listener
from web.state import LiveState

M = 16
SECONDS = 4.0  # at least this long (wall time) of telemetry
WAIT_S = 120.0  # deadline of the waits on a condition below
MESSAGES_PER_STEP = 2 * M + 1 + M  # UAV position and attitude, payload, tensions


def _info16() -> SceneInfo:
    mission = load_mission("paper-obstacles")
    polys = zone_polytopes(mission.zones, mission.formation, n_edges=16)
    zones = tuple(ZoneGeometry(p.zone.name, np.array(p.zone.centre_ne_m), p.zone.radius_m,
                               p.inflated_radius_m, np.array(p.normals_ne),
                               np.array(p.offsets_m)) for p in polys)
    a = 2 * math.pi * np.arange(1, M + 1) / M
    return SceneInfo(mission_name="sixteen", n_uavs=M, horizon_n=10, dt_s=0.5, altitude_m=10.0,
                     wire_length_m=6.0, max_tension_n=30.0, static_tension_n=0.25,
                     uav_radius_m=0.3, safety_distance_m=0.41,
                     directions_ne=np.column_stack([np.cos(a), np.sin(a)]), zones=zones,
                     goal_ne_m=np.array([100.0, 100.0]), goal_radius_m=1.0,
                     start_ne_m=np.array([5.0, 5.0]))


def _fleet_sender(port: int, stop: threading.Event, counts: dict) -> None:
    """Physics-like telemetry of 16 UAVs at 100 Hz of simulated time, at real time
    (catching up when it fell behind), and one way-point per UAV every 0.5 s, as the ground
    station forwards them."""
    link = transport.Link(0, src_system=1, src_component=1)
    mav = link.mav
    addr = (contract.HOST, port)
    a = 2 * math.pi * np.arange(1, M + 1) / M
    k, t0 = 0, time.perf_counter()
    while not stop.is_set():
        t = k * 0.01
        centre = np.array([5.0 + t, 5.0 + t, 0.0])
        for i in range(M):
            mav.srcSystem, mav.srcComponent = i + 1, 1
            p = centre + [4.5 * math.cos(a[i] + 0.1 * t), 4.5 * math.sin(a[i] + 0.1 * t), -10.0]
            link.send(contract.local_position(mav, t, p, np.zeros(3)), addr)
            link.send(contract.attitude_quaternion(mav, t, quat_from_euler(0.05, -0.1, t),
                                               np.zeros(3)), addr)
        mav.srcSystem = contract.SYS_PAYLOAD
        link.send(contract.local_position(mav, t, centre + [0, 0, -4.0], np.zeros(3)), addr)
        for i in range(M):
            link.send(contract.named_float(mav, t, f"tens{i + 1}", 0.2 + 0.1 * math.sin(t + i)), addr)
        if k % 50 == 0:
            mav.srcSystem, mav.srcComponent = contract.SYS_GCS, contract.COMP_GCS
            tw = t + 4.5
            for i in range(M):
                ne = np.array([5.0 + tw, 5.0 + tw]) + 4.5 * np.array([math.cos(a[i]),
                                                                      math.sin(a[i])])
                link.send(contract.waypoint(mav, tw, i + 1, ne, 10.0), addr)
            link.send(mav.statustext_encode(mavlink.MAV_SEVERITY_INFO, b"mission: flying"),
                      addr)
        counts["sent"] = link.sent
        counts["t"] = t
        counts["steps"] = k + 1
        k += 1
        delay = t0 + k * 0.01 - time.perf_counter()
        if delay > 0:
            time.sleep(delay)
    link.close()


def test_sixteen_uavs_at_full_rate_render_smoothly():
    info = _info16()
    state = LiveState(info)
    listener = Listener(state, (contract.HOST, 0), None)
    listener.connect()
    server = viser.ViserServer(host="127.0.0.1", port=0, verbose=False)
    stop, stop_sender = threading.Event(), threading.Event()
    counts: dict = {"sent": 0, "steps": 0}
    cpu_s: list[float] = []  # each tick's CPU time in the renderer thread
    try:
        view = FleetView(server, info, source="test")
        render = view.render

        def render_timed(frame, **kw):
            c0 = time.thread_time()
            render(frame, **kw)
            cpu_s.append(time.thread_time() - c0)

        view.render = render_timed
        listener.start()
        sender = threading.Thread(target=_fleet_sender, args=(listener.port, stop_sender, counts))
        renderer = threading.Thread(target=view.run, args=(state.snapshot,),
                                    kwargs={"stop": stop})
        wall0 = time.monotonic()
        sender.start()
        renderer.start()
        # the stream runs SECONDS, and on until the view has rendered the ticks of SECONDS at
        # its fixed rate (a busy host gives the renderer less CPU; a view that stopped
        # rendering under the stream never gets there)
        ticks_due = int(0.75 * RATE_HZ * SECONDS)
        wait_until(lambda: time.monotonic() - wall0 >= SECONDS and len(cpu_s) >= ticks_due,
                   WAIT_S, lambda: f"the view rendered {len(cpu_s)} ticks, not {ticks_due}, "
                                   "while the telemetry came")
        ticks_streamed = len(cpu_s)
        stop_sender.set()
        sender.join()
        wall = time.monotonic() - wall0
        # the listener drains its socket
        wait_until(lambda: state.messages >= counts["sent"], WAIT_S,
                   lambda: f"the listener took {state.messages} of {counts['sent']} messages")
        stop.set()
        renderer.join()
        frame = state.snapshot()
    finally:
        stop.set()
        stop_sender.set()
        listener.stop()
        server.stop()
    wall_cost, cost = np.array(view.frame_times_s), np.array(cpu_s)
    print(f"\n{counts['sent'] / wall:.0f} messages/s for {wall:.1f} s, {ticks_streamed} ticks; "
          f"render cost median {np.median(cost) * 1e3:.1f} ms CPU, "
          f"{np.median(wall_cost) * 1e3:.1f} ms wall; p95 {np.percentile(cost, 95) * 1e3:.1f} "
          f"ms CPU, {np.percentile(wall_cost, 95) * 1e3:.1f} ms wall")
    # the full telemetry of 16 UAVs at every 100 Hz step of simulated time
    waypoint_bursts = (counts["steps"] - 1) // 50 + 1
    assert counts["sent"] == counts["steps"] * MESSAGES_PER_STEP + waypoint_bursts * (M + 1)
    assert state.messages == counts["sent"], "the listener dropped or missed telemetry"
    assert frame.time_s == counts["t"]
    assert frame.uav_known.all() and frame.payload_known
    assert np.isfinite(frame.waypoints_ne_m).all(axis=2).any(axis=1).all()
    # a frame costs the renderer well under its period while the listener takes ~5000
    # messages/s (its own CPU time: a tick of 40 ms can be held at 25 Hz)
    assert np.median(cost) < 0.010 and np.percentile(cost, 95) < 0.040, (
        f"render cost (CPU) median {np.median(cost) * 1e3:.1f} ms, "
        f"p95 {np.percentile(cost, 95) * 1e3:.1f} ms")
    assert "scene: 16 UAVs · payload · 16 wires · 4 zones" in view.panel.scene_md.content
