"""A light touch is a steady, living small force; rest, a dead sensor and a stuck one are not."""

from __future__ import annotations

import numpy as np

from wheelarm.light_touch import LIGHT_TOUCH_N, LIGHT_TOUCH_READINGS, LightTouch


def fed(forces_n: list[float]) -> LightTouch:
    light = LightTouch()
    for i, force_n in enumerate(forces_n):
        light.update(0.02 * i, force_n)
    return light


def test_a_small_noisy_force_on_every_reading_is_felt() -> None:
    rng = np.random.default_rng(3)
    forces = list(np.clip(0.06 + 0.01 * rng.normal(size=LIGHT_TOUCH_READINGS), 0, None))
    light = fed(forces)
    assert light.loaded and light.felt


def test_rest_a_dead_sensor_and_a_stuck_one_are_not_felt() -> None:
    assert not fed([0.0] * 20).felt
    assert not fed([0.0] * 20).loaded
    assert not fed([0.2] * 20).felt, "a reading stuck at one value is no touch"


def test_a_single_spike_or_a_force_below_the_level_is_not_felt() -> None:
    assert not fed([0.0, 0.0, 0.0, 0.0, 0.5]).felt
    assert fed([0.0, 0.0, 0.0, 0.0, 0.5]).loaded
    below = [LIGHT_TOUCH_N * f for f in (0.5, 0.6, 0.7, 0.6, 0.5)]
    assert not fed(below).felt


def test_a_reading_seen_twice_counts_once() -> None:
    light = LightTouch()
    for force_n in (0.05, 0.06, 0.07, 0.06):
        light.update(1.0 + force_n, force_n)
    light.update(1.06, 0.06)  # the same reading again, as a control cycle sees it twice
    assert not light.felt
    light.update(2.0, 0.05)
    assert light.felt
