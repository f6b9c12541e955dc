"""The single processes that ``slungload sitl`` starts; each can also be started by hand, on
another machine (give the peers' HOST:PORT)."""

from __future__ import annotations

import argparse
import dataclasses
import json
import math
import os
import signal
import sys
import time
from pathlib import Path

from mavlink_fleet import contract, inbound, signing, transport
from mavlink_fleet.contract import mavlink
from mavlink_fleet.link_shaper import PAIRS, LinkShaper, LinkShaping, PeerRoles
from slungload import atomic_file
from slungload.ports import host_port, port_offset
from slungload.processes.autopilot_standin import (
    STANDIN_FLAVOURS,
    StandinBehaviour,
    parse_ekf_offsets,
    parse_per_uav,
    parse_rc_switches,
)


def _stop_on_sigterm() -> None:
    """SIGTERM (and SIGINT) stop the process as Ctrl-C does, once: the first raises
    KeyboardInterrupt, any later one is only logged, so that a second signal (the launcher's
    SIGTERM, then its death's) cannot break off the writing of the run folder half-way. What
    bounds the writing is the launcher's SIGKILL, or the parent watch's deadline."""
    stopping = False

    def _raise(signum, frame):  # noqa: ARG001
        nonlocal stopping
        if stopping:
            print(f"[{os.getpid()}] {signal.Signals(signum).name} again: already stopping",
                  file=sys.stderr, flush=True)
            return
        stopping = True
        raise KeyboardInterrupt

    signal.signal(signal.SIGTERM, _raise)
    signal.signal(signal.SIGINT, _raise)


def _throughput_scheduling() -> bool:
    """Mark this process as throughput work (Linux SCHED_BATCH): a datagram that wakes it does
    not preempt the process running on that core, which keeps its turn until it blocks or the
    tick. For lockstep SITL onboards: otherwise each ODOMETRY the physics sends preempts the
    physics before it has sent the others, and the M onboards of a step run one after another
    instead of side by side (on this 2-core host the physics' M = 4 sends took 179-214 us of
    wall time per step, 63-72 us with it; CPU time 52-75 us either way). Not for free-running runs or a
    real autopilot, where an onboard's latency is what matters. False where not available."""
    if not hasattr(os, "sched_setscheduler"):
        return False
    try:
        os.sched_setscheduler(0, os.SCHED_BATCH, os.sched_param(0))
    except OSError:
        return False
    return True


def clock_text(speed: float, *, free_running: bool = False) -> str:
    """How a clock is described in logs: "lockstep x1", "lockstep, as fast as possible",
    "free-running x2"."""
    if free_running:
        return f"free-running x{speed:g}"
    return "lockstep, as fast as possible" if math.isinf(speed) else f"lockstep x{speed:g}"


def positive_speed(text: str) -> float:
    """argparse type of --speed: a number > 0 (inf allowed: as fast as possible)."""
    try:
        value = float(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"--speed = {text!r} must be a number > 0") from None
    if not value > 0:  # also refuses NaN
        raise argparse.ArgumentTypeError(f"--speed = {text} must be > 0 (inf: as fast as "
                                         "possible)")
    return value


