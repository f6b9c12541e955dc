"""The sweep driver: runs a plan on a pool, writes DIR/runs/<id>.json as results arrive,
retries a failed run once, resumes, prints progress; ``report_sweep`` redraws the tables."""

from __future__ import annotations

import datetime as _dt
import json
import os
import sys
import time
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path

from slungload.sweep.errors import MANIFEST, MAX_ATTEMPTS, RUNS_DIR, SweepError, log
from slungload.sweep.plan import RunSpec, SweepPlan
from slungload.sweep.pools import DaskPool, LocalPool, Pool


# -- the driver ----------------------------------------------------------------------------------
@dataclass(frozen=True)
class SweepStatus:
    """What the progress line shows; given to the progress callback at every tick.

    Fields: total runs of the plan; skipped (finished before, --resume); done and failed in this
    session; retried (resubmissions); running (run id -> worker: pid or Dask address);
    elapsed_s; eta_s (None until a run finished).
    """

    total: int
    skipped: int
    done: int
    failed: int
    retried: int
    running: dict[str, str]
    elapsed_s: float
    eta_s: float | None

@dataclass(frozen=True)
class SweepSummary:
    out_dir: Path
    total: int
    skipped: int
    done: int
    failed: tuple[str, ...]  # run ids that failed for good
    wall_time_s: float
    tables: tuple[Path, ...] = field(default=())


def _fmt_duration(s: float | None) -> str:
    if s is None:
        return "--"
    s = int(round(s))
    return f"{s // 3600}h{s % 3600 // 60:02d}m" if s >= 3600 else f"{s // 60}m{s % 60:02d}s"


class StderrProgress:
    """The progress line on stderr: rewritten in place on a terminal, else one line per change
    (and at least every ``every_s``)."""

    def __init__(self, every_s: float = 15.0) -> None:
        self.tty = sys.stderr.isatty()
        self.every_s = every_s
        self._last = ""
        self._last_t = 0.0

    def __call__(self, s: SweepStatus) -> None:
        line = (f"sweep: {s.skipped + s.done}/{s.total} done, {len(s.running)} running, "
                f"{s.failed} failed, {s.retried} retried | {_fmt_duration(s.elapsed_s)} elapsed, "
                f"ETA {_fmt_duration(s.eta_s)}")
        now = time.monotonic()
        head = line.split("|")[0]
        if self.tty:
            sys.stderr.write("\r" + line.ljust(len(self._last)))
            sys.stderr.flush()
        elif head != self._last.split("|")[0] or now - self._last_t >= self.every_s:
            log(line)
            self._last_t = now
        self._last = line

    def finish(self) -> None:
        if self.tty and self._last:
            sys.stderr.write("\n")
            sys.stderr.flush()


def _write_json(path: Path, doc: dict) -> None:
    tmp = path.with_name(f".{path.name}.{os.getpid()}.tmp")
    tmp.write_text(json.dumps(doc, indent=2) + "\n")
    os.replace(tmp, path)


def is_sweep_dir(path: str | Path) -> bool:
    return (Path(path) / MANIFEST).is_file()


def load_record(out_dir: Path, run_id: str) -> dict | None:
    path = Path(out_dir) / RUNS_DIR / f"{run_id}.json"
    if not path.is_file():
        return None
    try:
        return json.loads(path.read_text())
    except json.JSONDecodeError:
        return None  # a torn write from a killed driver: the run is done again


def _check_resumable(out: Path, manifest: dict) -> None:
    old = json.loads((out / MANIFEST).read_text())
    old_runs = {r["id"]: r["mission_sha256"] for r in old.get("runs", [])}
    for r in manifest["runs"]:
        if r["id"] in old_runs and old_runs[r["id"]] != r["mission_sha256"]:
            raise SweepError(f"{out} holds a different sweep: run {r['id']} had another mission "
                             "(changed grid or mission); use a new --out")


