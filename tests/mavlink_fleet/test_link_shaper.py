"""The link shaper (mavlink_fleet.link_shaper) on real UDP sockets on 127.0.0.1 with real MAVLink
2 bytes: the loss it is asked for, the same drops for the same seed and content whatever the
sequence numbers, a fresh decision for a re-sent message, the latency as a lower bound, the
peers it applies to, and bad flag values refused naming the flag and its range."""

from __future__ import annotations

import math
import os
import statistics
import threading
import time

import pytest

os.environ.setdefault("MAVLINK20", "1")

from waiting import wait_until  # noqa: E402

from mavlink_fleet import contract, transport  # noqa: E402
from mavlink_fleet.link_shaper import (  # noqa: E402
    LinkShaper,
    LinkShaping,
    PeerRoles,
    mavlink_content,
)
from slungload.cli import main  # noqa: E402

DRAIN_S = 60.0  # a generous deadline for loopback datagrams to arrive on a busy host


def _binomial_bound(n: int, p: float, sigmas: float = 5.0) -> float:
    """|count - n p| stays below this but with probability ~1e-6 (5 standard deviations)."""
    return sigmas * math.sqrt(n * p * (1.0 - p))


def _message(link: transport.Link, k: int):
    """The k-th test message: distinct content for each k (its value and time)."""
    return link.mav.named_value_float_encode(k, b"k", float(k))


class _Pair:
    """A shaped sender and a receiver Link on 127.0.0.1 (ports chosen by the system)."""

    def __init__(self, shaping: LinkShaping, role: str = "gcs", peer_role: str = "onboard"):
        self.rx = transport.Link(0, src_system=1, src_component=contract.COMP_ONBOARD)
        self.addr = (contract.HOST, self.rx.port)
        self.shaper = LinkShaper(shaping, role=role, peer_roles=lambda addr: peer_role)
        self.tx = transport.Link(0, src_system=contract.SYS_GCS,
                                 src_component=contract.COMP_GCS, shaper=self.shaper)
        self.got: list[int] = []  # the received NAMED_VALUE_FLOATs' values, in order
        self.n_received = 0  # every message received

    def drain(self) -> list[int]:
        """Receive until every datagram the shaper kept has come."""
        kept = self.shaper.stats.shaped - self.shaper.stats.dropped

        def enough():
            for m, _, _ in self.rx.poll(0.01):
                self.n_received += 1
                if m.get_type() == "NAMED_VALUE_FLOAT":
                    self.got.append(round(m.value))
            return self.n_received >= kept

        wait_until(enough, DRAIN_S, lambda: f"{self.n_received} of {kept} datagrams came",
                   poll_s=0.0)
        return self.got

    def close(self) -> None:
        self.tx.close()
        self.rx.close()


def _send_all(shaping: LinkShaping, values, *, interleave: int = 0, batch: int = 200) -> list[int]:
    """Send a NAMED_VALUE_FLOAT per value to one peer (and, with ``interleave`` > 0, a
    HEARTBEAT after every interleave-th, which shifts the sequence numbers of what follows);
    the values that arrived, in order."""
    pair = _Pair(shaping)
    try:
        for n, k in enumerate(values, 1):
            pair.tx.send(_message(pair.tx, k), pair.addr)
            if interleave and n % interleave == 0:
                pair.tx.send(contract.heartbeat(pair.tx.mav, contract.mavlink.MAV_TYPE_GCS,
                                                contract.mavlink.MAV_AUTOPILOT_INVALID),
                             pair.addr)
            if n % batch == 0:  # drain as we go: never more than a batch in the socket buffer
                pair.drain()
        return pair.drain()
    finally:
        pair.close()


def test_the_loss_fraction_over_10000_datagrams_is_the_one_asked():
    n, loss = 10_000, 0.20
    got = _send_all(LinkShaping(loss_pct=100 * loss, seed=7), range(n))
    dropped = n - len(got)
    print(f"{dropped} of {n} datagrams dropped ({100.0 * dropped / n:.2f} %, asked 20 %)")
    assert abs(dropped - n * loss) <= _binomial_bound(n, loss)
    assert len(set(got)) == len(got)  # none came twice
    assert got == sorted(got)  # no delay asked: none overtook another


@pytest.mark.parametrize("loss_pct", [0.0, 5.0, 50.0, 100.0])
def test_the_loss_fraction_at_other_rates(loss_pct):
    link = transport.Link(0, src_system=1, src_component=1)
    try:
        shaper = LinkShaper(LinkShaping(loss_pct=loss_pct), role="gcs")
        n = 10_000
        dropped = sum(shaper.decide(_message(link, k).pack(link.mav))[0] for k in range(n))
    finally:
        link.close()
    p = loss_pct / 100.0
    assert abs(dropped - n * p) <= _binomial_bound(n, p)  # exact at 0 and 100 %


