"""MAVLink 2 packing and parsing of the messages every simulation step carries, by precompiled
structs: the same bytes as pymavlink's, 2-7x faster in a tight loop and 1.5-4x with cold caches
(``slungload bench codec`` prints both).

In lockstep SITL each 10 ms step is a round trip physics -> M onboards -> physics plus the
ground station's telemetry, all Python processes on a few cores; pymavlink spends ~10 us to
encode or decode one message (its generic parser, a message object with per-field setup), a
large part of a step's CPU. The layouts are not written here: each message's struct format,
field order and CRC extra are read from pymavlink's generated dialect, so the two cannot drift
apart (tests/sitl/test_mavlink_codec.py checks every byte against pymavlink, both ways).

Frame (MAVLink 2, unsigned): 0xFD, payload length, incompat flags 0, compat flags 0, seq, system,
component, message id (24 bit LE), payload with trailing zero bytes trimmed, CRC-16/MCRF4XX over
everything after the magic byte plus the message's CRC extra. A well-formed MAVLink 2 frame of
another message is handed to pymavlink on its own; anything else in a datagram (MAVLink 1,
signing, a bad CRC, a truncated frame, a frame pymavlink refuses) makes ``parse_datagram``
return None, and the caller uses pymavlink for that datagram: the fast path only ever decodes
what it fully understands.
"""

from __future__ import annotations

import operator
import re
import struct

# the MAVLink 2 dialect itself (mavlink_fleet.contract, which imports this module, uses the same one)
from pymavlink.dialects.v20 import common as mavlink

try:  # pymavlink uses the same C CRC when it is installed (a dependency of ours)
    from fastcrc import crc16 as _crc16

    _mcrf4xx = _crc16.mcrf4xx
except ImportError:  # pragma: no cover - fastcrc is a declared dependency
    from pymavlink.generator.mavcrc import x25crc_slow

    def _mcrf4xx(data: bytes, crc: int = 0xFFFF) -> int:
        c = x25crc_slow()
        c.crc = crc
        c.accumulate(data)
        return c.crc

MAGIC_V2 = 0xFD
HEADER = struct.Struct("<BBBBBBBHB")  # magic, len, incompat, compat, seq, sys, comp, id lo, id hi
HEADER_LEN = HEADER.size  # 10
CRC = struct.Struct("<H")

FAST_MESSAGES = ("ODOMETRY", "HIL_ACTUATOR_CONTROLS", "LOCAL_POSITION_NED",
                 "ATTITUDE_QUATERNION", "NAMED_VALUE_FLOAT",
                 # a vehicle's frequent reports to ground stations (mavlink_fleet.vehicle_report)
                 "GLOBAL_POSITION_INT", "ATTITUDE", "GPS_RAW_INT", "VFR_HUD")


class Layout:
    """One message type's wire layout, read from pymavlink's generated class ``cls``."""

    def __init__(self, cls) -> None:
        self.cls = cls
        self.name: str = cls.msgname
        self.msg_id: int = cls.id
        self.crc_extra: int = cls.crc_extra
        self.struct = struct.Struct(cls.unpacker.format)
        self.fieldnames: list[str] = list(cls.fieldnames)  # the XML (encode argument) order
        ordered = list(cls.ordered_fieldnames)  # the wire order (by type size)
        tokens = re.findall(r"(\d*)([a-zA-Z?])", cls.unpacker.format.lstrip("<"))
        if len(tokens) != len(ordered):
            raise ValueError(f"{self.name}: cannot map {cls.unpacker.format} to {ordered}")
        counts = [1 if code == "s" or not n else int(n) for n, code in tokens]
        self.is_char = {name: code == "s" for name, (_, code) in zip(ordered, tokens, strict=True)}
        # wire position of each value: (field index in fieldnames, count: 1 = scalar, n = list)
        self.wire_plan = [(self.fieldnames.index(name), c) for name, c in zip(ordered, counts, strict=True)]
        starts, pos = [], 0
        for c in counts:
            starts.append(pos)
            pos += c
        # per field in fieldnames order: (name, first value, count, is a char array)
        self.read_plan = [(name, starts[ordered.index(name)], counts[ordered.index(name)],
                           self.is_char[name]) for name in self.fieldnames]
        self._ordered, self._counts, self._starts = ordered, counts, starts
        # no arrays: the wire order is a reordering of the arguments, done by one itemgetter
        self._reorder = (operator.itemgetter(*[i for i, _ in self.wire_plan])
                         if all(c == 1 for c in counts) and len(counts) > 1 else None)
        self._extra = bytes((self.crc_extra,))
        self.id_bytes = (self.msg_id & 0xFFFF, self.msg_id >> 16)
        self.received_class = _received_class(self)

    def span(self, first: str, last: str) -> slice:
        """The slice of a received message's ``wire_values`` from field ``first`` to field
        ``last`` (both included), fields in wire order: for reading a run of numbers at once."""
        i, j = self._ordered.index(first), self._ordered.index(last)
        if j < i or any(self.is_char[name] for name in self._ordered[i:j + 1]):
            raise ValueError(f"{self.name}: {first}..{last} is not a run of numbers on the wire")
        return slice(self._starts[i], self._starts[j] + self._counts[j])

    def payload(self, values) -> bytes:
        """The payload of ``values`` (in fieldnames order), trailing zero bytes trimmed as
        MAVLink 2 sends it (at least one byte kept)."""
        if self._reorder is not None:
            flat = self._reorder(values)
        else:
            flat = []
            for i, c in self.wire_plan:
                if c == 1:
                    flat.append(values[i])
                else:
                    flat.extend(values[i])
        body = self.struct.pack(*flat)
        end = len(body.rstrip(b"\x00"))
        return body[:max(end, 1)]

    def frame(self, values, seq: int, system: int, component: int) -> bytes:
        body = self.payload(values)
        lo, hi = self.id_bytes
        head = HEADER.pack(MAGIC_V2, len(body), 0, 0, seq, system, component, lo, hi)
        return b"".join((head, body, CRC.pack(self.crc(head[1:], body))))

    def crc(self, header_tail: bytes, body: bytes) -> int:
        """CRC-16/MCRF4XX of the header after the magic byte, the payload and the CRC extra."""
        return _mcrf4xx(self._extra, _mcrf4xx(body, _mcrf4xx(header_tail)))


