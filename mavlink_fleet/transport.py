"""The UDP transport of the MAVLink contract: ``Link`` (a socket with a MAVLink packer and a
per-datagram parser, batching a step's packets in one datagram), the .tlog writer, and the
boot beacon (HEARTBEAT MAV_STATE_BOOT while a process compiles)."""

from __future__ import annotations

import os
import select
import socket
import struct
import threading
import time

from mavlink_fleet.codec import parse_datagram
from mavlink_fleet.contract import HOST, heartbeat, mavlink
from mavlink_fleet.link_shaper import LinkShaper
from mavlink_fleet.signing import Signing


class TlogWriter:
    """A .tlog (pymavlink's format: 8-byte big-endian wall time in microseconds, then the raw
    packet) of everything a link sends and receives.

    Buffered, and flushed to the file every ``flush_every_s`` of wall time by a background
    thread and on ``close``: a process killed at any moment (``kill -9``) loses at most the
    last ``flush_every_s``. The default, 0.02 s, is well under 1 s of simulated time even in
    lockstep as fast as the host allows (10-17x here: 0.34 s at most; with 0.05 s a 20-run
    kill soak lost up to 0.56 s). Each record is one write to the buffer, so a flush never
    splits one."""

    def __init__(self, path: str, *, flush_every_s: float = 0.02) -> None:
        if not flush_every_s > 0:
            raise ValueError(f"flush_every_s = {flush_every_s} must be > 0")
        self._f = open(path, "ab", buffering=1 << 16)  # noqa: SIM115
        self.flush_every_s = flush_every_s
        self._stop = threading.Event()
        self._flusher = threading.Thread(target=self._flush_loop, name="tlog-flush",
                                         daemon=True)
        self._flusher.start()

    def _flush_loop(self) -> None:
        while not self._stop.wait(self.flush_every_s):
            try:
                self._f.flush()  # the buffered file holds its own lock against write()
            except ValueError:  # closed meanwhile
                return

    def write(self, packet: bytes) -> None:
        self._f.write(struct.pack(">Q", int(time.time() * 1e6)) + packet)

    def flush(self) -> None:
        self._f.flush()

    def close(self) -> None:
        self._stop.set()
        if self._flusher.is_alive() and self._flusher is not threading.current_thread():
            self._flusher.join()
        self._f.close()


TLOG = "tlog"  # the .tlog's own stream (``Link.log_sent``): a receiver of all sent
MAX_DATAGRAM_BYTES = 1472  # an Ethernet frame's UDP payload: batches never fragment


