"""A child of the launcher dies with it: no orphan keeps flying, holding its ports.

The launcher (``slungload sitl``, ``slungload soak``) sets ``SLUNGLOAD_PARENT_PID`` in each
child's environment; the child calls ``watch_parent()`` first thing (``slungload.cli.main``):

- Linux: ``prctl(PR_SET_PDEATHSIG, SIGTERM)``, so the kernel sends SIGTERM the moment the
  parent dies, however it dies (``kill -9`` too). The signal comes when the parent *thread*
  that started the child ends, so the launcher starts its children from its main thread.
- everywhere: a watchdog thread that sees ``os.getppid()`` change (the parent died and the child
  was re-parented); where there is no PR_SET_PDEATHSIG it sends the SIGTERM itself.

SIGTERM lets a child end as it does when the launcher stops it (the ground station writes its
run folder); ``PARENT_GONE_GRACE_S`` after the parent is gone it is ended for good by SIGALRM
(``signal.alarm``: the kernel ends the process, whatever holds the GIL), so that none is left
after 5 s. If the parent is gone before the watch is set up, the child exits at once.
"""

from __future__ import annotations

import ctypes
import ctypes.util
import os
import signal
import sys
import threading

ENV = "SLUNGLOAD_PARENT_PID"
PR_SET_PDEATHSIG = 1  # <linux/prctl.h>
PARENT_GONE_GRACE_S = 3  # whole seconds (signal.alarm): a child's time to finish its files
POLL_S = 0.2  # how often the watchdog looks at its parent


def child_env(env: dict[str, str] | None = None) -> dict[str, str]:
    """The environment for a child that is to die with this process."""
    return dict(os.environ if env is None else env, **{ENV: str(os.getpid())})


def _pdeathsig(sig: int) -> bool:
    """PR_SET_PDEATHSIG on Linux; False where not available."""
    if not sys.platform.startswith("linux"):
        return False
    try:
        libc = ctypes.CDLL(ctypes.util.find_library("c") or "libc.so.6", use_errno=True)
        return libc.prctl(PR_SET_PDEATHSIG, int(sig), 0, 0, 0) == 0
    except (OSError, AttributeError):
        return False


def _parent_gone(by_kernel: bool) -> None:
    print(f"[{os.getpid()}] the launcher is gone: stopping (at most {PARENT_GONE_GRACE_S} s)",
          file=sys.stderr, flush=True)
    signal.alarm(PARENT_GONE_GRACE_S)  # SIGALRM left at its default action: the end
    if not by_kernel:
        os.kill(os.getpid(), signal.SIGTERM)


def _watchdog(parent_pid: int, by_kernel: bool) -> None:
    stop = threading.Event()
    while not stop.wait(POLL_S):
        if os.getppid() != parent_pid:
            _parent_gone(by_kernel)
            return


def watch_parent(env: dict[str, str] | None = None) -> int | None:
    """Die with the parent named by ``SLUNGLOAD_PARENT_PID`` (removed from the environment, so
    that this process's own children do not inherit it); returns that pid, or None when the
    variable is not set (a process started by hand). Exits at once (code 143) if the parent is
    already gone."""
    env = os.environ if env is None else env
    text = env.pop(ENV, None)
    if not text:
        return None
    try:
        parent = int(text)
    except ValueError:
        raise ValueError(f"{ENV} = {text!r} must be a process id") from None
    signal.signal(signal.SIGALRM, signal.SIG_DFL)  # the deadline ends the process
    by_kernel = _pdeathsig(signal.SIGTERM)
    if os.getppid() != parent:  # it died before the watch was set up
        print(f"[{os.getpid()}] the launcher (pid {parent}) is gone before start: exiting",
              file=sys.stderr, flush=True)
        raise SystemExit(143)
    threading.Thread(target=_watchdog, args=(parent, by_kernel), name="parent-watch",
                     daemon=True).start()
    return parent
