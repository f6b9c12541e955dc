"""``slungload soak forge``: issue 13's forged packets, unsigned, signed with a wrong key and
real ones replayed, at a fleet that signs (the default); is every one dropped and counted, and
does the flight stay the clean one?

One clean lockstep flight of the mission first (the reference), then the same mission with
``slungload sitl --speed S`` (lockstep, throttled to S times the wall clock: the same flight,
long enough to take the forgeries) while a sender goes round the kinds of ``forgery_kinds``:
each round one datagram of every kind unsigned and the same signed with a wrong key, plus one
real datagram of the fleet's (the newest taken from the ground station's forward port, as a
viewer would) replayed to the ground station, which has heard every stream in it (its own
frames in it included: a process's own stream counts as heard). The sender starts once the
ground station says every UAV is armed and started, paces itself to be done within
``window_s``, and stops after ``per_kind`` rounds. The run passes when

- every process counted exactly what was sent to it: unsigned frames as unsigned, wrong-key
  frames as bad signatures, replayed frames as replayed (read from each log's ``signing:``
  line); the kernel's UDP receive-buffer drops over the run are reported beside it;
- no forged frame got as far as the contract's checks (the physics' ``refused`` is 0);
- the mission completed, every process exited 0, no log holds a traceback, and every metric
  equals the clean flight's (lockstep is exact).
"""

from __future__ import annotations

import json
import math
import re
import socket
import subprocess
import sys
import threading
import time
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from mavlink_fleet import contract, signing, transport
from mavlink_fleet.contract import mavlink
from slungload.soak_run import communicate_while, last_json

HOVER = (np.array([5.0, 5.0, -10.0]), np.zeros(3), np.array([1.0, 0.0, 0.0, 0.0]), np.zeros(3))
SIGNING_LINE = re.compile(r"signing: (\d+) frames signed, (\d+) verified; refused (\d+) "
                          r"unsigned, (\d+) with a bad signature, (\d+) replayed")
# metrics that must equal the clean flight's (wall time and the like are not the flight)
FLIGHT_METRICS = ("completed", "e_mean_m", "e_max_m", "min_zone_clearance_m",
                  "min_uav_separation_m", "max_wire_tension_n", "max_tilt_deg",
                  "max_wire_length_error_m", "slack_time_s", "mpc_soft_steps",
                  "mpc_fallback_steps", "sim_time_s")


def _pack(system: int, component: int, encode) -> bytes:
    mav = mavlink.MAVLink(None, srcSystem=system, srcComponent=component)
    return encode(mav).pack(mav)


