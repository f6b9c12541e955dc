"""What the sweep's parts share: its error, constants of the sweep folder, the log line."""

from __future__ import annotations

import re
import sys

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


