"""Telemetry names are parsed strictly, in one place (mavlink_fleet.contract): a name that is not
one of the contract's, e.g. a forged "tensX", is ignored, never a crash."""

from __future__ import annotations

import numpy as np
import pytest

from mavlink_fleet import contract, transport
from mavlink_fleet.contract import mavlink
from slungload.mission import load_mission
from slungload.processes.gcs_node import GroundStation


@pytest.mark.parametrize(("name", "wire"), [
    ("tens1", 1), ("tens4", 4), ("tens0", None), ("tens5", None), ("tensX", None),
    ("tens", None), ("tens+1", None), ("tens01", None), ("tens\u0663", None), ("xtens1", None),
    ("turb_w20", None)])
def test_tension_names(name, wire):
    assert contract.tension_wire(name, 4) == wire
    if wire is not None:
        assert contract.tension_name(wire) == name


def test_the_ground_station_ignores_a_forged_tension_name():
    link = transport.Link(0, src_system=contract.SYS_GCS, src_component=contract.COMP_GCS)
    try:
        gs = GroundStation(load_mission("paper-obstacles"), link)
        tx, rx = mavlink.MAVLink(None), mavlink.MAVLink(None)
        tx.srcSystem, tx.srcComponent = contract.SYS_PAYLOAD, contract.COMP_AUTOPILOT
        for name, value in (("tensX", 1.0), ("tens9", 2.0), ("tens2", 3.5)):
            msg = rx.parse_buffer(contract.named_float(tx, 0.5, name, value).pack(tx))[0]
            gs._dispatch(msg)
        recorded = gs.rec.tension[500]
        assert np.isnan(recorded[[0, 2, 3]]).all() and recorded[1] == 3.5
    finally:
        link.close()


@pytest.mark.parametrize(("name", "wire"), [
    ("slack1", 1), ("slack4", 4), ("slack0", None), ("slack5", None), ("slackX", None),
    ("slack", None), ("slack+1", None), ("slack01", None), ("slack\u0663", None),
    ("xslack1", None), ("slack1 ", None), ("tens1", None)])
def test_slack_time_names(name, wire):
    assert contract.slack_wire(name, 4) == wire
    assert contract.tension_wire(name, 4) is None or name == "tens1"
    if wire is not None:
        assert contract.slack_name(wire) == name


def test_every_wire_name_of_the_largest_fleet_fits_ten_characters():
    for i in (1, 9, 10, 99, 100, 249):  # M <= 249 (contract.link_id_onboard)
        for name, parse in ((contract.tension_name(i), contract.tension_wire),
                            (contract.slack_name(i), contract.slack_wire)):
            assert len(name) <= 10 and parse(name, 249) == i


def test_the_ground_station_ignores_a_forged_or_impossible_slack_time():
    """Only "slack<i>" of a wire of the fleet, from the physics, 0 .. its stamp's time."""
    link = transport.Link(0, src_system=contract.SYS_GCS, src_component=contract.COMP_GCS)
    try:
        gs = GroundStation(load_mission("paper-obstacles"), link)
        rx = mavlink.MAVLink(None)
        sent = (("slackX", 0.1, contract.SYS_PAYLOAD), ("slack9", 0.2, contract.SYS_PAYLOAD),
                ("slack1", 0.3, 1),  # UAV 1's autopilot, not the physics
                ("slack3", 0.75, contract.SYS_PAYLOAD),  # slack longer than the flight so far
                ("slack4", -0.01, contract.SYS_PAYLOAD), ("slack2", 0.25, contract.SYS_PAYLOAD))
        for name, value, system in sent:
            tx = mavlink.MAVLink(None, srcSystem=system, srcComponent=contract.COMP_AUTOPILOT)
            msg = rx.parse_buffer(contract.named_float(tx, 0.5, name, value).pack(tx))[0]
            gs._dispatch(msg)
        recorded = gs.rec.slack[500]
        assert np.isnan(recorded[[0, 2, 3]]).all() and recorded[1] == 0.25
        assert not gs.rec.tension  # none of them is a tension
    finally:
        link.close()