def add_standin_arguments(p) -> None:
    """The stand-in autopilots' flags, the same on ``slungload sitl`` and ``physics``
    (``autopilot_standin.StandinBehaviour``: each a firmware behaviour, firmware-like by
    default)."""
    p.add_argument("--autopilot-standin", choices=STANDIN_FLAVOURS,
                   help="fly each UAV through a stand-in autopilot answering like this one "
                        "(mixed: odd UAVs ArduPilot, even PX4)")
    p.add_argument("--standin-ekf-origins", metavar="N,E,D;...",
                   help="each stand-in's EKF origin, metres from the mission's origin (one for "
                        "all, or one per UAV; default: the mission's origin): their local "
                        "frames differ by these")
    g = p.add_argument_group("stand-in behaviours", "firmware-like by default: landed and "
                             "disarmed, pre-arm checks failing for 5 s, take-off, auto-disarm")
    g.add_argument("--standin-airborne", action="store_true",
                   help="start hovering at the mission altitude, armed, in the hold mode "
                        "(default: landed on a pad --standin-takeoff-m below, disarmed)")
    g.add_argument("--standin-takeoff-m", type=float, default=StandinBehaviour.takeoff_m,
                   metavar="M", help="how far below the mission altitude the pads are "
                                     f"(default {StandinBehaviour.takeoff_m:g})")
    g.add_argument("--standin-prearm-fail-s", default=str(StandinBehaviour.prearm_fail_s),
                   metavar="S[,S...]", help="the pre-arm checks fail this long after boot (one "
                   f"for all, or one per UAV; default {StandinBehaviour.prearm_fail_s:g})")
    g.add_argument("--standin-arm-check", metavar="TEXT",
                   help="an arm-time check that fails although the pre-arm checks pass: every "
                        "ARM is refused with \"Arm: TEXT\" (ArduPilot FAILED, PX4 "
                        "TEMPORARILY_REJECTED)")
    g.add_argument("--standin-origin-after-s", type=float,
                   default=StandinBehaviour.origin_after_s, metavar="S",
                   help="no EKF origin (no local position) before this "
                        f"(default {StandinBehaviour.origin_after_s:g})")
    g.add_argument("--standin-boot-s", default="0", metavar="S[,S...]",
                   help="each stand-in's clock at the simulation's 0 (time_boot_ms; one for "
                        "all, or one per UAV; default 0)")
    g.add_argument("--standin-disarm-delay-s", type=float,
                   default=StandinBehaviour.disarm_delay_s, metavar="S",
                   help="auto-disarm after this long armed on the ground (DISARM_DELAY, "
                        f"COM_DISARM_PRFLT; 0: never; default {StandinBehaviour.disarm_delay_s:g})")
    g.add_argument("--standin-rc-switch", action="append", default=[], metavar="UAV@S",
                   help="a pilot's RC mode switch on UAV S s (simulation time) after its "
                        "onboard's setpoints first fly it (ArduPilot to LOITER, PX4 to POSCTL); "
                        "repeatable")
    g.add_argument("--standin-old-mask", action="store_true",
                   help="ArduCopter 4.0's setpoint handling: a velocity + acceleration mask "
                        "stops the vehicle")


def standin_argv(args) -> list[str]:
    """The stand-in flags of ``args`` as the physics process takes them (``sitl`` passes them
    on)."""
    out = ["--standin-takeoff-m", repr(args.standin_takeoff_m),
           "--standin-prearm-fail-s", args.standin_prearm_fail_s,
           "--standin-origin-after-s", repr(args.standin_origin_after_s),
           "--standin-boot-s", args.standin_boot_s,
           "--standin-disarm-delay-s", repr(args.standin_disarm_delay_s)]
    out += ["--standin-airborne"] * args.standin_airborne
    out += ["--standin-old-mask"] * args.standin_old_mask
    out += ["--standin-arm-check", args.standin_arm_check] if args.standin_arm_check else []
    for item in args.standin_rc_switch:
        out += ["--standin-rc-switch", item]
    return out


def standin_behaviours(args, n_uavs: int) -> list[StandinBehaviour]:
    """Each UAV's stand-in behaviour from the flags (ValueError naming a bad one)."""
    prearm = parse_per_uav(args.standin_prearm_fail_s, n_uavs, "--standin-prearm-fail-s", 0.0,
                           1e6)
    boot = parse_per_uav(args.standin_boot_s, n_uavs, "--standin-boot-s", 0.0, 3.9e6)
    switches = parse_rc_switches(args.standin_rc_switch, n_uavs)
    return [StandinBehaviour(start_landed=not args.standin_airborne,
                             takeoff_m=args.standin_takeoff_m, prearm_fail_s=prearm[i],
                             arm_check_text=args.standin_arm_check,
                             origin_after_s=args.standin_origin_after_s, boot_s=boot[i],
                             disarm_delay_s=args.standin_disarm_delay_s,
                             rc_switch_after_s=switches.get(i + 1),
                             old_mask_handling=args.standin_old_mask)
            for i in range(n_uavs)]


