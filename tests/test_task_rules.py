"""Press task rules that need no simulator: the contact search bound, the settle timer."""

from __future__ import annotations

from wheelarm.task import SETTLED_M, STUCK_WINDOW, FrozenReading, SettleTimer


def test_a_loaded_reading_frozen_bit_for_bit_is_stuck() -> None:
    frozen = FrozenReading()
    assert not any(frozen.update(0.31) for _ in range(STUCK_WINDOW - 1))
    assert frozen.update(0.31)
    noisy = FrozenReading()
    assert not any(noisy.update(0.31 + 1e-4 * (i % 2)) for i in range(3 * STUCK_WINDOW))
    unloaded = FrozenReading()  # an unloaded FSR reads exactly zero: that alone is no fault
    assert not any(unloaded.update(0.0) for _ in range(3 * STUCK_WINDOW))


def test_the_approach_counts_as_settled_after_a_second_inside_the_band() -> None:
    timer = SettleTimer()
    assert not timer.update(0.0, 0.0015, 0.01)
    assert not timer.update(0.9, 0.0015, 0.01)
    assert not timer.update(0.95, 2 * SETTLED_M, 0.01)  # out of the band: the clock restarts
    assert not timer.update(1.5, 0.001, 0.01)
    assert not timer.update(2.4, 0.001, None)
    assert not timer.update(2.5, 0.001, 0.01)
    assert timer.update(3.5, 0.001, 0.01)