def forgery_kinds(ports: contract.Ports, n_uavs: int) -> dict[str, Callable[[int], tuple]]:
    """Issue 13's forgeries by kind: ``kinds[name](k)`` is the k-th one, (datagram, port).

    The first ones a receiver refuses by its own checks even unsigned (a wrong sender, a stamp
    off the clock, a value out of range); those marked "right source" only a key tells from
    the real thing (from the very peer the contract names, in range and on the clock).
    """
    from slungload.fuzz_soak import random_message

    uav = lambda k: 1 + k % n_uavs  # noqa: E731 - cycle the fleet
    rng = np.random.default_rng(13)
    fuzz = []
    while len(fuzz) < 257:
        if (data := random_message(rng)) is not None:
            fuzz.append(data)
    targets = [ports.physics, ports.gcs] + [ports.onboard(i) for i in range(1, n_uavs + 1)]
    nan_velocity = (HOVER[0], np.full(3, math.nan), HOVER[2], HOVER[3])
    disarm = mavlink.MAV_CMD_COMPONENT_ARM_DISARM
    return {
        "way-point from 42.190": lambda k: (_pack(42, contract.COMP_GCS, lambda m: contract.waypoint(
            m, (k % 160) * 0.5, uav(k), np.array([60.0, 60.0]), 10.0)), ports.onboard(uav(k))),
        "way-point 20 m off (right source)": lambda k: (_pack(
            contract.SYS_GCS, contract.COMP_GCS, lambda m: contract.waypoint(
                m, (k % 160) * 0.5, uav(k), np.array([10.0, 30.0]), 10.0)),
            ports.onboard(uav(k))),
        "HIL motors 0, time 2^63-1": lambda k: (_pack(
            uav(k), contract.COMP_ONBOARD, lambda m: m.hil_actuator_controls_encode(
                2**63 - 1, [0.0] * 16, 0, 0)), ports.physics),
        "HIL motors 0 now (right source)": lambda k: (_pack(
            uav(k), contract.COMP_ONBOARD, lambda m: m.hil_actuator_controls_encode(
                int((k % 160) * 0.5e6), [0.0] * 16, 0, 0)), ports.physics),
        "disarm from 42": lambda k: (_pack(42, contract.COMP_GCS, lambda m: m.command_long_encode(
            uav(k), contract.COMP_ONBOARD, disarm, 0, 0, 0, 0, 0, 0, 0, 0)), ports.onboard(uav(k))),
        "disarm from the GCS (right source)": lambda k: (_pack(
            contract.SYS_GCS, contract.COMP_GCS, lambda m: m.command_long_encode(
                uav(k), contract.COMP_ONBOARD, disarm, 0, 0, 0, 0, 0, 0, 0, 0)),
            ports.onboard(uav(k))),
        "ODOMETRY stamped 1e6 s": lambda k: (_pack(
            uav(k), contract.COMP_AUTOPILOT, lambda m: contract.odometry(
                m, contract.VehicleTruth(1e6, *HOVER))), ports.onboard(uav(k))),
        "ODOMETRY stamped 5e6 s": lambda k: (_pack(
            uav(k), contract.COMP_AUTOPILOT, lambda m: contract.odometry(
                m, contract.VehicleTruth(5e6, *HOVER))), ports.onboard(uav(k))),
        "ODOMETRY NaN velocity": lambda k: (_pack(
            uav(k), contract.COMP_AUTOPILOT, lambda m: contract.odometry(
                m, contract.VehicleTruth(1.0 + k % 100, *nan_velocity))), ports.onboard(uav(k))),
        "LOCAL_POSITION_NED from 100, 2^32-1 ms": lambda k: (_pack(
            contract.SYS_PAYLOAD, contract.COMP_AUTOPILOT, lambda m: m.local_position_ned_encode(
                2**32 - 1, 100.0, 100.0, -8.0, 0, 0, 0)), ports.gcs),
        "NAMED_VALUE_FLOAT tensX": lambda k: (_pack(
            contract.SYS_PAYLOAD, contract.COMP_AUTOPILOT,
            lambda m: m.named_value_float_encode(700, b"tensX", 1.0)), ports.gcs),
        "fleet HEARTBEATs (right source)": lambda k: (_pack(
            uav(k), contract.COMP_ONBOARD, lambda m: contract.heartbeat(
                m, mavlink.MAV_TYPE_ONBOARD_CONTROLLER, mavlink.MAV_AUTOPILOT_INVALID,
                state=mavlink.MAV_STATE_STANDBY)), ports.gcs),
        "STATUSTEXT mission: completed": lambda k: (_pack(
            contract.SYS_GCS, contract.COMP_GCS, lambda m: m.statustext_encode(
                mavlink.MAV_SEVERITY_INFO, b"mission: completed")), ports.gcs),
        "PARAM_SET TURB_W20 14.5": lambda k: (_pack(42, 1, lambda m: m.param_set_encode(
            contract.SYS_PAYLOAD, 1, contract.PARAM_TURBULENCE.encode(), 14.5,
            mavlink.MAV_PARAM_TYPE_REAL32)), ports.physics),
        "gust from the web (right source)": lambda k: (_pack(
            contract.SYS_GCS, contract.COMP_WEB, lambda m: m.command_long_encode(
                contract.SYS_PAYLOAD, contract.COMP_AUTOPILOT, contract.CMD_TRIGGER_GUST, 0,
                0.0, 8.0, 0.0, 20.0, 0, 0, 0)), ports.physics),
        "random valid-CRC message": lambda k: (fuzz[k % len(fuzz)], targets[k % len(targets)]),
    }


def _pools(kinds: dict, wrong: signing.Signing, size: int = 40) -> dict:
    """Per kind, ``size`` (unsigned, wrong-key signed, port) datagrams, made once."""
    pools = {}
    for name, make in kinds.items():
        pool = []
        for k in range(size):
            data, port = make(k)
            pool.append((data, wrong.sign_all(data), port))
        pools[name] = pool
    return pools


