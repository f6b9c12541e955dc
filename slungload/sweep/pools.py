"""Where a sweep's runs execute: ``LocalPool`` (worker processes on this host) or ``DaskPool``
(a Dask cluster), both behind the ``Pool`` protocol; ``execute_run`` is one run in a worker."""

from __future__ import annotations

import math
import os
import signal
import socket
import time
import traceback
import uuid
from collections.abc import Iterator
from contextlib import contextmanager
from dataclasses import dataclass
from typing import Any, Protocol

from slungload.sweep.errors import _WORKER_ENV, SweepError
from slungload.sweep.plan import RunSpec


# -- one run (in a worker) -------------------------------------------------------------------------
def execute_run(payload: dict) -> dict:
    """Fly one run of a sweep; called in a worker process (local pool or Dask). Never raises for
    a failing run: the error comes back as text."""
    t0 = time.perf_counter()
    worker = f"{socket.gethostname()}:{os.getpid()}"
    try:
        from slungload.mission import parse_mission
        from slungload.runner import run_mission

        mission = parse_mission(payload["mission_toml"], f"{payload['run_id']}.toml")
        metrics = run_mission(mission).metrics.as_dict()
        return {"run_id": payload["run_id"], "ok": True, "metrics": metrics, "error": None,
                "worker": worker, "run_wall_time_s": time.perf_counter() - t0}
    except Exception as exc:  # noqa: BLE001 - the driver records it and retries
        return {"run_id": payload["run_id"], "ok": False, "metrics": None,
                "error": f"{type(exc).__name__}: {exc}\n{traceback.format_exc(limit=8)}",
                "worker": worker, "run_wall_time_s": time.perf_counter() - t0}


# -- backends ------------------------------------------------------------------------------------
@dataclass(frozen=True)
class Outcome:
    """A run's attempt came back: its worker's answer, or an error (e.g. the worker died).
    ``attempts`` is how many tries it stands for (>1 when a Dask scheduler already retried)."""

    spec: RunSpec
    result: dict | None
    error: str | None
    attempts: int = 1


def _worker_main(conn) -> None:
    """A local worker: runs one payload at a time until told to stop (None) or orphaned."""
    signal.signal(signal.SIGINT, signal.SIG_IGN)  # the driver decides what an interrupt stops
    while True:
        try:
            payload = conn.recv()
        except (EOFError, OSError):
            return
        if payload is None:
            return
        result = execute_run(payload)
        try:
            conn.send(result)
        except (BrokenPipeError, OSError):
            return


@contextmanager
def _worker_environment() -> Iterator[None]:
    saved = {k: os.environ.get(k) for k in _WORKER_ENV}
    for k, v in _WORKER_ENV.items():
        os.environ.setdefault(k, v)
    try:
        yield
    finally:
        for k, v in saved.items():
            if v is None:
                os.environ.pop(k, None)
            else:
                os.environ[k] = v


class Pool(Protocol):
    """What the driver needs of a backend: hand it runs, ask what runs, collect what finished."""

    def submit(self, spec: RunSpec) -> None:
        """Queue one run; it starts when a worker is free."""

    def running(self) -> dict[str, str]:
        """run id -> where it runs (a worker's name), for the progress line."""

    def poll(self, timeout_s: float) -> list[Outcome]:
        """The runs that finished (or died) since the last call, waiting up to ``timeout_s``."""

    def close(self) -> None:
        """Stop every worker; queued runs are dropped."""


@dataclass
class _Worker:
    process: Any
    conn: Any
    spec: RunSpec | None = None


class LocalPool:
    """N spawned worker processes, each given one run at a time over its own pipe, so the driver
    knows which run a dead worker held; a dead worker is replaced."""

    def __init__(self, n_workers: int) -> None:
        import multiprocessing as mp

        if n_workers < 1:
            raise SweepError(f"--workers = {n_workers} must be >= 1")
        self._ctx = mp.get_context("spawn")
        self._n = n_workers
        self._workers: list[_Worker] = []
        self._queue: list[RunSpec] = []
        self.description = f"{n_workers} local worker process{'es' if n_workers > 1 else ''}"

    def _start(self) -> _Worker:
        parent, child = self._ctx.Pipe(duplex=True)
        with _worker_environment():
            proc = self._ctx.Process(target=_worker_main, args=(child,), daemon=True,
                                     name="slungload-sweep-worker")
            proc.start()
        child.close()
        w = _Worker(proc, parent)
        self._workers.append(w)
        return w

    def submit(self, spec: RunSpec) -> None:
        self._queue.append(spec)
        self._dispatch()

    def _dispatch(self) -> None:
        for w in [w for w in self._workers if w.spec is None and not w.process.is_alive()]:
            w.conn.close()  # an idle worker that died: replace it
            self._workers.remove(w)
        while self._queue:
            idle = next((w for w in self._workers if w.spec is None), None)
            if idle is None:
                if len(self._workers) >= self._n:
                    return
                idle = self._start()
            spec = self._queue.pop(0)
            try:
                idle.conn.send(spec.as_payload())
            except (BrokenPipeError, OSError):
                self._queue.insert(0, spec)
                idle.conn.close()
                self._workers.remove(idle)
                continue
            idle.spec = spec

    def running(self) -> dict[str, str]:
        return {w.spec.run_id: str(w.process.pid) for w in self._workers if w.spec is not None}

    def poll(self, timeout_s: float) -> list[Outcome]:
        from multiprocessing.connection import wait

        busy = [w for w in self._workers if w.spec is not None]
        if not busy:
            time.sleep(timeout_s)
            return []
        handles = [w.conn for w in busy] + [w.process.sentinel for w in busy]
        ready = set(wait(handles, timeout_s))
        out: list[Outcome] = []
        for w in busy:
            if w.conn in ready or w.process.sentinel in ready:
                answer = None
                try:
                    if w.conn.poll():
                        answer = w.conn.recv()
                except (EOFError, OSError):
                    answer = None
                spec, w.spec = w.spec, None
                if answer is not None:
                    out.append(Outcome(spec, answer, None if answer["ok"] else answer["error"]))
                    if w.process.sentinel not in ready:
                        continue
                else:
                    w.process.join(timeout=5.0)
                    code = w.process.exitcode
                    why = f"exit code {code}"
                    if code is not None and code < 0:
                        why = f"killed by {signal.Signals(-code).name}"
                    out.append(Outcome(spec, None, f"worker process {w.process.pid} died "
                                                   f"({why}) while flying {spec.run_id}"))
                w.conn.close()
                self._workers.remove(w)
        self._dispatch()
        return out

    def close(self) -> None:
        for w in self._workers:
            try:
                if w.spec is None:
                    w.conn.send(None)
                else:
                    w.process.terminate()
            except (BrokenPipeError, OSError):
                pass
        for w in self._workers:
            w.process.join(timeout=5.0)
            if w.process.is_alive():
                w.process.kill()
                w.process.join(timeout=5.0)
            w.conn.close()
        self._workers.clear()
        self._queue.clear()


