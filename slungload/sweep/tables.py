"""Tables and heat maps of a sweep folder, drawn from its saved results only (``sweep.json`` and
``runs/<id>.json``), so ``slungload report SWEEP_DIR`` redraws them without flying again.

Per part of the grid: ``<part>.md`` in the layout of the paper's tables (the last swept field
across, the others down: for the paper's grid W20 down and the gust across), ``<part>.csv`` with
one row per cell (the layout of the paper's own CSV files, our statistics and the paper's value),
and ``<part>_e_mean.png``, E_mean over the grid: a line plot when one field is swept, else a
heat map.

A cell's statistics are over the seeds whose mission completed: mean, sample standard deviation
(ddof = 1), min and max of E_mean and E_max (27)-(29). A cell shows "not completed (k of K seeds)"
when k of its K seeds did not complete the mission. Ours is "at or below the paper's" when every
seed completed and our mean E_mean, rounded to 0.01 m as the paper prints it, is <= the paper's.
"""

from __future__ import annotations

import csv
import itertools
import json
import math
import textwrap
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from slungload.sweep.driver import load_record
from slungload.sweep.errors import MANIFEST, SweepError

LABELS = {
    "atmosphere.turbulence.w20_m_s": "W20 (m/s)",
    "atmosphere.gust.amplitude_ned_m_s": "gust NED (m/s)",
    "atmosphere.mean_wind_ned_m_s": "mean wind NED (m/s)",
    "mpc.w_half_width": "W half-widths",
    "planner.beta": "beta",
    "planner.cruise_speed_m_s": "V_cruise (m/s)",
    "world.n_uavs": "M",
}


def label(path: str | None) -> str:
    return "" if path is None else LABELS.get(path, path)


def fmt_value(v: Any) -> str:
    if v is None:
        return "(mission)"
    if isinstance(v, bool):
        return str(v).lower()
    if isinstance(v, (int, float)):
        return f"{v:g}"
    if isinstance(v, (list, tuple)):
        return "[" + ", ".join(fmt_value(x) for x in v) + "]"
    if isinstance(v, dict):
        return "{" + ", ".join(f"{k} = {fmt_value(x)}" for k, x in v.items()) + "}"
    return str(v)


def _canon(v: Any) -> Any:
    if isinstance(v, bool) or v is None or isinstance(v, str):
        return v
    if isinstance(v, (int, float)):
        return float(v)
    if isinstance(v, (list, tuple)):
        return [_canon(x) for x in v]
    if isinstance(v, dict):
        return {k: _canon(x) for k, x in v.items()}
    return str(v)


def value_key(v: Any) -> str:
    """Equal for equal values (10 and 10.0 alike): the layout's lookup key."""
    return json.dumps(_canon(v), sort_keys=True)


def _sort_key(v: Any):
    c = _canon(v)
    flat = c if isinstance(c, list) else [c]
    if all(isinstance(x, float) for x in flat):
        return (0, tuple(flat))
    return (1, json.dumps(c, sort_keys=True))


@dataclass(frozen=True)
class Stats:
    mean: float
    sd: float | None  # None for one value
    lo: float
    hi: float

    @classmethod
    def of(cls, values: list[float]) -> Stats | None:
        if not values:
            return None
        a = np.asarray(values, dtype=float)
        sd = float(np.std(a, ddof=1)) if a.size > 1 else None
        return cls(float(a.mean()), sd, float(a.min()), float(a.max()))

    def text(self) -> str:
        return f"{self.mean:.2f}" + ("" if self.sd is None else f" ± {self.sd:.2f}")


