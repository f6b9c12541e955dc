"""MAVLink 2 signing on a pymavlink connection (``mavutil.mavlink_connection``): the onboard's
link to a real autopilot, serial, UDP or TCP alike.

ArduPilot and PX4 take signed MAVLink 2 once a key is set on them (ArduPilot: MAVProxy's
``signing setup PASSPHRASE`` stores SHA-256(PASSPHRASE); PX4: the key in its signing file) and
then sign what they send. Both directions go through ``mavlink_fleet.signing.Signing``, not
pymavlink's own signing, because pymavlink stores a new stream's timestamp before it checks
the signature (one forged frame stamped in the future then makes every real one look replayed).

- out: every frame pymavlink writes (``conn.mav.send``, ``*_send``) is signed on its way to the
  wire (the connection packs MAVLink 2; MAVLINK20=1 before pymavlink is imported);
- in: pymavlink parses the byte stream (frames may span reads on a serial line) without a key,
  and ``recv_msg()`` hands on only the messages whose whole frame, signature included
  (``msg.get_msgbuf()``), verifies; the others are dropped and counted in ``signing.stats``.
"""

from __future__ import annotations

from mavlink_fleet.signing import IFLAG_SIGNED, MAGIC_V2, Signing


class _SigningWriter:
    """Stands in for pymavlink's ``MAVLink.file``: signs each packed frame, then writes it."""

    def __init__(self, file, signing: Signing) -> None:
        self._file = file
        self._signing = signing

    def write(self, buf: bytes) -> None:
        self._file.write(self._signing.sign_all(bytes(buf)))

    def __getattr__(self, name: str):
        return getattr(self._file, name)


class SignedConnection:
    """A pymavlink connection with every frame out signed and every frame in verified."""

    def __init__(self, conn, signing: Signing) -> None:
        self.conn = conn
        self.signing = signing
        self.mav = conn.mav
        self.mav.file = _SigningWriter(conn.mav.file, signing)

    @property
    def fd(self):
        return self.conn.fd

    def recv_msg(self):
        """The next verified message, or None when nothing (more) is waiting."""
        while (msg := self.conn.recv_msg()) is not None:
            if msg.get_type() == "BAD_DATA":
                continue  # pymavlink's garbage report (a bad CRC, a torn frame)
            frame = bytes(msg.get_msgbuf())
            if not frame or frame[0] != MAGIC_V2 or not frame[2] & IFLAG_SIGNED:
                self.signing.stats.unsigned += 1  # MAVLink 1 included
                continue
            if self.signing.verify_all(frame):
                return msg
        return None

    def close(self) -> None:
        self.conn.close()
