"""Writing TOML (tomllib only reads it): one value (``toml_value``) and a whole document from the
dict tomllib.loads would give for it (``dump_toml``). The mission files and the sweep's mission
documents are written by these two."""

from __future__ import annotations

import datetime as _dt
import math
import re
from typing import Any

import numpy as np

_BARE_KEY = re.compile(r"^[A-Za-z0-9_-]+$")


_ESCAPES = {'"': '\\"', "\\": "\\\\", "\b": "\\b", "\t": "\\t", "\n": "\\n", "\f": "\\f",
            "\r": "\\r"}


def _toml_str(s: str) -> str:
    """A TOML basic string (control characters and DEL escaped)."""
    return '"' + "".join(_ESCAPES.get(ch) or (f"\\u{ord(ch):04x}" if ord(ch) < 0x20 or ch == "\x7f"
                                              else ch) for ch in s) + '"'


def _toml_key(key: str) -> str:
    return key if _BARE_KEY.match(key) else _toml_str(key)


def toml_value(v: Any) -> str:
    """One TOML value: bools, integers and floats (numpy's too; nan, inf), strings, dates,
    arrays (lists, tuples, numpy arrays), inline tables; TypeError for anything else."""
    if isinstance(v, (bool, np.bool_)):
        return "true" if v else "false"
    if isinstance(v, (int, np.integer)):
        return str(int(v))
    if isinstance(v, (float, np.floating)):
        v = float(v)
        if math.isnan(v):
            return "nan"
        if math.isinf(v):
            return "inf" if v > 0 else "-inf"
        return repr(v)
    if isinstance(v, str):
        return _toml_str(v)
    if isinstance(v, (_dt.datetime, _dt.date, _dt.time)):
        return v.isoformat()
    if isinstance(v, np.ndarray):
        v = v.tolist()
    if isinstance(v, (list, tuple)):
        return "[" + ", ".join(toml_value(x) for x in v) + "]"
    if isinstance(v, dict):
        return "{" + ", ".join(f"{_toml_key(k)} = {toml_value(x)}" for k, x in v.items()) + "}"
    raise TypeError(f"cannot write {v!r} ({type(v).__name__}) to TOML")


def _is_table_array(v: Any) -> bool:
    return isinstance(v, list) and bool(v) and all(isinstance(x, dict) for x in v)


def dump_toml(doc: dict) -> str:
    """A TOML document from the dict that tomllib.loads would give for it."""
    lines: list[str] = []

    def emit(table: dict, prefix: list[str]) -> None:
        for k, v in table.items():
            if not isinstance(v, dict) and not _is_table_array(v):
                lines.append(f"{_toml_key(k)} = {toml_value(v)}")
        for k, v in table.items():
            name = ".".join(_toml_key(p) for p in [*prefix, k])
            if isinstance(v, dict):
                lines.extend(["", f"[{name}]"])
                emit(v, [*prefix, k])
            elif _is_table_array(v):
                for item in v:
                    lines.extend(["", f"[[{name}]]"])
                    emit(item, [*prefix, k])

    emit(doc, [])
    return "\n".join(lines) + "\n"