def test_the_same_seed_drops_the_same_messages_whatever_their_sequence_numbers():
    n = 2000
    shaping = LinkShaping(loss_pct=30, seed=3)
    first = _send_all(shaping, range(n))
    again = _send_all(shaping, range(n))
    # the same messages with other sequence numbers (a HEARTBEAT between every 7th and the
    # next, as re-sends and other traffic shift them in a flight)
    shifted = _send_all(shaping, range(n), interleave=7)
    assert first == again
    assert first == shifted
    other_seed = _send_all(LinkShaping(loss_pct=30, seed=4), range(n))
    assert other_seed != first
    print(f"seed 3 kept {len(first)}, seed 4 kept {len(other_seed)}, "
          f"{len(set(first) & set(other_seed))} in common")


def test_the_content_is_the_first_packet_without_its_sequence_number_and_crc():
    mav = contract.mavlink.MAVLink(None, srcSystem=5, srcComponent=191)
    first = mav.named_value_float_encode(10, b"a", 1.5)
    rest = [mav.heartbeat_encode(18, 8, 0, 0, 3), mav.command_ack_encode(400, 0, 0, 0, 255, 190)]
    packed = []
    for seq in (0, 17, 255):
        mav.seq = seq
        packed.append(first.pack(mav))
        packed.append(b"".join(m.pack(mav) for m in [first, *rest]))  # a batch (Link.queue)
    assert len(set(packed)) == 6  # the bytes differ (sequence numbers, CRCs, what follows)
    assert len({mavlink_content(p) for p in packed}) == 1  # what they say first does not
    # the value, the time, the name and the source are what a packet says
    mav.seq = 0
    said = {mavlink_content(m.pack(mav)) for m in (
        first, mav.named_value_float_encode(10, b"a", 1.25),
        mav.named_value_float_encode(11, b"a", 1.5), mav.named_value_float_encode(10, b"b", 1.5))}
    mav.srcSystem = 6
    said.add(mavlink_content(first.pack(mav)))
    assert len(said) == 5
    assert mavlink_content(b"not mavlink") == b"not mavlink"
    assert mavlink_content(packed[0][:-3]) == packed[0][:-3]  # not a whole packet: as it is


def test_a_re_sent_identical_datagram_gets_a_fresh_decision():
    """The same bytes sent again and again: about the loss asked is dropped, not all or none
    (a message dropped once would otherwise be dropped at every re-send, forever)."""
    n, loss = 2000, 0.25
    pair = _Pair(LinkShaping(loss_pct=100 * loss, seed=11))
    try:
        data = _message(pair.tx, 42).pack(pair.tx.mav)
        for j in range(n):
            pair.tx.send_raw(data, pair.addr)
            if (j + 1) % 200 == 0:
                pair.drain()
        dropped = n - len(pair.drain())
    finally:
        pair.close()
    print(f"the same datagram {n} times: {dropped} dropped")
    assert abs(dropped - n * loss) <= _binomial_bound(n, loss)
    # and the sequence of decisions is the same for the same seed
    a = LinkShaper(LinkShaping(loss_pct=25, seed=11), role="gcs")
    b = LinkShaper(LinkShaping(loss_pct=25, seed=11), role="gcs")
    assert [a.decide(data) for _ in range(100)] == [b.decide(data) for _ in range(100)]


class _Receiver(threading.Thread):
    """Receives on a Link and notes each message's arrival time (time.monotonic)."""

    def __init__(self, link: transport.Link) -> None:
        super().__init__(daemon=True)
        self.link = link
        self.arrived: dict[int, float] = {}
        self.order: list[int] = []
        self.stop = threading.Event()

    def run(self) -> None:
        while not self.stop.is_set():
            for m, _, _ in self.link.poll(0.05):
                now = time.monotonic()
                if m.get_type() == "NAMED_VALUE_FLOAT":
                    self.arrived[round(m.value)] = now
                    self.order.append(round(m.value))


def _delays(shaping: LinkShaping, n: int = 200, every_s: float = 0.002):
    """Send n messages, ``every_s`` apart; (their one-way delays in s, the arrival order)."""
    pair = _Pair(shaping)
    rx = _Receiver(pair.rx)
    rx.start()
    sent = {}
    try:
        for k in range(n):
            sent[k] = time.monotonic()
            pair.tx.send(_message(pair.tx, k), pair.addr)
            time.sleep(every_s)  # a sender's pace, not a wait on a result
        wait_until(lambda: len(rx.arrived) >= n, DRAIN_S,
                   lambda: f"{len(rx.arrived)} of {n} delayed datagrams came")
        assert pair.shaper.stats.delayed == n
    finally:
        rx.stop.set()
        rx.join()
        pair.close()
    return [rx.arrived[k] - sent[k] for k in range(n)], rx.order


def test_latency_delays_every_datagram_by_at_least_the_latency():
    delays, order = _delays(LinkShaping(latency_ms=100))
    median = statistics.median(delays)
    print(f"latency 100 ms: min {min(delays) * 1e3:.1f} ms, median {median * 1e3:.1f} ms, "
          f"max {max(delays) * 1e3:.1f} ms")
    assert min(delays) >= 0.100
    assert median < 0.100 + 0.5  # a sanity bound only: a busy host may be late, never early
    assert order == sorted(order)  # the same delay for all: the order is kept


