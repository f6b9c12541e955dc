"""An independent MAVLink ground station (MAVProxy, headless) attached to the GCS port sees the
whole fleet and the payload, at the positions the run recorded (issue 5, item 3), and each UAV
and the payload on the map (GLOBAL_POSITION_INT through the mission's origin; issue 14), every
source's stream gap-free in the tlog MAVProxy writes of what it received."""

from __future__ import annotations

import os
import re
import subprocess
import sys
import threading
import time
from pathlib import Path

import numpy as np
import pytest
from sitl_helpers import free_offset, mavloss
from waiting import wait_until

from mavlink_fleet import contract
from slungload.mission import load_mission, mission_to_toml

pytestmark = pytest.mark.slow  # a SITL fleet and MAVProxy

CLI = [sys.executable, "-m", "slungload.cli"]
# Deadlines (a wait returns as soon as its condition holds): the fleet compiles before it says
# ready, and on a busy host a lockstep flight takes longer than its simulated time.
SEEN_S = 600.0  # MAVProxy has seen every vehicle and knows where each is
FLIGHT_S = 900.0
ANSWER_S = 10.0  # MAVProxy answers a command (asked again after this)
SET_VEHICLE = re.compile(r"Set vehicle (\d+) ")
LINE = re.compile(r"LOCAL_POSITION_NED \{time_boot_ms : (\d+), x : ([-\d.e]+), y : ([-\d.e]+), "
                  r"z : ([-\d.e]+)")
GLOBAL = re.compile(r"GLOBAL_POSITION_INT \{time_boot_ms : (\d+), lat : (-?\d+), lon : (-?\d+), "
                    r"alt : (-?\d+)")


def _short_circle(tmp: Path) -> Path:
    text = mission_to_toml(load_mission("klausen-circle"))
    text = text.replace("cruise_s = 20.0", "cruise_s = 2.0")
    text = text.replace("accelerate_s = 15.0", "accelerate_s = 6.0")
    text = text.replace("decelerate_s = 15.0", "decelerate_s = 6.0")
    path = tmp / "short-circle.toml"
    path.write_text(text)
    return path


def _position_of(lines: list[str], start: int, sysid: int, pattern=LINE) -> tuple | None:
    """The LOCAL_POSITION_NED MAVProxy printed for vehicle ``sysid`` after line ``start``: a
    status line that follows a "Set vehicle <sysid>" line with no other vehicle set between.
    (MAVProxy answers its commands in order, so that status is that vehicle's.)"""
    current = None
    for ln in lines[start:]:
        if (v := SET_VEHICLE.search(ln)) is not None:
            current = int(v.group(1))
        elif current == sysid and (m := pattern.search(ln)) is not None:
            return tuple(float(g) for g in m.groups())
    return None


def _ask_each(mavproxy, lines: list[str], sysids, message: str, pattern, deadline: float):
    """``status MESSAGE`` of each vehicle, as MAVProxy holds it: {sysid: the pattern's groups}.
    One question at a time, each waited for (asked again, after the others, if MAVProxy holds
    no such message of that vehicle yet)."""
    got: dict[int, tuple] = {}
    while len(got) < len(sysids):
        assert time.monotonic() < deadline, "".join(lines)[-2000:]
        for sysid in sysids:
            if sysid in got:
                continue
            start = len(lines)
            mavproxy.stdin.write(f"vehicle {sysid}\nstatus {message}\n")
            mavproxy.stdin.flush()
            try:
                got[sysid] = wait_until(lambda s=start, i=sysid: _position_of(lines, s, i, pattern),
                                        ANSWER_S, "no answer", poll_s=0.05)
            except AssertionError:
                continue
    return got


