"""``slungload sitl``: start the physics, M onboard processes and the ground station (and the web
view) on 127.0.0.1, fly the mission, print the metrics, write the run folder, and stop every
process it started on completion, on Ctrl-C, or when any of them dies.

Supervision: a child that dies unexpectedly is reported by name, pid, exit code or signal and
its last log lines, on the terminal and as a ``process_exit`` event in the run's events.jsonl,
and the run FAILED with that reason (in metrics.json too, when the ground station wrote one).
Stopping gives every child ``STOP_GRACE_S`` after SIGTERM to end (the ground station writes its
run folder) before SIGKILL; and every child dies with the launcher, even by ``kill -9``
(``processes/parent_watch``)."""

from __future__ import annotations

import json
import math
import os
import signal
import subprocess
import sys
import time
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path

from mavlink_fleet import contract, signing
from mavlink_fleet.link_shaper import LinkShaping
from slungload import atomic_file
from slungload.event_log import EventLog, EventTail, names_text
from slungload.mission import Mission, mission_to_toml
from slungload.ports import FleetPorts
from slungload.processes.commands import clock_text, link_shaping_argv
from slungload.processes.parent_watch import child_env

# SIGTERM to SIGKILL. The ground station writes its run folder on SIGTERM. Measured on this
# 2-core host (paper-obstacles, launcher interrupted at t = 40 and 70 s of 80, the other
# processes stopping beside it, other engineers' test runs on the host, load 9-12): write_run
# took 3.1-6.9 s and the ground station ended 4.3-9.4 s after the SIGTERM (2.2 s for write_run
# alone on a less busy moment: the six figures ~1.8 s, the beta study 0.5 s). The old 3 s cut
# wire_tensions.png and what came after; 30 s is three times the worst seen.
STOP_GRACE_S = 30.0
TAIL_LINES = 12


def exit_text(code: int) -> str:
    """A Popen return code in words: "exited with code 3", "killed by SIGKILL"."""
    if code < 0:
        try:
            return f"killed by {signal.Signals(-code).name}"
        except ValueError:
            return f"killed by signal {-code}"
    return f"exited with code {code}"


@dataclass
class Child:
    name: str
    proc: subprocess.Popen
    log_path: Path
    essential: bool = True  # its death ends the run

    def last_lines(self, n: int = TAIL_LINES) -> list[str]:
        try:
            return self.log_path.read_text(errors="replace").splitlines()[-n:]
        except OSError:
            return []

    def tail(self, n: int = TAIL_LINES) -> str:
        return "\n".join("    " + ln for ln in self.last_lines(n))

    def died_text(self) -> str:
        """"onboard 2 (pid 4242) died: killed by SIGKILL"."""
        return f"{self.name} (pid {self.proc.pid}) died: {exit_text(self.proc.returncode)}"


class SitlError(RuntimeError):
    """The run failed because a process died (``reason``: one line; ``str()`` adds its last
    log lines). ``metrics``: what the ground station wrote, with this reason (None if it wrote
    nothing); ``sim_time_s``: the mission time when it happened, as far as the event log
    tells (None before the mission clock ran)."""

    def __init__(self, reason: str, *, details: str = "", metrics: dict | None = None,
                 sim_time_s: float | None = None) -> None:
        super().__init__(reason + (f"; its last lines:\n{details}" if details else ""))
        self.reason = reason
        self.metrics = metrics
        self.sim_time_s = sim_time_s

    def outcome_metrics(self) -> dict:
        """The metrics object of the failed run (a minimal one if the ground station wrote
        none): completed false, the failure reason, the mission time."""
        if self.metrics is not None:
            return self.metrics
        when = "" if self.sim_time_s is None else (
            f" (the event log's last mission time: t = {self.sim_time_s:.1f} s)")
        return {"completed": False, "failure_reason": self.reason + when, "sim_time_s": None}


def _spawn(name: str, argv: list[str], log_dir: Path, *, essential: bool = True) -> Child:
    log_path = log_dir / f"{name.replace(' ', '_')}.log"
    f = open(log_path, "w")  # noqa: SIM115 - handed to the child, closed with it
    # the child dies with this process, even by kill -9 (parent_watch: PR_SET_PDEATHSIG, which
    # fires when the *thread* that started the child ends: spawn from the thread that
    # supervises the children to their end, as run_sitl does, never from a short-lived helper)
    env = child_env(dict(os.environ, PYTHONUNBUFFERED="1"))
    proc = subprocess.Popen([sys.executable, "-m", "slungload.cli", *argv], stdout=f,
                            stderr=subprocess.STDOUT, stdin=subprocess.DEVNULL, env=env,
                            start_new_session=True)  # Ctrl-C reaches us only; we stop them
    f.close()  # the child has its own copy
    return Child(name, proc, log_path, essential)


