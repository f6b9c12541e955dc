"""Refusals of the command line (issue 16), each by the real CLI as a subprocess: exit code 2,
a message naming the flag, or the file, line and field, and what is allowed; no traceback;
before anything starts."""

from __future__ import annotations

import os
import socket
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from mavlink_fleet import contract, transport

ROOT = Path(__file__).resolve().parents[2]
PAPER = (ROOT / "slungload" / "missions" / "paper-obstacles.toml").read_text()
CLI = [sys.executable, "-m", "slungload.cli"]


def _run(argv: list[str], timeout_s: float = 300) -> subprocess.CompletedProcess:
    """The CLI to its end; a hang fails the test (TimeoutExpired) instead of hanging it."""
    env = dict(os.environ, PYTHONPATH=str(ROOT))
    return subprocess.run([*CLI, *argv], capture_output=True, text=True, timeout=timeout_s,
                          cwd=ROOT, env=env)


def _refused(proc: subprocess.CompletedProcess, *texts: str) -> None:
    assert proc.returncode == 2, (proc.returncode, proc.stderr[-3000:])
    assert "Traceback" not in proc.stderr, proc.stderr[-3000:]
    for text in texts:
        assert text in proc.stderr, (text, proc.stderr[-3000:])


def _line(text: str, starts: str, after: str | None = None) -> int:
    """The 1-based number of the first line starting with ``starts`` (after ``after``)."""
    lines = text.splitlines()
    begin = next(i for i, ln in enumerate(lines) if ln.startswith(after)) if after else 0
    return next(i for i, ln in enumerate(lines) if i >= begin and ln.startswith(starts)) + 1


# -- ports ----------------------------------------------------------------------------------------
@pytest.mark.parametrize(("argv", "allowed"), [
    (["sitl", "--port", "99999"], "a port is an integer in 1-65535"),
    (["sitl", "--port", "0"], "a port is an integer in 1-65535"),
    (["web", "--port", "99999"], "a port is an integer in 1-65535, or 0 for any free port"),
    (["replay", "runs/none", "--port", "99999"],
     "a port is an integer in 1-65535, or 0 for any free port"),
    (["web", "--port", "-1"], "a port is an integer in 1-65535, or 0 for any free port"),
])
def test_a_bad_port_is_refused_before_anything_starts(argv, allowed, tmp_path: Path):
    """`web --port 99999` used to hang deaf to SIGTERM; `sitl --port 99999` printed a URL that
    never existed and exited 0."""
    out = tmp_path / "run"
    proc = _run([*argv, *(["--out", str(out), "--no-signing"] if argv[0] == "sitl" else [])],
                timeout_s=120)
    _refused(proc, f"argument --port: {argv[-1]} is not a port: {allowed}")
    assert not out.exists()  # nothing started, no run folder


@pytest.mark.parametrize(("argv", "text"), [
    (["sitl", "--port-offset", "60000"],
     "argument --port-offset: 60000 is out of range: it must be an integer in [-14549, 50671]"),
    (["web", "--listen", "127.0.0.1:70000"],
     "argument --listen: address '127.0.0.1:70000' must be HOST:PORT, PORT an integer in "
     "1-65535"),
    (["gcs", "--forward", "127.0.0.1:99999"],
     "argument --forward: address '127.0.0.1:99999' must be HOST:PORT"),
])
def test_a_port_offset_or_address_out_of_range_is_refused_naming_the_flag(argv, text):
    _refused(_run(argv, timeout_s=120), text)


def test_a_web_server_that_cannot_listen_is_refused_promptly():
    """192.0.2.1 (TEST-NET-1) is no address of this host: viser's server thread would give
    up and leave the command waiting for ever."""
    off = transport.free_port_offset(4)
    _refused(_run(["web", "--host", "192.0.2.1", "--port", "0", "--port-offset", str(off)],
                  timeout_s=120),
             "--host 192.0.2.1 --port 0: the web server cannot listen there")


def _udp(port: int) -> socket.socket:
    s = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    s.bind((contract.HOST, port))
    return s


