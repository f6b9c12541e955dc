"""The ``slungload`` console script (DESIGN.md, command-line contract).

``--json`` prints exactly one JSON object on stdout; logs and progress go to stderr.
"""

from __future__ import annotations

import argparse
import contextlib
import json
import sys
from pathlib import Path


def _print_result(result: dict, as_json: bool) -> None:
    if as_json:
        sys.stdout.write(json.dumps(result) + "\n")
    else:
        sys.stdout.write(json.dumps(result, indent=2) + "\n")


def _sitl_signing_key(args: argparse.Namespace) -> bytes | str | None:
    """The launcher's signing: None (--no-signing), the key of --signing-key or
    --signing-passphrase, or "new" (a fresh key per run)."""
    if args.no_signing:
        return None
    from slungload.processes.commands import signing_key

    key = signing_key(args)
    return "new" if key is None else key


def _cmd_keygen(args: argparse.Namespace) -> int:
    from mavlink_fleet import signing

    out = Path(args.out)
    if out.exists():
        raise SystemExit(f"slungload keygen: {out} exists (not overwritten)")
    signing.write_key(out, signing.new_key())
    print(f"slungload keygen: wrote {out} (mode 0600); give it to every process with "
          f"--signing-key {out}", file=sys.stderr)
    return 0


def _cmd_bench(args: argparse.Namespace) -> int:
    from slungload.bench import BENCHES

    print(f"bench {args.what}: running (medians over repeats)...", file=sys.stderr)
    _print_result(BENCHES[args.what](), args.json)
    return 0


@contextlib.contextmanager
def _flag_named(flag: str, field: str, metavar: str):
    """A config's refusal of a value given by a flag, re-worded to name the flag (the user
    typed ``--gust``, not ``gust.amplitude_ned_m_s``), the field it sets said after."""
    try:
        yield
    except ValueError as exc:
        text = str(exc)
        for k, name in enumerate(metavar.split()):  # gust.amplitude_ned_m_s[1] -> --gust GY
            text = text.replace(f"{field}[{k}]", f"{flag} {name}")
        text = text.replace(field, flag)
        raise ValueError(f"{text} (the mission's atmosphere.{field})") from None


def _apply_disturbance_flags(mission, args):
    """--turbulence and --gust and --seed override the mission's atmosphere and seed."""
    import dataclasses

    from vehicle_sim.atmosphere import GustConfig, TurbulenceConfig

    air = mission.atmosphere
    if args.turbulence is not None:
        with _flag_named("--turbulence", "turbulence.w20_m_s", "W20_M_S"):
            air = dataclasses.replace(
                air, turbulence=TurbulenceConfig(**{**dataclasses.asdict(air.turbulence),
                                                    "w20_m_s": args.turbulence}))
    if args.gust is not None:
        with _flag_named("--gust", "gust.amplitude_ned_m_s", "GX GY GZ"):
            air = dataclasses.replace(
                air, gust=GustConfig(**{**dataclasses.asdict(air.gust),
                                        "amplitude_ned_m_s": tuple(args.gust)}))
    seed = mission.seed if args.seed is None else args.seed
    if seed < 0:
        raise ValueError(f"--seed = {seed} must be >= 0")
    return dataclasses.replace(mission, atmosphere=air, seed=seed)


def _cmd_simulate(args: argparse.Namespace) -> int:
    from slungload.mission import load_mission
    from slungload.run_folder import write_run
    from slungload.runner import run_mission, stderr_progress

    mission = _apply_disturbance_flags(load_mission(args.mission), args)
    print(f"simulate {mission.name}: seed {mission.seed}, W20 "
          f"{mission.atmosphere.turbulence.w20_m_s} m/s, gust "
          f"{list(mission.atmosphere.gust.amplitude_ned_m_s)} m/s", file=sys.stderr)
    result = run_mission(mission, progress=stderr_progress)
    metrics = result.metrics.as_dict()
    if args.out:
        out = write_run(Path(args.out), mission, metrics, result.series,
                        extra={"breakdown_s": result.breakdown_s,
                               "planner_held_steps": result.planner_held_steps})
        print(f"run folder: {out}", file=sys.stderr)
    _print_result(metrics, args.json)
    return 0 if metrics["completed"] else 1