def test_mavproxy_sees_every_vehicle_and_the_payload(tmp_path: Path):
    mission = _short_circle(tmp_path)
    out = tmp_path / "run"
    offset = free_offset()
    mavproxy = subprocess.Popen(
        [sys.executable, str(Path(sys.executable).parent / "mavproxy.py"),
         f"--master=udpin:127.0.0.1:{contract.Ports.shifted(offset).gcs_forward}", "--nowait",
         f"--logfile={tmp_path / 'mavproxy.tlog'}"],
        stdin=subprocess.PIPE, stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True,
        cwd=tmp_path, env=dict(os.environ, PYTHONUNBUFFERED="1"))
    lines: list[str] = []
    reader = threading.Thread(target=lambda: lines.extend(iter(mavproxy.stdout.readline, "")),
                              daemon=True)
    reader.start()
    fleet = subprocess.Popen([*CLI, "sitl", "--mission", str(mission), "--speed", "2",
                              "--no-web", "--out", str(out), "--port-offset", str(offset)],
                             stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    try:
        deadline = time.monotonic() + SEEN_S
        wanted = {f"Detected vehicle {s}:1 on link" for s in (1, 2, 3, 4, 100)}

        def seen_all():
            assert fleet.poll() is None, fleet.communicate()[1][-3000:]
            return all(any(w in ln for ln in lines) for w in wanted)

        wait_until(seen_all, SEEN_S, lambda: "MAVProxy did not see every vehicle:\n"
                   + "".join(lines)[-2000:], poll_s=0.2)
        # ask MAVProxy, vehicle by vehicle, for the position it holds, and each UAV's on the
        # map (GLOBAL_POSITION_INT, issue 14)
        reports = _ask_each(mavproxy, lines, (1, 2, 3, 4, 100), "LOCAL_POSITION_NED", LINE,
                            deadline)
        on_map = _ask_each(mavproxy, lines, (1, 2, 3, 4, 100), "GLOBAL_POSITION_INT", GLOBAL,
                           deadline)
        fleet.communicate(timeout=FLIGHT_S)
        assert fleet.returncode == 0
    finally:
        # killed: MAVProxy 1.8 reading a pipe hung on after "exit" and after SIGTERM for the
        # whole 30 s wait (half of this test's time); its tlog is what it wrote by then
        mavproxy.kill()
        mavproxy.wait()
        if fleet.poll() is None:
            fleet.terminate()  # the launcher stops every process it started
            fleet.wait(timeout=120)
    # what MAVProxy received on the forward, in its own tlog: every fleet source gap-free (the
    # ground station packs its own messages on each receiver's stream; issue 14)
    loss = mavloss(tmp_path / "mavproxy.tlog")
    print(f"mavloss.py on MAVProxy's tlog: {loss}")
    fleet_sources = {(i, c) for i in (1, 2, 3, 4) for c in (1, 191)} | {
        (contract.SYS_PAYLOAD, 1), (contract.SYS_GCS, contract.COMP_GCS)}
    assert fleet_sources <= set(loss), loss
    assert all(loss[s][1] == 0 for s in fleet_sources), loss
    # the positions MAVProxy reported are the ones the run recorded at those instants
    with np.load(out / "timeseries.npz") as ts:
        t_ms = np.round(ts["time_s"] * 1e3).astype(int)
        for sysid, (ms, x, y, z) in reports.items():
            k = np.nonzero(t_ms == int(ms))[0]
            assert k.size == 1, (sysid, ms)
            rec = (ts["payload_position_ned_m"][k[0]] if sysid == 100
                   else ts["uav_position_ned_m"][k[0], sysid - 1])
            np.testing.assert_allclose([x, y, z], rec, atol=1e-4)
        # the map positions, back through the mission's origin, are the recorded ones (to the
        # 1e-7 deg and 1 mm steps of the message)
        origin = load_mission(str(mission)).origin
        for sysid, (ms, lat, lon, alt) in on_map.items():
            k = np.nonzero(t_ms == int(ms))[0]
            assert k.size == 1, (sysid, ms)
            ned = origin.to_ned(int(lat) * 1e-7, int(lon) * 1e-7, int(alt) * 1e-3)
            rec = (ts["payload_position_ned_m"][k[0]] if sysid == 100  # the load, too
                   else ts["uav_position_ned_m"][k[0], sysid - 1])
            np.testing.assert_allclose(ned, rec, atol=0.05)