def _stop_all(children: list[Child], grace_s: float = STOP_GRACE_S, log=None) -> None:
    """SIGTERM to every child still running, SIGKILL to any still running ``grace_s`` later;
    says (``log``) which took more than a second to end, and which had to be killed."""
    began = time.monotonic()
    stopping = []
    for c in children:
        if c.proc.poll() is None:
            try:
                c.proc.send_signal(signal.SIGTERM)
                stopping.append(c)
            except ProcessLookupError:
                pass
    deadline = began + grace_s
    slow = []
    for c in stopping:
        while c.proc.poll() is None and time.monotonic() < deadline:
            time.sleep(0.02)
        if c.proc.poll() is None:
            c.proc.kill()
            c.proc.wait()
            slow.append(f"{c.name} killed after {grace_s:g} s")
        elif (took := time.monotonic() - began) > 1.0:
            slow.append(f"{c.name} {took:.1f} s")
    if log is not None and slow:
        log(f"sitl: stopped after SIGTERM: {', '.join(slow)}")


def precompile(mission: Mission, log=print) -> float:
    """Compile (or load from numba's cache) every compiled function the fleet runs in its loop,
    here, once, before any process starts: on a first run (cold cache) the children then load
    the cache instead of compiling side by side, six at a time on two cores. Says what it does
    when it takes a while; returns the seconds it took."""
    import threading

    from onboard.inner_loop import InnerLoopBank
    from slungload.processes.onboard_node import warm_up_inner_path
    from slungload.processes.physics_node import warm_up_step_path
    from slungload.runner import make_world

    t0 = time.perf_counter()
    slow = threading.Timer(1.5, lambda: log(
        "sitl: compiling the physics and the controllers (first run only, ~10-30 s; later "
        "runs load them from numba's cache)..."))
    slow.daemon = True
    slow.start()
    try:
        world = make_world(mission)
        cfg = mission.world
        warm_up_step_path(world, cfg.hover_motor_commands())
        inner = InnerLoopBank(mission.inner, cfg.vehicle, 1, gravity_m_s2=cfg.gravity_m_s2)
        warm_up_inner_path(inner, mission.flight.altitude_m)
    finally:
        slow.cancel()
    took = time.perf_counter() - t0
    if took > 1.5:
        log(f"sitl: compiled in {took:.0f} s")
    return took


class StoryTeller:
    """Turns the ground station's event log into the terminal's story: what the start waits
    for, "fleet ready", a progress line every 10 s of mission time (with the achieved speed
    and, when the host cannot keep the speed asked for, a word on it)."""

    def __init__(self, events_path: Path, *, speed: float, free_running: bool,
                 launched_unix_s: float, log=print) -> None:
        self.tail = EventTail(events_path)
        self.speed = speed
        self.free_running = free_running
        self.launched = launched_unix_s
        self.log = log
        self._last_wait = 0.0
        self._t0_sim_s: float | None = None  # the simulation time of way-point 0
        self.mission_time_s: float | None = None  # the newest the event log tells

    def poll(self) -> None:
        for ev in self.tail.new():
            kind = ev.get("event")
            if kind == "first_waypoint":
                self._t0_sim_s = ev.get("time_s")
            if kind == "progress":
                self.mission_time_s = ev.get("t_s")
            elif ev.get("sim_s") is not None and self._t0_sim_s is not None:
                self.mission_time_s = max(self.mission_time_s or 0.0,
                                          ev["sim_s"] - self._t0_sim_s)
            if kind == "waiting" and time.monotonic() - self._last_wait >= 2.0:
                self._last_wait = time.monotonic()
                self.log(f"sitl: waiting for {names_text(ev.get('for') or [])}")
            elif kind == "fleet_ready":
                n = ev.get("n_uavs")
                self.log(f"sitl: fleet ready: {n}/{n} onboards and the physics, "
                         f"{ev['wall_unix_s'] - self.launched:.1f} s after launch")
            elif kind == "progress":
                self.log(self._progress_line(ev))

    def _progress_line(self, ev: dict) -> str:
        text = (f"t = {ev['t_s']:6.1f} s  payload {ev['goal_distance_m']:6.1f} m from goal  "
                f"E {ev['e_m']:.3f} m")
        got = ev.get("speed")
        if got is not None:
            text += f"  x{got:.2f} real time"
            if math.isfinite(self.speed) and got < 0.9 * self.speed:
                text += (f" (asked x{self.speed:g}: the host cannot keep up"
                         + ("; late commands are counted)" if self.free_running else
                            "; lockstep keeps the flight exact, only slower)"))
        return text