class _Received:
    """A parsed message: its fields as attributes (arrays as lists, char arrays as str, as
    pymavlink gives them), read from the unpacked values only when asked (a receiver reads a
    few fields of each), and the pymavlink accessors our receivers use."""

    __slots__ = ("_values", "_system", "_component", "_seq", "_buf")
    _type = ""
    _fieldnames: tuple[str, ...] = ()

    def get_type(self) -> str:
        return self._type

    def get_srcSystem(self) -> int:  # noqa: N802 - pymavlink's name
        return self._system

    def get_srcComponent(self) -> int:  # noqa: N802 - pymavlink's name
        return self._component

    def get_seq(self) -> int:
        return self._seq

    def get_msgbuf(self) -> bytes:
        return self._buf

    @property
    def wire_values(self) -> tuple:
        """Every number of the payload, arrays flattened, in wire order (``Layout.span``)."""
        return self._values

    def get_fieldnames(self) -> list[str]:
        return list(self._fieldnames)

    def __repr__(self) -> str:
        fields = ", ".join(f"{name}={getattr(self, name)!r}" for name in self._fieldnames)
        return f"{self._type} {{{fields}}}"


def _field(start: int, count: int, is_char: bool) -> property:
    if count != 1:
        return property(lambda self: list(self._values[start:start + count]))
    if is_char:
        return property(lambda self: self._values[start].split(b"\x00", 1)[0]
                        .decode("ascii", "replace"))
    return property(lambda self: self._values[start])


def _received_class(layout: Layout) -> type:
    fields = {name: _field(start, count, is_char)
              for name, start, count, is_char in layout.read_plan}
    return type(f"Received_{layout.name}", (_Received,),
                {"__slots__": (), "_type": layout.name,
                 "_fieldnames": tuple(layout.fieldnames), **fields})


LAYOUTS: dict[str, Layout] = {
    name: Layout(getattr(mavlink, f"MAVLink_{name.lower()}_message")) for name in FAST_MESSAGES}
_BY_ID: dict[int, Layout] = {lay.msg_id: lay for lay in LAYOUTS.values()}


class Outgoing:
    """A message to send, packed at ``pack(mav)`` with the link's source ids and sequence
    number, as a pymavlink message object would be (``Link.send``/``queue`` call that)."""

    __slots__ = ("layout", "values")

    def __init__(self, name: str, *values) -> None:
        self.layout = LAYOUTS[name]
        self.values = values

    def pack(self, mav) -> bytes:
        if mav.signing.sign_outgoing:  # signed links: pymavlink's own encoder signs
            return self.layout.cls(*self.values).pack(mav)
        return self.layout.frame(self.values, mav.seq, mav.srcSystem, mav.srcComponent)


def parse_datagram(data: bytes) -> list | None:
    """Every message of a datagram made only of unsigned MAVLink 2 frames with good CRCs: those
    of FAST_MESSAGES unpacked here, any other one by pymavlink alone (a vehicle's reports ride
    in its step's telemetry datagram: one of them sent all 40-odd frames of a 16-UAV step to
    pymavlink). None when anything in it is otherwise (the caller then uses pymavlink on the
    whole datagram, robustly)."""
    out = []
    pos, n = 0, len(data)
    while pos < n:
        if n - pos < HEADER_LEN + 2 or data[pos] != MAGIC_V2 or data[pos + 2] or data[pos + 3]:
            return None
        plen = data[pos + 1]
        end = pos + HEADER_LEN + plen + 2
        if end > n:
            return None
        lay = _BY_ID.get(data[pos + 7] | data[pos + 8] << 8 | data[pos + 9] << 16)
        if lay is None:  # another message: pymavlink, on this frame only
            try:
                one = mavlink.MAVLink(None).parse_buffer(data[pos:end])
            except mavlink.MAVError:
                return None
            if not one or len(one) != 1 or one[0].get_type() == "BAD_DATA":
                return None
            out.append(one[0])
            pos = end
            continue
        frame = data[pos:end]
        body = frame[HEADER_LEN:HEADER_LEN + plen]
        if CRC.unpack_from(frame, HEADER_LEN + plen)[0] != lay.crc(frame[1:HEADER_LEN], body):
            return None
        size = lay.struct.size
        if plen < size:  # MAVLink 2 trims trailing zeros: put them back
            body += bytes(size - plen)
        msg = lay.received_class.__new__(lay.received_class)
        msg._values = lay.struct.unpack_from(body)
        msg._system, msg._component, msg._seq = frame[5], frame[6], frame[4]
        msg._buf = frame
        out.append(msg)
        pos = end
    return out
