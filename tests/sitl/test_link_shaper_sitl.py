"""The link shaper in a SITL fleet (issue 12): ``slungload sitl --link-loss ... --link-peers ...``
gives every process the same shaper; each logs what it dropped and delayed when it exits."""

from __future__ import annotations

import json
import math
import re
import subprocess
import sys
from pathlib import Path

import pytest
from sitl_helpers import free_offset, short_mission_file

from slungload.mission import load_mission
from slungload.runner import run_mission

pytestmark = pytest.mark.slow

CLI = [sys.executable, "-m", "slungload.cli"]
READY_S = 600.0  # launch to flying, on a busy host (compiling, loading caches)
STOP_S = 120.0
_STATS = re.compile(r"to (\w+): (\d+) shaped, (\d+) dropped")


def _shaper_stats(log: Path) -> dict[str, tuple[int, int]]:
    """The process's last "link shaper" line: destination role -> (shaped, dropped)."""
    lines = [ln for ln in log.read_text().splitlines() if "link shaper (" in ln]
    assert lines, f"{log.name} has no link shaper line"
    return {role: (int(n), int(d)) for role, n, d in _STATS.findall(lines[-1])}


def _delayed(log: Path) -> int:
    line = [ln for ln in log.read_text().splitlines() if "link shaper (" in ln][-1]
    return int(re.search(r"(\d+) delayed", line).group(1))


def test_loss_on_the_physics_onboard_links_leaves_a_lockstep_flight_unchanged(tmp_path: Path):
    """Lockstep waits for every answer and re-sends a lost one's state, so loss between the
    physics and the onboards changes how long the flight takes, not the flight: the same
    metrics as the in-process run, as without loss (test_sitl_fleet). 2 % here: at 20 % the
    run completes as well, identical, but each lost state or answer costs the physics' 50 ms
    receive time-out (680 s of flight instead of 18 s here, see the README)."""
    out = tmp_path / "loss"
    loss = 0.02
    mission = short_mission_file(tmp_path)  # the whole flight, shorter (the full one: README)
    proc = subprocess.run([*CLI, "sitl", "--mission", str(mission), "--lockstep",
                           "--no-web", "--json", "--out", str(out), "--port-offset",
                           str(free_offset()), "--link-loss", str(100 * loss),
                           "--link-peers", "physics-onboard", "--link-seed", "5"],
                          capture_output=True, text=True, timeout=1800)
    assert proc.returncode == 0, proc.stderr[-3000:]
    got = json.loads(proc.stdout)
    physics = _shaper_stats(out / "logs" / "physics.log")
    onboards = [_shaper_stats(out / "logs" / f"onboard_{i}.log") for i in (1, 2, 3, 4)]
    print(f"2 % loss physics <-> onboards, lockstep: completed {got['completed']}, E_mean "
          f"{got['e_mean_m']:.4f} m, E_max {got['e_max_m']:.4f} m, max tilt "
          f"{got['max_tilt_deg']:.2f} deg, wall {got['wall_time_s']:.0f} s; physics {physics}, "
          f"onboards {onboards}")
    assert got["completed"] is True, got["failure_reason"]
    # the shaper dropped about the share asked, on these links only (not the GCS's telemetry)
    assert set(physics) == {"onboard"}
    n, dropped = physics["onboard"]
    assert abs(dropped - n * loss) <= 5 * math.sqrt(n * loss * (1 - loss))
    for stats in onboards:
        assert set(stats) == {"physics"} and stats["physics"][1] > 0
    assert _shaper_stats(out / "logs" / "gcs.log") == {}  # the GCS's links: not shaped
    ref = run_mission(load_mission(str(mission))).metrics.as_dict()
    for key, atol in (("e_mean_m", 1e-3), ("e_max_m", 1e-3), ("min_zone_clearance_m", 1e-3),
                      ("min_uav_separation_m", 1e-3), ("max_tilt_deg", 0.01),
                      ("sim_time_s", 1e-9)):
        assert got[key] == pytest.approx(ref[key], abs=atol), key


def test_loss_and_latency_on_the_gcs_onboard_links_cost_no_tracking(tmp_path: Path):
    """20 % loss and 100 ms latency on every GCS <-> onboard link (the issue's acceptance
    setting): the fleet starts (ARM and MISSION_START retried until acknowledged), the mission
    completes and tracks as the clean in-process run does (the way-points sent three times,
    and again while the lockstep clock waits for one lost), and the ground station and the
    onboards drop and delay what they send each other, nothing else."""
    out = tmp_path / "gcs"
    mission = short_mission_file(tmp_path)  # the whole flight, shorter (the full one: README)
    proc = subprocess.run([*CLI, "sitl", "--mission", str(mission), "--lockstep",
                           "--no-web", "--json", "--out", str(out), "--port-offset",
                           str(free_offset()), "--link-loss", "20", "--link-latency-ms", "100",
                           "--link-peers", "gcs-onboard"],
                          capture_output=True, text=True, timeout=1800)
    assert proc.returncode == 0, proc.stderr[-3000:]
    err = proc.stderr
    got = json.loads(proc.stdout)
    ref = run_mission(load_mission(str(mission))).metrics.as_dict()
    print(f"\n20 % loss + 100 ms GCS <-> onboards: completed {got['completed']}, E_mean "
          f"{got['e_mean_m']:.4f} m (clean {ref['e_mean_m']:.4f}), E_max {got['e_max_m']:.4f} m "
          f"(clean {ref['e_max_m']:.4f}), wall {got['wall_time_s']:.0f} s")
    assert got["completed"] is True, got["failure_reason"]
    assert got["e_max_m"] < ref["e_max_m"] + 0.3  # the bound
    assert got["e_mean_m"] < ref["e_mean_m"] + 0.05
    assert "link shaper: 20 % loss, 100 ms latency, seed 0, on gcs-onboard links" in err
    logs = out / "logs"
    gcs = _shaper_stats(logs / "gcs.log")
    onboards = [_shaper_stats(logs / f"onboard_{i}.log") for i in (1, 2, 3, 4)]
    print(f"20 % loss + 100 ms GCS <-> onboards: gcs {gcs}, onboards {onboards}, delayed: gcs "
          f"{_delayed(logs / 'gcs.log')}, onboards "
          f"{[_delayed(logs / f'onboard_{i}.log') for i in (1, 2, 3, 4)]}")
    assert set(gcs) == {"onboard"} and gcs["onboard"][1] > 0
    assert _delayed(logs / "gcs.log") > 0
    for i, stats in enumerate(onboards, 1):
        assert set(stats) == {"gcs"} and stats["gcs"][0] > 0, i
        assert _delayed(logs / f"onboard_{i}.log") > 0, i
    assert sum(stats["gcs"][1] for stats in onboards) > 0
    assert _shaper_stats(logs / "physics.log") == {}  # physics <-> onboard: not shaped