def run_sitl(mission: Mission, out_dir: Path, *, speed: float = 1.0,
             free_running: bool = False, standin: str | None = None,
             standin_ekf_origins: str | None = None, standin_args: list[str] = (),
             web_port: int | None = None, port_offset: int = 0, log=print,
             launched_unix_s: float | None = None,
             link_shaping: LinkShaping | None = None,
             signing_key: bytes | None | str = "new",
             after_flight: Callable[[dict], None] | None = None) -> dict:
    """Fly the mission with real processes; returns the metrics object (raises SitlError if a
    process died). The clock is lockstep throttled to ``speed`` x real time (``inf``: as fast
    as the host allows), or with ``free_running`` the physics steps by the wall clock with the
    newest commands. ``link_shaping``: loss and delay at the socket of every process (each
    logs what its shaper did when it exits). A port the fleet needs that is taken (another
    fleet on the host) is refused before anything starts (``ports.PortInUse``, a ValueError).
    ``after_flight(metrics)``: with the web view on, called when the flight is over and every
    other process has stopped, the web view still showing the flight's end (the caller tells
    the outcome and waits); it is stopped after."""
    if free_running and not math.isfinite(speed):
        raise ValueError("free_running needs a finite speed")
    # a second fleet on the host is refused here, naming the port, before anything starts
    FleetPorts(port_offset, mission.world.n_uavs, web_port, standin=bool(standin)).check()
    launched = time.time() if launched_unix_s is None else launched_unix_s
    out_dir = Path(out_dir)
    log_dir = out_dir / "logs"
    log_dir.mkdir(parents=True, exist_ok=True)
    mission_file = out_dir / "mission.toml"
    atomic_file.write_text(mission_file, mission_to_toml(mission))
    precompile(mission, log)
    shaping = link_shaping_argv(link_shaping)  # the same shaper flags for every process
    common = ["--mission", str(mission_file), "--port-offset", str(port_offset), *shaping]
    if shaping:
        log(f"sitl: link shaper: {link_shaping.describe()}")
    keyed = []  # the signing flags of every process
    if signing_key is not None:
        key = signing.new_key() if signing_key == "new" else signing_key
        key_file = signing.write_key(out_dir / "signing.key", key)
        keyed = ["--signing-key", str(key_file)]
        common += keyed
        log(f"sitl: MAVLink 2 signing on every link (key {key_file}, mode 0600)")
    else:
        log("sitl: MAVLink 2 signing off (--no-signing): any process on this host can speak "
            "for the fleet")
    ports = contract.Ports.shifted(port_offset)
    children: list[Child] = []
    story = StoryTeller(out_dir / "events.jsonl", speed=speed, free_running=free_running,
                        launched_unix_s=launched, log=log)
    supervisor = EventLog(out_dir / "events.jsonl")  # the launcher's events, beside the GCS's
    died: Child | None = None
    web: Child | None = None
    flown = False  # the flight ended by itself (not interrupted): the web view may stay
    try:
        phys = ["physics", *common, "--stats", str(out_dir / "physics_stats.json")]
        phys += ["--lockstep"] if math.isinf(speed) else ["--speed", repr(speed)]
        if free_running:
            phys.append("--free-running")
        if standin:
            phys += ["--autopilot-standin", standin]
        if standin_ekf_origins:
            phys += ["--standin-ekf-origins", standin_ekf_origins]
        if standin:
            phys += list(standin_args)
        children.append(_spawn("physics", phys, log_dir))
        for i in range(1, mission.world.n_uavs + 1):
            argv = ["onboard", "--id", str(i), *common]
            if free_running:
                argv.append("--free-running")
            if standin:
                argv += ["--autopilot", f"udpout:127.0.0.1:{ports.standin(i)}"]
            children.append(_spawn(f"onboard {i}", argv, log_dir))
        gcs = ["gcs", *common, "--out", str(out_dir)]
        gcs += ["--forward", f"127.0.0.1:{ports.gcs_forward}"]
        if web_port is not None:
            gcs += ["--forward", f"127.0.0.1:{ports.web}"]
            web = _spawn("web", ["web", "--port", str(web_port), "--listen",
                                 f"127.0.0.1:{ports.web}", "--physics",
                                 f"127.0.0.1:{ports.physics}", "--mission", str(mission_file),
                                 "--run-folder", str(out_dir), *shaping, *keyed],
                         log_dir, essential=False)
            children.append(web)
            log(f"sitl: web view on http://127.0.0.1:{web_port}")
        ground = _spawn("gcs", gcs, log_dir)
        children.append(ground)
        atomic_file.write_text(out_dir / "pids.json",
                               json.dumps({c.name: c.proc.pid for c in children}))
        log(f"sitl: {len(children)} processes started ({clock_text(speed, free_running=free_running)}); "
            f"logs in {log_dir}")
        died = _supervise(children, ground, story, supervisor, log)
        flown = True
    except KeyboardInterrupt:
        story.poll()
        supervisor.write("interrupted", sim_s=None, t_s=story.mission_time_s,
                         by="the launcher got SIGINT or SIGTERM")
        log(f"sitl: interrupted: stopping the {len(children)} processes (up to "
            f"{STOP_GRACE_S:g} s for the ground station to write {out_dir})")
        raise
    finally:
        stays = web if flown and after_flight is not None else None
        with _signals_held(log):
            _stop_all([c for c in children if c is not stays], log=log)
        supervisor.close()
    try:
        story.poll()
        metrics_path = out_dir / "metrics.json"
        metrics = json.loads(metrics_path.read_text()) if metrics_path.is_file() else None
        error = None
        if died is not None:
            reason = died.died_text()
            if metrics is not None:  # the ground station's metrics, with the reason first
                metrics = dict(metrics, completed=False,
                               failure_reason="; ".join(filter(None, (
                                   reason, metrics["failure_reason"]))),
                               process_exit=_exit_fields(died))
                atomic_file.write_text(metrics_path, json.dumps(metrics, indent=2) + "\n")
            error = SitlError(reason, details=died.tail(), metrics=metrics,
                              sim_time_s=story.mission_time_s)
        elif metrics is None:
            error = SitlError("the ground station wrote no metrics", details=ground.tail(),
                              sim_time_s=story.mission_time_s)
        if stays is not None and stays.proc.poll() is None:
            after_flight(metrics if error is None else error.outcome_metrics())
    finally:
        if stays is not None:
            _stop_all([stays], log=log)
    if error is not None:
        raise error
    return metrics