@dataclass(frozen=True)
class CellSummary:
    """One cell of a part: counts over its seeds and the statistics of the completed ones."""

    index: int
    condition: dict[str, Any]
    paper: dict | None
    n_seeds: int
    n_completed: int
    n_not_completed: int
    n_failed: int  # runs that ended in an error (after their retry)
    n_pending: int  # not flown (yet)
    e_mean: Stats | None
    e_max: Stats | None
    reasons: tuple[str, ...]  # "seed s: why" for each run that did not complete or failed

    @property
    def all_completed(self) -> bool:
        return self.n_completed == self.n_seeds

    def at_or_below_paper(self) -> bool | None:
        """None without a paper value; True if we complete where the paper did not."""
        if self.paper is None:
            return None
        if not self.all_completed:
            return False
        if not self.paper["completed"]:
            return True
        return round(self.e_mean.mean, 2) <= self.paper["e_mean_m"] + 1e-9

    def text(self) -> str:
        if self.n_pending == self.n_seeds:
            ours = "pending"
        elif self.n_failed == self.n_seeds:
            ours = f"run failed ({self.n_failed} of {self.n_seeds})"
        elif self.n_not_completed:
            ours = f"not completed ({self.n_not_completed} of {self.n_seeds} seeds)"
        elif self.n_completed:
            ours = f"{self.e_mean.text()} / {self.e_max.text()}"
        else:
            ours = "—"
        extra = []
        if self.n_failed and self.n_failed != self.n_seeds:
            extra.append(f"{self.n_failed} run{'s' if self.n_failed > 1 else ''} failed")
        if self.n_pending and self.n_pending != self.n_seeds:
            extra.append(f"{self.n_pending} pending")
        if extra:
            ours += f" ({', '.join(extra)})"
        if self.paper is not None:
            ours += f" · paper {paper_text(self.paper)}"
        return ours


def paper_text(p: dict) -> str:
    if not p["completed"]:
        return "not completed"
    return f"{p['e_mean_m']:.2f} / {p['e_max_m']:.2f}"


def load_manifest(sweep_dir: Path) -> dict:
    path = Path(sweep_dir) / MANIFEST
    if not path.is_file():
        raise SweepError(f"{sweep_dir} holds no {MANIFEST} (not a sweep folder)")
    return json.loads(path.read_text())


def summarise(sweep_dir: Path, manifest: dict | None = None) -> dict[str, list[CellSummary]]:
    """Part name -> its cells' summaries, from the records on disk (a record whose resolved
    mission is not the planned one counts as pending)."""
    manifest = manifest or load_manifest(sweep_dir)
    by_cell: dict[tuple[str, int], list[dict]] = {}
    for run in manifest["runs"]:
        by_cell.setdefault((run["part"], run["cell"]), []).append(run)
    out: dict[str, list[CellSummary]] = {}
    for part in manifest["parts"]:
        cells = []
        for cell in part["cells"]:
            runs = by_cell.get((part["name"], cell["index"]), [])
            done_e_mean, done_e_max, reasons = [], [], []
            n_done = n_nc = n_failed = n_pending = 0
            for run in runs:
                rec = load_record(sweep_dir, run["id"])
                if rec is None or rec.get("mission_sha256") != run["mission_sha256"]:
                    n_pending += 1
                elif rec["status"] != "ok":
                    n_failed += 1
                    reasons.append(f"seed {run['seed']}: run failed: "
                                   f"{(rec.get('error') or '').splitlines()[0]}")
                elif rec["metrics"]["completed"]:
                    n_done += 1
                    done_e_mean.append(rec["metrics"]["e_mean_m"])
                    done_e_max.append(rec["metrics"]["e_max_m"])
                else:
                    n_nc += 1
                    reasons.append(f"seed {run['seed']}: {rec['metrics']['failure_reason']}")
            cells.append(CellSummary(
                index=cell["index"], condition=cell["condition"], paper=cell["paper"],
                n_seeds=len(runs), n_completed=n_done, n_not_completed=n_nc, n_failed=n_failed,
                n_pending=n_pending, e_mean=Stats.of(done_e_mean), e_max=Stats.of(done_e_max),
                reasons=tuple(reasons)))
        out[part["name"]] = cells
    return out


@dataclass(frozen=True)
class Layout:
    """Rows and columns of a part's table: rows are value tuples of ``row_paths``, columns the
    values of ``col_path`` (None: one column); ``at`` maps (row index, col index) to a cell."""

    row_paths: tuple[str, ...]
    col_path: str | None
    rows: tuple[tuple[Any, ...], ...]
    cols: tuple[Any, ...]
    at: dict[tuple[int, int], CellSummary]


