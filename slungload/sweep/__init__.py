"""The disturbance sweep (this package: ``grid``, ``plan``, ``pools``, ``driver``, ``cli``,
``tables``): one mission flown over a grid of changed fields and several seeds, on
local processes or a Dask cluster, with tables set beside the paper's Tables 1 and 2.

    grid (TOML: [set], [[part]] with [part.axes] / [[part.cells]])  +  mission (name or file)
      -> plan_sweep: one resolved mission per (cell, seed); each cell is the mission file with the
                     grid's dotted paths set, read back by parse_mission (which names a bad field)
      -> run_sweep:  a backend (local process pool, or Dask) calls execute_run(spec) per run; the
                     driver writes DIR/runs/<id>.json as each result arrives, retries a failed
                     run once, prints progress on stderr
      -> slungload.sweep.tables.write_tables: DIR/<part>.md, <part>.csv, <part>_e_mean.png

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

