"""The README's layout table names every module of every package, and nothing that is not there."""

from __future__ import annotations

import re
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
PACKAGES = ("common", "mavlink_fleet", "vehicle_sim", "onboard", "groundstation", "slungload",
            "web")


def _table() -> dict[str, set[str]]:
    """package -> the backticked names in its row of the README's layout table."""
    rows = {}
    for line in (ROOT / "README.md").read_text().splitlines():
        m = re.match(r"^\| `(\w+)/` \| (.*) \|$", line)
        if m:
            rows[m.group(1)] = set(re.findall(r"`([\w/]+?)/?`", m.group(2)))
    return rows


def _modules(package: str, sub: str = "") -> set[str]:
    """Modules (without .py) and sub-packages (and their modules) of a package."""
    base = ROOT / package / sub
    out = set()
    for p in base.iterdir():
        if p.suffix == ".py" and p.stem != "__init__":
            out.add(p.stem)
        elif p.is_dir() and (p / "__init__.py").is_file():
            out.add(p.name)
            out |= _modules(package, f"{sub}{p.name}/")
        elif p.is_dir() and not p.name.startswith((".", "_")):
            out.add(p.name)  # data folders: missions/, grids/
    return out


def test_every_package_has_a_row_and_every_module_is_named():
    table = _table()
    assert set(table) == set(PACKAGES)
    for package in PACKAGES:
        modules = _modules(package)
        missing = modules - table[package]
        assert not missing, f"README layout: {package}/ does not name {sorted(missing)}"
        # lower-case names are modules; `Link`, `World` are classes named in passing
        stale = {n for n in table[package] if n.islower() and n not in modules}
        assert not stale, f"README layout: {package}/ names {sorted(stale)}, not in the tree"
