"""A new arm's finger is offered its calibration; a measured or simulated one is not."""

from __future__ import annotations

from pathlib import Path

from wheelarm.app import App
from wheelarm.config import Config, load_config
from wheelarm.setup_steps import FINGER_STEP, finger_calibrated, setup_steps

CONFIG = Path(__file__).resolve().parents[1] / "config.yaml"


def on_a_real_arm(*overrides: str) -> Config:
    """The config with a bus arm and a Pi camera in place of the simulated ones."""
    config = load_config(CONFIG, list(overrides))
    drivers = config.drivers
    drivers.arm = drivers.arm.model_copy(update={"driver": "feetech"})
    drivers.camera = drivers.camera.model_copy(update={"driver": "picamera2"})
    return config


def test_a_real_arm_with_the_drawings_finger_is_offered_the_calibration() -> None:
    config = on_a_real_arm()
    assert not finger_calibrated(config)
    assert setup_steps(config) == [FINGER_STEP]
    assert "wheelarm calibrate finger" in FINGER_STEP.text


def test_the_status_lists_the_steps_left_for_the_gui() -> None:
    status = App(on_a_real_arm()).status()
    assert status["setup"] == [FINGER_STEP.as_dict()]
    assert App(load_config(CONFIG)).status()["setup"] == []


def test_a_measured_finger_needs_no_step() -> None:
    config = on_a_real_arm("robot.mounts.finger.xyz=[0.08012, -0.00131, 0.0]")
    assert finger_calibrated(config)
    assert setup_steps(config) == []


def test_the_simulated_arm_calibrates_itself() -> None:
    assert setup_steps(load_config(CONFIG)) == []
