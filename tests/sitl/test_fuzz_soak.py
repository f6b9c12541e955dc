"""The fuzz soak's short version (``slungload soak fuzz --messages 1000000`` is the long one):
valid-CRC random messages at every process through a whole flight, signing off."""

from __future__ import annotations

import math

import numpy as np
import pytest
from sitl_helpers import short_mission_file

from slungload.fuzz_soak import random_message, soak_fuzz

pytestmark = pytest.mark.slow


def test_random_messages_are_valid_mavlink2_of_many_types_and_sources():
    from pymavlink.dialects.v20 import common as mavlink

    rng = np.random.default_rng(1)
    got = [m for m in (random_message(rng) for _ in range(3000)) if m is not None]
    assert len(got) > 2000
    parsed = [mavlink.MAVLink(None).parse_buffer(d)[0] for d in got]
    assert all(m.get_type() != "BAD_DATA" for m in parsed)  # every CRC good
    assert len({m.get_type() for m in parsed}) > 100
    assert len({(m.get_srcSystem(), m.get_srcComponent()) for m in parsed}) > 30


def test_a_flight_under_random_valid_messages_completes_with_no_traceback(tmp_path):
    # x2: the 26.5 s flight in ~13 s of wall time, 1,000 datagrams a second meanwhile
    summary = soak_fuzz(15_000, tmp_path / "soak", rate_hz=1000.0, seed=7,
                        mission=str(short_mission_file(tmp_path)), speed=2.0)
    run = summary["every_run"][0]
    print(f"\nfuzz: {run['sent']} datagrams in run 1; E_mean {run['e_mean_m']} m, E_max "
          f"{run['e_max_m']} m; {summary['passed']}/{summary['runs']} runs passed")
    assert run["sent"] >= 10_000  # the fleet flew while they came
    assert run["tracebacks"] == [] and run["returncode"] == 0 and run["completed"]
    assert math.isfinite(run["e_max_m"]) and run["e_max_m"] < 0.5