class DaskPool:
    """Runs on a Dask cluster through dask.distributed's futures; results are gathered as they
    finish (not left in worker memory)."""

    def __init__(self, address: str) -> None:
        try:
            from distributed import Client
        except ImportError as exc:
            raise SweepError(f"--scheduler needs dask.distributed (pip install "
                             f"'slungload[sweep]'): {exc}") from None
        try:
            self.client = Client(address, timeout="20s")
        except (OSError, TimeoutError) as exc:
            raise SweepError(f"--scheduler {address}: cannot reach the Dask scheduler: "
                             f"{exc}") from None
        try:  # the scheduler resubmits a task of a dead worker this many times
            self.allowed_failures = int(self.client.run_on_scheduler(
                lambda dask_scheduler: dask_scheduler.allowed_failures))
        except Exception:  # noqa: BLE001 - run_on_scheduler may be disabled on a cluster
            import dask

            self.allowed_failures = int(dask.config.get("distributed.scheduler.allowed-failures"))
        threads = sum(self.client.nthreads().values())
        self.description = (f"Dask scheduler {address} ({len(self.client.nthreads())} workers, "
                            f"{threads} threads)")
        self._futures: dict[str, tuple[Any, RunSpec]] = {}
        self._running: dict[str, str] = {}
        self._running_t = -math.inf

    def submit(self, spec: RunSpec) -> None:
        key = f"slungload-sweep-{spec.run_id}-{uuid.uuid4().hex[:8]}"
        fut = self.client.submit(execute_run, spec.as_payload(), key=key, pure=False)
        self._futures[key] = (fut, spec)

    def running(self) -> dict[str, str]:
        """Our tasks on each worker, at most its thread count of them (the rest wait there);
        asked of the scheduler at most once a second."""
        now = time.monotonic()
        if now - self._running_t >= 1.0:
            self._running_t = now
            try:
                processing, nthreads = self.client.processing(), self.client.nthreads()
            except Exception:  # noqa: BLE001 - only for the progress line
                return self._running
            self._running = {}
            for worker, keys in processing.items():
                ours = [k for k in keys if k in self._futures][: nthreads.get(worker, 1)]
                self._running.update({self._futures[k][1].run_id: worker for k in ours})
        return {k: v for k, v in self._running.items()
                if any(s.run_id == k for _, s in self._futures.values())}

    def poll(self, timeout_s: float) -> list[Outcome]:
        from distributed import wait

        if not self._futures:
            time.sleep(timeout_s)
            return []
        try:
            done, _ = wait([f for f, _ in self._futures.values()], timeout=timeout_s,
                           return_when="FIRST_COMPLETED")
        except TimeoutError:
            return []
        out = []
        for fut in done:
            _, spec = self._futures.pop(fut.key)
            if fut.status == "finished":
                answer = fut.result()
                out.append(Outcome(spec, answer, None if answer["ok"] else answer["error"]))
            else:
                exc = fut.exception() if fut.status == "error" else None
                name = type(exc).__name__ if exc is not None else fut.status
                tries = 1 + self.allowed_failures if name == "KilledWorker" else 1
                note = (f" (the scheduler tried it {tries} times: "
                        f"distributed.scheduler.allowed-failures = {self.allowed_failures})"
                        if tries > 1 else "")
                out.append(Outcome(spec, None, f"{name}: {exc}{note}", attempts=tries))
            fut.release()
        return out

    def close(self) -> None:
        futures = [f for f, _ in self._futures.values()]
        if futures:
            self.client.cancel(futures)
        self._futures.clear()
        self.client.close()


