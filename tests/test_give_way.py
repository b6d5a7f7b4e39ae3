"""The vision gives way to a late control loop: fewer frames while its cycles run late."""

from __future__ import annotations

import itertools

import pytest

from wheelarm.give_way import DECAY, MAX_INTERVAL_S, STEP_S, GiveWay

PERIOD_S = 0.02
FRAME_S = 1.0 / 30.0


def test_every_frame_is_admitted_while_the_control_loop_keeps_time() -> None:
    gate = GiveWay(PERIOD_S)
    for seq in range(100):
        gate.note_period(PERIOD_S * 1.2)  # jitter below the lateness threshold
        assert gate.admits(seq, seq * FRAME_S)
    assert gate.interval_s == 0.0 and gate.late_cycles == 0


def test_late_cycles_widen_the_gap_between_frames_up_to_a_floor_rate() -> None:
    gate = GiveWay(PERIOD_S)
    admitted = []
    for seq in range(60):
        gate.note_period(PERIOD_S * 3)
        if gate.admits(seq, seq * FRAME_S):
            admitted.append(seq * FRAME_S)
        # One step wider per decision after late cycles, never past the floor rate.
        assert gate.interval_s == pytest.approx(min(MAX_INTERVAL_S, (seq + 1) * STEP_S))
    assert gate.late_cycles == 60
    gaps = [b - a for a, b in itertools.pairwise(admitted)]
    assert len(gaps) >= 2 and min(gaps) >= MAX_INTERVAL_S - 1e-9
    assert max(gaps) < MAX_INTERVAL_S + FRAME_S  # the first frame past the gap is taken


def test_the_gap_closes_again_once_the_control_loop_is_on_time() -> None:
    gate = GiveWay(PERIOD_S)
    for seq in range(5):
        gate.note_period(PERIOD_S * 2)
        gate.admits(seq, seq * FRAME_S)
    assert gate.interval_s == pytest.approx(5 * STEP_S)
    gate.admits(5, 5 * FRAME_S)
    assert gate.interval_s == pytest.approx(5 * STEP_S * DECAY)  # slower down than up
    seq = 6
    while gate.interval_s > 0.0:
        gate.admits(seq, seq * FRAME_S)
        seq += 1
    assert seq < 60
    assert all(gate.admits(s, s * FRAME_S) for s in range(seq, seq + 10))


def test_every_stage_gets_the_same_verdict_for_a_frame() -> None:
    gate = GiveWay(PERIOD_S)
    gate.note_period(PERIOD_S * 5)
    first = gate.admits(0, 0.0)
    gate.note_period(PERIOD_S * 5)
    second = gate.admits(1, FRAME_S)  # too soon after frame 0
    # The mapper asks later, after more late cycles and on-time ones: the same answers.
    gate.note_period(PERIOD_S)
    assert (gate.admits(0, 0.0), gate.admits(1, FRAME_S)) == (first, second) == (True, False)


def test_a_stage_behind_the_others_still_gets_older_frames_when_nothing_is_late() -> None:
    # A busy stage asks about an older frame after a newer one was decided: with the control
    # loop on time nothing is held back (the lockstep clock never runs late, so its runs are
    # the same with and without the gate).
    gate = GiveWay(PERIOD_S)
    assert gate.admits(5, 5 * FRAME_S)
    assert gate.admits(3, 3 * FRAME_S)
