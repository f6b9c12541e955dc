"""``slungload bench physics|control|mission|sitl|codec``: figures, medians over repeats, one core.

Speed is measured here, never asserted in tests (the machines are shared and noisy)."""

from __future__ import annotations

import dataclasses
import json
import math
import re
import statistics
import tempfile
import time
from pathlib import Path

import numpy as np


def bench_physics() -> dict:
    from vehicle_sim.bench_physics import bench_physics as run

    return run()


def planner_step_ms() -> dict:
    """Median and p99 of the planner's step over the paper-obstacles reference path."""
    from groundstation.mission import load_mission
    from groundstation.planner import ReferencePlanner

    m = load_mission("paper-obstacles")
    planner = ReferencePlanner(m.planner, m.formation, m.zones, start_ne_m=m.flight.start_ne_m,
                               start_l_m=m.flight.start_l_m)
    times = []
    for _ in range(400):
        if planner.at_goal:
            break
        t0 = time.perf_counter()
        planner.step()
        times.append(time.perf_counter() - t0)
    ms = np.array(times) * 1e3
    return {"median": float(np.median(ms)), "p99": float(np.percentile(ms, 99)),
            "steps": len(times)}


def bench_control() -> dict:
    from onboard.bench_control import bench_mpc

    out = bench_mpc(1000)
    out["planner_step_ms"] = planner_step_ms()
    return out