def add_link_shaping_arguments(p) -> None:
    """The link shaper's flags (``mavlink_fleet.link_shaper``), the same on ``slungload sitl``
    and on every process it starts."""
    g = p.add_argument_group("link shaper", "fault injection at the socket: loss and delay on "
                             "the datagrams this process sends to the chosen peers")
    g.add_argument("--link-loss", type=float, default=0.0, metavar="PCT",
                   help="drop PCT %% of the datagrams on the shaped links, in [0, 100] "
                        "(default 0; deterministic per message and attempt, seeded)")
    g.add_argument("--link-latency-ms", type=float, default=0.0, metavar="MS",
                   help="delay every kept datagram by at least MS ms, >= 0 (default 0)")
    g.add_argument("--link-jitter-ms", type=float, default=0.0, metavar="MS",
                   help="and by a further 0..MS ms, uniform (datagrams may overtake one "
                        "another), >= 0 (default 0)")
    g.add_argument("--link-seed", type=int, default=0, metavar="N",
                   help="seed of the drops and delays, in [0, 2^32 - 1] (default 0)")
    g.add_argument("--link-peers", default="all", metavar="all|PAIR[,PAIR]",
                   help=f"the links shaped: all (default) or pairs of {', '.join(PAIRS)}")


def add_signing_arguments(p) -> None:
    """MAVLink 2 signing flags of one process (``mavlink_fleet.signing``): with a key, every
    frame it sends is signed and every frame it takes in must be signed with that key."""
    g = p.add_argument_group("signing", "MAVLink 2 message signing (none of these: unsigned)")
    k = g.add_mutually_exclusive_group()
    k.add_argument("--signing-key", metavar="FILE",
                   help="the key file (64 hex digits, as `slungload keygen` writes)")
    k.add_argument("--signing-passphrase", metavar="TEXT",
                   help="the key is SHA-256 of TEXT (MAVProxy's `signing setup TEXT`)")


def signing_key(args) -> bytes | None:
    """The key the flags name, or None (unsigned); SystemExit naming the flag when unusable."""
    try:
        if getattr(args, "signing_key", None):
            return signing.read_key(Path(args.signing_key))
        if getattr(args, "signing_passphrase", None) is not None:
            return signing.key_from_passphrase(args.signing_passphrase)
    except (OSError, ValueError) as err:
        raise SystemExit(f"slungload: --signing-key/--signing-passphrase: {err}") from None
    return None


def process_signing(args, link_id: int) -> signing.Signing | None:
    """This process's signing (its own link id), or None when the flags give no key."""
    key = signing_key(args)
    return None if key is None else signing.Signing(key, link_id=link_id)


def signing_totals(stats: list[signing.SigningStats]) -> signing.SigningStats:
    """The sum of several links' counts (the physics' stand-in autopilots)."""
    total = signing.SigningStats()
    for st in stats:
        for f in dataclasses.fields(total):
            setattr(total, f.name, getattr(total, f.name) + getattr(st, f.name))
    return total


def signing_report(link) -> str | None:
    return None if link.signing is None else link.signing.stats.summary()


def link_shaping(args) -> LinkShaping:
    """The validated shaper config of the flags (ValueError naming the flag and its range)."""
    return LinkShaping(loss_pct=args.link_loss, latency_ms=args.link_latency_ms,
                       jitter_ms=args.link_jitter_ms, seed=args.link_seed,
                       peers=args.link_peers)


def link_shaping_argv(shaping: LinkShaping | None) -> list[str]:
    """The flags that give a child process the same shaper (none if it does nothing)."""
    if shaping is None or not shaping.active:
        return []
    return ["--link-loss", repr(shaping.loss_pct), "--link-latency-ms", repr(shaping.latency_ms),
            "--link-jitter-ms", repr(shaping.jitter_ms), "--link-seed", str(shaping.seed),
            "--link-peers", shaping.peers]


def process_shaper(args, role: str, ports: contract.Ports, n_uavs: int,
                   known: dict[tuple[str, int], str] | None = None) -> LinkShaper | None:
    """This process's shaper from its flags, or None when they ask for nothing. ``known``:
    peers given by address (--physics, --gcs), whose role their port may not tell."""
    shaping = link_shaping(args)
    if not shaping.active:
        return None
    return LinkShaper(shaping, role=role, peer_roles=PeerRoles(ports, n_uavs, known=known))


