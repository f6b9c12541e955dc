"""A link shaper at the socket layer: loss, latency and jitter on the datagrams a process sends,
for users and tests (``slungload sitl --link-loss PCT --link-latency-ms MS --link-jitter-ms MS
--link-seed N --link-peers all|PAIR[,PAIR]``; every process of the fleet gets the same flags).

Each process shapes what it SENDS (``transport.Link`` hands every datagram to
``LinkShaper.sendto``), so a link shaped at both ends is shaped in both directions. Which
datagrams: those to a peer whose role pairs with the process's own role in ``peers`` ("all":
every datagram; "gcs-onboard": the ground station's to the onboards and the onboards' to the
ground station). A destination's role is told by its address (``PeerRoles``: the peers given
by address, else the fleet's port layout, ``contract.Ports``).

Loss is deterministic per content and attempt, not drawn from a random stream: a datagram is
dropped when a hash of (seed, its content: the first MAVLink packet without its sequence number
and CRC, ``mavlink_content``; how many times this process sent that content before) falls
below the loss fraction. The lockstep clock re-sends a step's state after wall-clock time-outs,
so how many datagrams a process sends, and the sequence numbers in them, depend on the host's
speed; what a state, a motor command or a way-point says does not (it carries the simulation
time). The same seed therefore drops the same of these messages in every lockstep run, and a
re-send of a dropped message (same content, next attempt) gets a fresh decision rather than
being lost forever. (A message the wall clock paces, a HEARTBEAT, gets its n-th decision at its
n-th send, whenever that is.) The destination is not in the hash: the port offset would change
the drops.

Latency and jitter: a kept datagram is sent ``latency_ms`` plus a share of ``jitter_ms``
(uniform in [0, jitter_ms], from the same hash) after it was handed over, by one background
thread per shaper (a heap of due times; with jitter, datagrams may overtake one another as on a
real network). Closing the shaper stops the thread and drops what is still pending.
"""

from __future__ import annotations

import hashlib
import heapq
import socket
import threading
import time
from collections import OrderedDict
from collections.abc import Mapping
from dataclasses import dataclass, field

from common.validation import check_int, check_number

ALL = "all"
ROLES = ("physics", "onboard", "gcs", "web")
# the pairs --link-peers can name (either order): every link the fleet's processes talk over
PAIRS = ("physics-onboard", "gcs-onboard", "physics-gcs", "gcs-web", "physics-web")
OTHER = "other"  # a destination of no known role (a viewer on the forward port, anyone else)
MAX_SEED = 2**32 - 1
_KNOWN_PAIRS = {frozenset(p.split("-")): p for p in PAIRS}


def parse_peers(text: str) -> frozenset[frozenset[str]] | None:
    """The role pairs of a ``--link-peers`` value ("gcs-onboard,physics-onboard"), or None for
    "all"; ValueError naming the flag and what it allows."""
    allowed = f"allowed: {ALL} or a comma-separated list of {', '.join(PAIRS)}"
    if not isinstance(text, str) or not text.strip():
        raise ValueError(f"--link-peers = {text!r} is empty; {allowed}")
    items = [t.strip() for t in text.split(",")]
    if items == [ALL]:
        return None
    pairs = set()
    for item in items:
        pair = frozenset(item.split("-"))
        if item.count("-") != 1 or pair not in _KNOWN_PAIRS:
            raise ValueError(f"--link-peers = {text!r}: {item!r} is not a pair; {allowed}")
        pairs.add(pair)
    return frozenset(pairs)


@dataclass(frozen=True)
class LinkShaping:
    """What the shaper does (the flags of every process, validated; the messages name the
    flag): ``loss_pct`` (--link-loss) the share of shaped datagrams dropped, in [0, 100];
    ``latency_ms`` (--link-latency-ms) the least one-way delay added, >= 0; ``jitter_ms``
    (--link-jitter-ms) a further delay uniform in [0, jitter_ms]; ``seed`` (--link-seed) the
    drops' and delays' seed, in [0, 2^32 - 1]; ``peers`` (--link-peers) which links: "all" or
    pairs of roles ("physics-onboard", "gcs-onboard", ...)."""

    loss_pct: float = 0.0
    latency_ms: float = 0.0
    jitter_ms: float = 0.0
    seed: int = 0
    peers: str = ALL

    def __post_init__(self) -> None:
        set_ = object.__setattr__
        set_(self, "loss_pct", check_number("--link-loss", self.loss_pct, 0.0, 100.0))
        set_(self, "latency_ms", check_number("--link-latency-ms", self.latency_ms, 0.0))
        set_(self, "jitter_ms", check_number("--link-jitter-ms", self.jitter_ms, 0.0))
        set_(self, "seed", check_int("--link-seed", self.seed, 0, MAX_SEED))
        parse_peers(self.peers)

    @property
    def active(self) -> bool:
        """Anything to do: some loss or some delay."""
        return self.loss_pct > 0 or self.latency_ms > 0 or self.jitter_ms > 0

    @property
    def pairs(self) -> frozenset[frozenset[str]] | None:
        """The role pairs shaped, None for every datagram."""
        return parse_peers(self.peers)

    def applies(self, own_role: str, peer_role: str) -> bool:
        """Whether a datagram from a process of ``own_role`` to one of ``peer_role`` is shaped."""
        pairs = self.pairs
        return pairs is None or frozenset((own_role, peer_role)) in pairs

    def describe(self) -> str:
        """As the logs say it: "20 % loss, 100 ms latency (+0-10 ms jitter), seed 0, on
        gcs-onboard links"."""
        text = f"{self.loss_pct:g} % loss, {self.latency_ms:g} ms latency"
        if self.jitter_ms > 0:
            text += f" (+0-{self.jitter_ms:g} ms jitter)"
        where = "every link" if self.pairs is None else f"{self.peers} links"
        return f"{text}, seed {self.seed}, on {where}"


