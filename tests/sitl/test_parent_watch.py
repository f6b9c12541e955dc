"""No orphan survives its launcher (issue 12): a child started with ``child_env`` dies with
its parent, even when the parent is killed with SIGKILL; checked by pid with real processes."""

from __future__ import annotations

import os
import signal
import subprocess
import sys
import textwrap
import time
from pathlib import Path

from sitl_helpers import alive
from waiting import wait_until

from slungload.processes import parent_watch

GONE_S = 5.0  # the bound: no child left 5 s after the launcher's death

# A launcher in miniature: starts a child that watches it (optionally without
# PR_SET_PDEATHSIG, the portable watchdog alone), prints the child's pid, then waits to be
# killed. The child ignores nothing: it just sleeps, as a stuck process would, or (``stubborn``)
# ignores SIGTERM, so that only the deadline can end it.
PARENT = textwrap.dedent("""
    import subprocess, sys, time
    from slungload.processes.parent_watch import child_env
    child = subprocess.Popen([sys.executable, "-c", sys.argv[1]], env=child_env(),
                             start_new_session=True)
    print(child.pid, flush=True)
    time.sleep(600)
""")
CHILD = textwrap.dedent("""
    import signal, sys, time
    from slungload.processes import parent_watch
    if "{mode}" == "watchdog":
        parent_watch._pdeathsig = lambda sig: False  # as where there is no PR_SET_PDEATHSIG
    if "{mode}" == "stubborn":
        signal.signal(signal.SIGTERM, lambda *a: print("SIGTERM ignored", flush=True))
    parent_watch.watch_parent()
    print("watching", flush=True)
    time.sleep(600)
""")


def _child_dies_with_its_parent(mode: str, tmp_path: Path) -> float:
    out = tmp_path / f"{mode}.out"
    with open(out, "w") as f:
        parent = subprocess.Popen([sys.executable, "-c", PARENT, CHILD.format(mode=mode)],
                                  stdout=f, stderr=subprocess.STDOUT, text=True)
        wait_until(lambda: "watching" in out.read_text(), 120, lambda: out.read_text())
    child = int(out.read_text().split()[0])
    assert alive(child)
    parent.send_signal(signal.SIGKILL)
    parent.wait()
    t0 = time.monotonic()
    wait_until(lambda: not alive(child), GONE_S, f"the {mode} child outlived its parent")
    return time.monotonic() - t0


def test_a_child_dies_with_its_parent_killed_by_sigkill(tmp_path: Path):
    took = _child_dies_with_its_parent("pdeathsig", tmp_path)
    print(f"gone {took:.2f} s after the parent's SIGKILL (PR_SET_PDEATHSIG)")


def test_the_watchdog_alone_ends_the_child_where_there_is_no_pdeathsig(tmp_path: Path):
    took = _child_dies_with_its_parent("watchdog", tmp_path)
    print(f"gone {took:.2f} s after the parent's SIGKILL (watchdog on getppid)")


def test_a_child_that_ignores_sigterm_is_ended_by_the_deadline(tmp_path: Path):
    took = _child_dies_with_its_parent("stubborn", tmp_path)
    assert took >= parent_watch.PARENT_GONE_GRACE_S - 0.5  # it had its time to write
    print(f"gone {took:.2f} s after the parent's SIGKILL (deadline)")


def test_a_child_whose_parent_is_already_gone_exits_at_once():
    # the variable names a pid that is not our parent: the launcher died before the watch
    env = dict(os.environ, **{parent_watch.ENV: str(os.getpid() + 1_000_000)})
    proc = subprocess.run([sys.executable, "-c", CHILD.format(mode="pdeathsig")], env=env,
                          capture_output=True, text=True, timeout=120)
    assert proc.returncode == 143, proc.stderr
    assert "gone before start" in proc.stderr
    assert "watching" not in proc.stdout


def test_the_watch_is_not_inherited_and_absent_without_a_launcher():
    env = {"PATH": "/bin"}
    assert parent_watch.watch_parent(env) is None  # started by hand: nothing to watch
    env = parent_watch.child_env(env)
    assert env[parent_watch.ENV] == str(os.getpid())
