"""``slungload bench physics|control|mission|sitl|codec|onboard``: figures, medians over repeats, one core.

Speed is measured here, never asserted in tests (the machines are shared and noisy)."""

from __future__ import annotations

import dataclasses
import json
import math
import re
import statistics
import sys
import tempfile
import time
from pathlib import Path

import numpy as np


def bench_physics() -> dict:
    from vehicle_sim.bench_physics import bench_physics as run

    return run()


def planner_step_ms() -> dict:
    """Median and p99 of the planner's step over the paper-obstacles reference path."""
    from groundstation.planner import ReferencePlanner
    from slungload.mission import load_mission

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
    from slungload.mission import load_mission
    from slungload.runner import run_mission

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
    from slungload.mission import load_mission, mission_to_toml, parse_mission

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


def fleet_mission(m: int):
    """paper-obstacles flown by M UAVs, for the lockstep scale bench: alpha_i = 2 pi i / M; l in
    [l_min, l_max] with l_min just above the bound (13a) (d_UAV + delta) / sin(pi / M) and
    l_max = max(5, l_min + 0.7) m; wires l_max + 1 m; the payload starts with its UAVs 1 m
    inside X, and X grows by l_max - 5 m on every side so that the formation fits at the goal;
    m_l / M of the payload on each inner loop. For M > 4 the reference counts as arrived within
    1 m of the goal (a 32-UAV formation's reference settles 0.6 m short). M = 4 is the mission
    itself."""
    from slungload.mission import load_mission, mission_to_toml, parse_mission

    base = load_mission("paper-obstacles")
    if m == base.world.n_uavs:
        return base
    f = base.formation
    bound = (base.world.vehicle.radius_m + f.safety_distance_m) / math.sin(math.pi / m)
    l_min = max(f.l_min_m, math.ceil((bound + 0.01) * 10.0) / 10.0)
    l_max = max(f.l_max_m, round(l_min + 0.7, 1))
    grow = l_max - f.l_max_m
    start_l = round(0.5 * (l_min + l_max), 2)
    lo, hi = base.mpc.state_lower, base.mpc.state_upper
    mission = dataclasses.replace(
        base, name=f"paper-obstacles-m{m}",
        world=dataclasses.replace(base.world, n_uavs=m, wires=dataclasses.replace(
            base.world.wires, length_m=l_max + 1.0)),
        flight=dataclasses.replace(base.flight, start_l_m=start_l,
                                   start_ne_m=(lo[0] + 1.0 + start_l, lo[2] + 1.0 + start_l)),
        formation=dataclasses.replace(f, n_uavs=m, wire_length_m=l_max + 1.0, l_min_m=l_min,
                                      l_max_m=l_max, angles_rad=tuple(
            2.0 * math.pi * i / m for i in range(1, m + 1))),
        mpc=dataclasses.replace(base.mpc, state_lower=(lo[0] - grow, lo[1], lo[2] - grow, lo[3]),
                                state_upper=(hi[0] + grow, hi[1], hi[2] + grow, hi[3])),
        inner=dataclasses.replace(base.inner,
                                  payload_share_kg=base.world.payload.mass_kg / m),
        planner=dataclasses.replace(base.planner, goal_radius_m=1.0))
    # through the file format: every field validated and the derived ones derived again
    return parse_mission(mission_to_toml(mission), f"{mission.name}.toml")


def _progress(text: str) -> None:
    """A line on stderr as each run ends (bench sitl takes minutes; stdout keeps the result)."""
    print(f"bench sitl: {text}", file=sys.stderr, flush=True)