def udp_receive_buffer_errors() -> int | None:
    """The host's UDP datagrams dropped for a full receive buffer so far (Linux), or None."""
    try:
        lines = Path("/proc/net/snmp").read_text().splitlines()
    except OSError:
        return None
    rows = [ln.split() for ln in lines if ln.startswith("Udp:")]
    if len(rows) < 2 or "RcvbufErrors" not in rows[0]:
        return None
    return int(rows[1][rows[0].index("RcvbufErrors")])


@dataclass
class Sprayed:
    rounds: int = 0
    by_port: dict = field(default_factory=dict)  # port -> [unsigned, wrong key, replayed frames]
    replayed_datagrams: int = 0

    def add(self, port: int, column: int, n: int = 1) -> None:
        self.by_port.setdefault(port, [0, 0, 0])[column] += n


def _frames(datagram: bytes) -> int:
    """How many MAVLink 2 frames a datagram holds (signed ones: 13 bytes more each)."""
    n, pos = 0, 0
    while pos + 12 <= len(datagram) and datagram[pos] == signing.MAGIC_V2:
        pos += 12 + datagram[pos + 1] + (signing.SIGNATURE_LEN if datagram[pos + 2] & 1 else 0)
        n += 1
    return n


def _spray(ports: contract.Ports, n_uavs: int, logs: Path, per_kind: int, window_s: float,
           stop: threading.Event, sprayed: Sprayed, log) -> None:
    kinds = forgery_kinds(ports, n_uavs)
    pools = _pools(kinds, signing.Signing(signing.new_key(), link_id=7))
    capture = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)  # the forward, as a viewer
    capture.bind(("127.0.0.1", ports.gcs_forward))
    capture.setblocking(False)
    gcs_log = logs / "gcs.log"
    while not stop.is_set():  # from when every process listens (the GCS armed them all) ...
        if gcs_log.is_file() and "armed and started" in gcs_log.read_text(errors="replace"):
            break
        stop.wait(0.05)
    sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    newest = None
    period_s = window_s / per_kind
    t0 = time.monotonic()
    log(f"soak forge: spraying {len(kinds)} kinds x {per_kind} (unsigned and wrong-key) and "
        f"{per_kind} replays, one round each {1e3 * period_s:.1f} ms")
    for k in range(per_kind):  # ... for at most window_s: done well before the flight ends
        if stop.is_set():
            break
        for pool in pools.values():
            plain, wrong, port = pool[k % len(pool)]
            sock.sendto(plain, ("127.0.0.1", port))
            sock.sendto(wrong, ("127.0.0.1", port))
            sprayed.add(port, 0)
            sprayed.add(port, 1)
        # the newest real datagram of the fleet's (the same again until a newer one came: the
        # forward carries ~60 a second), to the ground station again
        while True:
            try:
                newest = capture.recv(65536)
            except BlockingIOError:
                break
        if newest is not None:
            sock.sendto(newest, ("127.0.0.1", ports.gcs))
            sprayed.add(ports.gcs, 2, _frames(newest))
            sprayed.replayed_datagrams += 1
        sprayed.rounds = k + 1
        ahead = (k + 1) * period_s - (time.monotonic() - t0)
        if ahead > 0:
            stop.wait(ahead)
    sock.close()
    capture.close()


def _run_sitl(mission: str, out: Path, offset: int, clock: list[str]) -> subprocess.Popen:
    return subprocess.Popen([sys.executable, "-m", "slungload.cli", "sitl", "--mission", mission,
                             *clock, "--no-web", "--json", "--out", str(out), "--port-offset",
                             str(offset)], stdout=subprocess.PIPE, stderr=subprocess.PIPE,
                            text=True)


def _counted(logs: Path) -> dict[str, tuple[int, int, int]]:
    """Each process's refused frames from its log's signing line: (unsigned, bad, replayed)."""
    out = {}
    for path in sorted(logs.glob("*.log")):
        m = SIGNING_LINE.search(path.read_text(errors="replace"))
        if m is not None:
            out[path.stem] = (int(m.group(3)), int(m.group(4)), int(m.group(5)))
    return out


