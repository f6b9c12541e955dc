"""An autopilot's boot clock on the mission clock (``onboard.autopilot_clock``): SYSTEM_TIME
samples with millisecond rounding, a stray stamp, a GPS time step and a reboot."""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import given
from hypothesis import strategies as st

from onboard.autopilot_clock import BootClock

EPOCH = 1.7e9  # the mission clock's 0, unix s
BOOTED = -600.0  # the autopilot booted 10 min before the mission clock's 0


def _sample(boot_s: float, offset_s: float = BOOTED) -> tuple[float, float, float]:
    """(its GPS time, its time since boot rounded to the ms as time_boot_ms is, the epoch)."""
    return EPOCH + boot_s + offset_s, round(boot_s * 1e3) * 1e-3, EPOCH


def test_the_offset_is_the_boot_on_the_mission_clock_to_the_millisecond():
    clock = BootClock()
    rng = np.random.default_rng(3)
    changes = [clock.take(*_sample(b)) for b in np.cumsum(rng.uniform(0.9, 1.1, 40))]
    assert changes[0].why == "first" and not any(changes[1:])  # one line, not forty
    assert clock.offset_s == pytest.approx(BOOTED, abs=1e-3)


@given(st.floats(-5.0, 5.0).filter(lambda x: abs(x) > 0.06), st.integers(0, 8))
def test_one_stray_stamp_moves_nothing(stray_s, at):
    clock = BootClock()
    for k in range(12):
        clock.take(*_sample(100.0 + k, BOOTED + (stray_s if k == at + 1 else 0.0)))
    assert clock.offset_s == pytest.approx(BOOTED, abs=1e-3) and clock.rejected == 1


def test_a_gps_time_step_is_taken_once_three_samples_agree():
    clock = BootClock()
    for k in range(10):
        clock.take(*_sample(100.0 + k))
    step = [clock.take(*_sample(110.0 + k, BOOTED + 0.3)) for k in range(3)]
    assert step[:2] == [None, None] and step[2].why == "step"
    assert step[2].before_s == pytest.approx(BOOTED, abs=1e-3)
    assert clock.offset_s == pytest.approx(BOOTED + 0.3, abs=1e-3)
    # two strays that disagree with each other are no step
    clock.take(*_sample(120.0, BOOTED + 1.0))
    clock.take(*_sample(121.0, BOOTED - 1.0))
    clock.take(*_sample(122.0, BOOTED + 0.3))
    assert clock.offset_s == pytest.approx(BOOTED + 0.3, abs=1e-3)


def test_a_reboot_voids_the_old_samples_at_once():
    clock = BootClock()
    for k in range(10):
        clock.take(*_sample(3000.0 + k))
    change = clock.take(*_sample(2.0, BOOTED + 3010.0))  # booted again 3,008 s later
    assert change.why == "reboot" and clock.offset_s == pytest.approx(BOOTED + 3010.0, abs=1e-3)


def test_bad_parameters_are_refused():
    with pytest.raises(ValueError, match="window"):
        BootClock(window=0)
