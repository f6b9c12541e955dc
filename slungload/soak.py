"""``slungload soak kill-gcs``: does a run lose data when its ground station is killed?

Each of N runs flies ``paper-obstacles`` with ``slungload sitl --lockstep --no-web`` and kills
the ground station (``kill -9``, by pid) at a random moment of the flight, then checks:

- the launcher reports it: exit code 1, an outcome line "FAILED ... gcs (pid ...) died: killed
  by SIGKILL", and no process of the fleet left;
- ``flight.tlog`` reads back with pymavlink with no BAD_DATA, and covers the flight up to at
  most ``MAX_LOSS_S`` of simulated time before the kill. The reference is what the ground
  station had received when it died: it forwards every datagram to the GCS port (here, to
  this soak) right after it has written it to the tlog's buffer, so the newest payload
  telemetry time (LOCAL_POSITION_NED 100.1, ``time_boot_ms``) forwarded before the kill is
  the newest the tlog could hold; the loss is that minus the newest in the tlog. The wall
  time lost (the kill's wall time minus the tlog's last record stamp) is reported beside it;
- every other file of the run folder is complete or absent: JSON and JSON lines parse, npz
  archives load every array, PNGs decode, TOML loads, no temporary file is left; logs are
  streams and not checked.

The kill moment: a mission time drawn uniformly in ``KILL_WINDOW_S`` (inside the ~80 s flight
of paper-obstacles), and the kill is sent as soon as the forwarded telemetry reaches it; the
GCS's flushes (every 0.02 s of wall time) are not in step with that, so the kill falls at a
random point of the flush cycle. Seeded (``--seed``): the same mission times again.
"""

from __future__ import annotations

import json
import math
import os
import random
import signal
import statistics
import subprocess
import sys
import time
import tomllib
from dataclasses import asdict, dataclass, field
from pathlib import Path

from slungload.atomic_file import is_temporary

MISSION = "paper-obstacles"
KILL_WINDOW_S = (5.0, 70.0)  # mission time of the kill (paper-obstacles flies ~80 s)
MAX_LOSS_S = 1.0  # simulated time the tlog may miss at the end
FLYING_TIMEOUT_S = 900.0  # launch to flying, on a busy host with a cold numba cache
STOP_TIMEOUT_S = 180.0  # the launcher notices, stops the others and exits
GONE_TIMEOUT_S = 30.0


@dataclass
class TlogReadback:
    packets: int
    bad_data: int
    last_payload_time_s: float | None  # simulated (time_boot_ms of 100.1 LOCAL_POSITION_NED)
    last_record_unix_s: float | None  # the last record's wall stamp


def read_tlog(path: Path, n_uavs: int) -> TlogReadback:
    """Read a .tlog back with pymavlink, counting BAD_DATA, with its newest payload
    telemetry time."""
    os.environ.setdefault("MAVLINK20", "1")
    from pymavlink import mavutil

    from mavlink_fleet import events

    log = mavutil.mavlink_connection(str(path), robust_parsing=True)
    packets = bad = 0
    last_t = last_wall = None
    while (msg := log.recv_msg()) is not None:
        if msg.get_type() == "BAD_DATA":
            bad += 1
            continue
        packets += 1
        last_wall = getattr(msg, "_timestamp", last_wall)
        if isinstance(ev := events.decode(msg, n_uavs), events.PayloadPosition):
            last_t = ev.time_ms * 1e-3 if last_t is None else max(last_t, ev.time_ms * 1e-3)
    log.close()
    return TlogReadback(packets, bad, last_t, last_wall)


def check_file(path: Path) -> str | None:
    """None if the file is complete (it parses as its kind), else what is wrong with it."""
    path = Path(path)
    if is_temporary(path):
        return "a temporary file left behind (a write that never finished)"
    kind = path.suffix
    try:
        if kind == ".json":
            json.loads(path.read_text())
        elif kind == ".jsonl":
            for n, line in enumerate(path.read_text().split("\n")[:-1], 1):
                try:
                    json.loads(line)
                except ValueError as exc:
                    return f"line {n}: {exc}"
            if path.stat().st_size and not path.read_bytes().endswith(b"\n"):
                return "its last line is not whole"
        elif kind == ".npz":
            import numpy as np

            with np.load(path) as npz:
                for name in npz.files:
                    npz[name]  # decompress and check every array
        elif kind == ".png":
            from matplotlib import image

            image.imread(path)
        elif kind == ".toml":
            tomllib.loads(path.read_text())
        elif kind == ".key":  # the run's signing key: whole, and only its owner's
            from mavlink_fleet.signing import read_key

            read_key(path)
            if path.stat().st_mode & 0o077:
                return f"readable by others (mode {path.stat().st_mode & 0o777:o})"
        elif kind in (".log", ".tlog"):  # streams (the tlog is checked by read_tlog)
            return None
        else:
            return f"a file of unknown kind {kind or '(no suffix)'}"
    except Exception as exc:  # noqa: BLE001 - any failure to read it back is the finding
        return f"{type(exc).__name__}: {exc}"
    return None