def test_a_second_fleet_is_refused_naming_the_taken_port_and_a_free_port_offset(tmp_path):
    """The first fleet's physics port taken: the launcher says which port, whose, and a
    --port-offset whose ports are all free, before it starts anything."""
    off = transport.free_port_offset(4)
    taken = _udp(contract.Ports.shifted(off).physics)
    out = tmp_path / "run"
    try:
        proc = _run(["sitl", "--no-web", "--no-signing", "--port-offset", str(off),
                     "--out", str(out)])
    finally:
        taken.close()
    port = contract.Ports.shifted(off).physics
    _refused(proc, f"UDP port {port} on 127.0.0.1 (the physics, --port-offset {off}) is taken",
             "Is another fleet running on this host?", "give this fleet --port-offset ")
    suggested = int(proc.stderr.split("give this fleet --port-offset ")[1].split()[0])
    assert suggested != off and (suggested - off) % 100 == 0
    assert not out.exists()


def test_a_taken_web_port_is_refused_naming_it_and_a_free_one(tmp_path):
    off = transport.free_port_offset(4)
    with socket.socket() as listener:
        listener.setsockopt(socket.SOL_SOCKET, socket.SO_REUSEADDR, 1)
        listener.bind((contract.HOST, 0))
        listener.listen()
        port = listener.getsockname()[1]
        proc = _run(["sitl", "--port", str(port), "--port-offset", str(off), "--no-signing",
                     "--out", str(tmp_path / "run")])
    _refused(proc, f"TCP port {port} on 127.0.0.1 (the web view, --port) is taken",
             "Give --port ", "or --no-web")


def test_a_single_process_whose_port_is_taken_names_it_and_port_offset():
    off = transport.free_port_offset(4)
    port = contract.Ports.shifted(off).gcs
    taken = _udp(port)
    try:
        proc = _run(["gcs", "--port-offset", str(off)])
    finally:
        taken.close()
    _refused(proc, f"UDP port {port} on 127.0.0.1 (the ground station) cannot be bound",
             "--port-offset N")


# -- missions ------------------------------------------------------------------------------------
def _wall() -> str:
    """A row of zones across the whole region at north = 55, between start and goal."""
    return PAPER + "".join(f"\n[[zones]]\ncentre_ne_m = [55.0, {e:.1f}]\nradius_m = 5.0\n"
                           for e in range(0, 113, 8))


MISSIONS = {
    "goal-in-zone": (PAPER.replace("goal_ne_m = [100.0, 100.0]", "goal_ne_m = [70.0, 70.0]"),
                     ("goal_ne_m = ", None),
                     "planner.goal_ne_m = [70, 70] is inside zone 4 (centre [70, 70], "
                     "radius_m = 5, line {zone4}): the payload can never arrive"),
    "start-in-zone": (PAPER.replace("start_ne_m = [5.0, 5.0]", "start_ne_m = [40.0, 45.0]"),
                      ("start_ne_m = ", None),
                      "flight.start_ne_m = [40, 45] is inside zone 1 (centre [40, 45.5], "
                      "radius_m = 5, line {zone1}): the payload would start in a no-fly zone"),
    "uav-starts-in-zone": (PAPER.replace("start_ne_m = [5.0, 5.0]", "start_ne_m = [40.0, 36.0]"),
                           ("start_ne_m = ", None),
                           "flight.start_ne_m = [40, 36] with flight.start_l_m = 4 puts UAV 1 "
                           "at [40, 40], inside zone 1 (centre [40, 45.5], radius_m = 5, line "
                           "{zone1}) grown by d_UAV + delta = 0.904 m"),
    "goal-is-start": (PAPER.replace("goal_ne_m = [100.0, 100.0]", "goal_ne_m = [5.5, 5.0]"),
                      ("goal_ne_m = ", None),
                      "planner.goal_ne_m = [5.5, 5] is 0.5 m from flight.start_ne_m = [5, 5], "
                      "within completion.goal_radius_m = 1 m: the mission would be complete "
                      "before it starts"),
    "wall": (_wall(), ("goal_ne_m = ", None),
             "planner.goal_ne_m = [100, 100] cannot be reached: 15 zones from zone 5 (centre "
             "[55, 0], radius_m = 5, line {zone5}) to zone 19 (centre [55, 112], radius_m = 5, "
             "line {zone19}), grown by d_UAV + delta = 0.904 m as the planner keeps them, wall "
             "it off from flight.start_ne_m = [5, 5] inside the planner's region [0.4261, "
             "0.4261] .. [109.6, 109.6] m (planner.region_lo_ne_m, region_hi_ne_m): no UAV can "
             "get from its start to the goal (decided on a 0.109 m grid"),
    "one-uav": (PAPER.replace("n_uavs = 4 ", "n_uavs = 1 "), ("n_uavs = ", None),
                "world.n_uavs = 1 must be an integer in [2, 64]"),
    "no-uav": (PAPER.replace("n_uavs = 4 ", "n_uavs = 0 "), ("n_uavs = ", None),
               "world.n_uavs = 0 must be an integer in [2, 64]"),
    "typo-section": (PAPER.replace("[flight]", "[fligth]"), ("[fligth]", None),
                     "mission.fligth is not a known section or field (known: atmosphere, "
                     "completion, failsafe, flight"),
    "nan-vector": (PAPER.replace("goal_ne_m = [100.0, 100.0]", "goal_ne_m = [nan, 10.0, 3.0]"),
                   ("goal_ne_m = ", None),
                   "planner.goal_ne_m = [nan, 10.0, 3.0] must have 2 components, not 3"),
}


