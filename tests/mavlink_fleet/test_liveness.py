"""Liveness: a peer is lost once heard and then silent for its time-out, said once; heard again
is said once too; a peer never heard is never lost."""

from __future__ import annotations

from mavlink_fleet.liveness import Liveness, PeerChange


def test_lost_after_its_own_timeout_and_said_once():
    live = Liveness(5.0, {"physics": 3.0})
    live.heard("physics", 0.0)
    live.heard("gcs", 0.0)
    assert live.changes(2.9) == []
    assert live.changes(3.1) == [PeerChange("physics", True, 3.1)]  # its own 3 s
    assert live.changes(4.9) == []  # said once
    assert live.changes(5.2) == [PeerChange("gcs", True, 5.2)]  # the default 5 s
    assert live.lost == {"physics", "gcs"}


def test_heard_again_once_and_lost_again_only_after_a_new_silence():
    live = Liveness(1.0)
    live.heard("onboard 2", 0.0)
    assert [c.lost for c in live.changes(1.5)] == [True]
    live.heard("onboard 2", 2.0)
    assert live.changes(2.5) == [PeerChange("onboard 2", False, 0.0)]
    assert not live.is_lost("onboard 2")
    assert live.changes(2.9) == []
    assert [c.peer for c in live.changes(3.1)] == ["onboard 2"]


def test_a_peer_never_heard_is_never_lost():
    live = Liveness(1.0)
    assert live.changes(100.0) == []
    assert not live.ever_heard("gcs") and live.silent_s("gcs", 100.0) is None
