"""Press task rules that need no simulator: the contact search bound, the settle timer."""

from __future__ import annotations

from wheelarm.task import (
    LOST_MAP_RESET_S,
    OBLIQUE_READINGS,
    SETTLE_RESET,
    SETTLED_M,
    SETTLED_RAD,
    STUCK_WINDOW,
    FrozenReading,
    LostMapCheck,
    SettleTimer,
    TiltedMapCheck,
)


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
    far = 1.1 * SETTLE_RESET * SETTLED_M
    assert not timer.update(0.95, far, 0.01)  # far out of the band: the clock restarts
    assert not timer.update(1.5, 0.001, 0.01)
    assert not timer.update(2.4, 0.001, None)
    assert not timer.update(2.5, 0.001, 0.01)
    assert timer.update(3.5, 0.001, 0.01)


def test_a_jittering_error_settles_by_its_medians_and_a_steady_offset_does_not() -> None:
    # Every other sample just outside the band, as a noisy panel normal makes the axis error.
    jitter = SettleTimer()
    settled = [
        jitter.update(0.1 * i, 0.0015, SETTLED_RAD * (1.2 if i % 2 else 0.6)) for i in range(15)
    ]
    assert not any(settled[:10]) and settled[-1]
    offset = SettleTimer()  # near the band all along, but never inside it
    assert not any(offset.update(0.1 * i, 1.3 * SETTLED_M, 0.01) for i in range(30))


def test_a_map_whose_panel_makes_every_echo_oblique_is_called_tilted() -> None:
    verdicts: dict[str, int] = {"incidence": 5, "accepted": 1}
    check = TiltedMapCheck(verdicts)
    assert not check.update(map_good=False)
    assert not check.update(map_good=True), "the count starts when the map turns good"
    verdicts["incidence"] += OBLIQUE_READINGS - 1
    assert not check.update(map_good=True)
    verdicts["incidence"] += 1
    verdicts["accepted"] += OBLIQUE_READINGS // 4 + 1  # over a quarter taken: it may be right
    assert not check.update(map_good=True)
    verdicts["accepted"] -= 2
    assert check.update(map_good=True)
    assert not check.update(map_good=True), "a new count after each verdict"


def test_a_map_that_takes_the_sonar_readings_is_not_tilted() -> None:
    verdicts: dict[str, int] = {}
    check = TiltedMapCheck(verdicts)
    check.update(map_good=True)
    verdicts.update(incidence=OBLIQUE_READINGS * 2, accepted=OBLIQUE_READINGS)
    assert not check.update(map_good=True)


def test_a_map_lost_for_a_second_without_a_break_is_replaced() -> None:
    check = LostMapCheck()
    assert not check.update(True, 10.0)
    assert not check.update(True, 10.0 + 0.9 * LOST_MAP_RESET_S)
    assert not check.update(False, 10.95)  # it found itself: the wait starts again
    assert not check.update(True, 11.0)
    assert check.update(True, 11.0 + LOST_MAP_RESET_S)
    assert not check.update(True, 11.0 + LOST_MAP_RESET_S + 0.1)  # a new map gets its own time