def layout(part: dict, cells: list[CellSummary]) -> Layout:
    paths: list[str] = []
    for c in cells:
        paths += [p for p in c.condition if p not in paths]

    def values(path: str) -> list[Any]:
        seen: dict[str, Any] = {}
        given = part["axes"].get(path)
        for v in given if given is not None else [c.condition.get(path) for c in cells]:
            seen.setdefault(value_key(v), v)
        vals = list(seen.values())
        return vals if given is not None else sorted(vals, key=_sort_key)

    if len(paths) <= 1:
        row_paths, col_path = tuple(paths), None
    else:
        row_paths, col_path = tuple(paths[:-1]), paths[-1]
    present = {tuple(value_key(c.condition.get(p)) for p in row_paths) for c in cells}
    rows = tuple(r for r in itertools.product(*(values(p) for p in row_paths))
                 if tuple(value_key(v) for v in r) in present)
    cols = tuple(values(col_path)) if col_path is not None else (None,)
    row_index = {tuple(value_key(v) for v in r): i for i, r in enumerate(rows)}
    col_index = {value_key(v): j for j, v in enumerate(cols)}
    at = {}
    for c in cells:
        i = row_index[tuple(value_key(c.condition.get(p)) for p in row_paths)]
        j = col_index[value_key(c.condition.get(col_path))] if col_path is not None else 0
        at[(i, j)] = c
    return Layout(row_paths, col_path, rows, cols, at)


def _where(c: CellSummary) -> str:
    return ", ".join(f"{label(p)} = {fmt_value(v)}" for p, v in c.condition.items()) or "the cell"


def _markdown(manifest: dict, part: dict, cells: list[CellSummary], lay: Layout) -> str:
    seeds = manifest["seeds"]
    seed_text = (f"seed {seeds[0]}" if len(seeds) == 1 else
                 f"seeds {seeds[0]}..{seeds[-1]}")
    lines = [f"# {part['title']}", "",
             f"Mission `{manifest['mission_name']}`, grid `{manifest['grid']}` (part "
             f"`{part['name']}`), {len(seeds)} seed{'s' if len(seeds) > 1 else ''} per cell "
             f"({seed_text})."]
    if part["set"]:
        lines.append("Set in every cell: " + "; ".join(
            f"{p} = {fmt_value(v)}" for p, v in part["set"].items()) + ".")
    lines += ["Each cell: our E_mean / E_max in m, mean ± sample standard deviation over the "
              "seeds, or \"not completed (k of K seeds)\" when k of the K seeds did not complete "
              "the mission" + ("; after \"paper\", the paper's value." if any(
                  c.paper for c in cells) else "."), ""]
    corner = ", ".join(label(p) for p in lay.row_paths) or "cell"
    if lay.col_path is not None:
        corner += f" \\ {label(lay.col_path)}"
        heads = [fmt_value(v) for v in lay.cols]
    else:
        heads = ["E_mean / E_max (m)"]
    lines.append("| " + " | ".join([corner, *heads]) + " |")
    lines.append("|" + "---|" * (len(heads) + 1))
    for i, row in enumerate(lay.rows):
        name = ", ".join(fmt_value(v) for v in row) or "—"
        texts = [lay.at[(i, j)].text() if (i, j) in lay.at else "" for j in range(len(lay.cols))]
        lines.append("| " + " | ".join([name, *texts]) + " |")
    lines.append("")
    n = len(cells)
    full = sum(c.all_completed for c in cells)
    with_paper = [c for c in cells if c.paper is not None]
    if with_paper:
        paper_full = sum(c.paper["completed"] for c in with_paper)
        lines.append(f"Completed for every seed: {full} of {n} cells (the paper completed "
                     f"{paper_full} of its {len(with_paper)}).")
        both = [c for c in with_paper if c.paper["completed"] and c.all_completed]
        below = sum(bool(c.at_or_below_paper()) for c in both)
        lines.append(f"E_mean at or below the paper's (ours rounded to 0.01 m): {below} of the "
                     f"{len(both)} cells that both completed.")
        extra = [c for c in with_paper if not c.paper["completed"] and c.all_completed]
        if extra:
            lines.append("Completed where the paper did not: "
                         + "; ".join(_where(c) for c in extra) + ".")
        short = [c for c in with_paper if c.at_or_below_paper() is False]
        if short:
            lines += ["", "Short of the paper:"]
            for c in short:
                if c.all_completed:
                    lines.append(f"- {_where(c)}: E_mean {c.e_mean.mean:.2f} m > paper "
                                 f"{c.paper['e_mean_m']:.2f} m (E_max {c.e_max.mean:.2f} m, "
                                 f"paper {c.paper['e_max_m']:.2f} m)")
                else:
                    lines.append(f"- {_where(c)}: {c.text()}")
                    lines += [f"  - {r}" for r in c.reasons]
    else:
        lines.append(f"Completed for every seed: {full} of {n} cells.")
        for c in cells:
            if c.reasons:
                lines.append(f"- {_where(c)}: {c.text()}")
                lines += [f"  - {r}" for r in c.reasons]
    return "\n".join(lines) + "\n"