class Link:
    """A UDP socket with a MAVLink codec: ``send`` packs as (src_system, src_component);
    ``queue`` packs likewise but holds the packet until ``flush``, which sends each address's
    packets concatenated in as few datagrams as fit (a MAVLink stream may share a datagram, as
    autopilots' UDP links do; every MAVLink parser reads it as a byte stream): one system call
    and one wake-up of the receiver per step instead of one per message. ``poll`` returns every
    message waiting, with the address and the datagram it came in. No blocking reads in control
    loops: ``poll(timeout_s)`` waits at most that long for the first datagram. With a
    ``shaper`` (``mavlink_fleet.link_shaper``) every datagram it sends goes through the shaper,
    which may drop or delay it (what the .tlog and ``sent`` count is what was handed over)."""

    def __init__(self, port: int, *, src_system: int, src_component: int, host: str = HOST,
                 tlog: TlogWriter | None = None, shaper: LinkShaper | None = None,
                 signing: Signing | None = None) -> None:
        self.sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        self.sock.setsockopt(socket.SOL_SOCKET, socket.SO_RCVBUF, 1 << 21)
        self.sock.bind((host, port))
        self.sock.setblocking(False)
        self.port = self.sock.getsockname()[1]
        self.mav = mavlink.MAVLink(None, srcSystem=src_system, srcComponent=src_component)
        self.tlog = tlog
        self.shaper = shaper  # loss and delay on what it sends (mavlink_fleet.link_shaper)
        # MAVLink 2 signing (mavlink_fleet.signing): every frame sent signed, every frame
        # taken in verified first; None: an unsigned link
        self.signing = signing
        self._pending: dict[tuple[str, int], bytearray] = {}
        self._seq: dict[tuple, int] = {}  # (system, component, peer) -> next sequence number
        self.sent = 0
        self.received = 0
        self.bad = 0

    def pack(self, msg, addr: tuple[str, int] | str, *, sign: bool = True) -> bytes:
        """``msg`` (a pymavlink message or an ``Outgoing``) as bytes from the current source
        (``mav.srcSystem``, ``mav.srcComponent``) with that source's next sequence number
        towards ``addr``: as MAVLink numbers packets per link (a channel of the C library has
        its own counter), each receiver sees its own stream counted 0, 1, 2, ... without gaps
        (one link may speak for several systems, the physics for every vehicle, to several
        peers). ``addr`` may also name a stream that is no peer (``TLOG``)."""
        mav = self.mav
        stream = (mav.srcSystem, mav.srcComponent, addr)
        mav.seq = self._seq.get(stream, 0)
        data = msg.pack(mav)
        self._seq[stream] = (mav.seq + 1) & 0xFF
        if sign and self.signing is not None:
            data = self.signing.sign(data)
        return data

    def log_sent(self, msg) -> None:
        """``msg``, sent (to one peer or several), once in the .tlog on a stream of its own:
        the log reads as one more receiver of everything this process sends, gap-free per
        source (``mavloss.py`` counts 0 % for it), and each message is in it once, however many
        peers it went to. Unsigned, as the frames it logs on receipt (verified, then stripped)."""
        if self.tlog is not None:
            self.tlog.write(self.pack(msg, TLOG, sign=False))

    def send(self, msg, addr: tuple[str, int], *, log: bool = True) -> bytes:
        """``msg`` to ``addr`` on its stream; with ``log`` in the .tlog (``log_sent``)."""
        data = self.pack(msg, addr)
        self.send_raw(data, addr)
        if log:
            self.log_sent(msg)
        return data

    def send_all(self, msg, addrs) -> None:
        """``msg`` to each of ``addrs``, each on its own stream; in the .tlog once."""
        for addr in addrs:
            self.send(msg, addr, log=False)
        self.log_sent(msg)

    def queue(self, msg, addr: tuple[str, int]) -> None:
        """Pack ``msg`` now (with the current source ids) and send it at the next ``flush``."""
        data = self.pack(msg, addr)
        self.log_sent(msg)
        buf = self._pending.setdefault(addr, bytearray())
        if len(buf) + len(data) > MAX_DATAGRAM_BYTES:
            self._sendto(bytes(buf), addr)
            buf.clear()
        buf += data
        self.sent += 1

    def flush(self) -> None:
        for addr, buf in self._pending.items():
            if buf:
                self._sendto(bytes(buf), addr)
                buf.clear()

    def _sendto(self, data: bytes, addr: tuple[str, int]) -> bool:
        if self.shaper is not None:  # the one way out of every datagram: send, drop or delay
            return self.shaper.sendto(self.sock, data, addr)
        try:
            self.sock.sendto(data, addr)
        except OSError:  # peer gone (ICMP unreachable); UDP keeps no state, nothing to undo
            return False
        return True

    def send_raw(self, data: bytes, addr: tuple[str, int]) -> None:
        """Send bytes as they are (one datagram), not logged: either this link's own frames
        (``send`` logs the message) or another's, forwarded (logged when they came in)."""
        if self._sendto(data, addr):
            self.sent += 1

    def poll(self, timeout_s: float = 0.0) -> list[tuple[object, tuple[str, int], bytes]]:
        out = []
        if timeout_s > 0:
            ready, _, _ = select.select([self.sock], [], [], timeout_s)
            if not ready:
                return out
        while True:
            try:
                data, addr = self.sock.recvfrom(65536)
            except (BlockingIOError, InterruptedError):
                break
            except OSError:
                continue
            raw = data  # as it came (forwarded as it came)
            if self.signing is not None:
                data = self.signing.verify_all(data)  # the verified frames, unsigned
                if not data:
                    continue
            msgs = parse_datagram(data)  # a step's messages, fast; anything else: pymavlink
            if msgs is None:
                # a parser of its own for each datagram: one never continues another, and a
                # truncated or corrupt one must not swallow the start of the next
                rx = mavlink.MAVLink(None)
                rx.robust_parsing = True
                try:
                    msgs = rx.parse_buffer(data) or []
                except mavlink.MAVError:
                    self.bad += 1
                    continue
            for m in msgs:
                if m.get_type() == "BAD_DATA":
                    self.bad += 1
                    continue
                self.received += 1
                if self.tlog is not None:  # one packet per record, as .tlog readers expect
                    self.tlog.write(m.get_msgbuf())
                out.append((m, addr, raw))
        return out

    def close(self) -> None:
        if self.shaper is not None:  # its thread sends on the socket: stopped first
            self.shaper.close()
        self.sock.close()
        if self.tlog is not None:
            self.tlog.close()


