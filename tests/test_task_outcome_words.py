"""A task names its button by the place the scan names it, and logs its outcome in one line."""

from __future__ import annotations

import logging

import pytest

from tests.task_harness import start_sim
from wheelarm.task import CANCELLED


async def test_the_task_names_the_button_as_the_list_does_and_logs_one_outcome_line(
    caplog: pytest.LogCaptureFixture,
) -> None:
    sim = await start_sim()
    try:
        frame = sim.app.topics.frames.latest()
        assert frame is not None
        listed = await sim.app.list_buttons(frame.seq)
        assert all(b["name"] for b in listed["buttons"])
        chosen = listed["buttons"][len(listed["buttons"]) // 2]
        caplog.set_level(logging.INFO, logger="wheelarm")
        await sim.app.select_target(chosen["x"], chosen["y"], frame.seq, snap_radius_px=30.0)
        assert sim.app.status()["task"]["button"] == chosen["name"]
        await sim.clock.advance(0.5)
        sim.app.cancel_task()
        await sim.until(lambda: sim.app.task is None, 20, "the cancelled task's end")
        last = sim.app.status()["last_task"]
        assert last["button"] == chosen["name"] and last["reason"] == CANCELLED
        outcomes = [r for r in caplog.records if r.getMessage().startswith("task ")]
        assert [r.getMessage() for r in outcomes] == [
            f"task Press: aborted, button {chosen['name']}, {last['duration_s']:.1f} s, "
            f"peak force 0.0 N: {CANCELLED}"
        ]
        assert outcomes[0].levelno == logging.INFO
        assert not [r for r in caplog.records if "press task aborted" in r.getMessage()]
    finally:
        await sim.close()