def _num(x: float | None) -> str:
    return "" if x is None or not math.isfinite(x) else f"{x:.4f}"


def _csv(path: Path, part: dict, cells: list[CellSummary], lay: Layout) -> None:
    paths = [*lay.row_paths, *([lay.col_path] if lay.col_path else [])]
    head = ["part", "cell", *paths, "n_seeds", "n_completed", "n_not_completed",
            "n_failed_runs", "n_pending"]
    for what in ("e_mean_m", "e_max_m"):
        head += [f"{what}_mean", f"{what}_sd", f"{what}_min", f"{what}_max"]
    head += ["paper_completed", "paper_e_mean_m", "paper_e_max_m", "e_mean_at_or_below_paper",
             "reasons"]
    with path.open("w", newline="") as f:
        w = csv.writer(f)
        w.writerow(head)
        for c in cells:
            row = [part["name"], c.index, *(fmt_value(c.condition.get(p)) for p in paths),
                   c.n_seeds, c.n_completed, c.n_not_completed, c.n_failed, c.n_pending]
            for s in (c.e_mean, c.e_max):
                row += ([_num(s.mean), _num(s.sd), _num(s.lo), _num(s.hi)] if s else [""] * 4)
            p = c.paper
            row += ["" if p is None else str(p["completed"]).lower(),
                    "" if p is None else _num(p["e_mean_m"]),
                    "" if p is None else _num(p["e_max_m"])]
            verdict = c.at_or_below_paper()
            row += ["" if verdict is None else str(verdict).lower(), "; ".join(c.reasons)]
            w.writerow(row)


def e_mean_figure(manifest: dict, part: dict, lay: Layout):
    """The figure of a part's E_mean: a line over the values of its one swept field (one
    axis: a heat map would have an empty axis), else a heat map (the last field across)."""
    from matplotlib.figure import Figure

    one_axis = lay.col_path is None and len(lay.row_paths) == 1
    nr, nc = len(lay.rows), len(lay.cols)
    size = (max(6.0, 0.9 * nr + 3.0), 4.5) if one_axis else (1.5 * nc + 3.0, 0.8 * nr + 2.2)
    fig = Figure(figsize=size)
    ax = fig.subplots()
    if one_axis:
        _line_plot(ax, lay)
    else:
        _heat_map(fig, ax, lay)
    seeds = manifest["seeds"]
    ax.set_title("\n".join(textwrap.wrap(part["title"], 60)) +
                 f"\n{manifest['mission_name']}: E_mean (m), mean over {len(seeds)} "
                 f"seed{'s' if len(seeds) > 1 else ''}", fontsize=9)
    fig.tight_layout()
    return fig


def _cell_note(c: CellSummary) -> str:
    """What a cell without a mean over every seed shows instead."""
    return ("pending" if c.n_pending == c.n_seeds else
            f"n.c. {c.n_not_completed}/{c.n_seeds}" if c.n_not_completed else
            f"failed {c.n_failed}/{c.n_seeds}" if c.n_failed else
            f"{c.n_completed}/{c.n_seeds} done")


