"""StageBudget: a busy computer gets a longer approach, within what a user would wait."""

from __future__ import annotations

import pytest

from wheelarm.stage_budget import MIN_SHARE, NOMINAL_TARGET_FPS, StageBudget, pace_share


def test_the_pace_is_the_slower_of_the_vision_and_the_control_loop() -> None:
    assert pace_share(None, None, 50.0) == 1.0
    assert pace_share(2 * NOMINAL_TARGET_FPS, 50.0, 50.0) == 1.0
    assert pace_share(NOMINAL_TARGET_FPS / 2, 50.0, 50.0) == pytest.approx(0.5)
    assert pace_share(NOMINAL_TARGET_FPS, 20.0, 50.0) == pytest.approx(0.4)
    assert pace_share(0.0, 0.0, 50.0) == MIN_SHARE


def test_a_stage_at_half_pace_gets_twice_the_time_and_says_it_is_busy() -> None:
    budget = StageBudget(limit_s=10.0, max_s=90.0, started_s=100.0)
    for tick in range(1, 100):
        budget.tick(100.0 + tick * 0.5, 0.5)
        if budget.expired(100.0 + tick * 0.5):
            break
    assert budget.elapsed_s(100.0 + tick * 0.5) == pytest.approx(20.5)
    assert budget.busy


def test_time_the_vision_held_the_arm_back_does_not_count_but_the_wall_cap_holds() -> None:
    budget = StageBudget(limit_s=10.0, max_s=30.0, started_s=0.0)
    budget.tick(29.0, 0.0)
    assert not budget.expired(29.0) and budget.paced_s == 0.0
    budget.tick(30.5, 0.0)
    assert budget.expired(30.5)


def test_a_free_computer_is_not_busy() -> None:
    budget = StageBudget(limit_s=10.0, max_s=90.0, started_s=0.0)
    budget.tick(1.0, 1.0)
    assert not budget.busy and not budget.expired(1.0)
    budget.tick(11.5, 1.0)
    assert budget.expired(11.5)


def test_the_busy_word_does_not_flicker_at_the_line() -> None:
    budget = StageBudget(limit_s=10.0, max_s=90.0, started_s=0.0)
    budget.tick(1.0, 0.5)
    assert budget.busy
    budget.tick(2.0, 0.7)  # better, not yet the usual pace
    assert budget.busy
    budget.tick(3.0, 0.0)  # held back by the vision: no new verdict
    assert budget.busy
    budget.tick(4.0, 0.9)
    assert not budget.busy
    budget.tick(5.0, 0.7)
    assert not budget.busy
