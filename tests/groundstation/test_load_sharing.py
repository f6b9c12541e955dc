"""Six UAVs on one payload in calm air keep every wire loaded (issue 15, defect 4).

Six wires hold a point mass with three degrees of freedom: how its weight is shared is
statically indeterminate. Each UAV holding its altitude with a pure integrator is infinitely
stiff at DC, so the sharing wandered with the integrators' history until two wires went slack
for 12-20 s (the same at 1 and 4 kHz physics: not the wire model). The altitude integrator's
leak (``inner.alt_integral_tau_s``) gives every UAV a finite static stiffness and the sharing a
determinate, spring-like answer.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from slungload.mission import load_mission
from slungload.runner import run_mission

START_NE_M = np.array([5.0, 90.0])
GOAL_NE_M = np.array([95.0, 10.0])


def _slalom_text(extra: str = "") -> str:
    """The calm six-UAV slalom of the issue: start [5, 90], goal [95, 10], six zones of radius
    4-6 m alternating 3 m either side of the straight line."""
    along = GOAL_NE_M - START_NE_M
    normal = np.array([-along[1], along[0]]) / np.linalg.norm(along)
    zones = []
    for frac, side, radius in zip((0.2, 0.33, 0.46, 0.59, 0.72, 0.85), (1, -1, 1, -1, 1, -1),
                                  (5.0, 4.0, 6.0, 5.0, 4.0, 5.0), strict=True):
        c = START_NE_M + frac * along + 3.0 * side * normal
        zones.append(f"[[zones]]\ncentre_ne_m = [{c[0]:.2f}, {c[1]:.2f}]\nradius_m = {radius}\n")
    return f"""name = "slalom6-calm"
seed = 0
[world]
n_uavs = 6
[flight]
altitude_m = 10.0
start_ne_m = [{START_NE_M[0]}, {START_NE_M[1]}]
start_l_m = 4.0
[formation]
l_min_m = 3.0
l_max_m = 5.0
[planner]
goal_ne_m = [{GOAL_NE_M[0]}, {GOAL_NE_M[1]}]
cruise_speed_m_s = 2.0
[completion]
time_limit_s = 200.0
{extra}
""" + "\n".join(zones)


def _longest_slack_s(tension_n: np.ndarray, dt_s: float) -> np.ndarray:
    """(M,) the longest run of samples with a slack wire, s."""
    out = np.zeros(tension_n.shape[1])
    for i in range(tension_n.shape[1]):
        run = best = 0
        for slack in tension_n[:, i] <= 0.0:
            run = run + 1 if slack else 0
            best = max(best, run)
        out[i] = best * dt_s
    return out


def _fly(tmp_path: Path, name: str, extra: str = ""):
    path = tmp_path / f"{name}.toml"
    path.write_text(_slalom_text(extra))
    result = run_mission(load_mission(str(path)))
    s = result.series
    dt = float(np.median(np.diff(s.time_s)))
    return result, _longest_slack_s(s.wire_tension_n, dt)


def test_calm_six_uav_slalom_keeps_every_wire_taut(tmp_path):
    result, longest = _fly(tmp_path, "slalom")
    m = result.metrics
    tension = result.series.wire_tension_n
    print(f"calm six-UAV slalom: completed {m.completed} in {m.sim_time_s:.1f} s, E_max "
          f"{m.e_max_m:.3f} m, slack time per wire {np.round(m.slack_time_s, 3)} s, longest "
          f"slack {longest.max():.2f} s, least tension {tension.min(axis=0).round(3)} N, max "
          f"{m.max_wire_tension_n:.2f} N")
    assert m.completed, m.failure_reason
    assert np.all(longest <= 0.1), longest
    assert max(m.slack_time_s) <= 0.1
    assert np.all(tension.min(axis=0) > 0.0)


def test_pure_altitude_integrators_let_the_load_sharing_wander_until_wires_go_slack(tmp_path):
    """The cause, shown: the same flight with the leak off (a time constant of 1e9 s)."""
    result, longest = _fly(tmp_path, "slalom-pure-integrators",
                           "[inner]\nalt_integral_tau_s = 1e9\n")
    print(f"pure integrators: slack time per wire {np.round(result.metrics.slack_time_s, 2)} s, "
          f"longest slack {longest.round(2)} s")
    assert result.metrics.completed  # it still flies, on fewer wires
    assert longest.max() > 5.0


@pytest.mark.parametrize("tau", [0.01, -1.0])
def test_an_altitude_integrator_time_constant_below_ten_inner_steps_is_refused(tmp_path, tau):
    path = tmp_path / "bad.toml"
    path.write_text(_slalom_text(f"[inner]\nalt_integral_tau_s = {tau}\n"))
    with pytest.raises(Exception, match="inner.alt_integral_tau_s"):
        load_mission(str(path))
