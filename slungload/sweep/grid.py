"""Sweep grids: the TOML grid file (``[set]``, ``[axes]``, ``[[part]]``), parsed and checked,
and ``set_path`` to change a mission document at a dotted path. See ``slungload.sweep``."""

from __future__ import annotations

import itertools
import tomllib
from dataclasses import dataclass
from importlib import resources
from pathlib import Path
from typing import Any

from slungload.sweep.errors import (
    _FORBIDDEN_ROOTS,
    _NAME_RE,
    BUILTIN_GRIDS,
    PAPER_TABLES,
    SweepError,
)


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


