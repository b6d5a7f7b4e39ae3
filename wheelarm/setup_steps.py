"""Set-up steps a new arm still needs, in plain words for the start-up text and the GUI."""

from __future__ import annotations

from dataclasses import dataclass

from wheelarm.config import Config

# `calibrate finger` writes what it measured to 0.01 mm; values on whole millimetres are a
# drawing's, not a measurement.
_DRAWING_STEP_M = 0.001


@dataclass(frozen=True)
class SetupStep:
    """One thing left to do: ``text`` in full (start-up, GUI notice), ``short`` for a chip."""

    name: str
    text: str
    short: str

    def as_dict(self) -> dict[str, str]:
        return {"name": self.name, "text": self.text, "short": self.short}


FINGER_STEP = SetupStep(
    name="calibrate_finger",
    text=(
        "The finger tip has not been calibrated yet: until it is, presses may land a few "
        "millimetres off the button's centre. With the app stopped, put the marker on the "
        "finger tip and run `wheelarm calibrate finger` (README: Calibration)."
    ),
    short="Finger not calibrated: presses may land off-centre",
)


def finger_calibrated(config: Config) -> bool:
    """Whether ``robot.mounts.finger`` holds a measurement rather than the drawing's values.

    The simulated arm counts as calibrated: it measures its finger itself at start.
    """
    if config.drivers.arm.driver == "sim" and config.drivers.camera.driver == "sim":
        return True
    xyz = config.robot.mounts.finger.xyz
    return any(abs(v / _DRAWING_STEP_M - round(v / _DRAWING_STEP_M)) > 1e-6 for v in xyz)


def setup_steps(config: Config) -> list[SetupStep]:
    """What is left to do before the arm presses as accurately as it can; empty when nothing."""
    return [] if finger_calibrated(config) else [FINGER_STEP]
