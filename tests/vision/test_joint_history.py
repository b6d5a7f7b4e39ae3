"""The joint history the vision and the control loop both look past joints up in."""

from __future__ import annotations

import numpy as np

from wheelarm.drivers import JointState
from wheelarm.joint_history import JointHistory


def test_joint_history_interpolates_inside_its_window() -> None:
    hist = JointHistory(hold_s=0.1)
    assert hist.at(0.0) is None
    hist.add(JointState(np.zeros(5), 1.0, True))
    hist.add(JointState(np.ones(5), 1.1, True))
    hist.add(JointState(np.ones(5) * 5, 1.05, True))  # out of order: ignored
    np.testing.assert_allclose(hist.at(1.025), np.full(5, 0.25))
    np.testing.assert_allclose(hist.at(1.15), np.ones(5))  # just past the newest: held
    assert hist.at(1.5) is None and hist.at(0.5) is None


def test_a_history_kept_by_age_holds_its_ends_at_any_distance() -> None:
    """The control loop's history: a second of states, a stamp past either end gets the end."""
    hist = JointHistory(keep_s=1.0)
    for k in range(31):
        hist.add(JointState(np.full(3, float(k)), k / 10, True))
    hist.add(JointState(np.full(3, 99.0), 3.0, True))  # the newest's stamp: replaces it
    np.testing.assert_array_equal(hist.at(10.0), np.full(3, 99.0))
    np.testing.assert_array_equal(hist.at(0.0), np.full(3, 20.0))  # older ones dropped
    np.testing.assert_allclose(hist.at(2.05), np.full(3, 20.5))


def test_a_history_of_bounded_length_keeps_the_newest_states() -> None:
    hist = JointHistory(max_states=2)
    for k in range(5):
        hist.add(JointState(np.full(2, float(k)), float(k), True))
    np.testing.assert_array_equal(hist.at(0.0), np.full(2, 3.0))
    returned = hist.at(4.0)
    assert returned is not None
    returned[:] = -1.0  # a copy: the history keeps its own
    np.testing.assert_array_equal(hist.at(4.0), np.full(2, 4.0))
