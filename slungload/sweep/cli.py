"""``slungload sweep``: the command line of the sweep (``add_sweep_commands``)."""

from __future__ import annotations

import argparse
from pathlib import Path

from slungload.sweep.driver import run_sweep
from slungload.sweep.errors import BUILTIN_GRIDS
from slungload.sweep.grid import load_grid
from slungload.sweep.plan import plan_sweep

GRID_HELP = """\
Fly every (cell, seed) of a grid as an in-process run, in parallel; write DIR/runs/<id>.json as
runs finish and the tables at the end: DIR/<part>.md, <part>.csv and <part>_e_mean.png (E_mean
over the grid: a line plot for one swept field, a heat map for two or more).

A grid file (TOML) names mission fields by their dotted paths, as in the mission file
(a number steps into an array of tables: zones.0.radius_m); any field but seed and name:

    mission = "paper-obstacles"             # optional: the mission it is meant for
    [set]                                   # optional: changed in every cell
    "completion.time_limit_s" = 300.0
    [axes]                                  # one list each; the cells are their product
    "planner.beta" = [1e-3, 1e-5]
    "planner.cruise_speed_m_s" = [1.5, 2.0, 2.5]

(6 cells, each flown with --seeds K seeds: the mission's seed + 0..K-1). Explicit cells:
[[cells]] tables of field = value, instead of [axes] or beside it (then every axes value with
every explicit cell). Several tables in one sweep:
[[part]] entries, each with name, title, paper ("table1"/"table2": the paper's values beside
ours), [part.set], [part.axes] and [[part.cells]]; a top-level [set] then applies to every
part (slungload/grids/paper.toml). A wrong path or value is refused by the mission's own
validation, which names the field.
"""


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
        description=GRID_HELP, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--mission", default=None,
                   help="built-in name or TOML file (default: the grid's, else paper-obstacles)")
    p.add_argument("--grid", default="paper",
                   help="'paper' (the paper's Tables 1 and 2, slungload/grids/paper.toml) or a "
                        "grid file (TOML, the format above)")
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