@pytest.mark.parametrize("case", sorted(MISSIONS))
def test_a_mission_that_cannot_fly_is_refused_at_load_naming_file_line_and_field(case, tmp_path):
    """Each used to fly (or hover) for up to 76 s before failing, or to name no line."""
    text, (starts, after), message = MISSIONS[case]
    path = tmp_path / f"{case}.toml"
    path.write_text(text)
    lines = [i + 1 for i, ln in enumerate(text.splitlines()) if ln.startswith("centre_ne_m")]
    zones = {f"zone{k + 1}": n for k, n in enumerate(lines)}
    proc = _run(["simulate", "--mission", str(path), "--out", str(tmp_path / "run")])
    _refused(proc, f"{path}:{_line(text, starts, after)}: {message.format(**zones)}")
    assert "array(" not in proc.stderr and "np.float64" not in proc.stderr
    assert not (tmp_path / "run").exists()


@pytest.mark.parametrize(("argv", "text"), [
    (["--turbulence", "-3"], "--turbulence = -3.0 is out of range [0, 30] (the mission's "
                             "atmosphere.turbulence.w20_m_s)"),
    (["--gust", "1", "nan", "0"], "--gust GY = nan is not finite; allowed range [-30, 30]"),
])
def test_a_disturbance_flag_out_of_range_is_refused_naming_the_flag(argv, text):
    proc = _run(["simulate", *argv])
    _refused(proc, text)
    assert "turbulence.w20_m_s =" not in proc.stderr


# -- run folders ----------------------------------------------------------------------------------
def _run_folder(folder: Path, npz: bytes) -> Path:
    folder.mkdir()
    (folder / "timeseries.npz").write_bytes(npz)
    (folder / "mission.toml").write_text(PAPER)
    return folder


def _npz_bytes(tmp_path: Path) -> bytes:
    path = tmp_path / "whole.npz"
    np.savez(path, time_s=np.arange(20_000.0), payload=np.ones((20_000, 3)))
    return path.read_bytes()


@pytest.mark.parametrize("command", ["report", "replay"])
def test_a_cut_short_or_corrupt_timeseries_is_named_with_what_is_wrong(command, tmp_path):
    whole = _npz_bytes(tmp_path)
    cut = _run_folder(tmp_path / "cut", whole[: len(whole) // 2])
    _refused(_run([command, str(cut)], timeout_s=120),
             f"{cut / 'timeseries.npz'} is not a readable timeseries.npz: not a whole zip "
             "archive (no zip directory at its end")
    flipped = bytearray(whole)
    flipped[len(whole) // 3: len(whole) // 3 + 64] = b"x" * 64
    bad = _run_folder(tmp_path / "bad", bytes(flipped))
    proc = _run([command, str(bad)], timeout_s=120)
    _refused(proc, f"{bad / 'timeseries.npz'} is not a readable timeseries.npz: BadZipFile")
    assert "allow_pickle" not in proc.stderr


@pytest.mark.parametrize("command", ["report", "replay"])
def test_a_missing_run_folder_is_no_such_folder(command, tmp_path):
    missing = tmp_path / "no-such-run"
    _refused(_run([command, str(missing)], timeout_s=120), f"{missing}: no such folder")


def test_python_dash_m_slungload_runs_the_console_script():
    proc = subprocess.run([sys.executable, "-m", "slungload", "missions"], capture_output=True,
                          text=True, timeout=120, cwd=ROOT,
                          env=dict(os.environ, PYTHONPATH=str(ROOT)))
    assert proc.returncode == 0, proc.stderr
    assert proc.stdout.startswith("paper-obstacles\t")
