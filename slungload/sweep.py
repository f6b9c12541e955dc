"""The disturbance sweep: one mission flown over a grid of changed fields and several seeds, on
local processes or a Dask cluster, with tables set beside the paper's Tables 1 and 2.

    grid (TOML: [set], [[part]] with [part.axes] / [[part.cells]])  +  mission (name or file)
      -> plan_sweep: one resolved mission per (cell, seed); each cell is the mission file with the
                     grid's dotted paths set, read back by parse_mission (which names a bad field)
      -> run_sweep:  a backend (local process pool, or Dask) calls execute_run(spec) per run; the
                     driver writes DIR/runs/<id>.json as each result arrives, retries a failed
                     run once, prints progress on stderr
      -> slungload.sweep_table.write_tables: DIR/<part>.md, <part>.csv, <part>_e_mean.png

A sweep folder: ``sweep.json`` (the plan: mission, grid text, seeds, cells, runs with the SHA-256
of each run's resolved mission) and ``runs/<id>.json`` (one per finished or failed run: metrics,
resolved mission, seed, condition, attempts, errors). ``--resume`` skips every run whose record
is ``ok`` for the same resolved mission; failed runs are tried again.

Grid files (TOML; the built-in ``paper`` grid is ``slungload/grids/paper.toml``). Keys are
dotted paths of mission fields, quoted or not (``planner.beta`` or ``"planner.beta"``); a number
steps into an array of tables (``zones.0.radius_m``). Any field of the mission file can be swept
except ``seed`` and ``name``; a wrong path or value is refused by the mission's own validation,
which names the field::

    mission = "paper-obstacles"              # optional: the mission the grid is meant for
    [set]                                    # optional: changed in every cell
    "completion.time_limit_s" = 300.0
    [axes]                                   # the product of the axes is the grid
    "planner.beta" = [1e-3, 1e-5]
    "planner.cruise_speed_m_s" = [1.5, 2.0, 2.5]

Several tables in one sweep: ``[[part]]`` entries, each with ``name``, ``title``, ``paper``
("table1" / "table2": set the paper's values beside ours), ``[part.set]``, ``[part.axes]`` and
explicit ``[[part.cells]]`` (cells = product of the axes x the explicit cells).

Seeds: the runs of a cell use the mission's seed + 0 .. K-1, the same K seeds in every cell, so
cells differ only in the swept fields (same turbulence realisation per seed).

Retries: a run whose worker dies, or that raises, is tried once more, then recorded as failed
with its error. On a Dask cluster the scheduler itself resubmits a task whose worker died up to
``distributed.scheduler.allowed-failures`` times before it reports KilledWorker; those attempts
are counted, so the driver adds a retry only if the scheduler did not already make one.

CLI: ``add_sweep_commands(subparsers)`` registers ``sweep``; ``report_sweep(path)`` redraws a sweep
folder's tables (``slungload report`` calls it when ``is_sweep_dir(path)``).
"""

from __future__ import annotations

import argparse
import copy
import datetime as _dt
import hashlib
import itertools
import json
import math
import os
import re
import signal
import socket
import sys
import time
import tomllib
import traceback
import uuid
from collections.abc import Callable, Iterator, Sequence
from contextlib import contextmanager
from dataclasses import dataclass, field
from importlib import resources
from pathlib import Path
from typing import Any

from common.toml_io import dump_toml

BUILTIN_GRIDS = ("paper",)
PAPER_TABLES = ("table1", "table2")
MAX_ATTEMPTS = 2  # a failed run is tried once more
MANIFEST = "sweep.json"
RUNS_DIR = "runs"
FORMAT_VERSION = 1
_NAME_RE = re.compile(r"^[A-Za-z0-9_-]+$")
_FORBIDDEN_ROOTS = {"seed": "the run seeds are set by --seeds (the mission's seed + 0..K-1)",
                    "name": "a sweep keeps the mission's name"}
# thread pools of numerical libraries: one per worker process, so N workers use N cores
_WORKER_ENV = {"OMP_NUM_THREADS": "1", "OPENBLAS_NUM_THREADS": "1", "MKL_NUM_THREADS": "1"}


