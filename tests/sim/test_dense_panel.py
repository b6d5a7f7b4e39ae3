"""Dense look-alike panels: one make of button in a grid, distinct labels, finishes and glare."""

from __future__ import annotations

import cv2
import numpy as np
import pytest
from wheelarm_sim.dense_panel import FINISHES
from wheelarm_sim.world import SimWorld

from wheelarm.clock import LockstepClock
from wheelarm.geometry import make_pose

from .conftest import Rig, make_config
from .test_contact import place_finger_before, push_until, retract


def world(*overrides: str) -> SimWorld:
    return SimWorld(make_config(*overrides), LockstepClock())


def test_dense_panels_are_grids_of_one_make_with_distinct_labels() -> None:
    finishes = set()
    for seed in range(1, 11):
        scene = world("sim.panel=dense", f"sim.seed={seed}").scene
        buttons = scene.buttons
        assert 20 <= len(buttons) <= 50
        labels = [b.label for b in buttons]
        assert len(set(labels)) == len(labels), "only the labels tell the buttons apart"
        assert len({(b.radius_m, b.bezel_m) for b in buttons}) == 1, "one make of button"
        us = sorted({round(b.center_uv_m[0], 9) for b in buttons})
        vs = sorted({round(b.center_uv_m[1], 9) for b in buttons})
        assert 3 <= len(us) <= 6 and len(vs) <= 9
        assert np.allclose(np.diff(us), us[1] - us[0]) and np.allclose(np.diff(vs), vs[1] - vs[0])
        assert scene.finish in FINISHES and scene.glare is not None
        finishes.add(scene.finish)
    assert finishes == set(FINISHES)


def test_classic_is_the_default_and_any_keeps_the_classic_seeds_panels() -> None:
    kinds = []
    for seed in range(1, 21):
        classic = world(f"sim.seed={seed}").scene
        assert classic.finish == "classic" and classic.glare is None
        drawn = world("sim.panel=any", f"sim.seed={seed}").scene
        kinds.append(drawn.finish != "classic")
        if drawn.finish == "classic":
            assert drawn.buttons == classic.buttons
            assert drawn.plate_size_m == classic.plate_size_m
            assert np.array_equal(drawn.wall_pose, classic.wall_pose)
    assert 3 <= sum(kinds) <= 17, "sim.panel=any draws both kinds"


def test_glare_is_a_highlight_that_moves_with_the_camera() -> None:
    w = world("sim.panel=dense", "sim.seed=4", "sim.image_noise=0")
    scene, renderer = w.scene, w.renderer
    glare = scene.glare
    assert glare is not None
    peaks_uv = []
    for shift_m in (-0.04, 0.04):
        camera_in_wall = make_pose(np.diag([1.0, -1.0, -1.0]), (shift_m, 0.0, 0.42))
        pose = scene.wall_pose @ camera_in_wall
        lit = renderer.render(pose, None).astype(np.float32)
        scene.glare = None
        try:
            plain = renderer.render(pose, None).astype(np.float32)
        finally:
            scene.glare = glare
        diff = cv2.GaussianBlur((lit - plain).mean(axis=2), (0, 0), 3.0)
        assert diff.min() >= -1.0 and diff.max() > 20.0
        y, x = np.unravel_index(int(np.argmax(diff)), diff.shape)
        camera_wall = (shift_m, 0.0, 0.42)
        centre = glare.centre_uv_m(camera_wall, scene.plate_thickness_m)
        centre_base = scene.to_base(np.array([*centre, scene.plate_thickness_m]))
        expected = w.project(centre_base[None, :], pose)[0]
        assert expected is not None, "the highlight is in view"
        assert np.hypot(x - expected[0], y - expected[1]) < 12.0
        peaks_uv.append(centre)
    moved_m = np.hypot(peaks_uv[1][0] - peaks_uv[0][0], peaks_uv[1][1] - peaks_uv[0][1])
    assert moved_m > 0.03, "the highlight moved across the plate with the camera"


@pytest.mark.parametrize("seed", [2, 6])
async def test_a_push_on_a_look_alike_button_registers_that_button(rig_factory, seed) -> None:
    rig: Rig = await rig_factory("sim.panel=dense", f"sim.seed={seed}")
    w = rig.world
    for button in (w.scene.buttons[len(w.scene.buttons) // 2], w.scene.buttons[-1]):
        place_finger_before(w, button.center_uv_m, 0.003)
        await push_until(rig, 3.0)
        await retract(rig)
        press = w.truth()["presses"][-1]
        assert press["button"] == button.id and press["label"] == button.label
        assert press["registered"] and press["offset_m"] < 0.002
    assert len(w.truth()["presses"]) == 2
