"""``slungload soak fuzz``: valid-CRC MAVLink 2 messages of random types and values sprayed at
every process of a flying fleet; does anything crash, or let a value in?

Each run flies the mission with ``slungload sitl --speed 1 --no-web --no-signing`` (signing
off: every message reaches the contract's checks) while a sender sends ``rate_hz`` datagrams
a second, round robin to the physics, the ground station and every onboard: one message of a
type drawn from the whole dialect, each field drawn from its type's range with the values that
broke things before weighted in (NaN, +-inf, 1e30, the type's extremes, 2^32 - 1 ms stamps,
bytes that are no ASCII), from a source drawn mostly among the fleet's own ids (so that the
checks of who may send what are what stops them). Runs follow one another until ``messages``
were sent. A run passes when the launcher exits 0 with the mission completed, no process log
holds a Python traceback, and the metrics are finite.
"""

from __future__ import annotations

import math
import os
import socket
import subprocess
import sys
import threading
import time
from dataclasses import asdict, dataclass
from pathlib import Path

import numpy as np
from pymavlink.dialects.v20 import common as mavlink

from mavlink_fleet import contract, transport
from slungload.soak_run import communicate_while, last_json

CLASSES = sorted(mavlink.mavlink_map.values(), key=lambda c: c.id)
_SPECIAL_FLOATS = (math.nan, math.inf, -math.inf, 1e30, -1e30, 3.4e38, 0.0, 1.0, -1.0)
_INTS = {"int8_t": (-128, 127), "uint8_t": (0, 255), "uint8_t_mavlink_version": (0, 255),
         "int16_t": (-32768, 32767), "uint16_t": (0, 65535),
         "int32_t": (-(2**31), 2**31 - 1), "uint32_t": (0, 2**32 - 1),
         "int64_t": (-(2**63), 2**63 - 1), "uint64_t": (0, 2**64 - 1)}
_SYSTEMS = (1, 2, 3, 4, contract.SYS_PAYLOAD, contract.SYS_GCS, 0, 42)
_COMPONENTS = (contract.COMP_AUTOPILOT, contract.COMP_ONBOARD, contract.COMP_GCS, 0, 250)


def _scalar(rng: np.random.Generator, ftype: str):
    if ftype in ("float", "double"):
        if rng.random() < 0.3:
            return _SPECIAL_FLOATS[rng.integers(len(_SPECIAL_FLOATS))]
        return float(rng.normal() * 10.0 ** rng.integers(-3, 8))
    lo, hi = _INTS[ftype]
    r = rng.random()
    if r < 0.15:
        return hi
    if r < 0.25:
        return lo
    return int(rng.integers(lo, hi, endpoint=True, dtype=np.int64)) if hi < 2**63 else int(
        rng.integers(0, 2**63 - 1, dtype=np.int64))


def random_message(rng: np.random.Generator) -> bytes | None:
    """One valid-CRC MAVLink 2 packet of a random type, values and source (None when pymavlink
    cannot pack what was drawn)."""
    cls = CLASSES[rng.integers(len(CLASSES))]
    values = []
    for ftype, n in zip(cls.fieldtypes, cls.array_lengths, strict=True):
        if ftype == "char":
            values.append(bytes(rng.integers(0, 256, size=rng.integers(0, max(n, 1) + 1),
                                             dtype=np.uint8)))
        elif n:
            values.append([_scalar(rng, ftype) for _ in range(n)])
        else:
            values.append(_scalar(rng, ftype))
    system = (_SYSTEMS[rng.integers(len(_SYSTEMS))] if rng.random() < 0.8
              else int(rng.integers(0, 256)))
    component = (_COMPONENTS[rng.integers(len(_COMPONENTS))] if rng.random() < 0.8
                 else int(rng.integers(0, 256)))
    mav = mavlink.MAVLink(None, srcSystem=system, srcComponent=component)
    mav.seq = int(rng.integers(0, 256))
    try:
        return cls(*values).pack(mav)
    except Exception:  # noqa: BLE001 - a value pymavlink's struct refuses: draw again
        return None


@dataclass
class FuzzRun:
    run: int
    sent: int
    returncode: int
    completed: bool
    e_mean_m: float | None
    e_max_m: float | None
    tracebacks: list[str]
    passed: bool