class SweepError(ValueError):
    """A grid, mission or sweep folder that cannot be used; the message says which and why."""


def log(line: str) -> None:
    print(line, file=sys.stderr, flush=True)


# -- grids ---------------------------------------------------------------------------------------
@dataclass(frozen=True)
class GridPart:
    """One table of a sweep: its cells are the product of ``axes`` times ``cells`` (an empty
    product is one cell: the mission with ``set`` applied).

    Fields: name (file stem of its table, [A-Za-z0-9_-]), title, paper ("table1" / "table2" /
    None: the paper's table to set beside ours), set / axes / cells keyed by dotted mission path.
    """

    name: str
    title: str
    paper: str | None
    set: dict[str, Any]
    axes: dict[str, list[Any]]
    cells: list[dict[str, Any]]

    def conditions(self) -> list[dict[str, Any]]:
        """The swept values of each cell, in order: axes (first axis slowest), then cells."""
        explicit = self.cells or [{}]
        out = []
        for combo in itertools.product(*self.axes.values()):
            for extra in explicit:
                out.append({**dict(zip(self.axes, combo, strict=True)), **extra})
        return out


@dataclass(frozen=True)
class Grid:
    """A parsed grid file. ``set`` applies to every part; ``mission`` is the mission the grid was
    written for (used when --mission is not given)."""

    source: str
    text: str
    mission: str | None
    set: dict[str, Any]
    parts: tuple[GridPart, ...]


def _flatten(table: dict, prefix: str, where: str) -> dict[str, Any]:
    """{a: {b: 1}, "c.d": 2} -> {"a.b": 1, "c.d": 2}; tables are path steps, anything else a value."""
    out: dict[str, Any] = {}
    for key, value in table.items():
        path = f"{prefix}.{key}" if prefix else str(key)
        if isinstance(value, dict):
            out.update(_flatten(value, path, where))
        else:
            steps = path.split(".")
            if any(not s.strip() for s in steps):
                raise SweepError(f"{where}: {path!r} is not a dotted path of mission fields")
            out[".".join(s.strip() for s in steps)] = value
    return out


def _check_paths(paths, where: str) -> None:
    for path in paths:
        root = path.split(".", 1)[0]
        if root in _FORBIDDEN_ROOTS:
            raise SweepError(f"{where}: {path} may not be swept: {_FORBIDDEN_ROOTS[root]}")


