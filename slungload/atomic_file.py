"""Files of a run folder that are complete or absent, never truncated: each is written to a
temporary name in the same folder and renamed onto its own (``os.replace``, atomic on one file
system), so a process killed while writing leaves at most a temporary file (``TEMP_MARK`` in its
name), never half a ``metrics.json``.

This guards against a killed process, not against a power cut (no fsync)."""

from __future__ import annotations

import os
from collections.abc import Iterator
from contextlib import contextmanager
from pathlib import Path

TEMP_MARK = ".tmp-"  # in every temporary name: ".metrics.tmp-1234.json"


def is_temporary(path: Path) -> bool:
    """A temporary file of ``replacing`` (left behind by a process killed while writing)."""
    return Path(path).name.startswith(".") and TEMP_MARK in Path(path).name


@contextmanager
def replacing(path: Path) -> Iterator[Path]:
    """A temporary path beside ``path`` with the same suffix (``np.savez`` and ``savefig`` go by
    it) to write to; renamed onto ``path`` when the block ends, removed if it raises."""
    path = Path(path)
    tmp = path.with_name(f".{path.stem}{TEMP_MARK}{os.getpid()}{path.suffix}")
    try:
        yield tmp
        os.replace(tmp, path)
    finally:
        try:
            tmp.unlink()
        except FileNotFoundError:
            pass


def write_text(path: Path, text: str) -> Path:
    with replacing(path) as tmp:
        tmp.write_text(text)
    return Path(path)


def write_bytes(path: Path, data: bytes) -> Path:
    with replacing(path) as tmp:
        tmp.write_bytes(data)
    return Path(path)
