"""Texts longer than one STATUSTEXT (50 characters), as MAVLink 2 carries them: chunks of 50
sharing one ``id`` (not 0), numbered by ``chunk_seq``, the last one shorter than 50 (an empty
one when the text fills its chunks). ``chunks`` cuts, ``Reassembly`` joins. No I/O."""

from __future__ import annotations

from dataclasses import dataclass, field

CHUNK_CHARS = 50
MAX_CHUNKS = 20  # a text of more than 1000 characters is cut there
MAX_OPEN = 16  # texts being reassembled at once; the oldest is dropped past that


def chunks(text: str, text_id: int) -> list[tuple[int, int, bytes]]:
    """(id, chunk_seq, bytes) of each STATUSTEXT carrying ``text``: one with id 0 when it fits,
    else chunks with ``text_id`` (1..65535)."""
    data = text.encode()[:CHUNK_CHARS * MAX_CHUNKS]
    if len(data) <= CHUNK_CHARS:
        return [(0, 0, data)]
    out = [(text_id, k, data[i:i + CHUNK_CHARS])
           for k, i in enumerate(range(0, len(data), CHUNK_CHARS))]
    if len(out[-1][2]) == CHUNK_CHARS:  # the end said by a shorter chunk
        out.append((text_id, len(out), b""))
    return out


@dataclass
class Reassembly:
    """Joins the chunks of each source's texts; a chunk lost leaves its text out (a later
    chunk of another text, or the next text with the same id, starts again)."""

    _open: dict[tuple[object, int], list[str]] = field(default_factory=dict)

    def take(self, source: object, text_id: int, chunk_seq: int, piece: str) -> str | None:
        """A STATUSTEXT's text (``piece``) from ``source``: the whole text once complete, else
        None."""
        if text_id == 0:
            return piece
        key = (source, text_id)
        parts = self._open.get(key)
        if chunk_seq == 0:
            parts = self._open[key] = []
            while len(self._open) > MAX_OPEN:
                self._open.pop(next(iter(self._open)))
        if parts is None or chunk_seq != len(parts) or chunk_seq >= MAX_CHUNKS:
            self._open.pop(key, None)  # a chunk missing: this text is lost
            return None
        parts.append(piece)
        if len(piece.encode()) < CHUNK_CHARS:
            return "".join(self._open.pop(key))
        return None
