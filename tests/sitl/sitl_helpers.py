"""Helpers of the SITL tests: a free port offset, and waits on a condition with a deadline."""

from __future__ import annotations

import json
import os
import subprocess
import sys
from pathlib import Path

from waiting import wait_until

from mavlink_fleet import transport

SHORT_GOAL_NE_M = (35.0, 35.0)
# 14 m from the start, clear of every zone: ~12 s of flight, for tests where a flight must
# happen and its path does not matter (a cold compile, the ready handshake)
HOP_GOAL_NE_M = (15.0, 15.0)


def short_mission_file(directory: Path, goal_ne_m: tuple[float, float] = SHORT_GOAL_NE_M) -> Path:
    """paper-obstacles with the goal at SHORT_GOAL_NE_M: the same fleet, zones (the path passes
    2 m from zone 2's safety ring) and controllers, 26.5 s of flight instead of 80.5 s (the
    suite's short version of a whole-flight check; the full mission is for the soak and the
    closing notes). With ``goal_ne_m`` HOP_GOAL_NE_M: a hop (paper-obstacles-hop.toml)."""
    import dataclasses

    from slungload.mission import load_mission, mission_to_toml

    base = load_mission("paper-obstacles")
    name = "paper-obstacles-short" if goal_ne_m == SHORT_GOAL_NE_M else "paper-obstacles-hop"
    short = dataclasses.replace(base, name=name, planner=dataclasses.replace(
        base.planner, goal_ne_m=goal_ne_m))
    path = Path(directory) / f"{name}.toml"
    path.write_text(mission_to_toml(short))
    return path


def free_offset(n_uavs: int = 4) -> int:
    """A ``--port-offset`` whose every UDP port of a fleet of ``n_uavs`` is free on 127.0.0.1
    right now, so that a test fleet does not meet another test run's fleet on this host (each
    parallel test worker looks in a range of its own: tests/conftest.py)."""
    return transport.free_port_offset(n_uavs)


def events(run_dir: Path) -> list[dict]:
    """The ground station's event log of a run so far (events.jsonl; whole lines only)."""
    path = Path(run_dir) / "events.jsonl"
    if not path.is_file():
        return []
    out = []
    for line in path.read_text().splitlines():
        try:
            out.append(json.loads(line))
        except ValueError:
            continue  # the last line, half written
    return out


def alive(pid: int) -> bool:
    """The process exists and is not a zombie (exited, not yet reaped by its parent)."""
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return False
    try:
        with open(f"/proc/{pid}/stat") as f:
            return f.read().rsplit(")", 1)[1].split()[0] != "Z"  # after "pid (comm)"
    except OSError:
        return False


def wait_flying(out: Path, proc: subprocess.Popen, timeout_s: float) -> dict:
    """The fleet's pids (the launcher's pids.json) once `slungload sitl` writing to ``out``
    flies: the UAVs started and the physics' clock running. Fails at once if the launcher
    ended."""
    def flying():
        assert proc.poll() is None, proc.communicate()
        gcs_log = out / "logs" / "gcs.log"
        return ((out / "pids.json").is_file() and gcs_log.is_file()
                and "armed and started" in gcs_log.read_text()
                and any(e["event"] == "process_state" and e.get("process") == "physics"
                        and e.get("state") == "active" for e in events(out)))

    wait_until(flying, timeout_s, "the fleet never started flying", poll_s=0.2)
    return json.loads((out / "pids.json").read_text())


def flying_onboard(mission):
    """(node, its link, a sink socket): onboard 1 of ``mission``, armed and started, with the
    mission's fence and way-points for 20 s (slots 0..40, north 5 -> 13 m, east 5 m); its
    physics and GCS addresses the sink. The caller closes node.control, the link and the sink."""
    import socket

    import numpy as np

    from mavlink_fleet import contract
    from slungload.processes.commands import waypoint_fence
    from slungload.processes.onboard_node import OnboardNode

    sink = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    sink.bind(("127.0.0.1", 0))
    link = transport.Link(0, src_system=1, src_component=contract.COMP_ONBOARD)
    node = OnboardNode(1, link, mpc=mission.mpc, inner=mission.inner,
                       vehicle=mission.world.vehicle, gravity_m_s2=mission.world.gravity_m_s2,
                       altitude_m=10.0, physics_addr=sink.getsockname(),
                       gcs_addr=sink.getsockname(), lockstep=False,
                       max_time_s=mission.physics_time_limit_s, fence=waypoint_fence(mission))
    node.armed = node.started = True
    for k in range(41):
        node.buffer.put(k * mission.mpc.dt_s, np.array([5.0 + 0.2 * k, 5.0]))
    return node, link, sink


def mavloss(tlog) -> dict[tuple[int, int], tuple[int, int]]:
    """pymavlink's mavloss.py on a .tlog: (packets, lost) per source (system, component)."""
    script = os.path.join(os.path.dirname(sys.executable), "mavloss.py")
    out = subprocess.run([sys.executable, script, str(tlog)], capture_output=True, text=True,
                         check=True, timeout=300).stdout
    table = {}
    for line in out.splitlines():
        cells = line.split()
        if len(cells) == 5 and all(c.isdigit() for c in cells[:4]):
            table[(int(cells[0]), int(cells[1]))] = (int(cells[2]), int(cells[3]))
    assert table, out
    return table
