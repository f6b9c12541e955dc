"""``slungload web`` and ``slungload replay``: ``add_web_commands(subparsers)`` registers both on
the console script; ``python -m web.cli web|replay ...`` runs them on their own.

Both print one line ``web view: http://HOST:PORT`` on stdout (logs go to stderr) and run until
Ctrl-C or SIGTERM.
"""

from __future__ import annotations

import argparse
import signal
import sys
import threading
from pathlib import Path

from mavlink_fleet import contract
from web.server_start import start_server


def _serve(host: str, port: int):
    import contextlib

    import viser

    with contextlib.redirect_stdout(sys.stderr):  # viser's banner is a log, not our output
        return viser.ViserServer(host=host, port=port, label="slungload", verbose=False)


def _shutdown(server) -> None:
    import contextlib

    with contextlib.redirect_stdout(sys.stderr):  # "(viser) Server stopped"
        server.stop()


def _stop_event() -> threading.Event:
    stop = threading.Event()

    def _set(signum, frame):  # noqa: ARG001
        stop.set()

    signal.signal(signal.SIGTERM, _set)
    signal.signal(signal.SIGINT, _set)
    return stop


def _announce(server, what: str, access=None) -> None:
    """The address the page is really served on (stdout, with the control token if there is
    one), and a warning when that is beyond this machine (anyone who reaches it can watch)."""
    host, port = server.get_host(), server.get_port()
    everywhere = host in ("0.0.0.0", "", "::")
    url = (lambda h: access.page_url(h, port)) if access is not None else (
        lambda h: f"http://{h}:{port}")
    print(f"web view: {url(host or '0.0.0.0')}", flush=True)
    if everywhere or not _loopback(host):
        where = "every network interface" if everywhere else host
        also = ""
        if everywhere:
            also = f" (from this machine: {url('127.0.0.1')}"
            if (outward := _outward_address()) is not None:
                also += f"; from the network: {url(outward)}"
            also += ")"
        print(f"[web] WARNING: listening on {where}, port {port}: the page is reachable from "
              f"the network{also}", file=sys.stderr, flush=True)
    print(f"[web] {what}", file=sys.stderr, flush=True)


def _outward_address() -> str | None:
    """This machine's address on its default route (a UDP connect sends nothing), or None."""
    import socket

    try:
        with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as s:
            s.connect(("192.0.2.1", 9))  # TEST-NET-1 (RFC 5737): never answered, never sent
            address = s.getsockname()[0]
    except OSError:
        return None
    return None if address.startswith("127.") or address == "0.0.0.0" else address


def _loopback(host: str) -> bool:
    import ipaddress
    import socket

    try:
        return ipaddress.ip_address(socket.gethostbyname(host)).is_loopback
    except (OSError, ValueError):
        return False


def main_web(args: argparse.Namespace) -> int:
    from slungload.mission import load_mission
    from slungload.processes.commands import process_shaper, process_signing, shaper_report
    from web.app import FleetView
    from web.control_access import ControlAccess
    from web.frame import SceneInfo
    from web.listener import Listener
    from web.state import LiveState

    mission = load_mission(args.mission)
    info = SceneInfo.from_mission(mission)
    listen = contract.parse_addr(args.listen) if args.listen else (
        contract.HOST, contract.Ports.shifted(args.port_offset).web)
    physics = contract.parse_addr(args.physics) if args.physics else (
        contract.HOST, contract.Ports.shifted(args.port_offset).physics)
    state = LiveState(info)
    shaper = process_shaper(args, "web", contract.Ports.shifted(args.port_offset),
                            mission.world.n_uavs, {physics: "physics"})
    listener = Listener(state, listen, physics, shaper=shaper,
                        signing=process_signing(args, contract.LINK_ID_WEB))
    try:
        listener.connect()  # fail before the web server starts if the port is taken
    except OSError as exc:
        raise ValueError(f"--listen {listen[0]}:{listen[1]}: {exc.strerror}") from None
    stop = _stop_event()
    server = start_server(lambda: _serve(args.host, args.port), args.host, args.port, stop)
    access = ControlAccess.for_host(loopback=_loopback(server.get_host()),
                                    allow_control=args.allow_control)
    view = FleetView(server, info, source="live",
                     run_folder=Path(args.run_folder) if args.run_folder else None)
    view.add_live_controls(listener, initial_w20_m_s=mission.atmosphere.turbulence.w20_m_s,
                           access=access)
    listener.start()
    _announce(server, f"{mission.name}: MAVLink on {listen[0]}:{listener.port}, "
                      f"controls to physics {physics[0]}:{physics[1]}; {access.describe()}",
              access)
    try:
        view.run(state.snapshot, stop=stop)
        view.render_last(state.snapshot())
    finally:
        listener.stop()
        _shutdown(server)
        if (report := shaper_report(shaper)) is not None:
            print(f"[web] {report}", file=sys.stderr, flush=True)
        if listener.signing is not None:
            print(f"[web] {listener.signing.stats.summary()}", file=sys.stderr, flush=True)
    return 0