class PeerRoles:
    """The role of a destination address: the peers given by address first, else by port in
    the fleet's layout (``contract.Ports``: physics, gcs, onboard 1..n, web), else "other".
    (By port, so that "localhost" and "127.0.0.1", or a peer on another host of the same
    layout, are the same peer.)"""

    def __init__(self, ports, n_uavs: int, *,
                 known: Mapping[tuple[str, int], str] | None = None) -> None:
        self.known = dict(known or {})
        self.by_port = {ports.physics: "physics", ports.gcs: "gcs", ports.web: "web",
                        **{ports.onboard(i): "onboard" for i in range(1, n_uavs + 1)}}

    def __call__(self, addr: tuple[str, int]) -> str:
        role = self.known.get(addr)
        if role is None:
            role = self.by_port.get(addr[1], OTHER)
        return role


@dataclass
class ShaperStats:
    """What a shaper did: datagrams handed to it for shaped peers (``shaped``), of which
    dropped and delayed, the ones sent unshaped (other peers), and delayed ones still pending
    when it was closed (dropped then). ``by_role``: shaped and dropped per destination role."""

    shaped: int = 0
    dropped: int = 0
    delayed: int = 0
    unshaped: int = 0
    pending_at_close: int = 0
    by_role: dict[str, list[int]] = field(default_factory=dict)  # role -> [shaped, dropped]

    @property
    def loss_fraction(self) -> float:
        return self.dropped / self.shaped if self.shaped else 0.0

    def summary(self) -> str:
        """One line for the logs: "to onboard: 1000 shaped, 201 dropped (20.1 %); ..."."""
        parts = [f"to {role}: {n} shaped, {d} dropped ({100.0 * d / max(1, n):.1f} %)"
                 for role, (n, d) in sorted(self.by_role.items())]
        parts.append(f"{self.delayed} delayed, {self.unshaped} unshaped")
        if self.pending_at_close:
            parts.append(f"{self.pending_at_close} pending at close (dropped)")
        return "; ".join(parts)


# content -> attempts so far, for this many distinct contents (re-sends come within seconds;
# a content seen often, a HEARTBEAT, stays in; the oldest others are forgotten)
_REMEMBERED = 1 << 16


def mavlink_content(data: bytes) -> bytes:
    """What a datagram says, for the drop decision: its first MAVLink packet with the sequence
    byte and the CRC (which covers it) zeroed, and a signature (which holds a timestamp) too;
    the whole datagram if it does not start with a whole MAVLink packet. The first packet only:
    a batch (``Link.queue``) is named by its first message, a step's telemetry by its first
    position at that time, and what the sender appends by the wall clock (the 1 Hz heartbeats
    after a step's telemetry, an MPC step's solve time after its status) does not change the
    decision."""
    n = len(data)
    if n >= 12 and data[0] == 0xFD:  # MAVLink 2: stx len incompat compat seq sys comp id*3
        length = data[1]
        end = 12 + length + (13 if data[2] & 0x01 else 0)
        if end <= n:
            return b"\xfd" + data[1:4] + b"\0" + data[5:10 + length]
    elif n >= 8 and data[0] == 0xFE:  # MAVLink 1: stx len seq sys comp id
        length = data[1]
        if 8 + length <= n:
            return b"\xfe" + data[1:2] + b"\0" + data[3:6 + length]
    return bytes(data)


