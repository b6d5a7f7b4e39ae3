"""The simulator's app starts with its finger calibrated, as the benchmarks' arms are."""

from __future__ import annotations

import numpy as np
from wheelarm_sim.self_calibration import calibrated_config, needs_calibration
from wheelarm_sim.world import SimWorld

from tests.sim.conftest import CONFIG
from wheelarm.clock import LockstepClock
from wheelarm.config import Config, load_config
from wheelarm.kinematics import ArmModel


def _config(*overrides: str) -> Config:
    return load_config(CONFIG, overrides=list(overrides))


def _finger_in_camera_m(model: ArmModel) -> np.ndarray:
    return (np.linalg.inv(model.mounts["camera"]) @ model.mounts["finger"])[:3, 3]


def test_only_a_wall_clock_app_on_the_simulated_arm_calibrates_itself() -> None:
    assert needs_calibration(_config())
    assert not needs_calibration(_config("sim.calibrate_finger=false"))
    # Lockstep runs (tests, benchmarks) set their finger themselves.
    assert not needs_calibration(_config("sim.clock=lockstep"))
    real_arm = _config()
    real_arm.drivers.arm = real_arm.drivers.arm.model_copy(update={"driver": "dynamixel"})
    assert not needs_calibration(real_arm)


async def test_the_measured_finger_is_where_the_seeded_arm_really_has_it() -> None:
    config = _config("sim.seed=7")
    calibrated = await calibrated_config(config)
    truth = SimWorld(config, LockstepClock()).true_model
    nominal = ArmModel.from_config(config.robot)
    measured = ArmModel.from_config(calibrated.robot)
    # Seed 7's finger sits 2.4 mm off its nominal mount: the calibration finds it.
    nominal_error_m = np.linalg.norm(_finger_in_camera_m(nominal) - _finger_in_camera_m(truth))
    measured_error_m = np.linalg.norm(_finger_in_camera_m(measured) - _finger_in_camera_m(truth))
    assert nominal_error_m > 0.001
    assert measured_error_m < 0.5 * nominal_error_m
    # Only the finger changed, and the config the app runs with stays on the wall clock.
    assert calibrated.sim.clock == "realtime" and calibrated.sim.render_finger is False
    assert calibrated.robot.mounts.camera == config.robot.mounts.camera


async def test_a_world_the_app_builds_from_the_measured_config_keeps_its_finger() -> None:
    # A plain `wheelarm run` builds its world from the config it runs with, the measured one:
    # the simulated arm must stay the one that was measured, not move by the correction.
    config = _config("sim.seed=7")
    calibrated = await calibrated_config(config)
    before = SimWorld(config, LockstepClock()).true_model.mounts["finger"]
    after = SimWorld(calibrated, LockstepClock()).true_model.mounts["finger"]
    assert np.allclose(after, before, atol=1e-12)