def check_run_folder(run_dir: Path) -> dict[str, str | None]:
    """{file (relative): None if complete, else what is wrong} for every file of the folder."""
    run_dir = Path(run_dir)
    return {str(p.relative_to(run_dir)): check_file(p)
            for p in sorted(run_dir.rglob("*")) if p.is_file()}


@dataclass
class KillRun:
    run: int
    run_dir: str
    passed: bool = False
    problems: list[str] = field(default_factory=list)
    kill_mission_time_s: float | None = None  # drawn
    killed_at_sim_s: float | None = None  # the newest payload time the GCS had forwarded
    tlog_last_sim_s: float | None = None
    sim_loss_s: float | None = None
    wall_loss_s: float | None = None
    tlog_packets: int = 0
    files_complete: list[str] = field(default_factory=list)
    files_broken: dict[str, str] = field(default_factory=dict)
    outcome: str = ""
    wall_s: float = 0.0


def _alive(pid: int) -> bool:
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return False
    except PermissionError:
        return True
    try:
        with open(f"/proc/{pid}/stat") as f:  # a zombie is gone (exited, not yet reaped)
            return f.read().rsplit(")", 1)[1].split()[0] != "Z"
    except OSError:
        return True


def _events(run_dir: Path) -> list[dict]:
    path = run_dir / "events.jsonl"
    out = []
    if path.is_file():
        for line in path.read_text().splitlines():
            try:
                out.append(json.loads(line))
            except ValueError:
                continue
    return out


def _wait(condition, timeout_s: float, what: str, proc: subprocess.Popen):
    deadline = time.monotonic() + timeout_s
    while not (result := condition()):
        if proc.poll() is not None:
            raise RuntimeError(f"the launcher ended before {what} (code {proc.returncode})")
        if time.monotonic() > deadline:
            raise TimeoutError(f"no {what} after {timeout_s:g} s")
        time.sleep(0.05)
    return result


def kill_gcs_run(run: int, run_dir: Path, kill_mission_time_s: float) -> KillRun:
    """One run: fly, kill -9 the ground station at that mission time, check what is left."""
    from mavlink_fleet import contract, events, transport
    from slungload.mission import load_mission

    mission_n_uavs = load_mission(MISSION).world.n_uavs
    began = time.monotonic()
    res = KillRun(run, str(run_dir), kill_mission_time_s=kill_mission_time_s)
    offset = transport.free_port_offset(mission_n_uavs)
    ports = contract.Ports.shifted(offset)
    # we stand where QGroundControl would: the ground station forwards every datagram here
    listen = transport.Link(ports.gcs_forward, src_system=contract.SYS_GCS, src_component=250)
    newest = [None]  # the newest payload time forwarded, simulated s

    def pump() -> None:
        for msg, _, _ in listen.poll(0.0):
            if isinstance(ev := events.decode(msg, mission_n_uavs), events.PayloadPosition):
                t = ev.time_ms * 1e-3
                newest[0] = t if newest[0] is None else max(newest[0], t)

    from slungload.processes.parent_watch import child_env

    proc = subprocess.Popen(
        [sys.executable, "-m", "slungload.cli", "sitl", "--mission", MISSION, "--lockstep",
         "--no-web", "--out", str(run_dir), "--port-offset", str(offset)],
        stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True, env=child_env())
    try:
        def first_waypoint() -> list[float] | None:  # [sim time of way-point 0]
            pump()
            return next(([e["time_s"]] for e in _events(run_dir)
                         if e.get("event") == "first_waypoint"), None)

        t0_sim = _wait(first_waypoint, FLYING_TIMEOUT_S, "first way-point", proc)[0]
        pids = json.loads((run_dir / "pids.json").read_text())
        target = t0_sim + kill_mission_time_s

        def reached():
            pump()
            return newest[0] is not None and newest[0] >= target - 1e-9

        _wait(reached, FLYING_TIMEOUT_S, f"mission time {kill_mission_time_s:.1f} s", proc)
        os.kill(pids["gcs"], signal.SIGKILL)
        killed_unix = time.time()
        out, err = proc.communicate(timeout=STOP_TIMEOUT_S)
        pump()  # what was forwarded before the kill, still in our socket's buffer
    except BaseException:
        proc.kill()
        proc.communicate()
        raise
    finally:
        listen.close()
    res.killed_at_sim_s = newest[0]
    res.outcome = next((ln for ln in out.splitlines() if ln.startswith(("FAILED", "COMPLETED"))),
                       "")
    if proc.returncode != 1:
        res.problems.append(f"the launcher exited with code {proc.returncode}, not 1")
    if not (res.outcome.startswith("FAILED") and f"gcs (pid {pids['gcs']}) died: killed by "
                                                 "SIGKILL" in res.outcome):
        res.problems.append(f"the outcome line does not report the kill: {res.outcome!r}")
    deadline = time.monotonic() + GONE_TIMEOUT_S
    while (left := [n for n, p in pids.items() if _alive(p)]) and time.monotonic() < deadline:
        time.sleep(0.1)
    if left:
        res.problems.append(f"processes left running: {left}")

    tlog = run_dir / "flight.tlog"
    if not tlog.is_file():
        res.problems.append("no flight.tlog")
    else:
        back = read_tlog(tlog, mission_n_uavs)
        res.tlog_packets = back.packets
        res.tlog_last_sim_s = back.last_payload_time_s
        if back.bad_data:
            res.problems.append(f"flight.tlog: {back.bad_data} BAD_DATA")
        if back.last_payload_time_s is None or res.killed_at_sim_s is None:
            res.problems.append("no payload telemetry in the tlog or forwarded")
        else:
            res.sim_loss_s = res.killed_at_sim_s - back.last_payload_time_s
            if res.sim_loss_s > MAX_LOSS_S:
                res.problems.append(f"flight.tlog ends {res.sim_loss_s:.2f} s of simulated "
                                    f"time before the kill (at most {MAX_LOSS_S:g})")
        if back.last_record_unix_s is not None:
            res.wall_loss_s = killed_unix - back.last_record_unix_s
    for name, wrong in check_run_folder(run_dir).items():
        if wrong is None:
            res.files_complete.append(name)
        else:
            res.files_broken[name] = wrong
            res.problems.append(f"{name}: {wrong}")
    res.passed = not res.problems
    res.wall_s = time.monotonic() - began
    return res


