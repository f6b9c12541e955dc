"""The launcher supervises (issue 12), with a real fleet on 127.0.0.1: a child that dies is
reported by name, exit and last lines, in events.jsonl and as the run's FAILED reason; an
interrupted run says "interrupted" and the ground station has the time to write its whole run
folder; ``kill -9`` of the launcher leaves no child after 5 s; and the soak ``kill -9``s the
ground station at random moments and finds every file whole or absent."""

from __future__ import annotations

import json
import os
import signal
import socket
import subprocess
import sys
import time
from pathlib import Path

import pytest
from sitl_helpers import alive, events, free_offset, wait_flying
from waiting import wait_until

from slungload.soak import check_run_folder

pytestmark = pytest.mark.slow

CLI = [sys.executable, "-m", "slungload.cli"]
READY_S = 600.0  # launch to flying, on a busy host (compiles, six processes on two cores)
STOP_S = 120.0  # the launcher notices, stops every process (the GCS writes) and exits
GONE_S = 5.0  # the bound for the children of a launcher killed by SIGKILL
FIGURES = ("paths.png", "tracking_error.png", "zone_distances.png", "separation.png",
           "wire_tensions.png", "attitude_uav1.png", "beta_study.png")


def _free_tcp_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def _start(out: Path, *, web: bool = False) -> subprocess.Popen:
    """paper-obstacles at x1 (an 80 s flight: long enough to act on it mid-flight)."""
    argv = [*CLI, "sitl", "--mission", "paper-obstacles", "--speed", "1", "--out", str(out),
            "--port-offset", str(free_offset())]
    argv += ["--port", str(_free_tcp_port())] if web else ["--no-web"]
    return subprocess.Popen(argv, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)


def _outcome(stdout: str) -> str:
    return next(ln for ln in stdout.splitlines() if ln.startswith(("FAILED", "COMPLETED")))


def _whole(out: Path) -> dict[str, str]:
    """The files of the run folder that are not whole (none, if all is well)."""
    return {n: w for n, w in check_run_folder(out).items() if w is not None}


def test_kill_9_of_the_launcher_leaves_no_child_after_5_s(tmp_path: Path):
    out = tmp_path / "orphans"
    proc = _start(out, web=True)
    pids = wait_flying(out, proc, READY_S)
    assert set(pids) == {"physics", "onboard 1", "onboard 2", "onboard 3", "onboard 4", "web",
                         "gcs"}
    assert all(alive(p) for p in pids.values())
    proc.send_signal(signal.SIGKILL)
    proc.communicate()
    t0 = time.monotonic()
    wait_until(lambda: not any(alive(p) for p in pids.values()), GONE_S,
               lambda: f"left after the launcher's kill -9: "
                       f"{[n for n, p in pids.items() if alive(p)]}", poll_s=0.05)
    print(f"every child gone {time.monotonic() - t0:.2f} s after the launcher's kill -9")
    # what the ground station wrote in its grace (PARENT_GONE_GRACE_S) is whole or absent under
    # its name; a figure it was drawing when the grace ran out (a busy host) stays behind as
    # its hidden temporary file, never as a truncated figure
    left = {n: w for n, w in _whole(out).items() if w.startswith("a temporary file left")}
    assert {n: w for n, w in _whole(out).items() if n not in left} == {}
    assert all(n.startswith(".") and ".tmp-" in n for n in left), left


def test_a_dead_onboard_is_reported_by_name_exit_and_last_lines(tmp_path: Path):
    out = tmp_path / "dead"
    proc = _start(out)
    pids = wait_flying(out, proc, READY_S)
    os.kill(pids["onboard 2"], signal.SIGKILL)
    stdout, stderr = proc.communicate(timeout=STOP_S)
    assert proc.returncode == 1
    died = f"onboard 2 (pid {pids['onboard 2']}) died: killed by SIGKILL"
    outcome = _outcome(stdout)
    assert outcome.startswith("FAILED at t = ") and died in outcome, outcome
    assert died in stderr and "[onboard 2]" in stderr  # with its last log lines
    [ev] = [e for e in events(out) if e["event"] == "process_exit"]
    assert (ev["process"], ev["pid"], ev["signal"], ev["exit_code"]) == (
        "onboard 2", pids["onboard 2"], "SIGKILL", None)
    assert ev["last_lines"] and all("[onboard 2]" in ln for ln in ev["last_lines"])
    metrics = json.loads((out / "metrics.json").read_text())
    assert metrics["completed"] is False and metrics["failure_reason"].startswith(died)
    assert metrics["process_exit"]["process"] == "onboard 2"
    # the others were stopped with time to write: the whole run folder, every figure
    assert _whole(out) == {}
    assert all((out / f).is_file() for f in FIGURES), sorted(p.name for p in out.iterdir())