def _cmd_sitl(args: argparse.Namespace) -> int:
    import math
    import signal
    import time

    from slungload.processes.commands import link_shaping

    launched = time.time()
    shaping = link_shaping(args)  # refused here, naming the flag, before anything starts

    def _interrupt(signum, frame):  # SIGTERM like Ctrl-C: stop every process we started
        raise KeyboardInterrupt

    signal.signal(signal.SIGTERM, _interrupt)
    from slungload.mission import load_mission
    from slungload.sitl import SitlError, run_sitl

    mission = load_mission(args.mission)
    if args.standin_ekf_origins is not None:
        from slungload.processes.autopilot_standin import parse_ekf_offsets

        if not args.autopilot_standin:
            raise ValueError("--standin-ekf-origins needs --autopilot-standin")
        parse_ekf_offsets(args.standin_ekf_origins, mission.world.n_uavs)  # refused here
    from slungload.processes.commands import standin_argv, standin_behaviours

    standin_behaviours(args, mission.world.n_uavs)  # a bad stand-in flag refused here
    out = Path(args.out) if args.out else Path("runs") / f"{mission.name}-sitl-{time.strftime('%Y%m%d-%H%M%S')}"
    speed = math.inf if args.lockstep else args.speed
    if args.free_running and math.isinf(speed):
        raise ValueError("--free-running needs a finite --speed (it steps by the wall clock)")
    code = None
    told: list[dict] = []  # the outcome, once told while the web view stayed up

    def _web_stays(metrics: dict) -> None:
        """The flight is over, the web view still shows its end: tell the outcome, then keep
        the page up until Ctrl-C (or SIGTERM)."""
        for line in outcome_lines(metrics, out):
            print(line, flush=True)
        told.append(metrics)
        print(f"sitl: the web view http://127.0.0.1:{args.port} keeps showing the flight's "
              "end; Ctrl-C closes it", file=sys.stderr, flush=True)
        try:
            while True:
                signal.pause()
        except KeyboardInterrupt:
            pass

    # a person at a terminal may be watching the page; a script is not and expects the end
    stays = (not args.no_web and not args.json and sys.stdin.isatty()
             and sys.stdout.isatty())
    try:
        metrics = run_sitl(mission, out, speed=speed, free_running=args.free_running,
                           standin=args.autopilot_standin,
                           standin_ekf_origins=args.standin_ekf_origins,
                           standin_args=standin_argv(args),
                           web_port=None if args.no_web else args.port,
                           port_offset=args.port_offset, launched_unix_s=launched,
                           link_shaping=shaping, signing_key=_sitl_signing_key(args),
                           log=lambda s: print(s, file=sys.stderr, flush=True),
                           after_flight=_web_stays if stays else None)
    except SitlError as exc:
        print(f"slungload sitl: {exc}", file=sys.stderr)
        metrics, code = exc.outcome_metrics(), 1
    except KeyboardInterrupt:  # every process stopped; the ground station wrote what it could
        path = out / "metrics.json"
        metrics = json.loads(path.read_text()) if path.is_file() else {
            "completed": False, "failure_reason": "interrupted (no metrics were written)",
            "sim_time_s": None}
        code = 130
    if args.json:
        _print_result(metrics, True)
    elif not told:
        for line in outcome_lines(metrics, out):
            print(line, flush=True)
    if code is not None:
        return code
    return 0 if metrics["completed"] else 1


def outcome_lines(metrics: dict, run_dir: Path) -> list[str]:
    """The end of a flight in plain words: COMPLETED/FAILED with the figures that matter (or the
    reason: a criterion, "interrupted", a process that died), the run folder, how to replay it,
    and (free-running) the late motor commands."""
    if metrics["completed"]:
        head = (f"COMPLETED in {metrics['sim_time_s']:.1f} s: E_mean {metrics['e_mean_m']:.3f} m, "
                f"E_max {metrics['e_max_m']:.2f} m, max tilt {metrics['max_tilt_deg']:.1f} deg, "
                f"run folder {run_dir}")
    else:
        t = metrics.get("sim_time_s")
        when = "" if t is None else f" at t = {t:.1f} s"
        head = f"FAILED{when}: {metrics['failure_reason']}; run folder {run_dir}"
    lines = [head]
    stats = run_dir / "physics_stats.json"
    if stats.is_file():
        s = json.loads(stats.read_text())
        if s.get("free_running"):
            total = max(1, s["steps"] * s["n_uavs"])
            lines.append(f"free-running: {s['missed']} late motor commands of {total} "
                         f"({100.0 * s['missed'] / total:.2f} %)")
    lines.append(f"replay: slungload replay {run_dir}")
    return lines


