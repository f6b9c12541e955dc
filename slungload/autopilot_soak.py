"""``slungload soak autopilots``: does a mission fly through autopilots that behave like the
firmware as it flies through ones that are simply there?

For ArduPilot and for PX4 stand-ins (issue 17), two SITL flights of the mission
(``slungload sitl --lockstep --no-web``):

- **simple**: the stand-ins as they were before issue 17: hovering at the mission altitude,
  armed, in their hold mode, pre-arm checks passing, an EKF origin at once, one origin and one
  clock for all (``--standin-airborne --standin-prearm-fail-s 0 --standin-origin-after-s 0``);
- **firmware-like**: the defaults (landed and disarmed on pads 2 m below, pre-arm checks
  failing the first 5 s, no local position for 1 s, auto-disarm on the ground after 10 s),
  the EKF origins 30 m apart (one 7 m higher) and the clocks booted 0, 3, 10 and 60 minutes
  before the simulation's 0 (``--standin-ekf-origins``, ``--standin-boot-s``).

A flavour passes when both flights complete and their E_max differ by at most
``E_MAX_TOLERANCE_M`` (the issue's 0.1 m). The figures (E_max, E_mean, max tilt, wall time) of
each flight are printed and written to ``summary.json``.
"""

from __future__ import annotations

import json
import subprocess
import sys
import time
from collections.abc import Callable
from pathlib import Path

from mavlink_fleet import transport
from slungload import atomic_file
from slungload.mission import load_mission
from slungload.soak_run import last_json

E_MAX_TOLERANCE_M = 0.1
FLAVOURS = ("ardupilot", "px4")
# four UAVs' EKF origins (N,E,D m from the mission's) and boot clocks (s before its 0); more
# UAVs repeat them
SPREAD_ORIGINS = ((0, 0, 0), (30, 0, 0), (0, 30, -7), (-21, 21, 3))
SPREAD_BOOTS_S = (0, 180, 600, 3600)
SIMPLE = ["--standin-airborne", "--standin-prearm-fail-s", "0", "--standin-origin-after-s", "0"]
RUN_TIMEOUT_S = 1800.0


def firmware_like(n_uavs: int) -> list[str]:
    """The firmware-like flight's extra flags for n_uavs UAVs (the defaults do the rest)."""
    origins = ";".join(",".join(str(x) for x in SPREAD_ORIGINS[i % 4]) for i in range(n_uavs))
    boots = ",".join(str(SPREAD_BOOTS_S[i % 4]) for i in range(n_uavs))
    return ["--standin-ekf-origins", origins, "--standin-boot-s", boots]


def _fly(mission: str, n_uavs: int, out: Path, flavour: str, flags: list[str]) -> dict:
    offset = transport.free_port_offset(n_uavs)
    start = time.monotonic()
    proc = subprocess.run([sys.executable, "-m", "slungload.cli", "sitl", "--mission", mission,
                           "--lockstep", "--no-web", "--json", "--out", str(out),
                           "--port-offset", str(offset), "--autopilot-standin", flavour,
                           *flags], capture_output=True, text=True, timeout=RUN_TIMEOUT_S)
    result = last_json(proc.stdout)
    return {"exit": proc.returncode, "completed": bool(result.get("completed")),
            "failure_reason": result.get("failure_reason"),
            "e_max_m": result.get("e_max_m"), "e_mean_m": result.get("e_mean_m"),
            "max_tilt_deg": result.get("max_tilt_deg"),
            "wall_s": round(time.monotonic() - start, 1), "out": str(out),
            "stderr_tail": proc.stderr[-1500:] if proc.returncode else ""}


def soak_autopilots(out_dir: Path, *, mission: str = "paper-obstacles",
                    flavours: tuple[str, ...] = FLAVOURS,
                    log: Callable[[str], None] = print) -> dict:
    """The two flights of each flavour (module docstring); the summary: runs (flavours),
    passed, and each flight's figures."""
    out_dir.mkdir(parents=True, exist_ok=True)
    n_uavs = load_mission(mission).world.n_uavs
    pairs = []
    for k, flavour in enumerate(flavours, 1):
        flights = {}
        for j, (name, flags) in enumerate((("simple", SIMPLE),
                                           ("firmware-like", firmware_like(n_uavs))), 1):
            log(f"[{2 * (k - 1) + j}/{2 * len(flavours)}] {mission} through {name} {flavour} "
                "stand-ins ...")
            f = flights[name] = _fly(mission, n_uavs, out_dir / f"{flavour}-{name}", flavour,
                                         flags)
            if f["completed"]:
                log(f"    completed in {f['wall_s']:.0f} s: E_max {f['e_max_m']:.4f} m, "
                    f"E_mean {f['e_mean_m']:.4f} m, max tilt {f['max_tilt_deg']:.1f} deg")
            else:
                log(f"    NOT completed (exit {f['exit']}): {f['failure_reason']}\n"
                    f"{f['stderr_tail']}")
        simple, real = flights["simple"], flights["firmware-like"]
        both = simple["completed"] and real["completed"]
        diff = abs(real["e_max_m"] - simple["e_max_m"]) if both else None
        passed = both and diff <= E_MAX_TOLERANCE_M
        log(f"  {flavour}: " + (f"E_max {real['e_max_m']:.4f} m firmware-like vs "
                                f"{simple['e_max_m']:.4f} m simple (difference {diff:.4f} m, "
                                f"allowed {E_MAX_TOLERANCE_M:g}): "
                                if both else "a flight did not complete: ")
            + ("PASS" if passed else "FAIL"))
        pairs.append({"flavour": flavour, "passed": passed, "e_max_difference_m": diff,
                      **{name: f for name, f in flights.items()}})
    summary = {"mission": mission, "runs": len(pairs), "passed": sum(p["passed"] for p in pairs),
               "tolerance_m": E_MAX_TOLERANCE_M, "flavours": pairs}
    atomic_file.write_text(out_dir / "summary.json", json.dumps(summary, indent=2))
    return summary