class BootBeacon:
    """HEARTBEAT with MAV_STATE_BOOT at 1 Hz from a background thread while the process
    compiles (``with BootBeacon(link, addr, ...): warm_up()``), so that its peers know it is
    alive and not yet ready. The link must not be used by anything else meanwhile."""

    def __init__(self, link: Link, addr: tuple[str, int] | None, *, mav_type: int,
                 autopilot: int, src_system: int, src_component: int,
                 period_s: float = 1.0) -> None:
        self.link, self.addr = link, addr
        self._msg = (mav_type, autopilot)
        self._src = (src_system, src_component)
        self.period_s = period_s
        self._stop = threading.Event()
        self._thread = threading.Thread(target=self._run, name="boot-beacon", daemon=True)

    def _beat(self) -> None:
        link = self.link
        link.mav.srcSystem, link.mav.srcComponent = self._src
        link.send(heartbeat(link.mav, *self._msg, state=mavlink.MAV_STATE_BOOT), self.addr)

    def _run(self) -> None:
        while True:
            self._beat()
            if self._stop.wait(self.period_s):
                return

    def __enter__(self) -> BootBeacon:
        if self.addr is not None:
            self._thread.start()
        return self

    def __exit__(self, *exc) -> None:
        self._stop.set()
        if self._thread.is_alive():
            self._thread.join()


OFFSETS_ENV = "SLUNGLOAD_PORT_OFFSETS"  # "LO-HI": where free_port_offset looks by default


def default_offset_range() -> tuple[int, int]:
    """[lo, hi) of the port offsets ``free_port_offset`` tries by default: 100-400, or what
    $SLUNGLOAD_PORT_OFFSETS says ("LO-HI"): callers that run fleets side by side (parallel
    test workers, two users of one host) give each its own range, so that two fleets never
    pick ports that overlap between the pick and the bind."""
    text = os.environ.get(OFFSETS_ENV, "").strip()
    if not text:
        return 100, 400
    try:
        lo, hi = (int(x) for x in text.split("-"))
    except ValueError:
        lo = hi = -1
    if not 0 <= lo < hi:
        raise ValueError(f"${OFFSETS_ENV} = {text!r}: give LO-HI, two port offsets, "
                         "0 <= LO < HI")
    return lo, hi


def free_port_offset(n_uavs: int, lo: int | None = None, hi: int | None = None, *,
                     seed: int | None = None, host: str = HOST) -> int:
    """A ``--port-offset`` in [lo, hi) (default ``default_offset_range()``) whose every UDP
    port of a fleet of ``n_uavs`` (``Ports.all``) can be bound on ``host`` right now, tried in
    a random order (two callers at once rarely pick the same one); RuntimeError if there is
    none. For a second fleet on a host, and for tests on a shared machine."""
    import random

    from mavlink_fleet.contract import Ports

    if lo is None or hi is None:
        lo, hi = default_offset_range()
    offsets = list(range(lo, hi))
    random.Random(seed).shuffle(offsets)
    for off in offsets:
        socks = []
        try:
            for port in Ports.shifted(off).all(n_uavs):
                sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
                socks.append(sock)
                sock.bind((host, port))
            return off
        except OSError:
            continue
        finally:
            for sock in socks:
                sock.close()
    raise RuntimeError(f"no free port offset in [{lo}, {hi}) for {n_uavs} UAVs")