def shaper_report(shaper: LinkShaper | None) -> str | None:
    """What a process's shaper did, for its last log lines (None without one)."""
    if shaper is None:
        return None
    return f"link shaper ({shaper.shaping.describe()}): {shaper.stats.summary()}"


def open_link(who: str, port: int, **kwargs) -> transport.Link:
    """``transport.Link(port, **kwargs)``, or a ValueError naming the port, who wanted it and
    the usual cause (another fleet on the host: ``--port-offset``) when it cannot be bound."""
    try:
        return transport.Link(port, **kwargs)
    except OSError as exc:
        host = kwargs.get("host", contract.HOST)
        raise ValueError(f"UDP port {port} on {host} ({who}) cannot be bound: "
                         f"{exc.strerror or exc}. Is another fleet running on this host? Give "
                         "every process of this one the same --port-offset N") from None


def _mission(args):
    from slungload.mission import load_mission

    return load_mission(args.mission)


def main_physics(args) -> int:
    from slungload.processes.physics_node import PhysicsNode, log
    from slungload.runner import make_world

    _stop_on_sigterm()
    mission = _mission(args)
    ports = contract.Ports.shifted(args.port_offset)
    host = args.host
    onboard = [(args.onboard_host, ports.onboard(i)) for i in range(1, mission.world.n_uavs + 1)]
    gcs = contract.parse_addr(args.gcs) if args.gcs else (host, ports.gcs)
    shaper = process_shaper(args, "physics", ports, mission.world.n_uavs,
                            {gcs: "gcs", **{a: "onboard" for a in onboard}})
    link = open_link("the physics", ports.physics, src_system=1,
                     src_component=contract.COMP_AUTOPILOT, host=host, shaper=shaper,
                     signing=process_signing(args, contract.LINK_ID_PHYSICS))
    resend = {}  # lockstep: a step's state is re-sent after this long without every answer
    if shaper is not None and shaper.shaping.applies("physics", "onboard"):
        # shaped onboard links: soon after the round trip the shaper adds (a lost state or
        # answer would otherwise cost the default 0.2 s a time)
        added_ms = shaper.shaping.latency_ms + shaper.shaping.jitter_ms
        resend["resend_s"] = 0.01 + 2e-3 * added_ms
    standin_links = loops = behaviours = None
    world_mission = mission
    if args.autopilot_standin:
        behaviours = standin_behaviours(args, mission.world.n_uavs)
        if behaviours[0].start_landed:  # the stand-ins' pads: the world starts there
            world_mission = dataclasses.replace(mission, flight=dataclasses.replace(
                mission.flight, altitude_m=mission.flight.altitude_m - behaviours[0].takeoff_m))
        from onboard.inner_loop import InnerLoopBank

        # the stand-in autopilots' own loops: velocity and attitude control of every UAV
        loops = InnerLoopBank(mission.inner, mission.world.vehicle, mission.world.n_uavs,
                              gravity_m_s2=mission.world.gravity_m_s2)
        # signed as the onboards' autopilot links are (ArduPilot and PX4 with a key set)
        standin_links = [open_link(f"stand-in autopilot {i}", ports.standin(i),
                                   src_system=i, src_component=contract.COMP_AUTOPILOT,
                                   host=host,
                                   signing=process_signing(args, contract.LINK_ID_PHYSICS))
                         for i in range(1, mission.world.n_uavs + 1)]
    from onboard.inner_loop import InnerLoopBank

    # the simulated autopilots' failsafe: hold and descend a UAV whose commands stopped
    failsafe_loops = InnerLoopBank(mission.inner, mission.world.vehicle, mission.world.n_uavs,
                                   gravity_m_s2=mission.world.gravity_m_s2)
    speed = math.inf if args.lockstep else args.speed
    if args.free_running and math.isinf(speed):
        raise ValueError("--free-running needs a finite --speed (it steps by the wall clock)")
    node = PhysicsNode(make_world(world_mission), link, onboard_addrs=onboard, gcs_addr=gcs,
                       inner_dt_s=mission.inner.dt_s, lockstep=not args.free_running,
                       speed=speed,
                       max_time_s=mission.physics_time_limit_s,
                       standin=args.autopilot_standin, standin_links=standin_links,
                       standin_ekf_offsets=(None if args.standin_ekf_origins is None else
                                            parse_ekf_offsets(args.standin_ekf_origins,
                                                              mission.world.n_uavs)),
                       standin_behaviours=behaviours,
                       standin_loops=loops, altitude_m=mission.flight.altitude_m,
                       telemetry_hz=args.telemetry_hz, outer_dt_s=mission.mpc.dt_s,
                       failsafe=mission.failsafe, failsafe_loops=failsafe_loops,
                       origin=mission.origin, **resend)
    mode = clock_text(speed, free_running=args.free_running)
    if args.autopilot_standin:
        mode += f", stand-in {args.autopilot_standin} autopilots"
    with transport.BootBeacon(link, gcs, mav_type=mavlink.MAV_TYPE_GENERIC,
                         autopilot=mavlink.MAV_AUTOPILOT_INVALID, src_system=contract.SYS_PAYLOAD,
                         src_component=contract.COMP_AUTOPILOT):
        log(f"compiled in {node.warm_up():.1f} s")
    log(f"{mission.name}: {mission.world.n_uavs} UAVs, {mode}, port {link.port}; ready")
    try:
        stats = node.run()
    except KeyboardInterrupt:
        stats = node.stats
    log(f"stopped at t = {node.world.time_s:.2f} s after {stats.steps} steps, "
        f"{stats.missed} missed commands")
    for why, n in node.refusals.by_reason.items():
        log(f"refused {n} x {why}")
    if (report := shaper_report(link.shaper)) is not None:
        log(report)
    if (report := signing_report(link)) is not None:
        log(report)
    standin_signing = None
    if standin_links and standin_links[0].signing is not None:
        standin_signing = signing_totals([ln.signing.stats for ln in standin_links])
        log(f"stand-in autopilots {standin_signing.summary()}")
    if args.stats:
        doc = {"steps": stats.steps, "missed": stats.missed, "n_uavs": mission.world.n_uavs,
               "free_running": bool(args.free_running),
               "speed": None if math.isinf(speed) else speed,
               "sim_time_s": node.world.time_s, "wall_s": stats.wall_s,
               "flight_sim_s": stats.steps * node.dt, "flight_wall_s": stats.flight_wall_s,
               "longest_late_steps": stats.longest_late_steps,
               "failsafe_uavs": [int(i) for i in stats.failsafe_uavs],
               "refused": stats.refused,
               "signing": (None if link.signing is None
                           else dataclasses.asdict(link.signing.stats)),
               "standin_signing": (None if standin_signing is None
                                   else dataclasses.asdict(standin_signing))}
        if node.standin is not None:
            doc["standin"] = [{"flavour": ap.flavour.value, "custom_mode": ap.custom_mode_now,
                               "armed": ap.armed, "landed": ap.landed,
                               "rc_switched": ap.rc_switched,
                               "rc_switched_wall_unix_s": node.rc_switched_wall[i],
                               **{k: v for k, v in dataclasses.asdict(ap.counts).items()
                                  if k != "commands"},
                               "last_setpoint_s": (None if math.isinf(ap.counts.last_setpoint_s)
                                                   else ap.counts.last_setpoint_s),
                               "commands": {str(k): n for k, n in ap.counts.commands.items()}}
                              for i, ap in enumerate(node.standin)]
        atomic_file.write_text(Path(args.stats), json.dumps(doc))
    return 0


