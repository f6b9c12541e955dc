"""Long STATUSTEXTs as MAVLink 2 chunks (an onboard's reasons run past 50 characters): cut by
``chunks``, packed and parsed by pymavlink, joined by ``Reassembly``; a lost chunk loses its
text, never mixes two."""

from __future__ import annotations

import os

os.environ.setdefault("MAVLINK20", "1")
from pymavlink.dialects.v20 import common as mavlink  # noqa: E402

from mavlink_fleet import events  # noqa: E402
from mavlink_fleet.statustext import CHUNK_CHARS, Reassembly, chunks  # noqa: E402

LONG = "stopped: ARM refused (TEMPORARILY_REJECTED): Arm: Leaning"  # 57 characters


def _wire(text: str, text_id: int, system: int = 2) -> list:
    mav = mavlink.MAVLink(None, srcSystem=system, srcComponent=191)
    rx = mavlink.MAVLink(None)
    return [rx.parse_buffer(mav.statustext_encode(4, data, i, seq).pack(mav))[0]
            for i, seq, data in chunks(text, text_id)]


def test_a_long_text_goes_in_chunks_and_comes_back_whole():
    for text in ("short", LONG, "x" * CHUNK_CHARS, "y" * (2 * CHUNK_CHARS), "z" * 149):
        msgs = _wire(text, 7)
        evs = [events.decode(m, 4) for m in msgs]
        assert all(isinstance(e, events.OnboardText) and e.uav == 2 for e in evs)
        joined = Reassembly()
        got = [joined.take(e.uav, e.text_id, e.chunk_seq, e.text) for e in evs]
        assert got[-1] == text and got[:-1] == [None] * (len(got) - 1), (text, got)
        if len(text) > CHUNK_CHARS:
            assert len(msgs) == len(text) // CHUNK_CHARS + 1 and {e.text_id for e in evs} == {7}
        else:
            assert len(msgs) == 1 and evs[0].text_id == 0


def test_a_lost_chunk_loses_its_text_only():
    joined = Reassembly()
    first, second = _wire(LONG, 1), _wire("another reason, and one that runs past fifty characters", 2)
    e = [events.decode(m, 4) for m in first]
    assert joined.take(2, e[1].text_id, e[1].chunk_seq, e[1].text) is None  # chunk 0 lost
    assert len(second) == 2
    for m in second:
        ev = events.decode(m, 4)
        out = joined.take(2, ev.text_id, ev.chunk_seq, ev.text)
    assert out == "another reason, and one that runs past fifty characters"