def bench_mission(repeats: int = 3) -> dict:
    """In-process real-time factor of the whole paper-obstacles mission (sim s / wall s of
    run_mission, set-up included), the median run's breakdown of where the time went."""
    from groundstation.mission import load_mission
    from groundstation.runner import run_mission

    mission = load_mission("paper-obstacles")
    run_mission(dataclasses.replace(mission, completion=dataclasses.replace(
        mission.completion, time_limit_s=5.0)))  # warm the compiled kernels' caches
    runs = []
    for _ in range(repeats):
        r = run_mission(mission)
        runs.append((r.metrics.sim_time_s / r.metrics.wall_time_s, r))
    runs.sort(key=lambda x: x[0])
    factor, median_run = runs[len(runs) // 2]
    return {"realtime_factor": round(factor, 1),
            "breakdown_s": {k: round(v, 3) for k, v in median_run.breakdown_s.items()},
            "sim_time_s": median_run.metrics.sim_time_s,
            "wall_time_s": round(median_run.metrics.wall_time_s, 3)}


def _m16_mission():
    """klausen-circle with 16 UAVs (l in [4.7, 5], the circle shortened to 20 s)."""
    from groundstation.mission import load_mission, mission_to_toml, parse_mission

    base = load_mission("klausen-circle")
    text = mission_to_toml(base)
    text = re.sub(r"\nangles_rad = \[[^\]]*\]", "", text)  # alpha_i = 2 pi i / 16 by default
    text = text.replace("n_uavs = 4", "n_uavs = 16")
    text = text.replace("l_min_m = 3.0", "l_min_m = 4.7").replace("l_m = 4.0", "l_m = 4.85")
    text = text.replace("cruise_s = 20.0", "cruise_s = 0.0")
    text = text.replace("accelerate_s = 15.0", "accelerate_s = 10.0")
    text = text.replace("decelerate_s = 15.0", "decelerate_s = 10.0")
    text = text.replace("payload_share_kg = 0.1", "payload_share_kg = 0.025")
    return parse_mission(text, "klausen-circle-m16.toml")


def bench_sitl(repeats: int = 3) -> dict:
    """Lockstep real-time factor for M = 4 (paper-obstacles; the flight: simulated seconds per
    wall second from the first integrated step to the last, start-up excluded) and, paced in
    real time with M = 16, the fraction of inner-loop steps whose motor command came late (the
    steps after the mission, when the onboards have stopped, excluded); medians over
    ``repeats`` runs of each, every run's figure beside them."""
    from groundstation.mission import load_mission
    from slungload.sitl import run_sitl

    factors = []
    with tempfile.TemporaryDirectory() as tmp:
        for r in range(repeats):
            out = Path(tmp) / f"lockstep{r}"
            run_sitl(load_mission("paper-obstacles"), out, speed=math.inf, port_offset=40,
                     log=lambda s: None)
            stats = json.loads((out / "physics_stats.json").read_text())
            factors.append(stats["flight_sim_s"] / stats["flight_wall_s"])
        paced = []  # (missed fraction, steps, longest late run, completed, E_mean)
        for r in range(repeats):
            out = Path(tmp) / f"paced16_{r}"
            m16 = run_sitl(_m16_mission(), out, speed=1.0, free_running=True, port_offset=40,
                           log=lambda s: None)
            stats = json.loads((out / "physics_stats.json").read_text())
            paced.append((stats["missed"] / max(1, stats["steps"] * stats["n_uavs"]),
                          stats["steps"], stats["longest_late_steps"], m16["completed"],
                          m16["e_mean_m"]))
    missed, steps, _, _, e_mean = sorted(paced)[len(paced) // 2]  # the median run
    return {"lockstep_realtime_factor": round(statistics.median(factors), 1),
            "lockstep_realtime_factors": [round(f, 2) for f in factors],
            "paced_m16_missed_fraction": round(missed, 5),
            "paced_m16_missed_fractions": [round(p[0], 5) for p in paced],
            "paced_m16_steps": steps,
            "paced_m16_longest_late_steps": max(p[2] for p in paced),
            "paced_m16_completed": [p[3] for p in paced],
            "paced_m16_e_mean_m": round(e_mean, 4)}


def _median_us(fn, n: int, evict: np.ndarray | None) -> float:
    times = []
    for _ in range(n):
        if evict is not None:  # another process ran in between: caches hold its data
            evict[::8] += 1.0
        t0 = time.perf_counter()
        fn()
        times.append(time.perf_counter() - t0)
    return round(float(np.median(times)) * 1e6, 2)


def bench_codec(n: int = 2000) -> dict:
    """Per message of every step: microseconds to pack (encode + frame) and to parse one
    datagram, pymavlink vs slungload.mavlink_codec; "hot" is a tight loop, "cold" after 8 MB
    of other memory was touched (as in SITL, where six processes share two cores and each
    wakes to caches the others filled)."""
    from slungload import mavlink_codec as mc
    from slungload.wire import mavlink

    rng = np.random.default_rng(0)
    evict = np.ones(1 << 20)
    args = {
        "ODOMETRY": (123456789, 1, 12, 1.0, 2.0, -10.0, [1.0, 0.0, 0.0, 0.0], 0.1, 0.2, 0.3,
                     0.01, 0.02, 0.03, [float("nan")] * 21, [float("nan")] * 21, 0, 0, 100),
        "HIL_ACTUATOR_CONTROLS": (123456789, rng.random(4).tolist() + [0.0] * 12, 0, 0),
        "LOCAL_POSITION_NED": (12345, 1.0, 2.0, -10.0, 0.1, 0.2, 0.3),
        "ATTITUDE_QUATERNION": (12345, 1.0, 0.0, 0.0, 0.0, 0.01, 0.02, 0.03, [0.0] * 4),
        "NAMED_VALUE_FLOAT": (12345, b"tens1", 2.5),
    }
    tx = mavlink.MAVLink(None, srcSystem=1, srcComponent=1)
    rx = mavlink.MAVLink(None)
    out = {}
    for name, a in args.items():
        encode = getattr(tx, f"{name.lower()}_encode")
        data = encode(*a).pack(tx)
        cases = {"pymavlink_pack": lambda e=encode, a=a: e(*a).pack(tx),
                 "codec_pack": lambda n=name, a=a: mc.Outgoing(n, *a).pack(tx),
                 "pymavlink_parse": lambda d=data: rx.parse_buffer(d),
                 "codec_parse": lambda d=data: mc.parse_datagram(d)}
        out[name] = {f"{case}_us_{temp}": _median_us(fn, n, ev)
                     for temp, ev in (("hot", None), ("cold", evict))
                     for case, fn in cases.items()}
    return out


BENCHES = {"physics": bench_physics, "control": bench_control, "mission": bench_mission,
           "sitl": bench_sitl, "codec": bench_codec}