def _cmd_soak(args: argparse.Namespace) -> int:
    import time

    out = Path(args.out) if args.out else Path("runs") / f"soak-{args.what}-{time.strftime('%Y%m%d-%H%M%S')}"
    say = lambda s: print(s, file=sys.stderr, flush=True)  # noqa: E731
    if args.what == "fuzz":
        from slungload.fuzz_soak import soak_fuzz

        summary = soak_fuzz(args.messages, out, rate_hz=args.rate, seed=args.seed,
                            mission=args.mission, log=say)
    elif args.what == "autopilots":
        from slungload.autopilot_soak import FLAVOURS, soak_autopilots

        summary = soak_autopilots(out, mission=args.mission,
                                  flavours=tuple(args.flavour or FLAVOURS), log=say)
    elif args.what == "forge":
        from slungload.forge_soak import soak_forge

        summary = soak_forge(args.per_kind, out, mission=args.mission, speed=args.speed,
                             log=say)
        summary = {**summary, "runs": 1, "passed": int(summary["passed"])}
    else:
        from slungload.soak import soak_kill_gcs

        summary = soak_kill_gcs(args.runs, out, seed=args.seed, log=say)
    if args.json:
        _print_result(summary, True)
    else:
        print(f"soak {args.what}: {summary['passed']}/{summary['runs']} runs passed; "
              f"runs in {out}", flush=True)
    return 0 if summary["passed"] == summary["runs"] else 1


def _cmd_report(args: argparse.Namespace) -> int:
    from slungload.run_folder import redraw
    from slungload.sweep.driver import is_sweep_dir, report_sweep

    path = Path(args.run_dir)
    for p in report_sweep(path) if is_sweep_dir(path) else redraw(path):
        print(p)
    return 0


