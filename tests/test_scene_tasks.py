"""The tasks end to end on the harder scenes: a photo's panel, a door, a dense look-alike grid."""

from __future__ import annotations

import tempfile
from pathlib import Path
from typing import Any

import numpy as np
import pytest

from tests.sim.test_photo import photo_overrides, synthesise_panel, write_voc
from tests.task_harness import Sim, start_sim
from tests.test_actions_sim import KNOCK_RADIUS_M, Watch, run_task, touched_point_base
from wheelarm.actions import parse_action

pytestmark = [pytest.mark.slow, pytest.mark.lockstep_pool]


def assert_pressed(sim: Sim, button: dict[str, Any]) -> None:
    last = sim.app.last_task
    assert last is not None and last.outcome == "done", sim.brief()
    truth = sim.truth()
    pressed = [p for p in truth["presses"] if p["registered"]]
    assert [p["button"] for p in pressed] == [button["id"]], truth["presses"]
    assert truth["max_force_n"] < sim.app.config.task.max_force_n
    assert truth["collisions"] == []


async def press(sim: Sim, button: dict[str, Any]) -> None:
    await sim.touch(button)
    await run_task(sim, Watch(sim.app.config.sim.button_actuation_n))


async def test_a_button_of_a_panel_photo_is_pressed_through_the_vision() -> None:
    folder = tempfile.TemporaryDirectory()  # the pool's workers take no fixtures
    image, boxes = synthesise_panel(Path(folder.name))
    voc = write_voc(Path(folder.name) / "panel.xml", boxes, (300, 400))
    sim = await start_sim(*photo_overrides(image, voc))
    try:
        button = sim.central_button()
        await press(sim, button)
        assert_pressed(sim, button)
        label = next(b["label"] for b in sim.truth()["buttons"] if b["id"] == button["id"])
        assert sim.truth()["presses"][-1]["label"] == label
    finally:
        await sim.close()
        folder.cleanup()


async def test_a_knock_on_the_door_taps_its_leaf_where_touched() -> None:
    sim = await start_sim("sim.scene=door")
    try:
        frame = sim.app.topics.frames.latest()
        assert frame is not None
        pixel = (320.0, 240.0)
        aim = touched_point_base(sim, sim.truth(), pixel)
        await sim.app.select_target(*pixel, frame.seq, 50.0, parse_action("knock", None, 2))
        watch = Watch(sim.app.config.sim.button_actuation_n)
        await run_task(sim, watch)
        last = sim.app.last_task
        assert last is not None and last.outcome == "done" and last.knocked == 2, sim.brief()
        truth = sim.truth()
        logged = truth["contacts"]
        assert len(logged) == 2, logged
        for contact in logged:
            error_m = float(np.linalg.norm(np.asarray(contact["point_base_m"]) - aim))
            assert error_m < KNOCK_RADIUS_M, (contact, aim)
            assert 0.0 < contact["peak_force_n"] < sim.app.config.task.max_force_n
        assert truth["presses"] == [] and truth["collisions"] == []
    finally:
        await sim.close()


@pytest.mark.parametrize("seed", [2, 3])
async def test_a_button_of_a_dense_look_alike_grid_is_pressed_not_its_neighbour(seed: int) -> None:
    sim = await start_sim("sim.panel=dense", seed=seed)
    try:
        assert len(sim.truth()["buttons"]) >= 20
        button = sim.central_button()
        await press(sim, button)
        assert_pressed(sim, button)
    finally:
        await sim.close()