def parse_grid(text: str, path: str = "<grid>") -> Grid:
    """Read a grid file; raise SweepError naming the file and the bad key. Mission fields are
    checked later, against the mission (plan_sweep)."""
    try:
        doc = tomllib.loads(text)
    except tomllib.TOMLDecodeError as exc:
        raise SweepError(f"{path}: not valid TOML: {exc}") from None
    part_keys = {"name", "title", "paper", "set", "axes", "cells"}
    known = {"mission", "part"} | part_keys
    for key in doc:
        if key not in known:
            raise SweepError(f"{path}: {key} is not a grid key (keys: {', '.join(sorted(known))})")
    mission = doc.get("mission")
    if mission is not None and not isinstance(mission, str):
        raise SweepError(f"{path}: mission = {mission!r} must be a mission name or file (string)")
    if "part" in doc and part_keys & (doc.keys() - {"set"}):
        raise SweepError(f"{path}: give either [[part]] tables or top-level name/axes/cells, "
                         "not both")

    def table(d: dict, key: str, where: str) -> dict:
        value = d.get(key, {})
        if not isinstance(value, dict):
            raise SweepError(f"{where}{key} must be a table of dotted mission paths")
        return value

    common: dict[str, Any] = {}  # without [[part]], the top-level [set] is the one part's
    if "part" in doc:
        common = _flatten(table(doc, "set", f"{path}: "), "", f"{path}: set")
        _check_paths(common, f"{path}: set")
    raw_parts = doc.get("part", [doc])
    if not isinstance(raw_parts, list) or not all(isinstance(p, dict) for p in raw_parts):
        raise SweepError(f"{path}: part must be an array of tables [[part]]")
    parts = []
    for k, raw in enumerate(raw_parts):
        where = f"{path}: part[{k}]." if "part" in doc else f"{path}: "  # + the key
        if "part" in doc:
            for key in raw:
                if key not in part_keys:
                    raise SweepError(f"{where}{key} is not a part key "
                                     f"(keys: {', '.join(sorted(part_keys))})")
        name = raw.get("name", "sweep" if "part" not in doc else None)
        if not isinstance(name, str) or not _NAME_RE.match(name):
            raise SweepError(f"{where}name = {name!r} must be a name of letters, digits, _ or -")
        if any(p.name == name for p in parts):
            raise SweepError(f"{where}name = {name!r} is used by an earlier part")
        title = raw.get("title", name)
        paper = raw.get("paper")
        if paper is not None and paper not in PAPER_TABLES:
            raise SweepError(f"{where}paper = {paper!r} must be one of {', '.join(PAPER_TABLES)}")
        pset = _flatten(table(raw, "set", where), "", f"{where}set")
        axes = _flatten(table(raw, "axes", where), "", f"{where}axes")
        for axis, values in axes.items():
            if not isinstance(values, list) or not values:
                raise SweepError(f"{where}axes: {axis} = {values!r} must be a non-empty list "
                                 "of values (one per cell)")
        cells_raw = raw.get("cells", [])
        if not isinstance(cells_raw, list) or not all(isinstance(c, dict) for c in cells_raw):
            raise SweepError(f"{where}cells must be an array of tables [[part.cells]]")
        cells = [_flatten(c, "", f"{where}cells[{i}]") for i, c in enumerate(cells_raw)]
        for label, paths in (("set", pset), ("axes", axes),
                             *((f"cells[{i}]", c) for i, c in enumerate(cells))):
            _check_paths(paths, f"{where}{label}")
        cell_paths = {p for c in cells for p in c}
        for p in axes.keys() & (cell_paths | pset.keys()) | pset.keys() & cell_paths:
            raise SweepError(f"{where.rstrip('.: ')}: {p} is given twice (in set, axes or cells)")
        parts.append(GridPart(name=name, title=str(title), paper=paper, set=pset, axes=axes,
                              cells=cells))
    return Grid(source=path, text=text, mission=mission, set=common, parts=tuple(parts))


def load_grid(name_or_path: str) -> Grid:
    """A built-in grid by name ("paper") or a grid file by path."""
    if name_or_path in BUILTIN_GRIDS:
        text = resources.files("slungload.grids").joinpath(f"{name_or_path}.toml")
        return parse_grid(text.read_text(), name_or_path)
    path = Path(name_or_path)
    if not path.is_file():
        raise SweepError(f"no grid named {name_or_path!r} (built-in: {', '.join(BUILTIN_GRIDS)}) "
                         "and no such file")
    return parse_grid(path.read_text(), str(path))




def set_path(doc: dict, path: str, value: Any) -> None:
    """Set the dotted mission path in a TOML document, creating tables on the way; a number
    steps into an array of tables (``zones.0.radius_m``)."""
    steps = path.split(".")
    node: Any = doc
    for i, step in enumerate(steps):
        last = i == len(steps) - 1
        here = ".".join(steps[: i + 1])
        if isinstance(node, list):
            if not step.isdigit() or int(step) >= len(node):
                raise SweepError(f"{path}: {here} is not one of the {len(node)} entries of "
                                 f"{'.'.join(steps[:i])} (index 0..{len(node) - 1})")
            if last:
                node[int(step)] = value
            else:
                node = node[int(step)]
            continue
        if not isinstance(node, dict):
            raise SweepError(f"{path}: {'.'.join(steps[:i])} is a value, not a table")
        if last:
            node[step] = value
        else:
            node = node.setdefault(step, {})


# -- the plan ------------------------------------------------------------------------------------
@dataclass(frozen=True)
class RunSpec:
    """One (cell, seed): what a worker needs to fly it, and what its record is filed under."""

    run_id: str
    part: str
    cell: int
    seed: int
    condition: dict[str, Any]
    mission_toml: str

    @property
    def mission_sha256(self) -> str:
        return hashlib.sha256(self.mission_toml.encode()).hexdigest()

    def as_payload(self) -> dict:
        return {"run_id": self.run_id, "mission_toml": self.mission_toml}


