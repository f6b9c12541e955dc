"""MAVLink 2 message signing: every frame a process sends signed, every frame it takes in
verified first (a frame that fails is dropped and counted, and moves no state).

The wire format (MAVLink 2 "Message signing"): incompat flag 0x01 set in the header (the CRC
covers it), then after the CRC 13 bytes: link id (1), timestamp (6, little-endian, units of
10 us since 2015-01-01 00:00 UTC), signature (6): the first 6 bytes of
SHA-256(secret key (32) + header + payload + CRC + link id + timestamp). The key of a
passphrase is SHA-256(passphrase), as MAVProxy's ``signing setup PASSPHRASE``.

Replay: a stream is (link id, system, component); a frame is taken only with a timestamp
above the newest one taken on its stream (a process's own streams count as heard up to the
newest frame it signed: its own frames sent back to it are replays), and a stream never heard
before only with a timestamp at most a minute behind this process's own clock (the newest of the wall clock and
every timestamp verified). The order matters (pymavlink 2.4 stores a stream's timestamp
before it checks the signature, so one forged frame stamped in the future made every real one
look old): here the signature is checked first, and only a verified frame moves a timestamp.

Frames are handed on unsigned (the flag cleared, the CRC made again, the 13 bytes dropped):
the parsers after this (``mavlink_fleet.codec``, pymavlink) see what an unsigned link carries.
No sockets, no I/O.
"""

from __future__ import annotations

import hashlib
import os
import secrets
import struct
import time
from dataclasses import dataclass, field
from pathlib import Path

from mavlink_fleet.codec import _mcrf4xx
from mavlink_fleet.contract import mavlink

MAGIC_V2 = 0xFD
IFLAG_SIGNED = 0x01
SIGNATURE_LEN = 13  # link id, timestamp (6), signature (6)
HEADER_LEN = 10
EPOCH_2015_UNIX_S = 1420070400.0
NEW_STREAM_BEHIND = 60 * 100_000  # a new stream may be a minute behind (10 us units)
KEY_LEN = 32
_CRC_EXTRA = {msg_id: cls.crc_extra for msg_id, cls in mavlink.mavlink_map.items()}


def key_from_passphrase(passphrase: str) -> bytes:
    """The 32-byte key of a passphrase: SHA-256 of its UTF-8 bytes (MAVProxy's rule)."""
    if not passphrase:
        raise ValueError("signing passphrase: must not be empty")
    return hashlib.sha256(passphrase.encode("utf-8")).digest()


def new_key() -> bytes:
    return secrets.token_bytes(KEY_LEN)


def write_key(path: Path, key: bytes) -> Path:
    """The key as 64 hex digits and a newline, in a file only its owner may read (0600)."""
    path = Path(path)
    fd = os.open(path, os.O_WRONLY | os.O_CREAT | os.O_TRUNC, 0o600)
    with os.fdopen(fd, "w") as f:
        f.write(key.hex() + "\n")
    os.chmod(path, 0o600)  # an existing file keeps its mode through O_CREAT
    return path


def read_key(path: Path) -> bytes:
    """A key file written by ``write_key`` (``slungload keygen``): 64 hex digits."""
    text = Path(path).read_text().strip()
    try:
        key = bytes.fromhex(text)
    except ValueError:
        key = b""
    if len(key) != KEY_LEN:
        raise ValueError(f"signing key {path}: must hold {2 * KEY_LEN} hex digits (a 32-byte key, "
                         f"as `slungload keygen` writes), found {len(text)} characters")
    return key


def _now_ts() -> int:
    return int((time.time() - EPOCH_2015_UNIX_S) * 100_000)


def _crc(frame_without_crc: bytes, msg_id: int) -> int | None:
    extra = _CRC_EXTRA.get(msg_id)
    if extra is None:
        return None
    return _mcrf4xx(bytes((extra,)), _mcrf4xx(frame_without_crc[1:]))


@dataclass
class SigningStats:
    signed: int = 0  # frames sent signed
    verified: int = 0  # frames taken in with a good signature
    unsigned: int = 0  # refused: unsigned (or MAVLink 1, or not a MAVLink 2 frame at all)
    bad_signature: int = 0  # refused: a signature that is not the key's
    replayed: int = 0  # refused: a timestamp not above its stream's newest (or a new stream
    # more than a minute behind)

    @property
    def refused(self) -> int:
        return self.unsigned + self.bad_signature + self.replayed

    def summary(self) -> str:
        return (f"signing: {self.signed} frames signed, {self.verified} verified; refused "
                f"{self.unsigned} unsigned, {self.bad_signature} with a bad signature, "
                f"{self.replayed} replayed")


