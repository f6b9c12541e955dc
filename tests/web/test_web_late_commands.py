"""A free-running physics counts late motor commands; the view's model takes the count from the
physics (100.1) only, as a finite non-negative number, and a lockstep flight shows none."""

from __future__ import annotations

from mavlink_fleet import contract
from mavlink_fleet.contract import mavlink
from slungload.mission import load_mission
from web.frame import SceneInfo
from web.state import LiveState


def _feed(state, sysid, comp, name, value):
    tx, rx = mavlink.MAVLink(None), mavlink.MAVLink(None)
    tx.srcSystem, tx.srcComponent = sysid, comp
    state.feed(rx.parse_buffer(contract.named_float(tx, 1.0, name, value).pack(tx))[0])


def test_late_commands_from_the_physics_only():
    state = LiveState(SceneInfo.from_mission(load_mission("paper-obstacles")))
    assert state.snapshot().late_commands is None  # lockstep: the physics sends no count
    _feed(state, contract.SYS_PAYLOAD, contract.COMP_AUTOPILOT, contract.NAME_LATE_COMMANDS, 17.0)
    assert state.snapshot().late_commands == 17
    _feed(state, 3, contract.COMP_ONBOARD, contract.NAME_LATE_COMMANDS, 999.0)  # not the physics
    _feed(state, contract.SYS_PAYLOAD, contract.COMP_AUTOPILOT, contract.NAME_LATE_COMMANDS, float("nan"))
    _feed(state, contract.SYS_PAYLOAD, contract.COMP_AUTOPILOT, contract.NAME_LATE_COMMANDS, -5.0)
    assert state.snapshot().late_commands == 17
