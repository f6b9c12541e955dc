"""The sweep plan: one resolved mission per (cell, seed), each cell the mission file with the
grid's paths set and read back by parse_mission; the paper's values beside the cells."""

from __future__ import annotations

import copy
import hashlib
import math
import re
import tomllib
from collections.abc import Sequence
from dataclasses import dataclass
from importlib import resources
from pathlib import Path
from typing import Any

from common.toml_io import dump_toml
from slungload.sweep.errors import FORMAT_VERSION, SweepError
from slungload.sweep.grid import Grid, set_path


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