@dataclass
class Signing:
    """One process's signing: its key and link id, its outgoing timestamp, the streams heard."""

    key: bytes
    link_id: int = 0
    stats: SigningStats = field(default_factory=SigningStats)
    _timestamp: int = 0
    _streams: dict = field(default_factory=dict)  # (link id, system, component) -> newest ts

    def __post_init__(self) -> None:
        if len(self.key) != KEY_LEN:
            raise ValueError(f"signing key: must be {KEY_LEN} bytes, got {len(self.key)}")
        if not 0 <= self.link_id <= 255:
            raise ValueError(f"signing link_id = {self.link_id}: must be in 0..255")

    # -- out -----------------------------------------------------------------------------------
    def sign(self, frame: bytes) -> bytes:
        """An unsigned MAVLink 2 frame (one message) as a signed one."""
        if frame[0] != MAGIC_V2 or frame[2] & IFLAG_SIGNED:
            raise ValueError("sign: not an unsigned MAVLink 2 frame")
        plen = frame[1]
        msg_id = frame[7] | frame[8] << 8 | frame[9] << 16
        head = bytearray(frame[:HEADER_LEN + plen])
        head[2] |= IFLAG_SIGNED
        crc = _crc(bytes(head), msg_id)
        if crc is None:
            raise ValueError(f"sign: message id {msg_id} is not in the dialect")
        self._timestamp = max(self._timestamp + 1, _now_ts())
        # our own stream is one we have "heard" up to now: a frame of ours sent back to us
        # (reflected by a forward, replayed) is refused as replayed, not taken as a new stream
        self._streams[(self.link_id, frame[5], frame[6])] = self._timestamp
        tail = bytes((self.link_id,)) + self._timestamp.to_bytes(6, "little")
        body = bytes(head) + struct.pack("<H", crc) + tail
        self.stats.signed += 1
        return body + hashlib.sha256(self.key + body).digest()[:6]

    def sign_all(self, data: bytes) -> bytes:
        """Every frame of a datagram of unsigned MAVLink 2 frames, signed."""
        out, pos = [], 0
        while pos < len(data):
            end = pos + HEADER_LEN + data[pos + 1] + 2
            out.append(self.sign(data[pos:end]))
            pos = end
        return b"".join(out)

    # -- in ------------------------------------------------------------------------------------
    def verify_all(self, data: bytes) -> bytes:
        """The frames of a datagram that are signed with the key and new on their stream, each
        as an unsigned frame, concatenated (b"" when none); the rest counted and dropped.
        Anything that is not a whole MAVLink 2 frame ends the datagram (counted unsigned)."""
        out, pos, n = [], 0, len(data)
        while pos < n:
            if n - pos < HEADER_LEN + 2 or data[pos] != MAGIC_V2:
                self.stats.unsigned += 1
                break
            plen, flags = data[pos + 1], data[pos + 2]
            end = pos + HEADER_LEN + plen + 2
            if not flags & IFLAG_SIGNED:
                self.stats.unsigned += 1
                pos = end
                continue
            end += SIGNATURE_LEN
            if end > n:
                self.stats.unsigned += 1  # truncated
                break
            frame = data[pos:end]
            pos = end
            unsigned = self._verify(frame, plen)
            if unsigned is not None:
                out.append(unsigned)
        return b"".join(out)

    def _verify(self, frame: bytes, plen: int) -> bytes | None:
        if hashlib.sha256(self.key + frame[:-6]).digest()[:6] != frame[-6:]:
            self.stats.bad_signature += 1
            return None
        link_id, system, component = frame[-13], frame[5], frame[6]
        ts = int.from_bytes(frame[-12:-6], "little")
        stream = (link_id, system, component)
        newest = self._streams.get(stream)
        if newest is not None:
            if ts <= newest:
                self.stats.replayed += 1
                return None
        elif ts + NEW_STREAM_BEHIND < max(self._timestamp, _now_ts()):
            self.stats.replayed += 1
            return None
        # verified: only now does the frame move a timestamp
        self._streams[stream] = ts
        self._timestamp = max(self._timestamp, ts)
        self.stats.verified += 1
        head = bytearray(frame[:HEADER_LEN + plen])
        head[2] &= ~IFLAG_SIGNED & 0xFF
        crc = _crc(bytes(head), frame[7] | frame[8] << 8 | frame[9] << 16)
        if crc is None:  # signed by a key holder, but not our dialect: nothing to hand on
            return None
        return bytes(head) + struct.pack("<H", crc)
