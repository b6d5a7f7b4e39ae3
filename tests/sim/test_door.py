"""The door scene: a leaf, frame and handle with features to track, and knocks in the truth log."""

from __future__ import annotations

import cv2
import numpy as np
import pytest
from wheelarm_sim.world import SimWorld

from wheelarm.clock import LockstepClock

from .conftest import Rig, make_config
from .test_contact import finger_velocity, place_finger_before, retract


@pytest.mark.parametrize("seed", [1, 2, 3])
def test_the_door_has_a_leaf_frame_handle_and_features_to_track(seed: int) -> None:
    world = SimWorld(make_config("sim.scene=door", f"sim.seed={seed}"), LockstepClock())
    scene = world.scene
    door = scene.door
    assert door is not None and scene.buttons == [] and not scene.has_plate
    assert scene.wall_surface(0.0, 0.0) == "door", "the camera looks at the leaf"
    left, bottom, right, top = door.leaf_m
    assert 0.8 <= right - left <= 0.92 and top - bottom == pytest.approx(2.0)
    assert scene.wall_surface(right + door.frame_width_m / 2, 0.0) == "frame"
    assert scene.wall_surface(left - door.frame_width_m / 2, 0.0) == "frame"
    assert scene.wall_surface(right + door.frame_width_m + 0.05, 0.0) == "wall"
    truth = world.truth()
    assert truth["buttons"] == [] and truth["door"]["frame_width_m"] == door.frame_width_m
    handle_px = world.project(np.array([truth["door"]["handle_base_m"]]))[0]
    assert handle_px is not None, "the handle is in the home view"
    image = world.render_now()
    grey = cv2.cvtColor(image, cv2.COLOR_BGR2GRAY)
    assert len(cv2.SIFT_create().detect(grey)) >= 100
    assert grey.std() > 12.0


async def test_knocks_on_the_leaf_are_contacts_at_the_spring_force(rig_factory) -> None:
    rig: Rig = await rig_factory("sim.scene=door")
    world = rig.world
    scene = world.scene
    spot = (0.02, 0.05)
    k_finger = world.sim.contact_stiffness_npm
    for _ in range(3):
        place_finger_before(world, spot, 0.003)
        for _ in range(100):
            if world.true_force_n() >= 2.5:
                break
            await rig.arm.command_velocity(finger_velocity(world, -0.02 * scene.normal_base))
            await rig.clock.advance(0.01)
        touch = world.contact.touch(world.true_fingertip())
        assert touch.surface == "door"
        assert touch.force_n == pytest.approx(k_finger * touch.depth_m)
        await retract(rig)
    truth = world.truth()
    assert truth["presses"] == [], "a door has nothing to press"
    contacts = truth["contacts"]
    assert [c["surface"] for c in contacts] == ["door"] * 3
    expected = scene.to_base(np.array([*spot, 0.0]))
    times = [c["time_s"] for c in contacts]
    assert times == sorted(times)
    for contact in contacts:
        assert np.linalg.norm(np.asarray(contact["point_base_m"]) - expected) < 0.003
        assert 2.5 <= contact["peak_force_n"] < 4.0
        assert 0.0 < contact["duration_s"] < 1.0
    assert truth["collisions"] == []
