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