def _cmd_missions(args: argparse.Namespace) -> int:
    from slungload.mission import builtin_missions

    for name, about in builtin_missions():
        print(f"{name}\t{about}")
    return 0


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(
        prog="slungload",
        description="SITL ground station for a multicopter swarm carrying a slung payload.",
    )
    sub = parser.add_subparsers(dest="command", required=True)
    bench = sub.add_parser("bench", help="benchmarks that print figures")
    bench.add_argument("what", choices=["physics", "control", "mission", "sitl", "codec", "onboard"])
    bench.add_argument("--json", action="store_true", help="one JSON object on stdout")
    bench.set_defaults(func=_cmd_bench)

    sim = sub.add_parser("simulate", help="the whole system in one process")
    sim.add_argument("--mission", default="paper-obstacles", help="built-in name or TOML file")
    sim.add_argument("--turbulence", type=float, metavar="W20_M_S", help="Von Karman W20 (m/s)")
    sim.add_argument("--gust", type=float, nargs=3, metavar=("GX", "GY", "GZ"),
                     help="1-cosine gust amplitude, NED (m/s)")
    sim.add_argument("--seed", type=int)
    sim.add_argument("--out", help="write the run folder here")
    sim.add_argument("--json", action="store_true", help="one JSON object on stdout")
    sim.set_defaults(func=_cmd_simulate)

    st = sub.add_parser("sitl", help="the SITL fleet: physics, onboards, ground station, web")
    st.add_argument("--mission", default="paper-obstacles", help="built-in name or TOML file")
    from slungload.processes.commands import positive_speed

    clock = st.add_mutually_exclusive_group()
    clock.add_argument("--speed", type=positive_speed, default=1.0,
                       help="lockstep throttled to X times real time (default 1): the physics "
                            "never steps without every UAV's command nor ahead of the wall clock; "
                            "a slow host slows the flight, never crashes it")
    clock.add_argument("--lockstep", action="store_true",
                       help="lockstep as fast as the host allows")
    st.add_argument("--free-running", action="store_true",
                    help="the physics steps by the wall clock at --speed with the newest "
                         "commands, late ones counted (as with real autopilots or hardware)")
    st.add_argument("--no-web", action="store_true", help="do not start the web view")
    from slungload.ports import port_number, port_offset

    st.add_argument("--port", type=port_number, default=8080,
                    help="web view port, 1-65535 (default 8080)")
    st.add_argument("--out", help="run folder (default runs/NAME-sitl-TIME)")
    st.add_argument("--port-offset", type=port_offset, default=0,
                    help="shift every MAVLink port by N (a second fleet on this host)")
    st.add_argument("--json", action="store_true", help="one JSON object on stdout")
    from slungload.processes.commands import add_link_shaping_arguments, add_standin_arguments

    add_link_shaping_arguments(st)
    add_standin_arguments(st)
    sg = st.add_argument_group("signing", "MAVLink 2 signing of every link (default: on, a "
                               "fresh random key per run, in the run folder as signing.key)")
    k = sg.add_mutually_exclusive_group()
    k.add_argument("--signing-key", metavar="FILE",
                   help="use this key file (64 hex digits: `slungload keygen`)")
    k.add_argument("--signing-passphrase", metavar="TEXT",
                   help="the key is SHA-256 of TEXT (MAVProxy's `signing setup TEXT`)")
    k.add_argument("--no-signing", action="store_true",
                   help="unsigned links (for peers that cannot sign)")
    st.set_defaults(func=_cmd_sitl)

    kg = sub.add_parser("keygen", help="write a new random MAVLink 2 signing key (0600)")
    kg.add_argument("out", help="the key file to write (64 hex digits)")
    kg.set_defaults(func=_cmd_keygen)

    soak = sub.add_parser("soak", help="fault-injection soaks: kill-gcs (kill -9 the ground "
                                       "station at a random time of N runs, check that no data "
                                       "is lost), fuzz (random valid-CRC messages at every "
                                       "process of a flying fleet), forge (issue 13's forged "
                                       "packets unsigned, wrong-key and replayed at a signed "
                                       "fleet: all counted, the flight the clean one), "
                                       "autopilots (the mission through firmware-like "
                                       "ArduPilot and PX4 stand-ins and through simple ones: "
                                       "E_max within 0.1 m)")
    soak.add_argument("what", choices=["kill-gcs", "fuzz", "forge", "autopilots"])
    soak.add_argument("--per-kind", type=int, default=10_000,
                      help="forge: datagrams of each kind, unsigned and wrong-key each "
                           "(default 10,000)")
    soak.add_argument("--speed", type=float, default=1.0,
                      help="forge: the forged flight's clock, x wall (lockstep; default 1)")
    soak.add_argument("--runs", type=int, default=20, help="kill-gcs: how many runs (default 20)")
    soak.add_argument("--messages", type=int, default=1_000_000,
                      help="fuzz: valid-CRC random messages to send in all (default 1,000,000)")
    soak.add_argument("--rate", type=float, default=1000.0,
                      help="fuzz: datagrams a second (default 1000)")
    soak.add_argument("--mission", default="paper-obstacles",
                      help="fuzz, forge, autopilots: the mission flown (built-in name or TOML "
                           "file)")
    soak.add_argument("--flavour", choices=["ardupilot", "px4"], action="append",
                      help="autopilots: only this stand-in (repeatable; default both)")
    soak.add_argument("--seed", type=int, help="seed of the kill times")
    soak.add_argument("--out", help="where the runs go (default runs/soak-WHAT-TIME)")
    soak.add_argument("--json", action="store_true", help="one JSON object on stdout")
    soak.set_defaults(func=_cmd_soak)

    from slungload.sweep.cli import add_sweep_commands

    add_sweep_commands(sub)

    rep = sub.add_parser("report", help="redraw the figures and tables of a finished run or sweep")
    rep.add_argument("run_dir")
    rep.set_defaults(func=_cmd_report)

    mis = sub.add_parser("missions", help="the built-in missions, one a line")
    mis.set_defaults(func=_cmd_missions)

    from slungload.processes.commands import add_process_commands

    add_process_commands(sub)

    from web.cli import add_web_commands

    add_web_commands(sub)
    return parser


def main(argv: list[str] | None = None) -> int:
    from slungload.processes.parent_watch import watch_parent

    watch_parent()  # started by a launcher: die with it (SLUNGLOAD_PARENT_PID)
    parser = build_parser()
    args = parser.parse_args(argv)
    try:
        return int(args.func(args))
    except ValueError as exc:  # bad user input: say which field, no traceback
        print(f"slungload: error: {exc}", file=sys.stderr)
        return 2
    except KeyboardInterrupt:
        print("slungload: interrupted", file=sys.stderr)
        return 130


if __name__ == "__main__":
    sys.exit(main())