def bench_sitl(repeats: int = 3, fleet_sizes: tuple[int, ...] = (4, 16, 32)) -> dict:
    """Lockstep (as fast as possible) real-time factor of paper-obstacles flown by M UAVs
    (``fleet_mission``; the flight: simulated seconds per wall second from the first integrated
    step to the last, start-up excluded; signed, the default, and M = 4 also unsigned) and, free-running in real time with M = 16, the
    fraction of inner-loop steps whose motor command came late (the steps after the mission,
    when the onboards have stopped, excluded); medians over ``repeats`` runs of each, every
    run's figure beside them."""
    from slungload.sitl import run_sitl

    factors: dict[str, list[float]] = {}
    outcomes: dict[str, list[bool]] = {}
    with tempfile.TemporaryDirectory() as tmp:
        for m in fleet_sizes:
            mission = fleet_mission(m)
            for r in range(repeats):
                out = Path(tmp) / f"lockstep_m{m}_{r}"
                metrics = run_sitl(mission, out, speed=math.inf, port_offset=40,
                                   log=lambda s: None)
                stats = json.loads((out / "physics_stats.json").read_text())
                factors.setdefault(str(m), []).append(stats["flight_sim_s"]
                                                      / stats["flight_wall_s"])
                outcomes.setdefault(str(m), []).append(bool(metrics["completed"]))
                _progress(f"lockstep M = {m}, run {r + 1}/{repeats}: x"
                          f"{factors[str(m)][-1]:.2f} real time, completed "
                          f"{metrics['completed']}")
        unsigned = []  # M = 4 again without signing: what signing costs a whole fleet
        if 4 in fleet_sizes:
            for r in range(repeats):
                out = Path(tmp) / f"lockstep_m4_unsigned_{r}"
                run_sitl(fleet_mission(4), out, speed=math.inf, port_offset=40,
                         log=lambda s: None, signing_key=None)
                stats = json.loads((out / "physics_stats.json").read_text())
                unsigned.append(stats["flight_sim_s"] / stats["flight_wall_s"])
                _progress(f"lockstep M = 4 unsigned, run {r + 1}/{repeats}: x"
                          f"{unsigned[-1]:.2f} real time")
        free = []  # (missed fraction, steps, longest late run, completed, E_mean)
        for r in range(repeats):
            out = Path(tmp) / f"free16_{r}"
            m16 = run_sitl(_m16_mission(), out, speed=1.0, free_running=True, port_offset=40,
                           log=lambda s: None)
            stats = json.loads((out / "physics_stats.json").read_text())
            free.append((stats["missed"] / max(1, stats["steps"] * stats["n_uavs"]),
                          stats["steps"], stats["longest_late_steps"], m16["completed"],
                          m16["e_mean_m"]))
            _progress(f"free-running M = 16, run {r + 1}/{repeats}: {free[-1][0]:.2%} late "
                      f"commands, completed {m16['completed']}")
    missed, steps, _, _, e_mean = sorted(free)[len(free) // 2]  # the median run
    out = {"lockstep_realtime_factor_m": {m: round(statistics.median(f), 2)
                                          for m, f in factors.items()},
           "lockstep_realtime_factors_m": {m: [round(x, 2) for x in f]
                                           for m, f in factors.items()},
           "lockstep_completed_m": outcomes}
    if "4" in factors:
        out["lockstep_realtime_factor"] = round(statistics.median(factors["4"]), 1)
    if unsigned:
        out["lockstep_realtime_factor_m4_unsigned"] = round(statistics.median(unsigned), 2)
        out["lockstep_realtime_factors_m4_unsigned"] = [round(x, 2) for x in unsigned]
    out.update({"free_running_m16_missed_fraction": round(missed, 5),
                "free_running_m16_missed_fractions": [round(p[0], 5) for p in free],
                "free_running_m16_steps": steps,
                "free_running_m16_longest_late_steps": max(p[2] for p in free),
                "free_running_m16_completed": [p[3] for p in free],
                "free_running_m16_e_mean_m": round(e_mean, 4)})
    return out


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
    datagram, pymavlink vs mavlink_fleet.codec; "hot" is a tight loop, "cold" after 8 MB
    of other memory was touched (as in SITL, where six processes share two cores and each
    wakes to caches the others filled)."""
    from mavlink_fleet import codec as mc
    from mavlink_fleet.contract import mavlink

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
        out[name].update(_signing_us(data, n))
    return out


def _signing_us(frame: bytes, n: int) -> dict:
    """MAVLink 2 signing of one frame: microseconds to sign it, and to verify a signed one
    (each new on its stream, the path every real frame takes), hot."""
    from mavlink_fleet import signing

    key = bytes(range(32))
    tx, rx = signing.Signing(key, link_id=1), signing.Signing(key, link_id=2)
    signed = iter([tx.sign(frame) for _ in range(n)])
    sign_us = _median_us(lambda: tx.sign(frame), n, None)
    verify_us = _median_us(lambda: rx.verify_all(next(signed)), n, None)
    assert rx.stats.verified == n  # each one taken: the verified path was timed
    return {"sign_us_hot": sign_us, "verify_us_hot": verify_us}


def bench_onboard(n_states: int = 3000, repeats: int = 3) -> dict:
    """One onboard process's work per state, as in lockstep SITL: an ODOMETRY datagram from a
    real loopback socket read and parsed, liveness looked at, the step (inner loop; at every
    outer instant the tube MPC too, in line) and its HIL_ACTUATOR_CONTROLS sent. UAV 1 of
    paper-obstacles flies way-points 0.5 m apart from hover at 10 m, the states played back
    at hover (the loops' cost does not depend on the values). Microseconds per state: medians
    over ``n_states`` states, the inner-only and the outer-instant ones apart; the median of
    ``repeats`` runs, every run's figure beside it."""
    import socket

    from mavlink_fleet import contract, transport
    from slungload.mission import load_mission
    from slungload.processes.onboard_node import OnboardNode

    mission = load_mission("paper-obstacles")
    dt = mission.inner.dt_s
    inner_us, outer_us = [], []
    for _ in range(repeats):
        sink = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        sink.bind(("127.0.0.1", 0))
        sink.setblocking(False)
        link = transport.Link(0, src_system=1, src_component=contract.COMP_ONBOARD)
        tx = transport.Link(0, src_system=1, src_component=contract.COMP_AUTOPILOT)
        node = OnboardNode(1, link, mpc=mission.mpc, inner=mission.inner,
                           vehicle=mission.world.vehicle, gravity_m_s2=mission.world.gravity_m_s2,
                           altitude_m=10.0, physics_addr=sink.getsockname(),
                           gcs_addr=sink.getsockname(), lockstep=True)
        node.warm_up()
        node.armed = node.started = True
        n_inner = round(mission.mpc.dt_s / dt)
        n_wp = n_states // n_inner + mission.mpc.horizon + 2
        for k in range(n_wp):
            node.buffer.put(k * mission.mpc.dt_s, np.array([0.5 * k, 0.0]))
        times, outer = [], []
        try:
            for j in range(n_states):
                t = j * dt
                truth = contract.VehicleTruth(t, np.array([0.0, 0.0, -10.0]), np.zeros(3),
                                              np.array([1.0, 0.0, 0.0, 0.0]), np.zeros(3))
                tx.send(contract.odometry(tx.mav, truth), ("127.0.0.1", link.port))
                outer.append(j % n_inner == 0)  # an outer instant: the MPC solves in line
                t0 = time.perf_counter()
                s = node._poll(1.0)
                node._supervise()
                if s is None:
                    raise RuntimeError(f"bench onboard: the state of t = {t:.2f} s never came")
                node._step(s)
                times.append(time.perf_counter() - t0)
                try:  # the motor commands: drained, as the physics would
                    while sink.recv(65536):
                        pass
                except BlockingIOError:
                    pass
        finally:
            link.close()
            tx.close()
            sink.close()
        us, is_outer = np.array(times) * 1e6, np.array(outer)
        inner_us.append(float(np.median(us[~is_outer])))
        outer_us.append(float(np.median(us[is_outer])))
    return {"inner_step_us": round(statistics.median(inner_us), 1),
            "inner_step_us_runs": [round(x, 1) for x in inner_us],
            "outer_step_us": round(statistics.median(outer_us), 1),
            "outer_step_us_runs": [round(x, 1) for x in outer_us],
            "states": n_states}


BENCHES = {"physics": bench_physics, "control": bench_control, "mission": bench_mission,
           "sitl": bench_sitl, "codec": bench_codec, "onboard": bench_onboard}
