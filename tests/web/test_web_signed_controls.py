"""The web view's controls on a signed fleet: what it sends the physics is signed with the
fleet's key (the launcher gives the view the key), so a signed physics takes it; without the
key the physics drops it."""

from __future__ import annotations

import time

from mavlink_fleet import contract, signing, transport
from slungload.mission import load_mission
from web.frame import SceneInfo
from web.listener import Listener
from web.state import LiveState

KEY = bytes(range(32))
WAIT_S = 60.0


def _controls_reach(view_key: bytes | None) -> tuple[list, signing.SigningStats]:
    physics = transport.Link(0, src_system=contract.SYS_PAYLOAD, src_component=1,
                             signing=signing.Signing(KEY, contract.LINK_ID_PHYSICS))
    state = LiveState(SceneInfo.from_mission(load_mission("paper-obstacles")))
    view = Listener(state, ("127.0.0.1", 0), ("127.0.0.1", physics.port),
                    signing=None if view_key is None else signing.Signing(view_key,
                                                                          contract.LINK_ID_WEB))
    view.start()
    try:
        view.set_turbulence(7.5)
        got = []
        deadline = time.monotonic() + WAIT_S
        stats = physics.signing.stats
        while not got and stats.refused == 0 and time.monotonic() < deadline:
            got += [m for m, _, _ in physics.poll(0.05) if m.get_type() == "PARAM_SET"]
        return got, stats
    finally:
        view.stop()
        physics.close()


def test_a_signed_view_sets_the_wind_of_a_signed_physics():
    got, stats = _controls_reach(KEY)
    assert [(m.get_srcSystem(), m.get_srcComponent(), round(m.param_value, 3)) for m in got] \
        == [(contract.SYS_GCS, contract.COMP_WEB, 7.5)]
    assert stats.verified >= 1 and stats.refused == 0


def test_a_view_without_the_key_is_not_heard():
    got, stats = _controls_reach(None)
    assert got == [] and stats.unsigned >= 1
