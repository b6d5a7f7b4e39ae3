"""StrokeSonar: the sonar's own estimate of where the panel is along a press stroke."""

from __future__ import annotations

import pytest

from wheelarm.stroke_sonar import StrokeSonar


def test_readings_are_placed_on_the_travel_at_their_own_time() -> None:
    sonar = StrokeSonar(min_readings=3)
    for t_s, travel_m in ((0.0, 0.0), (1.0, 0.02), (2.0, 0.04)):
        sonar.note_travel(t_s, travel_m)
    # A panel 45 mm from the start: the gap shrinks as the finger travels.
    sonar.add(-0.2, 0.045)  # during the hold before the stroke: travel 0
    sonar.add(0.5, 0.035)
    assert sonar.surface_m() is None, "too few readings for a median"
    sonar.add(1.5, 0.015)
    assert sonar.surface_m() == pytest.approx(0.045)
    assert sonar.readings == 3


def test_a_reading_newer_than_the_last_travel_sample_waits() -> None:
    sonar = StrokeSonar(min_readings=1)
    sonar.note_travel(1.0, 0.02)
    assert sonar.can_place(1.0) and not sonar.can_place(1.01)
    with pytest.raises(ValueError, match="not known yet"):
        sonar.add(1.01, 0.01)
    sonar.note_travel(0.5, 0.0)  # out of order: ignored
    sonar.note_travel(1.2, 0.024)
    sonar.add(1.1, 0.025)
    assert sonar.surface_m() == pytest.approx(0.047)
