"""The load-time reachability check (groundstation.free_space): a wall of zones is found, a gap
in it is not closed by the grid, and no mission that flies is refused."""

from __future__ import annotations

import numpy as np

from groundstation.formation import FormationParams
from groundstation.free_space import reach
from groundstation.obstacles import NoFlyZone
from slungload.mission import load_mission

FORMATION = FormationParams(l_min_m=3.0, l_max_m=5.0, safety_distance_m=0.6)
LO, HI = (0.43, 0.43), (109.57, 109.57)


def _zones(centres, radius_m=5.0):
    return [NoFlyZone(np.array(c, dtype=float), radius_m, f"zone {k + 1}")
            for k, c in enumerate(centres)]


def _reach(zones, start=(5.0, 5.0), goal=(100.0, 100.0), goal_radius_m=1.0):
    return reach(zones, FORMATION, start_ne_m=start, start_l_m=4.0, goal_ne_m=goal,
                 goal_radius_m=goal_radius_m, region_lo_ne_m=LO, region_hi_ne_m=HI)


# a row of zones at north = 55 across the whole region: centres 8 m apart, radius 5 m
WALL = [(55.0, e) for e in range(0, 113, 8)]


def test_a_wall_of_zones_across_the_region_walls_the_goal_off_for_every_uav():
    r = _reach(_zones(WALL))
    assert r.kind == "walled" and r.all_uavs and r.uav == 1
    assert r.zones == tuple(range(len(WALL)))  # every zone of the row borders both sides
    assert 0.1 <= r.cell_m < 0.12


def test_a_gap_in_the_wall_is_found_however_narrow_it_is_beyond_the_grid():
    """Without the zone at east = 56 the gap between its neighbours is 16 - 2 (5 + 0.9) =
    4.2 m wide: a way through. A gap of 0.3 m between two grown discs (under three cells) is
    still one (the grid never closes free space); discs that overlap by 0.5 m close it."""
    assert _reach(_zones([c for c in WALL if c[1] != 56])).kind == "ok"
    # two zones whose grown discs leave a 0.3 m gap between them (3 cells), the rest a wall
    gap = 0.3
    r_grown = 5.0 + 0.9
    left = [(55.0, e) for e in np.arange(0.0, 50.0, 8.0)]
    x0 = left[-1][1] + 2 * r_grown + gap
    right = [(55.0, e) for e in np.arange(x0, 115.0, 8.0)]
    assert _reach(_zones(left + right)).kind == "ok"
    # and closed where the discs overlap by 0.5 m: a wall
    x1 = left[-1][1] + 2 * r_grown - 0.5
    right = [(55.0, e) for e in np.arange(x1, 115.0, 8.0)]
    assert _reach(_zones(left + right)).kind == "walled"


def test_a_ring_round_the_goal_walls_it_off():
    angles = np.linspace(0.0, 2 * np.pi, 16, endpoint=False)
    ring = [(80.0 + 15.0 * np.cos(a), 80.0 + 15.0 * np.sin(a)) for a in angles]
    r = _reach(_zones(ring, radius_m=4.0), goal=(80.0, 80.0))
    assert r.kind == "walled" and r.all_uavs
    assert set(r.zones) == set(range(16))


def test_a_goal_beside_a_zone_that_no_formation_fits_is_blocked():
    """The goal 1 m outside a zone of radius 5: with the payload within 1 m of it, some UAV is
    within R + d_UAV + delta of the centre for every l in [3, 5]."""
    r = _reach(_zones([(70.0, 70.0)]), goal=(70.0, 76.0))
    assert r.kind == "blocked" and r.zones == (0,)


def test_a_goal_outside_the_region_is_said_so():
    # UAV 4 (north of the payload) is at north >= 108 - 1 + l_min = 110 > 109.57
    r = _reach([], goal=(108.0, 50.0))
    assert r.kind == "outside" and r.uav == 4 and not r.all_uavs


def test_the_paper_mission_passes():
    """Its four zones leave ways round them: the check refuses no mission that flies (the
    slalom of test_load_sharing, six zones either side of the line, loads too)."""
    m = load_mission("paper-obstacles")
    r = reach(m.zones, m.formation, start_ne_m=m.flight.start_ne_m,
              start_l_m=m.flight.start_l_m, goal_ne_m=m.planner.goal_ne_m,
              goal_radius_m=m.completion.goal_radius_m, region_lo_ne_m=m.planner.region_lo_ne_m,
              region_hi_ne_m=m.planner.region_hi_ne_m)
    assert r.kind == "ok"
