"""``slungload sitl``: start the physics, M onboard processes and the ground station (and the web
view) on 127.0.0.1, fly the mission, print the metrics, write the run folder, and stop every
process it started on completion, on Ctrl-C, or when any of them dies (saying which, with its
last log lines)."""

from __future__ import annotations

import json
import math
import os
import signal
import subprocess
import sys
import time
from dataclasses import dataclass
from pathlib import Path

from mavlink_fleet import contract
from mavlink_fleet.link_shaper import LinkShaping
from slungload.event_log import EventTail, names_text
from slungload.mission import Mission, mission_to_toml
from slungload.processes.commands import clock_text, link_shaping_argv


@dataclass
class Child:
    name: str
    proc: subprocess.Popen
    log_path: Path
    essential: bool = True  # its death ends the run

    def tail(self, n: int = 12) -> str:
        try:
            lines = self.log_path.read_text(errors="replace").splitlines()
        except OSError:
            return ""
        return "\n".join("    " + ln for ln in lines[-n:])


class SitlError(RuntimeError):
    pass


def _spawn(name: str, argv: list[str], log_dir: Path, *, essential: bool = True) -> Child:
    log_path = log_dir / f"{name.replace(' ', '_')}.log"
    f = open(log_path, "w")  # noqa: SIM115 - handed to the child, closed with it
    env = dict(os.environ, PYTHONUNBUFFERED="1")
    proc = subprocess.Popen([sys.executable, "-m", "slungload.cli", *argv], stdout=f,
                            stderr=subprocess.STDOUT, stdin=subprocess.DEVNULL, env=env,
                            start_new_session=True)  # Ctrl-C reaches us only; we stop them
    return Child(name, proc, log_path, essential)


def _stop_all(children: list[Child], grace_s: float = 3.0) -> None:
    for c in children:
        if c.proc.poll() is None:
            try:
                c.proc.send_signal(signal.SIGTERM)
            except ProcessLookupError:
                pass
    deadline = time.monotonic() + grace_s
    for c in children:
        while c.proc.poll() is None and time.monotonic() < deadline:
            time.sleep(0.02)
        if c.proc.poll() is None:
            c.proc.kill()
            c.proc.wait()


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

    def poll(self) -> None:
        for ev in self.tail.new():
            kind = ev.get("event")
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
             web_port: int | None = None, port_offset: int = 0, log=print,
             launched_unix_s: float | None = None,
             link_shaping: LinkShaping | None = None) -> dict:
    """Fly the mission with real processes; returns the metrics object (raises SitlError if a
    process died). The clock is lockstep throttled to ``speed`` x real time (``inf``: as fast
    as the host allows), or with ``free_running`` the physics steps by the wall clock with the
    newest commands. ``link_shaping``: loss and delay at the socket of every process (each
    logs what its shaper did when it exits)."""
    if free_running and not math.isfinite(speed):
        raise ValueError("free_running needs a finite speed")
    launched = time.time() if launched_unix_s is None else launched_unix_s
    out_dir = Path(out_dir)
    log_dir = out_dir / "logs"
    log_dir.mkdir(parents=True, exist_ok=True)
    mission_file = out_dir / "mission.toml"
    mission_file.write_text(mission_to_toml(mission))
    precompile(mission, log)
    shaping = link_shaping_argv(link_shaping)  # the same shaper flags for every process
    common = ["--mission", str(mission_file), "--port-offset", str(port_offset), *shaping]
    if shaping:
        log(f"sitl: link shaper: {link_shaping.describe()}")
    ports = contract.Ports.shifted(port_offset)
    children: list[Child] = []
    story = StoryTeller(out_dir / "events.jsonl", speed=speed, free_running=free_running,
                        launched_unix_s=launched, log=log)
    try:
        phys = ["physics", *common, "--stats", str(out_dir / "physics_stats.json")]
        phys += ["--lockstep"] if math.isinf(speed) else ["--speed", repr(speed)]
        if free_running:
            phys.append("--free-running")
        if standin:
            phys += ["--autopilot-standin", standin]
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
            children.append(_spawn("web", ["web", "--port", str(web_port), "--listen",
                                           f"127.0.0.1:{ports.web}",
                                           "--physics",
                                           f"127.0.0.1:{ports.physics}",
                                           "--mission", str(mission_file), *shaping], log_dir,
                                   essential=False))
            log(f"sitl: web view on http://127.0.0.1:{web_port}")
        ground = _spawn("gcs", gcs, log_dir)
        children.append(ground)
        (out_dir / "pids.json").write_text(json.dumps({c.name: c.proc.pid for c in children}))
        log(f"sitl: {len(children)} processes started ({clock_text(speed, free_running=free_running)}); "
            f"logs in {log_dir}")
        while True:
            story.poll()
            code = ground.proc.poll()
            if code is not None:
                if code != 0:
                    raise SitlError(f"the ground station exited with code {code}:\n"
                                    f"{ground.tail()}")
                break
            for c in children:
                # exit code 0: it ended its part of the mission (an onboard, disarmed)
                if c is not ground and c.essential and c.proc.poll() not in (None, 0):
                    raise SitlError(f"{c.name} (pid {c.proc.pid}) died with code "
                                    f"{c.proc.returncode}; its last lines:\n{c.tail()}")
            time.sleep(0.1)
    finally:
        _stop_all(children)
    story.poll()
    metrics_path = out_dir / "metrics.json"
    if not metrics_path.is_file():
        raise SitlError(f"the ground station wrote no metrics:\n{ground.tail()}")
    return json.loads(metrics_path.read_text())