@dataclass(frozen=True)
class SweepPlan:
    mission: str  # as given: built-in name or file
    mission_name: str
    grid: Grid
    seeds: tuple[int, ...]
    cells: dict[str, list[dict]]  # part name -> [{"index", "condition", "paper"}]
    runs: tuple[RunSpec, ...]

    def manifest(self) -> dict:
        return {
            "format": FORMAT_VERSION,
            "mission": self.mission,
            "mission_name": self.mission_name,
            "grid": self.grid.source,
            "grid_toml": self.grid.text,
            "seeds": list(self.seeds),
            "parts": [{"name": p.name, "title": p.title, "paper": p.paper,
                       "set": {**self.grid.set, **p.set}, "axes": p.axes,
                       "cells": self.cells[p.name]} for p in self.grid.parts],
            "runs": [{"id": r.run_id, "part": r.part, "cell": r.cell, "seed": r.seed,
                      "mission_sha256": r.mission_sha256} for r in self.runs],
        }


def mission_source(name_or_path: str) -> tuple[str, str]:
    """(TOML text, label) of a mission; the mission is loaded once, so its own errors show."""
    from slungload.mission import BUILTIN, load_mission

    load_mission(name_or_path)
    if name_or_path in BUILTIN:
        text = resources.files("slungload.missions").joinpath(f"{name_or_path}.toml")
        return text.read_text(), f"{name_or_path}.toml"
    return Path(name_or_path).read_text(), name_or_path


def _paper_rows() -> list[dict]:
    text = resources.files("slungload.grids").joinpath("paper_tables.csv").read_text()
    lines = [ln for ln in text.splitlines() if ln and not ln.startswith("#")]
    head = lines[0].split(",")
    return [dict(zip(head, ln.split(","), strict=True)) for ln in lines[1:]]


def paper_value(table: str, w20_m_s: float, gust_ned_m_s: Sequence[float]) -> dict | None:
    """The paper's cell of Table 1 or 2 for a W20 and gust, or None if it has no such cell:
    {"completed": bool, "e_mean_m": float | None, "e_max_m": float | None}."""
    for row in _paper_rows():
        if row["table"] != table:
            continue
        key = (float(row["turbulence_w20_m_s"]), float(row["gust_x_m_s"]),
               float(row["gust_y_m_s"]), float(row["gust_z_m_s"]))
        if all(math.isclose(a, b, abs_tol=1e-9) for a, b in
               zip(key, (w20_m_s, *gust_ned_m_s), strict=True)):
            done = row["completed"] == "true"
            return {"completed": done,
                    "e_mean_m": float(row["e_mean_m"]) if done else None,
                    "e_max_m": float(row["e_max_m"]) if done else None}
    return None


def _describe(condition: dict[str, Any]) -> str:
    return ", ".join(f"{k} = {v!r}" for k, v in condition.items()) or "the mission itself"


def cell_mission(base_doc: dict, changes: dict[str, Any], where: str):
    """The Mission of one cell: the base document with the changes set, read by parse_mission,
    so derived fields (delta, the planner's region) follow the changed fields."""
    from slungload.mission import MissionError, parse_mission

    doc = copy.deepcopy(base_doc)
    for path, value in changes.items():
        try:
            set_path(doc, path, copy.deepcopy(value))
        except SweepError as exc:
            raise SweepError(f"{where}: {exc}") from None
    text = dump_toml(doc)
    try:
        return parse_mission(text, "<cell>")
    except (MissionError, ValueError) as exc:
        message = re.sub(r"^<cell>(:\d+)?: ", "", str(exc))
        raise SweepError(f"{where}: {message}") from None