def main_replay(args: argparse.Namespace) -> int:
    from web.app import FleetView
    from web.replay import Recording, play

    rec = Recording.load(Path(args.run), mission_file=Path(args.mission) if args.mission
                         else None)
    stop = _stop_event()
    server = start_server(lambda: _serve(args.host, args.port), args.host, args.port, stop)
    run = Path(args.run)
    view = FleetView(server, rec.info, source=f"replay of {run.name}",
                     speed_label="playback (sim s per wall s)",
                     run_folder=run if run.is_dir() else run.parent, live=False)
    _announce(server, f"replay {args.run}: {rec.t0_s:.1f} .. {rec.t1_s:.1f} s, "
                      f"{rec.info.n_uavs} UAVs")
    play(view, rec, stop=stop)
    _shutdown(server)
    return 0


def add_web_commands(sub) -> None:
    """Register ``web`` and ``replay`` on the console script's subparsers."""
    from slungload.ports import host_port, port_offset, web_port_number

    w = sub.add_parser("web", help="the browser view of a running fleet (Viser)")
    w.add_argument("--port", type=web_port_number, default=8080,
                   help="web port, 1-65535 (0: any free port)")
    w.add_argument("--host", default="127.0.0.1", help="bind address of the web server")
    w.add_argument("--listen", type=host_port,
                   help="UDP HOST:PORT for the ground station's forward "
                        f"(default {contract.HOST}:{contract.PORT_WEB} + offset)")
    w.add_argument("--mission", default="paper-obstacles", help="built-in name or TOML file")
    w.add_argument("--physics", type=host_port,
                   help="physics HOST:PORT for the controls "
                        f"(default {contract.HOST}:{contract.PORT_PHYSICS} + offset)")
    w.add_argument("--port-offset", type=port_offset, default=0,
                   help="shift the default ports")
    w.add_argument("--run-folder", help="where the ground station writes the run (its --out): "
                                        "the page shows its outcome, the folder and the "
                                        "replay command when the flight is over")
    w.add_argument("--allow-control", action="store_true",
                   help="bound beyond loopback: give the controls (pause, wind, gust) to "
                        "browsers that open the printed URL with its token (default: view only)")
    from slungload.processes.commands import add_link_shaping_arguments, add_signing_arguments

    add_link_shaping_arguments(w)
    add_signing_arguments(w)
    w.set_defaults(func=main_web)

    r = sub.add_parser("replay", help="the browser view of a finished run, with a time slider")
    r.add_argument("run", metavar="RUN_DIR|TLOG")
    r.add_argument("--port", type=web_port_number, default=8080,
                   help="web port, 1-65535 (0: any free port)")
    r.add_argument("--host", default="127.0.0.1", help="bind address of the web server")
    r.add_argument("--mission", help="mission file (default: mission.toml beside the run)")
    r.set_defaults(func=main_replay)


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(prog="python -m web.cli")
    add_web_commands(parser.add_subparsers(dest="command", required=True))
    args = parser.parse_args(argv)
    try:
        return int(args.func(args))
    except ValueError as exc:
        print(f"slungload {args.command}: error: {exc}", file=sys.stderr)
        return 2
    except KeyboardInterrupt:  # SIGTERM or Ctrl-C before the server was up
        print(f"slungload {args.command}: interrupted", file=sys.stderr)
        return 130


if __name__ == "__main__":
    sys.exit(main())