def _fmt(value: float | None, digits: int = 3) -> str:
    return "?" if value is None else f"{value:.{digits}f}"


def _median_worst(values: list[float]) -> dict:
    values = [v for v in values if v is not None and math.isfinite(v)]
    if not values:
        return {"median": None, "worst": None}
    return {"median": statistics.median(values), "worst": max(values)}


def soak_kill_gcs(runs: int, out_dir: Path, *, seed: int | None = None, log=print) -> dict:
    """N kill runs (see the module docstring); a summary with every run's findings."""
    if runs < 1:
        raise ValueError(f"--runs = {runs} must be >= 1")
    out_dir = Path(out_dir)
    taken = [p for k in range(1, runs + 1) if (p := out_dir / f"run{k:02d}").exists()]
    if taken:
        raise ValueError(f"--out {out_dir}: {taken[0].name} exists already (a soak writes "
                         "fresh run folders)")
    out_dir.mkdir(parents=True, exist_ok=True)
    rng = random.Random(seed)
    results = []
    for k in range(1, runs + 1):
        at = rng.uniform(*KILL_WINDOW_S)
        log(f"soak kill-gcs: run {k}/{runs}: kill -9 of the ground station at mission time "
            f"{at:.1f} s")
        r = kill_gcs_run(k, out_dir / f"run{k:02d}", at)
        with open(out_dir / "soak.jsonl", "a") as f:  # each run's findings, as they come
            f.write(json.dumps(asdict(r)) + "\n")
        results.append(r)
        log(f"soak kill-gcs: run {k}/{runs}: {'ok' if r.passed else 'FAILED'}: killed at "
            f"t_sim = {_fmt(r.killed_at_sim_s, 2)} s, tlog to {_fmt(r.tlog_last_sim_s, 2)} s "
            f"({r.tlog_packets} packets): {_fmt(r.sim_loss_s)} s simulated, "
            f"{_fmt(r.wall_loss_s)} s wall lost; {len(r.files_complete)} files complete, "
            f"{len(r.files_broken)} broken; {r.wall_s:.0f} s"
            + "".join(f"\n    {p}" for p in r.problems))
    summary = {
        "runs": runs, "seed": seed, "passed": sum(r.passed for r in results),
        "max_loss_s": MAX_LOSS_S, "kill_window_s": list(KILL_WINDOW_S),
        "sim_loss_s": _median_worst([r.sim_loss_s for r in results]),
        "wall_loss_s": _median_worst([r.wall_loss_s for r in results]),
        "results": [asdict(r) for r in results],
    }
    sl, wl = summary["sim_loss_s"], summary["wall_loss_s"]
    log(f"soak kill-gcs: {summary['passed']}/{runs} runs passed; tlog loss: simulated median "
        f"{_fmt(sl['median'])} s, worst {_fmt(sl['worst'])} s; wall median "
        f"{_fmt(wl['median'])} s, worst {_fmt(wl['worst'])} s (allowed {MAX_LOSS_S:g} s "
        "simulated)")
    return summary
