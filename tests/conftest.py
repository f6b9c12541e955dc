"""Shared by every test directory. The suite runs on two workers (pytest-xdist, ``-n 2``,
scripts/test.sh): each looks for free fleet port offsets in a range of its own
(``transport.default_offset_range``, inherited by every process a test launches), so that two
workers' fleets never overlap between one picking its ports and binding them; and the slow
tests (SITL fleets, browsers) are handed out first, so that the short ones fill the gaps at the
end instead of one worker finishing a long fleet alone."""

from __future__ import annotations

import os

from mavlink_fleet import transport

OFFSET_RANGE_STRIDE = 2000  # > the span of one fleet's ports (14550 .. 14800 + 64)


def pytest_configure(config) -> None:  # noqa: ARG001
    worker = os.environ.get("PYTEST_XDIST_WORKER", "")
    if worker.startswith("gw") and worker[2:].isdigit() and transport.OFFSETS_ENV not in os.environ:
        k = int(worker[2:])
        lo = 100 + OFFSET_RANGE_STRIDE * k
        os.environ[transport.OFFSETS_ENV] = f"{lo}-{lo + 300}"


def pytest_collection_modifyitems(config, items) -> None:  # noqa: ARG001
    items.sort(key=lambda item: item.get_closest_marker("slow") is None)  # stable: slow first