def run_sweep(plan: SweepPlan, out_dir: str | Path, *, workers: int | None = None,
              scheduler: str | None = None, resume: bool = False,
              progress: Callable[[SweepStatus], None] | None = None,
              tick_s: float = 0.25, write_tables: bool = True) -> SweepSummary:
    """Fly every run of the plan not finished yet; write each record as it arrives.

    workers: local worker processes (default: all cores); scheduler: a Dask scheduler address
    instead. resume: continue the sweep in out_dir (else out_dir must not hold one). progress:
    called with a SweepStatus at every tick (default: the stderr line).
    """
    out = Path(out_dir)
    manifest = plan.manifest()
    if (out / MANIFEST).is_file():
        if not resume:
            raise SweepError(f"{out} already holds a sweep ({MANIFEST}); pass --resume to "
                             "continue it, or choose another --out")
        _check_resumable(out, manifest)
    (out / RUNS_DIR).mkdir(parents=True, exist_ok=True)
    _write_json(out / MANIFEST, manifest)
    finished = set()
    for spec in plan.runs:
        rec = load_record(out, spec.run_id)
        if rec and rec.get("status") == "ok" and rec.get("mission_sha256") == spec.mission_sha256:
            finished.add(spec.run_id)
    todo = [s for s in plan.runs if s.run_id not in finished]
    show = progress or StderrProgress()
    t0 = time.perf_counter()
    log(f"sweep {plan.mission_name}, grid {plan.grid.source}: {len(plan.runs)} runs "
        f"({len(plan.runs) // max(len(plan.seeds), 1)} cells x {len(plan.seeds)} seeds), "
        f"{len(finished)} already finished, {len(todo)} to fly -> {out}")
    failed: list[str] = []
    done = retried = 0
    if todo:
        if scheduler is not None:
            backend: Pool = DaskPool(scheduler)
        else:
            n = workers if workers is not None else _cores()
            backend = LocalPool(min(n, len(todo)))
        log(f"sweep: on {backend.description}")
        attempts = {s.run_id: 0 for s in todo}
        errors: dict[str, list[str]] = {s.run_id: [] for s in todo}
        try:
            for spec in todo:
                backend.submit(spec)
            outstanding = len(todo)
            while outstanding:
                for o in backend.poll(tick_s):
                    rid = o.spec.run_id
                    attempts[rid] += o.attempts
                    if o.error is None:
                        done += 1
                        outstanding -= 1
                        _write_json(out / RUNS_DIR / f"{rid}.json", _record(
                            o.spec, "ok", o.result, attempts[rid], errors[rid]))
                        continue
                    errors[rid].append(o.error)
                    if attempts[rid] < MAX_ATTEMPTS:
                        retried += 1
                        log(f"sweep: {rid} failed ({o.error.splitlines()[0]}); trying it again")
                        backend.submit(o.spec)
                    else:
                        failed.append(rid)
                        outstanding -= 1
                        log(f"sweep: {rid} failed after {attempts[rid]} attempts: "
                            f"{o.error.splitlines()[0]}")
                        _write_json(out / RUNS_DIR / f"{rid}.json", _record(
                            o.spec, "failed", o.result, attempts[rid], errors[rid]))
                elapsed = time.perf_counter() - t0
                left = len(todo) - done - len(failed)
                eta = elapsed / (done + len(failed)) * left if done + len(failed) else None
                show(SweepStatus(total=len(plan.runs), skipped=len(finished), done=done,
                                 failed=len(failed), retried=retried, running=backend.running(),
                                 elapsed_s=elapsed, eta_s=eta))
        except KeyboardInterrupt:
            log(f"\nsweep: interrupted; {len(finished) + done} of {len(plan.runs)} runs are saved "
                f"in {out}; continue with --resume")
            raise
        finally:
            if isinstance(show, StderrProgress):
                show.finish()
            backend.close()
    tables: tuple[Path, ...] = ()
    if write_tables:
        from slungload.sweep.tables import write_tables as _write

        tables = tuple(_write(out))
    wall = time.perf_counter() - t0
    log(f"sweep: {done} runs flown, {len(failed)} failed, {len(finished)} skipped in "
        f"{_fmt_duration(wall)} ({wall:.1f} s)")
    return SweepSummary(out_dir=out, total=len(plan.runs), skipped=len(finished), done=done,
                        failed=tuple(failed), wall_time_s=wall, tables=tables)


def _cores() -> int:
    try:
        return len(os.sched_getaffinity(0))
    except AttributeError:  # not Linux
        return os.cpu_count() or 1


def _record(spec: RunSpec, status: str, result: dict | None, attempts: int,
            errors: list[str]) -> dict:
    result = result or {}
    return {
        "id": spec.run_id,
        "status": status,
        "part": spec.part,
        "cell": spec.cell,
        "seed": spec.seed,
        "condition": spec.condition,
        "metrics": result.get("metrics") if status == "ok" else None,
        "error": errors[-1] if status == "failed" else None,
        "errors": errors,
        "attempts": attempts,
        "worker": result.get("worker"),
        "run_wall_time_s": result.get("run_wall_time_s"),
        "finished_at": _dt.datetime.now(_dt.UTC).isoformat(timespec="seconds"),
        "mission_sha256": spec.mission_sha256,
        "mission_toml": spec.mission_toml,
    }


def report_sweep(path: str | Path) -> list[Path]:
    """Redraw a sweep folder's tables and heat maps from its saved results."""
    from slungload.sweep.tables import write_tables

    if not is_sweep_dir(path):
        raise SweepError(f"{path} holds no {MANIFEST} (not a sweep folder)")
    return write_tables(Path(path))