def _exit_fields(c: Child) -> dict:
    code = c.proc.returncode
    return {"process": c.name, "pid": c.proc.pid, "exit_code": code if code >= 0 else None,
            "signal": signal.Signals(-code).name if code < 0 and -code in signal.valid_signals()
            else None, "text": exit_text(code)}


def _supervise(children: list[Child], ground: Child, story: StoryTeller, supervisor,
               log) -> Child | None:
    """Follow the run until the ground station ends (None) or an essential child dies (that
    child, reported). A non-essential child (the web view) that dies is reported, and the run
    goes on."""
    reported: set[str] = set()
    while True:
        story.poll()
        code = ground.proc.poll()
        if code == 0:
            return None
        for c in children:  # the ground station last: a death it followed comes first
            if c.name in reported or c.proc.poll() is None:
                continue
            # exit code 0: it ended its part of the mission (an onboard, disarmed); the ground
            # station may have ended between the poll above and this one: the run is over
            if c.proc.returncode == 0:
                if c is ground:
                    return None
                continue
            reported.add(c.name)
            lines = c.last_lines()
            supervisor.write("process_exit", sim_s=None, t_s=story.mission_time_s,
                             last_lines=lines, **_exit_fields(c))
            if c.essential:  # its last lines come with the SitlError
                log(f"sitl: {c.died_text()}: stopping the others")
                return c
            log(f"sitl: {c.died_text()} (the flight goes on without it); its last lines:\n"
                f"{c.tail()}")
        time.sleep(0.1)


class _signals_held:
    """SIGINT and SIGTERM only logged while the children are being stopped: a second Ctrl-C
    does not cut the ground station's time to write its run folder (a kill -9 still ends
    everything: the children die with the launcher)."""

    def __init__(self, log) -> None:
        self.log = log
        self._saved: dict[int, object] = {}

    def __enter__(self):
        import threading

        if threading.current_thread() is threading.main_thread():
            for sig in (signal.SIGINT, signal.SIGTERM):
                self._saved[sig] = signal.signal(sig, self._note)
        return self

    def _note(self, signum, frame) -> None:  # noqa: ARG002
        self.log(f"sitl: {signal.Signals(signum).name}: already stopping, please wait")

    def __exit__(self, *exc) -> None:
        for sig, handler in self._saved.items():
            signal.signal(sig, handler)