def _line_plot(ax, lay: Layout) -> None:
    """E_mean (mean, +- one sd, min..max) over the values of the one swept field; a cell not
    completed by every seed is a grey mark on the axis, with why; the paper's values dashed."""
    values = [r[0] for r in lay.rows]
    numeric = all(isinstance(v, int | float) and not isinstance(v, bool) for v in values)
    x = np.array(values, dtype=float) if numeric else np.arange(len(values), dtype=float)
    cells = [lay.at.get((i, 0)) for i in range(len(values))]
    done = [(xi, c) for xi, c in zip(x, cells, strict=True) if c is not None and c.all_completed]
    if done:
        xs = np.array([xi for xi, _ in done])
        mean = np.array([c.e_mean.mean for _, c in done])
        sd = np.array([c.e_mean.sd or 0.0 for _, c in done])
        ax.fill_between(xs, [c.e_mean.lo for _, c in done], [c.e_mean.hi for _, c in done],
                        color="tab:blue", alpha=0.15, label="min .. max over the seeds")
        ax.errorbar(xs, mean, yerr=sd, color="tab:blue", marker="o", capsize=3,
                    label="ours: mean ± sd")
    paper = [(xi, c.paper["e_mean_m"]) for xi, c in zip(x, cells, strict=True)
             if c is not None and c.paper is not None and c.paper["completed"]]
    if paper:
        ax.plot(*zip(*paper, strict=True), "k--", marker="s", label="paper")
    for xi, c in zip(x, cells, strict=True):
        if c is not None and not c.all_completed:
            ax.plot([xi], [0.0], marker="x", color="0.5", ls="none", clip_on=False)
            ax.annotate(_cell_note(c), (xi, 0.0), textcoords="offset points", xytext=(0, 6),
                        ha="center", fontsize=8, color="0.35")
    ax.set_xticks(x, [fmt_value(v) for v in values])
    ax.set_xlabel(label(lay.row_paths[0]))
    ax.set_ylabel("E_mean (m)")
    ax.set_ylim(bottom=0.0)
    ax.margins(x=0.08)
    ax.grid(True, alpha=0.3)
    if done or paper:
        ax.legend(fontsize=8)


def _heat_map(fig, ax, lay: Layout) -> None:
    from matplotlib import colormaps
    from matplotlib.patches import Rectangle

    nr, nc = len(lay.rows), len(lay.cols)
    data = np.full((nr, nc), np.nan)
    for (i, j), c in lay.at.items():
        if c.all_completed:
            data[i, j] = c.e_mean.mean
    finite = data[np.isfinite(data)]
    lo, hi = 0.0, (float(finite.max()) if finite.size else 1.0)
    hi = hi if hi > lo else lo + 1e-3
    cmap = colormaps["YlOrRd"].with_extremes(bad="white")
    im = ax.imshow(np.ma.masked_invalid(data), cmap=cmap, vmin=lo, vmax=hi, aspect="auto")
    for (i, j), c in lay.at.items():
        if c.all_completed:
            ours = c.e_mean.text()
            dark = (data[i, j] - lo) / (hi - lo) > 0.6
        else:
            ax.add_patch(Rectangle((j - 0.5, i - 0.5), 1, 1, color="0.8", hatch="//",
                                   fill=True, ec="0.55"))
            ours = _cell_note(c)
            dark = False
        if c.paper is not None:
            ours += "\npaper " + (f"{c.paper['e_mean_m']:.2f}" if c.paper["completed"]
                                  else "n.c.")
        ax.text(j, i, ours, ha="center", va="center", fontsize=8,
                color="white" if dark else "black")
    ax.set_xticks(range(nc), [fmt_value(v) if v is not None else "" for v in lay.cols])
    ax.set_yticks(range(nr), [", ".join(fmt_value(v) for v in r) for r in lay.rows])
    ax.set_xlabel(label(lay.col_path))
    ax.set_ylabel(", ".join(label(p) for p in lay.row_paths))
    fig.colorbar(im, ax=ax, label="E_mean (m)")


def write_tables(sweep_dir: str | Path) -> list[Path]:
    """Write <part>.md, <part>.csv and <part>_e_mean.png for every part; return their paths."""
    sweep_dir = Path(sweep_dir)
    manifest = load_manifest(sweep_dir)
    summaries = summarise(sweep_dir, manifest)
    written = []
    for part in manifest["parts"]:
        cells = summaries[part["name"]]
        lay = layout(part, cells)
        md = sweep_dir / f"{part['name']}.md"
        md.write_text(_markdown(manifest, part, cells, lay))
        table = sweep_dir / f"{part['name']}.csv"
        _csv(table, part, cells, lay)
        png = sweep_dir / f"{part['name']}_e_mean.png"
        e_mean_figure(manifest, part, lay).savefig(png, dpi=120)
        written += [md, table, png]
    return written