def main_onboard(args) -> int:
    from slungload.processes.onboard_node import OnboardNode, log

    _stop_on_sigterm()
    mission = _mission(args)
    i = args.id
    if not 1 <= i <= mission.world.n_uavs:
        raise ValueError(f"--id = {i} is out of range [1, {mission.world.n_uavs}]")
    ports = contract.Ports.shifted(args.port_offset)
    physics = contract.parse_addr(args.physics) if args.physics else (args.host, ports.physics)
    gcs = contract.parse_addr(args.gcs) if args.gcs else (args.host, ports.gcs)
    shaper = process_shaper(args, "onboard", ports, mission.world.n_uavs,
                            {physics: "physics", gcs: "gcs"})
    link = open_link(f"onboard {i}", ports.onboard(i), src_system=i,
                     src_component=contract.COMP_ONBOARD, host=args.host, shaper=shaper,
                     signing=process_signing(args, contract.link_id_onboard(i)))
    autopilot = None
    if args.autopilot:
        os.environ.setdefault("MAVLINK20", "1")  # mavutil reads it on import: MAVLink 2
        from pymavlink import mavutil

        from slungload.processes.autopilot_link import AutopilotLink

        conn = mavutil.mavlink_connection(args.autopilot, baud=args.baud, source_system=i,
                                          source_component=contract.COMP_ONBOARD)
        ap_signing = process_signing(args, contract.link_id_onboard(i))
        if ap_signing is not None:  # the autopilot has the key too (README: real autopilots)
            from mavlink_fleet.signed_connection import SignedConnection

            conn = SignedConnection(conn, ap_signing)
        # its state at the inner loop's rate: each one answered with a setpoint, as the inner
        # loop would answer it
        autopilot = AutopilotLink(conn, i, altitude_m=mission.flight.altitude_m,
                                  stream_hz=1.0 / mission.inner.dt_s,
                                  mission_origin=mission.origin, log=lambda text: log(i, text))
        log(i, f"autopilot link {args.autopilot}"
            + (", signed" if ap_signing is not None else ", unsigned"))
    with transport.BootBeacon(link, gcs, mav_type=mavlink.MAV_TYPE_ONBOARD_CONTROLLER,
                         autopilot=mavlink.MAV_AUTOPILOT_INVALID, src_system=i,
                         src_component=contract.COMP_ONBOARD):
        node = OnboardNode(i, link, mpc=mission.mpc, inner=mission.inner,
                           vehicle=mission.world.vehicle,
                           gravity_m_s2=mission.world.gravity_m_s2,
                           altitude_m=mission.flight.altitude_m, physics_addr=physics,
                           gcs_addr=gcs, lockstep=not args.free_running and autopilot is None,
                           autopilot=autopilot,
                           climb_gain_1_s=mission.flight.autopilot_climb_gain_1_s,
                           max_climb_m_s=mission.flight.autopilot_max_climb_m_s,
                           failsafe=mission.failsafe,
                           max_time_s=mission.physics_time_limit_s,
                           fence=waypoint_fence(mission))
        log(i, f"compiled in {node.warm_up():.1f} s")
        if args.delay_ready_s > 0:  # fault injection (tests): a process slow to be ready
            log(i, f"delaying ready by {args.delay_ready_s:g} s")
            time.sleep(args.delay_ready_s)
    batch = node.lockstep and _throughput_scheduling()
    if node.worker is not None:  # the MPC solves in a thread: hand the GIL over sooner
        from onboard.outer_worker import shorten_gil_switch_interval

        shorten_gil_switch_interval()
    log(i, f"listening on {link.port}, physics {physics}, gcs {gcs}"
        + (" (lockstep: SCHED_BATCH)" if batch else ""))
    try:
        node.run()
    except KeyboardInterrupt:
        log(i, "stopped by a signal before the mission ended")
        return 143
    finally:
        if (report := shaper_report(link.shaper)) is not None:
            log(i, report)
        if (report := signing_report(link)) is not None:
            log(i, report)
        if autopilot is not None and (ap := getattr(autopilot.conn, "signing", None)):
            log(i, f"autopilot link {ap.stats.summary()}")
    if node.bad_states:
        log(i, f"{node.bad_states} implausible states refused (not finite / not a unit "
            "quaternion)")
    for why, n in node.refusals.by_reason.items():
        log(i, f"refused {n} x {why}")
    if node.physics_lost:
        return 3
    log(i, f"done: {node.soft_steps} soft, {node.fallback_steps} "
        f"fallback MPC steps, {node.late_waypoints} late way-points, "
        f"{node.missing_slots} way-point slots held (not yet arrived)")
    if node.worker is not None:
        log(i, f"outer loop in a background thread (nice +{node.worker.nice}: "
            f"{'yes' if node.worker.lowered else 'not available'}): {node.worker.skipped} "
            f"instants skipped while the solver was busy"
            + "".join(f"; error {e}" for e in node.worker.errors[:3]))
    return 0


