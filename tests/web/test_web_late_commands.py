"""A free-running physics counts late motor commands; the view's model takes the count from the
physics (100.1) only, as a finite non-negative number, and a lockstep flight shows none."""

from __future__ import annotations

from groundstation.mission import load_mission
from slungload import wire
from slungload.wire import mavlink
from web.frame import SceneInfo
from web.state import LiveState


def _feed(state, sysid, comp, name, value):
    tx, rx = mavlink.MAVLink(None), mavlink.MAVLink(None)
    tx.srcSystem, tx.srcComponent = sysid, comp
    state.feed(rx.parse_buffer(wire.named_float(tx, 1.0, name, value).pack(tx))[0])


def test_late_commands_from_the_physics_only():
    state = LiveState(SceneInfo.from_mission(load_mission("paper-obstacles")))
    assert state.snapshot().late_commands is None  # lockstep: the physics sends no count
    _feed(state, wire.SYS_PAYLOAD, wire.COMP_AUTOPILOT, wire.NAME_LATE_COMMANDS, 17.0)
    assert state.snapshot().late_commands == 17
    _feed(state, 3, wire.COMP_ONBOARD, wire.NAME_LATE_COMMANDS, 999.0)  # not the physics
    _feed(state, wire.SYS_PAYLOAD, wire.COMP_AUTOPILOT, wire.NAME_LATE_COMMANDS, float("nan"))
    _feed(state, wire.SYS_PAYLOAD, wire.COMP_AUTOPILOT, wire.NAME_LATE_COMMANDS, -5.0)
    assert state.snapshot().late_commands == 17