def fuzz_run(run: int, run_dir: Path, mission: str, budget: int, rate_hz: float,
             rng: np.random.Generator, port_offset: int, speed: float = 1.0) -> FuzzRun:
    """One flight under fuzz (lockstep throttled to ``speed``): at most ``budget`` datagrams
    at ``rate_hz``."""
    from slungload.mission import load_mission

    ports = contract.Ports.shifted(port_offset)
    n_uavs = load_mission(mission).world.n_uavs
    targets = [ports.physics, ports.gcs] + [ports.onboard(i) for i in range(1, n_uavs + 1)]
    proc = subprocess.Popen([sys.executable, "-m", "slungload.cli", "sitl", "--mission", mission,
                             "--speed", repr(speed), "--no-web", "--no-signing", "--json", "--out",
                             str(run_dir), "--port-offset", str(port_offset)],
                            stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    sent = [0]

    def spray(stop: threading.Event) -> None:
        sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        t0, k = time.monotonic(), 0
        while not stop.is_set() and sent[0] < budget:
            data = random_message(rng)
            if data is None:
                continue
            port = targets[k % len(targets)]
            k += 1
            try:
                sock.sendto(data, ("127.0.0.1", port))
            except OSError:
                pass
            sent[0] += 1
            ahead = sent[0] / rate_hz - (time.monotonic() - t0)
            if ahead > 0:
                stop.wait(ahead)
        sock.close()

    stdout, _ = communicate_while(proc, spray)
    metrics = last_json(stdout)
    tracebacks = [p.name for p in sorted((run_dir / "logs").glob("*.log"))
                  if "Traceback (most recent call last)" in p.read_text(errors="replace")]
    e_mean, e_max = metrics.get("e_mean_m"), metrics.get("e_max_m")
    completed = bool(metrics.get("completed"))
    finite = all(isinstance(v, int | float) and math.isfinite(v) for v in (e_mean, e_max))
    return FuzzRun(run, sent[0], proc.returncode, completed, e_mean, e_max, tracebacks,
                   passed=proc.returncode == 0 and completed and not tracebacks and finite)


def _port_taken(run_dir: Path) -> bool:
    return any("Address already in use" in p.read_text(errors="replace")
               for p in (run_dir / "logs").glob("*.log"))


def soak_fuzz(messages: int, out_dir: Path, *, rate_hz: float = 1000.0, seed: int | None = None,
              mission: str = "paper-obstacles", port_offset: int | None = None,
              speed: float = 1.0, log=print) -> dict:
    """Runs under fuzz until ``messages`` datagrams were sent; a summary (JSON-able)."""
    if messages < 1:
        raise ValueError(f"soak fuzz: --messages = {messages} must be >= 1")
    if not 1.0 <= rate_hz <= 100_000.0:
        raise ValueError(f"soak fuzz: --rate = {rate_hz} must be in [1, 100000] datagrams/s")
    out_dir = Path(out_dir)
    out_dir.mkdir(parents=True, exist_ok=True)
    seed = int.from_bytes(os.urandom(4), "little") if seed is None else seed
    rng = np.random.default_rng(seed)
    runs: list[FuzzRun] = []
    sent, retries = 0, 0
    while sent < messages:
        offset = transport.free_port_offset(64) if port_offset is None else port_offset
        run_dir = out_dir / (f"run{len(runs) + 1:02d}" + (f"-retry{retries}" if retries else ""))
        r = fuzz_run(len(runs) + 1, run_dir, mission, messages - sent, rate_hz, rng, offset,
                     speed)
        if _port_taken(run_dir) and retries < 3:
            # another program bound one of the fleet's ports between the choice and the bind:
            # not a finding of the fuzz; fly that run again on other ports
            retries += 1
            log(f"soak fuzz: run {r.run}: a port was taken by another program; again")
            continue
        retries = 0
        runs.append(r)
        sent += r.sent
        log(f"soak fuzz: run {r.run}: {r.sent} datagrams, "
            + ("PASSED" if r.passed else "FAILED") + f" (exit {r.returncode}, completed "
            f"{r.completed}, E_mean {r.e_mean_m}, E_max {r.e_max_m}"
            + (f", tracebacks in {', '.join(r.tracebacks)}" if r.tracebacks else "")
            + f"); {sent}/{messages} sent")
        if r.sent == 0:
            break  # the fleet never flew long enough to take any: do not loop for ever
    return {"seed": seed, "messages": sent, "rate_hz": rate_hz, "mission": mission,
            "runs": len(runs), "passed": sum(r.passed for r in runs),
            "every_run": [asdict(r) for r in runs]}