def plan_sweep(mission: str, grid: Grid, *, seeds: int) -> SweepPlan:
    """Resolve every cell of the grid against the mission and list the runs (cell x seed)."""
    import dataclasses

    from slungload.mission import mission_to_toml

    if isinstance(seeds, bool) or not isinstance(seeds, int) or not 1 <= seeds <= 10_000:
        raise SweepError(f"--seeds = {seeds!r} must be an integer in [1, 10000]")
    text, _ = mission_source(mission)
    base_doc = tomllib.loads(text)
    runs: list[RunSpec] = []
    cells: dict[str, list[dict]] = {}
    seed_list: tuple[int, ...] = ()
    name = ""
    for part in grid.parts:
        cells[part.name] = []
        for index, condition in enumerate(part.conditions()):
            where = f"grid {grid.source}, part {part.name}, cell {index} ({_describe(condition)})"
            m = cell_mission(base_doc, {**grid.set, **part.set, **condition}, where)
            name = m.name
            seed_list = tuple(m.seed + k for k in range(seeds))
            paper = None
            if part.paper is not None:
                paper = paper_value(part.paper, m.atmosphere.turbulence.w20_m_s,
                                    m.atmosphere.gust.amplitude_ned_m_s)
            cells[part.name].append({"index": index, "condition": condition, "paper": paper})
            for seed in seed_list:
                runs.append(RunSpec(run_id=f"{part.name}-{index:03d}-s{seed}", part=part.name,
                                    cell=index, seed=seed, condition=condition,
                                    mission_toml=mission_to_toml(dataclasses.replace(m, seed=seed))))
    return SweepPlan(mission=mission, mission_name=name, grid=grid, seeds=seed_list, cells=cells,
                     runs=tuple(runs))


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
            backend: LocalPool | DaskPool = DaskPool(scheduler)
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
        from slungload.sweep_table import write_tables as _write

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
    from slungload.sweep_table import write_tables

    if not is_sweep_dir(path):
        raise SweepError(f"{path} holds no {MANIFEST} (not a sweep folder)")
    return write_tables(Path(path))


# -- command line ---------------------------------------------------------------------------------
def cmd_sweep(args: argparse.Namespace) -> int:
    grid = load_grid(args.grid)
    mission = args.mission or grid.mission or "paper-obstacles"
    plan = plan_sweep(mission, grid, seeds=args.seeds)
    stem = Path(args.grid).stem if args.grid not in BUILTIN_GRIDS else args.grid
    out = Path(args.out) if args.out else Path(f"sweep-{stem}")
    summary = run_sweep(plan, out, workers=args.workers, scheduler=args.scheduler,
                        resume=args.resume)
    for p in summary.tables:
        print(p)
    return 1 if summary.failed else 0


def _positive_int(text: str) -> int:
    try:
        value = int(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"{text!r} is not an integer") from None
    if value < 1:
        raise argparse.ArgumentTypeError(f"{value} must be >= 1")
    return value


def add_sweep_commands(subparsers) -> None:
    """Register ``sweep`` on an argparse subparsers object (slungload's, or this module's)."""
    p = subparsers.add_parser(
        "sweep", help="one mission over a grid of conditions and seeds, in parallel",
        description="Fly every (cell, seed) of a grid as an in-process run, in parallel; write "
                    "DIR/runs/<id>.json as runs finish and the tables (DIR/<part>.md, .csv, "
                    "_e_mean.png) at the end.")
    p.add_argument("--mission", default=None,
                   help="built-in name or TOML file (default: the grid's, else paper-obstacles)")
    p.add_argument("--grid", default="paper",
                   help="'paper' (the paper's Tables 1 and 2) or a grid TOML file")
    p.add_argument("--seeds", type=_positive_int, default=1,
                   help="K runs per cell, seeds = the mission's seed + 0..K-1 (default 1)")
    where = p.add_mutually_exclusive_group()
    where.add_argument("--workers", type=_positive_int,
                       help="local worker processes (default: all cores)")
    where.add_argument("--scheduler", metavar="ADDRESS",
                       help="run on this Dask scheduler instead (e.g. tcp://host:8786)")
    p.add_argument("--out", help="the sweep folder (default: ./sweep-<grid>)")
    p.add_argument("--resume", action="store_true",
                   help="continue the sweep in --out, skipping its finished runs")
    p.set_defaults(func=cmd_sweep)