def test_jitter_spreads_the_delays_above_the_latency_and_may_reorder():
    delays, order = _delays(LinkShaping(latency_ms=50, jitter_ms=40, seed=2))
    median = statistics.median(delays)
    overtaken = sum(1 for a, b in zip(order, order[1:], strict=False) if b < a)
    print(f"latency 50 ms + jitter 0-40 ms: min {min(delays) * 1e3:.1f} ms, median "
          f"{median * 1e3:.1f} ms, max {max(delays) * 1e3:.1f} ms, {overtaken} overtaken")
    assert min(delays) >= 0.050
    assert max(delays) - min(delays) >= 0.010  # spread (the jitter draws span 0-40 ms)
    assert median < 0.050 + 0.040 + 0.5
    assert overtaken > 0  # 2 ms apart with 0-40 ms of jitter: some overtake


def test_closing_the_link_drops_what_is_pending():
    pair = _Pair(LinkShaping(latency_ms=60_000))
    for k in range(50):
        pair.tx.send(_message(pair.tx, k), pair.addr)
    pair.tx.close()  # stops the shaper's thread first
    assert pair.shaper.stats.pending_at_close == 50
    assert pair.shaper._thread is not None and not pair.shaper._thread.is_alive()
    assert pair.rx.poll(0.2) == []
    pair.rx.close()


def test_the_peers_decide_which_datagrams_are_shaped():
    ports = contract.Ports.shifted(0)
    roles = PeerRoles(ports, 4, known={("10.0.0.9", 5000): "gcs"})
    assert roles((contract.HOST, ports.physics)) == "physics"
    assert roles(("localhost", ports.onboard(3))) == "onboard"
    assert roles(("10.0.0.9", 5000)) == "gcs"
    assert roles((contract.HOST, ports.gcs_forward)) == "other"
    only = LinkShaping(loss_pct=100, peers="gcs-onboard")
    sock = transport.Link(0, src_system=1, src_component=contract.COMP_ONBOARD)
    try:
        shaper = LinkShaper(only, role="onboard", peer_roles=roles)
        data = _message(sock, 1).pack(sock.mav)
        shaper.sendto(sock.sock, data, (contract.HOST, ports.gcs))  # dropped (100 %)
        shaper.sendto(sock.sock, data, (contract.HOST, ports.physics))  # not shaped
        assert shaper.stats.by_role == {"gcs": [1, 1]} and shaper.stats.unshaped == 1
    finally:
        sock.close()
    assert only.applies("gcs", "onboard") and only.applies("onboard", "gcs")
    assert not only.applies("physics", "onboard") and not only.applies("gcs", "web")
    both = LinkShaping(loss_pct=1, peers="onboard-physics,gcs-onboard")
    assert both.applies("onboard", "physics") and both.applies("onboard", "gcs")
    assert not both.applies("gcs", "physics")
    assert LinkShaping(loss_pct=1).applies("gcs", "other")  # "all": every datagram


@pytest.mark.parametrize(("field", "value", "message"), [
    ("loss_pct", 120.0, "--link-loss = 120.0 is out of range [0, 100]"),
    ("loss_pct", -1.0, "--link-loss = -1.0 is out of range [0, 100]"),
    ("loss_pct", math.nan, "--link-loss = nan is not finite; allowed range [0, 100]"),
    ("latency_ms", -5.0, "--link-latency-ms = -5.0 is out of range [0, inf)"),
    ("jitter_ms", math.inf, "--link-jitter-ms = inf is not finite; allowed range [0, inf)"),
    ("seed", -1, "--link-seed = -1 is out of range [0, 4294967295]"),
    ("seed", 1.5, "--link-seed = 1.5 is not an integer in [0, 4294967295]"),
    ("peers", "gcs-physic", "--link-peers = 'gcs-physic': 'gcs-physic' is not a pair; "
                            "allowed: all or a comma-separated list of physics-onboard"),
    ("peers", "", "--link-peers = '' is empty"),
])
def test_a_bad_value_is_refused_naming_the_flag_and_its_range(field, value, message):
    with pytest.raises(ValueError) as err:
        LinkShaping(**{field: value})
    assert message in str(err.value)


@pytest.mark.parametrize(("argv", "message"), [
    (["--link-loss", "150"], "--link-loss = 150.0 is out of range [0, 100]"),
    (["--link-latency-ms", "-1"], "--link-latency-ms = -1.0 is out of range [0, inf)"),
    (["--link-peers", "web-onboard"], "--link-peers = 'web-onboard'"),
    (["--link-seed", "-2"], "--link-seed = -2 is out of range [0, 4294967295]"),
])
def test_slungload_sitl_refuses_a_bad_flag_before_starting_anything(argv, message, capsys,
                                                                    tmp_path):
    code = main(["sitl", "--no-web", "--out", str(tmp_path / "run"), *argv])
    assert code == 2
    assert message in capsys.readouterr().err
    assert not (tmp_path / "run").exists()  # nothing started, nothing written
