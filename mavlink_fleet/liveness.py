"""Who is alive: each peer's last sign of life (a HEARTBEAT, or a stream that stands for one)
on the wall clock, and the moments a peer is declared lost or heard again. Free of I/O: the
process passes the clock in."""

from __future__ import annotations

from dataclasses import dataclass


@dataclass(frozen=True)
class PeerChange:
    """A peer was declared lost (``lost``) or was heard again after being lost."""

    peer: str
    lost: bool
    silent_s: float  # how long it had been silent when declared lost (0 when heard again)


class Liveness:
    """Peers by name ("gcs", "physics", "onboard 3"). A peer is lost once it has been heard and
    then stayed silent for its time-out (``timeouts_s`` by name, else ``timeout_s``);
    ``changes(now)`` reports each declaration once."""

    def __init__(self, timeout_s: float, timeouts_s: dict[str, float] | None = None) -> None:
        self.timeout_s = timeout_s
        self.timeouts_s = dict(timeouts_s or {})
        self._last: dict[str, float] = {}
        self._lost: set[str] = set()
        self._pending: list[PeerChange] = []

    def heard(self, peer: str, now_s: float) -> None:
        self._last[peer] = now_s
        if peer in self._lost:
            self._lost.discard(peer)
            self._pending.append(PeerChange(peer, False, 0.0))

    def changes(self, now_s: float) -> list[PeerChange]:
        """The peers declared lost since the last call (and those heard again)."""
        out, self._pending = self._pending, []
        for peer, last in self._last.items():
            if peer not in self._lost and now_s - last > self.timeouts_s.get(peer,
                                                                             self.timeout_s):
                self._lost.add(peer)
                out.append(PeerChange(peer, True, now_s - last))
        return out

    def is_lost(self, peer: str) -> bool:
        return peer in self._lost

    def ever_heard(self, peer: str) -> bool:
        return peer in self._last

    def silent_s(self, peer: str, now_s: float) -> float | None:
        last = self._last.get(peer)
        return None if last is None else now_s - last

    @property
    def heard_count(self) -> int:
        """How many peers have been heard at least once."""
        return len(self._last)

    @property
    def lost(self) -> frozenset[str]:
        return frozenset(self._lost)