def waypoint_fence(mission) -> inbound.Fence:
    """Where an onboard takes a way-point: inside the MPC's position bounds (north, east of
    (21)'s state box) and outside every no-fly zone grown by the UAV's radius (the hard limit;
    the planner keeps delta more)."""
    lo, hi = mission.mpc.state_lower, mission.mpc.state_upper
    d = mission.world.vehicle.radius_m
    return inbound.Fence(north_m=(lo[0], hi[0]), east_m=(lo[2], hi[2]),
                         circles=tuple((float(z.centre_ne_m[0]), float(z.centre_ne_m[1]),
                                        float(z.radius_m + d)) for z in mission.zones))


def main_gcs(args) -> int:
    from slungload.event_log import EventLog
    from slungload.processes.gcs_node import FirstHalf, GroundStation, MissionNotStarted, log
    from slungload.run_folder import BetaPathsAhead, write_run

    _stop_on_sigterm()
    mission = _mission(args)
    ports = contract.Ports.shifted(args.port_offset)
    out = Path(args.out) if args.out else None
    before = None
    if args.resume:
        if out is None:
            raise SystemExit("slungload gcs: --resume needs --out RUN_FOLDER (the folder the "
                             "ground station before it flew into)")
        try:  # read before anything is appended to its tlog
            before = FirstHalf.read(out, mission.world.n_uavs)
        except ValueError as err:
            raise SystemExit(f"slungload gcs: {err}") from None
    tlog = None
    if out is not None:
        out.mkdir(parents=True, exist_ok=True)
        tlog = transport.TlogWriter(str(out / "flight.tlog"))
    link = open_link("the ground station", ports.gcs, src_system=contract.SYS_GCS,
                     src_component=contract.COMP_GCS, host=args.host, tlog=tlog,
                     shaper=process_shaper(args, "gcs", ports, mission.world.n_uavs),
                     signing=process_signing(args, contract.LINK_ID_GCS))
    forward = [contract.parse_addr(a) for a in args.forward]
    events = EventLog(out / "events.jsonl" if out is not None else None)
    n = mission.world.n_uavs
    gs = GroundStation(mission, link, forward=forward, events=events,
                       onboard_port=lambda i: ports.onboard(i) if 1 <= i <= n else None)
    beta = BetaPathsAhead(mission) if out is not None and mission.planner is not None else None
    log(f"{mission.name}: listening on {link.port}, forwarding to {forward}")
    interrupted = False
    try:
        if before is not None:
            gs.replay(before)
            gs.start_resumed()
        else:
            gs.start()
        gs.fly()
    except MissionNotStarted as why:
        # said at the ground station and to its viewers; nothing was flown, no run folder
        log(f"the mission did not start: {why}")
        events.write("mission_over", sim_s=gs.sim_time_s or None, completed=False,
                     reason=f"not started: {why}", t_s=0.0)
        gs.final_state, gs.final_reason, gs.over = "failed", f"not started: {why}", True
        gs._status(force=True)
        link.close()
        events.close()
        return 4
    except KeyboardInterrupt:
        interrupted = not gs.over  # over: the mission had ended, the disarm was cut short
        log("interrupted: writing what was flown")
    if (report := shaper_report(link.shaper)) is not None:  # before the slow writes
        log(report)
    if (report := signing_report(link)) is not None:
        log(report)
    for why, n in gs.refusals.by_reason.items():
        log(f"refused {n} x {why}")
    if interrupted and not gs.rec.series(gs.t0).time_s.size:  # nothing flown to measure
        log("interrupted before any telemetry: no run folder")
        events.write("mission_over", sim_s=None, completed=False,
                     reason="interrupted before the flight", t_s=0.0)
        link.close()
        events.close()
        return 0
    metrics, series = gs.metrics(interrupted=interrupted)
    doc = metrics.as_dict()
    events.write("mission_over", sim_s=gs.sim_time_s, completed=doc["completed"],
                 reason=doc["failure_reason"], t_s=doc["sim_time_s"])
    gs.final_reason = doc["failure_reason"]
    gs.final_state = "completed" if doc["completed"] else "failed"
    gs._status(force=True)
    if out is not None:
        began = time.perf_counter()
        # how each wire's slack time was counted ("reported": the physics' count, exact)
        write_run(out, mission, doc, series, beta=beta,
                  extra={"slack_time_counted": list(gs.slack_counted.how)})
        log(f"run folder: {out} (written in {time.perf_counter() - began:.1f} s)")
    link.close()
    events.close()
    if args.json:
        sys.stdout.write(json.dumps(doc) + "\n")
    return 0


