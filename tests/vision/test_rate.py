"""The vision's pace: results per second and their latency over a sliding window."""

from __future__ import annotations

import pytest

from wheelarm.vision.rate import RateMeter


def test_rate_and_latency_over_the_window() -> None:
    meter = RateMeter(window_s=2.0)
    assert meter.fps(0.0) is None and meter.latency_s(0.0) is None
    for i in range(21):  # 10 results a second for 2 s, each 0.1 s (every tenth 0.5 s) late
        meter.add(0.1 * i, 0.5 if i % 10 == 0 else 0.1)
    assert meter.fps(2.0) == pytest.approx(10.0)
    assert meter.latency_s(2.0) == pytest.approx(0.5, abs=0.05)


def test_a_vision_that_stopped_slows_down_and_is_forgotten() -> None:
    meter = RateMeter(window_s=2.0)
    for i in range(10):
        meter.add(0.1 * i, 0.1)
    assert meter.fps(1.9) == pytest.approx(9 / 1.9)  # nothing new since 0.9 s: slower
    assert meter.fps(5.0) is None  # all of it older than the window
    assert meter.latency_s(5.0) is None
