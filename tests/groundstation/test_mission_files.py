"""Mission files: built-ins load, a resolved mission round-trips, bad fields are named."""

from __future__ import annotations

from pathlib import Path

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