def add_process_commands(sub) -> None:
    """Register physics, onboard and gcs on the CLI's subparsers."""
    common = {"default": "paper-obstacles", "help": "built-in name or TOML file"}
    p = sub.add_parser("physics", help="the physics process (the world as a MAVLink peer)")
    p.add_argument("--mission", **common)
    clock = p.add_mutually_exclusive_group()
    clock.add_argument("--speed", type=positive_speed, default=1.0,
                       help="lockstep throttled to X times real time (default 1; a slow host "
                            "slows the flight, never crashes it)")
    clock.add_argument("--lockstep", action="store_true",
                       help="lockstep as fast as the host allows (no wall clock)")
    p.add_argument("--free-running", action="store_true",
                   help="do not wait for the onboards' commands: step at X times real time "
                        "with the newest command (real autopilots, hardware; late commands "
                        "are counted)")
    p.add_argument("--host", default=contract.HOST)
    p.add_argument("--onboard-host", default=contract.HOST)
    p.add_argument("--gcs", type=host_port, help="ground station HOST:PORT")
    p.add_argument("--port-offset", type=port_offset, default=0,
                   help="shift every default port")
    p.add_argument("--stats", help="write step statistics (JSON) here at the end")
    add_standin_arguments(p)
    p.add_argument("--telemetry-hz", type=float, default=contract.TELEMETRY_HZ,
                   help="vehicle and payload telemetry to the ground station, Hz (must divide "
                        f"the inner rate and the outer step; default {contract.TELEMETRY_HZ:g})")
    add_link_shaping_arguments(p)
    add_signing_arguments(p)
    p.set_defaults(func=main_physics)

    o = sub.add_parser("onboard", help="one UAV's onboard process")
    o.add_argument("--id", type=int, required=True, help="UAV id = MAVLink system id (1..M)")
    o.add_argument("--mission", **common)
    o.add_argument("--host", default=contract.HOST)
    o.add_argument("--physics", type=host_port, help="physics HOST:PORT")
    o.add_argument("--gcs", type=host_port, help="ground station HOST:PORT")
    o.add_argument("--free-running", "--paced", dest="free_running", action="store_true",
                   help="for a free-running physics or a real vehicle: never wait for "
                        "way-points, solve the MPC in the background (implied by --autopilot: "
                        "a vehicle's loop must not block)")
    o.add_argument("--delay-ready-s", type=float, default=0.0, metavar="S",
                   help="fault injection for tests: say ready S seconds after compiling")
    o.add_argument("--autopilot", metavar="CONNECTION",
                   help="a real autopilot (pymavlink connection: udpout:HOST:PORT, "
                        "/dev/ttyACM0, tcp:HOST:PORT); the MPC then streams velocity setpoints")
    o.add_argument("--baud", type=int, default=921600, help="serial baud rate")
    o.add_argument("--port-offset", type=port_offset, default=0)
    add_link_shaping_arguments(o)
    add_signing_arguments(o)
    o.set_defaults(func=main_onboard)

    g = sub.add_parser("gcs", help="the ground station process (planner, fleet, metrics)")
    g.add_argument("--mission", **common)
    g.add_argument("--host", default=contract.HOST)
    g.add_argument("--forward", action="append", default=[], type=host_port,
                   help=f"forward telemetry to HOST:PORT (e.g. {contract.HOST}:"
                        f"{contract.PORT_GCS_FORWARD}); repeatable")
    g.add_argument("--out", help="write the run folder here")
    g.add_argument("--resume", action="store_true",
                   help="take over the unfinished mission of a ground station that flew into "
                        "--out and died: its telemetry read back from the folder's tlog, the "
                        "mission resumed from where the payload is; one run folder")
    g.add_argument("--json", action="store_true")
    g.add_argument("--port-offset", type=port_offset, default=0)
    add_link_shaping_arguments(g)
    add_signing_arguments(g)
    g.set_defaults(func=main_gcs)
