"""The shared world: one per context, scene layouts, the ground-truth record, motion blur."""

from __future__ import annotations

import json

import cv2
import numpy as np
import pytest
from wheelarm_sim.drivers import SimArm
from wheelarm_sim.scene import build_scene
from wheelarm_sim.world import SimWorld

from wheelarm.clock import LockstepClock
from wheelarm.drivers import DriverContext, NoOptions, create_driver
from wheelarm.kinematics import ArmModel

from .conftest import Rig, make_config


async def test_the_four_drivers_share_one_world() -> None:
    config = make_config()
    context = DriverContext(LockstepClock(), config, shared={})
    drivers = [create_driver(kind, config, context) for kind in ("range", "contact", "arm")]
    for driver in drivers:
        await driver.start()
    worlds = {id(d.world) for d in drivers}  # type: ignore[attr-defined]
    assert len(worlds) == 1
    assert context.shared["sim_world"] is drivers[0].world  # type: ignore[attr-defined]
    other = DriverContext(LockstepClock(), config, shared={})
    assert SimWorld.shared(other) is not context.shared["sim_world"]


async def test_drivers_say_call_start_first() -> None:
    arm = SimArm(NoOptions(), DriverContext(LockstepClock(), make_config(), shared={}))
    assert not arm.health().ok
    with pytest.raises(RuntimeError, match="start"):
        await arm.read_state()


@pytest.mark.parametrize("seed", range(1, 41))
def test_layouts_fit_the_home_view_and_look_like_elevator_panels(seed: int) -> None:
    config = make_config()
    model = ArmModel.from_config(config.robot)
    home = model.forward(np.array(config.sim.start_joints_rad), "camera")
    scene = build_scene(np.random.default_rng(seed), home, 500.0, (640, 480))
    assert 4 <= len(scene.buttons) <= 12
    assert all(0.010 <= b.radius_m <= 0.015 for b in scene.buttons)
    assert len({b.label for b in scene.buttons}) == len(scene.buttons), "labels tell them apart"
    corners = np.array([scene.to_base(c) for c in scene.plate_corners_wall()])
    in_camera = (corners - home[:3, 3]) @ home[:3, :3]
    assert np.all((in_camera[:, 2] >= 0.30) & (in_camera[:, 2] <= 0.50))
    for a in scene.buttons:
        for b in scene.buttons:
            if a.id < b.id:
                gap = np.hypot(*np.subtract(a.center_uv_m, b.center_uv_m))
                assert gap > a.radius_m + a.bezel_m + b.radius_m + b.bezel_m
    # The wall roughly faces the arm.
    assert scene.normal_base @ np.array([-1.0, 0.0, 0.0]) > np.cos(np.deg2rad(10))


async def test_truth_has_the_api_fields_and_is_json(rig_factory) -> None:
    rig: Rig = await rig_factory(camera=True)
    frame = await rig.run(rig.camera.next_frame())
    truth = json.loads(json.dumps(rig.world.truth()))
    for key in (
        "time_s",
        "camera_pose_base",
        "fingertip_base_m",
        "buttons",
        "presses",
        "max_force_n",
        "collisions",
        "wall",
        "joints_rad",
    ):
        assert key in truth
    assert truth["frame_seq"] == frame.seq
    assert np.allclose(truth["camera_pose_base"], rig.world.true_camera_pose())
    assert np.asarray(truth["camera_pose_base"]).shape == (4, 4)
    for button in truth["buttons"]:
        assert set(button) >= {"id", "label", "center_base_m", "radius_m", "pixel"}
        assert button["pixel"] is not None, "every button is in view at home"
    # Looking away from the panel, no button has a pixel.
    q = np.array(rig.config.sim.start_joints_rad) + np.array([1.2, 0, 0, 0, 0])
    rig.world.set_joints(q)
    await rig.run(rig.camera.next_frame(frame.seq))
    assert all(b["pixel"] is None for b in rig.world.truth()["buttons"])


async def test_button_pixels_follow_the_delivered_frame(rig_factory) -> None:
    rig: Rig = await rig_factory(camera=True)
    frame = await rig.run(rig.camera.next_frame())
    before = [b["pixel"] for b in rig.world.truth()["buttons"]]
    await rig.hold_velocity(np.array([0.1, 0, 0, 0, 0]), 0.2)
    assert [b["pixel"] for b in rig.world.truth()["buttons"]] == before, "same frame, same pixels"
    await rig.run(rig.camera.next_frame(frame.seq))
    after = [b["pixel"] for b in rig.world.truth()["buttons"]]
    assert after[0][0] > before[0][0] + 5, "turning the base left moves the panel right"


async def test_motion_blur_smears_moving_frames_only(rig_factory) -> None:
    rig: Rig = await rig_factory(
        "sim.motion_blur=true", "sim.exposure_s=0.02", "sim.image_noise=0", camera=True
    )

    def sharpness(image: np.ndarray) -> float:
        return float(cv2.Laplacian(cv2.cvtColor(image, cv2.COLOR_BGR2GRAY), cv2.CV_64F).var())

    first = await rig.run(rig.camera.next_frame())
    assert sharpness(first.image) == pytest.approx(sharpness(rig.world.render_now()), rel=0.02)
    await rig.hold_velocity(np.array([0.3, 0, 0, 0, 0]), 0.3)  # ~150 px/s: a 3 px smear
    moving = await rig.run(rig.camera.next_frame(first.seq), step_s=0.001)
    unblurred = rig.world.render_now()  # (almost) the same pose, rendered sharp
    assert sharpness(moving.image) < 0.6 * sharpness(unblurred)
    await rig.hold_velocity(np.zeros(5), 0.5)
    settled = await rig.run(rig.camera.next_frame(moving.seq))
    assert sharpness(settled.image) == pytest.approx(sharpness(rig.world.render_now()), rel=0.02)


def test_contact_hysteresis_must_be_ordered() -> None:
    from wheelarm.errors import ConfigError

    with pytest.raises(ConfigError, match="fsr_contact_off_n must be below"):
        make_config("sim.fsr_contact_off_n=0.5")


def test_a_placed_arm_starts_where_placed_in_front_of_the_same_scene() -> None:
    placed = [0.1, 1.7, -2.35, 0.6, 0.05]
    home = Rig("sim.seed=7").world.truth()
    there = Rig("sim.seed=7", f"sim.place_joints_rad={placed}").world.truth()
    assert there["wall"] == home["wall"]
    assert [b["center_base_m"] for b in there["buttons"]] == [
        b["center_base_m"] for b in home["buttons"]
    ]
    # The encoders' quantisation is all that parts the arm from where it was placed.
    assert np.allclose(there["joints_rad"], placed, atol=0.002)
    assert not np.allclose(there["camera_pose_base"], home["camera_pose_base"], atol=1e-3)