def test_an_interrupted_launcher_says_interrupted_and_writes_everything(tmp_path: Path):
    out = tmp_path / "int"
    proc = _start(out)
    pids = wait_flying(out, proc, READY_S)
    proc.send_signal(signal.SIGINT)
    stdout, stderr = proc.communicate(timeout=STOP_S)
    assert proc.returncode == 130, stderr[-2000:]
    outcome = _outcome(stdout)
    metrics = json.loads((out / "metrics.json").read_text())
    assert metrics["failure_reason"] == "interrupted before the goal", metrics["failure_reason"]
    assert outcome.startswith("FAILED at t = ") and "interrupted before the goal" in outcome
    assert "time limit" not in outcome
    assert [e["event"] for e in events(out)].count("interrupted") == 1
    assert _whole(out) == {} and all((out / f).is_file() for f in FIGURES)
    wait_until(lambda: not any(alive(p) for p in pids.values()), STOP_S, "a child was left")


def test_a_ground_station_stopped_by_sigterm_says_interrupted(tmp_path: Path):
    out = tmp_path / "term"
    proc = _start(out)
    pids = wait_flying(out, proc, READY_S)
    os.kill(pids["gcs"], signal.SIGTERM)
    stdout, stderr = proc.communicate(timeout=STOP_S)
    assert proc.returncode == 1, stderr[-2000:]  # the run did not complete
    assert "interrupted before the goal" in _outcome(stdout)
    metrics = json.loads((out / "metrics.json").read_text())
    assert metrics["completed"] is False
    assert metrics["failure_reason"] == "interrupted before the goal"
    assert _whole(out) == {} and all((out / f).is_file() for f in FIGURES)


def test_soak_kill_gcs_two_runs(tmp_path: Path):
    """The soak's short version: two runs, each kill -9 of the ground station mid-flight; the
    tlog reads back without BAD_DATA and loses at most 1 s, every file whole or absent."""
    out = tmp_path / "soak"
    proc = subprocess.run([*CLI, "soak", "kill-gcs", "--runs", "2", "--seed", "7", "--out",
                           str(out), "--json"], capture_output=True, text=True, timeout=1800)
    summary = json.loads(proc.stdout)
    print(proc.stderr[-3000:])
    assert proc.returncode == 0, [r["problems"] for r in summary["results"]]
    assert summary["passed"] == 2
    for r in summary["results"]:
        assert r["problems"] == [] and r["files_broken"] == {}
        assert r["tlog_packets"] > 1000
        assert 0 <= r["sim_loss_s"] <= 1.0
        assert "metrics.json" not in r["files_complete"]  # the GCS was killed before writing
        assert {"mission.toml", "events.jsonl", "physics_stats.json"} <= set(r["files_complete"])


def test_a_ground_station_ending_between_two_polls_ends_the_run_not_reported_dead(tmp_path):
    """The ground station's exit (code 0) may fall between the supervisor's poll of it and its
    look at every child: the run is over, not "gcs died: exited with code 0" (seen once in the
    suite, on a busy host). Real processes: the ground station is one that exits 0 once the
    supervisor has polled it running."""
    from slungload.sitl import Child, _supervise

    class Story:
        mission_time_s = 1.0

        def poll(self) -> None:
            pass

    class Supervisor:
        def __init__(self) -> None:
            self.written = []

        def write(self, kind, **fields) -> None:
            self.written.append(kind)

    gate = tmp_path / "polled"
    # exits 0 once the first poll (below) has been answered "running"
    gcs = subprocess.Popen([sys.executable, "-c", "import os, time\nwhile not os.path.exists("
                            f"{str(gate)!r}): time.sleep(0.01)"])
    ground = Child("gcs", gcs, tmp_path / "gcs.log")
    polls = {"n": 0}
    real_poll = gcs.poll

    def poll():
        polls["n"] += 1
        code = real_poll()
        if polls["n"] == 1:  # the supervisor's own look: running; then the process ends
            assert code is None
            gate.touch()
            gcs.wait(timeout=60)
        return code

    gcs.poll = poll
    supervisor, said = Supervisor(), []
    try:
        assert _supervise([ground], ground, Story(), supervisor, said.append) is None
    finally:
        gate.touch()
        gcs.wait(timeout=60)
    assert polls["n"] >= 2 and supervisor.written == [] and said == []


def test_resume_refuses_a_folder_with_no_unfinished_mission(tmp_path: Path):
    """`slungload gcs --resume` takes over only a started, unfinished mission: a folder with no
    event log, one whose mission never started, and one whose mission is over are refused
    (exit 1, the folder and the reason named) before anything is bound or appended."""
    empty = tmp_path / "empty"
    empty.mkdir()
    never = tmp_path / "never"
    never.mkdir()
    (never / "events.jsonl").write_text('{"event": "waiting", "for": ["physics"]}\n')
    over = tmp_path / "over"
    over.mkdir()
    (over / "events.jsonl").write_text('{"event": "first_waypoint", "time_s": 0.0}\n'
                                       '{"event": "mission_over", "completed": true}\n')
    for folder, needle in ((empty, "does not exist"), (never, "no mission was started"),
                           (over, "is over")):
        proc = subprocess.run([*CLI, "gcs", "--mission", "paper-obstacles", "--out",
                               str(folder), "--resume", "--port-offset", str(free_offset())],
                              capture_output=True, text=True, timeout=300)
        assert proc.returncode == 1, proc.stderr[-2000:]
        assert needle in proc.stderr and str(folder) in proc.stderr, proc.stderr[-2000:]
        assert not (folder / "flight.tlog").exists()  # nothing appended