def soak_forge(per_kind: int, out_dir: Path, *, mission: str = "paper-obstacles",
               speed: float = 1.0, window_s: float = 55.0, log=print) -> dict:
    """One clean lockstep flight, then one under forgeries; a summary (JSON-able)."""
    from slungload.mission import load_mission

    if per_kind < 1:
        raise ValueError(f"soak forge: --per-kind = {per_kind} must be >= 1")
    if not 0.05 <= speed <= 10.0:
        raise ValueError(f"soak forge: --speed = {speed} must be in [0.05, 10]")
    out_dir = Path(out_dir)
    out_dir.mkdir(parents=True, exist_ok=True)
    n_uavs = load_mission(mission).world.n_uavs

    offset = transport.free_port_offset(n_uavs)
    clean = _run_sitl(mission, out_dir / "clean", offset, ["--lockstep"])
    stdout, _ = clean.communicate(timeout=3600)
    reference = last_json(stdout)
    log(f"soak forge: clean lockstep flight: exit {clean.returncode}, E_mean "
        f"{reference.get('e_mean_m')}, E_max {reference.get('e_max_m')}")

    offset = transport.free_port_offset(n_uavs)
    ports = contract.Ports.shifted(offset)
    run_dir = out_dir / "forged"
    kernel_before = udp_receive_buffer_errors()
    proc = _run_sitl(mission, run_dir, offset, ["--speed", repr(speed)])
    sprayed = Sprayed()
    stdout, _ = communicate_while(proc, lambda stop: _spray(
        ports, n_uavs, run_dir / "logs", per_kind, window_s, stop, sprayed, log))
    kernel_after = udp_receive_buffer_errors()
    metrics = last_json(stdout)
    counted = _counted(run_dir / "logs")
    role = {ports.physics: "physics", ports.gcs: "gcs",
            **{ports.onboard(i): f"onboard_{i}" for i in range(1, n_uavs + 1)}}
    per_process = {}
    for port, name in role.items():
        want = tuple(sprayed.by_port.get(port, [0, 0, 0]))
        got = counted.get(name)
        per_process[name] = {"sent": list(want), "counted": None if got is None else list(got),
                             "exact": got == want}
    stats_path = run_dir / "physics_stats.json"
    physics_refused = (json.loads(stats_path.read_text()).get("refused")
                       if stats_path.is_file() else None)
    tracebacks = [p.name for p in sorted((run_dir / "logs").glob("*.log"))
                  if "Traceback (most recent call last)" in p.read_text(errors="replace")]
    differ = [k for k in FLIGHT_METRICS if metrics.get(k) != reference.get(k)]
    kernel = (None if kernel_before is None or kernel_after is None
              else kernel_after - kernel_before)
    passed = (proc.returncode == 0 and clean.returncode == 0 and bool(metrics.get("completed"))
              and sprayed.rounds == per_kind and all(p["exact"] for p in per_process.values())
              and physics_refused == 0 and not tracebacks and not differ)
    summary = {"mission": mission, "per_kind": per_kind, "rounds": sprayed.rounds,
               "kinds": list(forgery_kinds(ports, n_uavs)), "speed": speed,
               "sent": {"unsigned": sum(v[0] for v in sprayed.by_port.values()),
                        "wrong_key": sum(v[1] for v in sprayed.by_port.values()),
                        "replayed_frames": sum(v[2] for v in sprayed.by_port.values()),
                        "replayed_datagrams": sprayed.replayed_datagrams},
               "per_process": per_process, "physics_refused_by_contract": physics_refused,
               "kernel_receive_buffer_drops": kernel, "tracebacks": tracebacks,
               "returncode": proc.returncode, "metrics": {k: metrics.get(k) for k in
                                                          FLIGHT_METRICS},
               "clean_metrics": {k: reference.get(k) for k in FLIGHT_METRICS},
               "metrics_differ": differ, "passed": passed,
               "runs": 1, "passed_runs": int(passed)}
    for name, p in per_process.items():
        log(f"soak forge: {name}: sent (unsigned, wrong key, replayed) {tuple(p['sent'])}, "
            f"counted {p['counted'] and tuple(p['counted'])}" + ("" if p["exact"] else "  <-- differs"))
    log(f"soak forge: {'PASSED' if passed else 'FAILED'}: {sprayed.rounds}/{per_kind} rounds, "
        f"exit {proc.returncode}, E_mean {metrics.get('e_mean_m')} (clean "
        f"{reference.get('e_mean_m')}), metrics differing: {differ or 'none'}, kernel drops "
        f"{kernel}, tracebacks {tracebacks or 'none'}")
    return summary