class LinkShaper:
    """The shaper of one process's ``Link``: ``sendto(sock, data, addr)`` sends, drops or
    delays one datagram (see the module docstring); ``close()`` stops the delay thread. Its
    decisions depend only on the config, the content and the attempt (``decide``)."""

    def __init__(self, shaping: LinkShaping, *, role: str,
                 peer_roles=lambda addr: OTHER) -> None:
        if role not in ROLES:
            raise ValueError(f"role = {role!r} is not one of {', '.join(ROLES)}")
        self.shaping = shaping
        self.role = role
        self.peer_roles = peer_roles
        self.stats = ShaperStats()
        self._loss = shaping.loss_pct / 100.0
        self._latency_s = shaping.latency_ms * 1e-3
        self._jitter_s = shaping.jitter_ms * 1e-3
        self._key = shaping.seed.to_bytes(8, "little")
        self._attempts: OrderedDict[bytes, int] = OrderedDict()
        self._shaped_addr: dict[tuple[str, int], str | None] = {}  # addr -> role if shaped
        self._lock = threading.Lock()
        self._wake = threading.Condition(self._lock)
        self._heap: list[tuple[float, int, socket.socket, bytes, tuple[str, int]]] = []
        self._order = 0
        self._thread: threading.Thread | None = None
        self._closed = False

    # -- the decision ----------------------------------------------------------------------
    def decide(self, data: bytes) -> tuple[bool, float]:
        """(dropped, delay in s) for this datagram, counting it as one more attempt of its
        content."""
        content = hashlib.blake2b(mavlink_content(data), digest_size=16).digest()
        attempts = self._attempts
        n = attempts.pop(content, 0)
        attempts[content] = n + 1
        if len(attempts) > _REMEMBERED:
            attempts.popitem(last=False)
        h = hashlib.blake2b(content + n.to_bytes(8, "little"), digest_size=16,
                            key=self._key).digest()
        u_loss = int.from_bytes(h[:8], "little") / 2.0**64
        if u_loss < self._loss:
            return True, 0.0
        u_jitter = int.from_bytes(h[8:], "little") / 2.0**64
        return False, self._latency_s + u_jitter * self._jitter_s

    def _role_if_shaped(self, addr: tuple[str, int]) -> str | None:
        try:
            return self._shaped_addr[addr]
        except KeyError:
            role = self.peer_roles(addr)
            shaped = self.shaping.active and self.shaping.applies(self.role, role)
            self._shaped_addr[addr] = role if shaped else None
            return self._shaped_addr[addr]

    # -- the socket ------------------------------------------------------------------------
    def sendto(self, sock: socket.socket, data: bytes, addr: tuple[str, int]) -> bool:
        """Send, drop or delay ``data`` to ``addr``; False only if the socket refused it at
        once (as ``Link._sendto``). A dropped or delayed datagram is, to the caller, sent."""
        role = self._role_if_shaped(addr)
        if role is None:
            self.stats.unshaped += 1
            return _send(sock, data, addr)
        with self._lock:
            dropped, delay_s = self.decide(data)
            st = self.stats
            st.shaped += 1
            per_role = st.by_role.setdefault(role, [0, 0])
            per_role[0] += 1
            if dropped:
                st.dropped += 1
                per_role[1] += 1
                return True
            if delay_s <= 0.0:
                return _send(sock, data, addr)
            if self._closed:
                st.pending_at_close += 1
                return True
            st.delayed += 1
            self._order += 1
            heapq.heappush(self._heap, (time.monotonic() + delay_s, self._order, sock, data,
                                        addr))
            if self._thread is None:
                self._thread = threading.Thread(target=self._run, name="link-shaper",
                                                daemon=True)
                self._thread.start()
            elif self._heap[0][1] == self._order:  # the new one is due first: re-arm
                self._wake.notify()
        return True

    def _run(self) -> None:
        heap = self._heap
        while True:
            with self._wake:
                while True:
                    if self._closed:
                        return
                    if heap:
                        wait_s = heap[0][0] - time.monotonic()
                        if wait_s <= 0:
                            break
                        self._wake.wait(wait_s)
                    else:
                        self._wake.wait()
                _, _, sock, data, addr = heapq.heappop(heap)
            _send(sock, data, addr)  # outside the lock: the senders never wait for it

    def close(self) -> None:
        """Stop the delay thread; what is still pending is dropped (counted)."""
        with self._wake:
            self._closed = True
            self.stats.pending_at_close += len(self._heap)
            self._heap.clear()
            self._wake.notify()
        if self._thread is not None and self._thread is not threading.current_thread():
            self._thread.join()


def _send(sock: socket.socket, data: bytes, addr: tuple[str, int]) -> bool:
    try:
        sock.sendto(data, addr)
    except OSError:  # peer gone (ICMP unreachable), socket closed: UDP keeps no state
        return False
    return True
