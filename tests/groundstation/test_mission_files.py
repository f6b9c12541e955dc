"""Mission files: built-ins load, a resolved mission round-trips, bad fields are named."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from slungload.mission import (
    BUILTIN,
    MissionError,
    builtin_missions,
    load_mission,
    mission_to_toml,
    parse_mission,
)

BASE = """
name = "t"
[wires]
length_m = 6.0
[formation]
l_min_m = 3.0
l_max_m = 5.0
[planner]
goal_ne_m = [100.0, 100.0]
[[zones]]
centre_ne_m = [40.0, 45.5]
radius_m = 5.0
"""


def test_builtins_load_and_are_listed():
    names = [n for n, _ in builtin_missions()]
    assert names == list(BUILTIN)
    paper = load_mission("paper-obstacles")
    assert len(paper.zones) == 4 and paper.world.n_uavs == 4
    assert paper.planner.beta == 1e-3
    # delta is derived from the onboard tube: eps's planar extent plus the Delta_z corner
    assert 0.4 < paper.formation.safety_distance_m < 1.0
    circle = load_mission("klausen-circle")
    assert circle.trajectory is not None and circle.planner is None
    assert tuple(circle.flight.start_ne_m) == pytest.approx((60.0, 50.0))


@pytest.mark.parametrize("name", BUILTIN)
def test_resolved_mission_round_trips(name, tmp_path: Path):
    m = load_mission(name)
    text = mission_to_toml(m)
    path = tmp_path / "resolved.toml"
    path.write_text(text)
    again = load_mission(str(path))
    assert mission_to_toml(again) == text
    assert again.formation.safety_distance_m == m.formation.safety_distance_m


@pytest.mark.parametrize(
    ("change", "field", "line"),
    [
        (("length_m = 6.0", "length_m = 5.0"), "l_max_m", None),  # l_max >= d_wire (13b)
        (("radius_m = 5.0", "radius_m = -2.0"), "radius_m", 12),
        (("l_min_m = 3.0", "l_min_m = nan"), "l_min_m", 6),
        (("[wires]", "[wires]\ncolour = 3"), "colour", 4),
        (("goal_ne_m = [100.0, 100.0]", "goal_ne_m = [100.0]"), "goal_ne_m", 9),
        # the open choices that were literals in code are fields, validated like the rest
        # one validation for every section: a bool is not a number anywhere
        (("[wires]", "[vehicle]\nmass_kg = true\n[wires]"), "vehicle.mass_kg", 4),
        (("[wires]", "[mpc]\nkappa = true\n[wires]"), "mpc.kappa", 4),
        (("[wires]", "[completion]\nsettle_s = -1.0\n[wires]"), "completion.settle_s", 4),
        (("[wires]", "[mpc]\nreanchor_m_s = 0.0\n[wires]"), "mpc.reanchor_m_s", 4),
        (("[wires]", "[flight]\nstart_ahead_s = inf\n[wires]"), "flight.start_ahead_s", 4),
        (("[wires]", "[flight]\nautopilot_max_climb_m_s = 0\n[wires]"),
         "flight.autopilot_max_climb_m_s", 4),
    ],
)
def test_bad_field_is_refused_naming_it(change, field, line, tmp_path: Path):
    path = tmp_path / "bad.toml"
    path.write_text(BASE.replace(*change))
    with pytest.raises(MissionError) as info:
        load_mission(str(path))
    msg = str(info.value)
    assert field in msg
    assert str(path) in msg
    if line is not None:
        assert f"{path}:{line}:" in msg


def test_unknown_mission_and_bad_toml():
    with pytest.raises(MissionError, match="paper-obstacles"):
        load_mission("no-such-mission")
    with pytest.raises(MissionError, match="not valid TOML"):
        parse_mission("[world\nn_uavs = 4", "x.toml")
    with pytest.raises(MissionError, match="derived"):
        parse_mission(BASE.replace("[formation]", "[formation]\nn_uavs = 3"), "x.toml")


def test_a_lockstep_wait_shorter_than_the_heartbeat_timeout_is_refused():
    """The GCS pauses the others once it declares an onboard lost; the physics must not let
    the clock run on without that UAV before then."""
    import pytest

    from common.failsafe_params import FailsafeParams

    with pytest.raises(ValueError, match=r"failsafe.lockstep_wait_s = 3 must be > "
                                         r"failsafe.heartbeat_timeout_s = 5"):
        FailsafeParams(lockstep_wait_s=3.0)
    with pytest.raises(ValueError, match=r"failsafe.heartbeat_timeout_s = 0.1 is out of range"):
        FailsafeParams(heartbeat_timeout_s=0.1)


def _formation_mission(n_uavs: int, angles: str) -> str:
    """BASE flown by n_uavs UAVs at the formation angles (a TOML array, rad)."""
    return BASE.replace("[wires]", f"[world]\nn_uavs = {n_uavs}\n[wires]").replace(
        "l_max_m = 5.0", f"l_max_m = 5.0\nangles_rad = {angles}")


def test_a_one_sided_formation_is_refused_at_load_naming_the_field(tmp_path: Path):
    """Angles 0, 0.8, 1.6 rad put all three UAVs on one side of the payload (a 4.68 rad gap):
    no pulling wires can hold it at rest at the start."""
    text = _formation_mission(3, "[0.0, 0.8, 1.6]")
    path = tmp_path / "one-sided.toml"
    path.write_text(text)
    with pytest.raises(MissionError) as info:
        load_mission(str(path))
    msg = str(info.value)
    line = text.splitlines().index("angles_rad = [0.0, 0.8, 1.6]") + 1
    assert msg.startswith(f"{path}:{line}: formation.angles_rad = (0.0, 0.8, 1.6)"), msg
    assert "must be at most pi (the largest here is 4.683 rad)" in msg
    assert "convex hull" in msg and "wire 2 to push" in msg


@pytest.mark.parametrize(("angles", "accepted"), [
    ("[0.0, 3.141592653589793]", True),  # a gap of exactly pi: the payload between the two
    ("[0.0, 3.0]", False),  # gaps of 3.0 and 3.28 rad
    ("[0.0, 3.3]", False),  # 3.3 and 2.98
])
def test_two_uavs_hold_the_payload_only_opposite_each_other(angles, accepted):
    text = _formation_mission(2, angles)
    if not accepted:
        with pytest.raises(MissionError, match=r"formation\.angles_rad .* at most pi"):
            parse_mission(text, "two.toml")
        return
    from slungload.runner import make_world
    from vehicle_sim.world import InitialState, static_tensions

    mission = parse_mission(text, "two.toml")
    world = make_world(mission)
    s = world.state()
    sol = static_tensions(mission.world, InitialState.of(s))
    assert sol.residual_n < 1e-12
    np.testing.assert_allclose(s.wire_tension_n, sol.tension_n, rtol=1e-12)
    assert np.all(s.wire_tension_n > 1.0)
