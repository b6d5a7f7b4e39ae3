"""Dense look-alike panels: grids of 20–50 buttons of one make, only their labels differing."""

from __future__ import annotations

import numpy as np

from wheelarm_sim.glare import Glare
from wheelarm_sim.scene import (
    SPECIAL_LABELS,
    Button,
    Scene,
    fits_in_view,
    floor_label,
    grid_buttons,
    wall_pose,
)
from wheelarm_sim.textures import brushed_metal, fractal_noise

FINISHES = ("stainless", "brass", "black")
MAX_ROWS = 9
MAX_COLS = 6
# Per finish: the caps' colour (BGR) and the glare's peak (grey levels), width (m) and tint.
CAPS = {"stainless": (200, 202, 205), "brass": (70, 160, 205), "black": (40, 40, 43)}
GLARE = {
    "stainless": (70.0, (0.03, 0.08), (1.0, 1.0, 1.0)),
    "brass": (60.0, (0.03, 0.08), (0.75, 0.95, 1.0)),
    "black": (110.0, (0.018, 0.022), (1.0, 1.0, 1.0)),
}


def _labels(rng: np.random.Generator, n: int) -> list[str]:
    n_special = int(rng.integers(0, 3))
    lowest = int(rng.integers(-3, 2))
    floors = [floor_label(f) for f in range(lowest, lowest + n - n_special)]
    # Read row by row from the top left, as tall buildings' panels are; specials last.
    return [*reversed(floors), *SPECIAL_LABELS[:n_special]]


def _grid(rng: np.random.Generator, labels: list[str]) -> tuple[tuple[float, float], list[Button]]:
    n = len(labels)
    cols = min(MAX_COLS, max(3, -(-n // MAX_ROWS)) + int(rng.integers(0, 2)))
    radius = float(rng.uniform(0.0085, 0.0105))
    bezel = float(rng.uniform(0.0015, 0.0025))
    gap = float(rng.uniform(0.012, 0.016))  # braille beside each button
    pitch_u = 2 * (radius + bezel) + gap
    pitch_v = 2 * (radius + bezel) + float(rng.uniform(0.006, 0.010))
    margin = float(rng.uniform(0.014, 0.020))
    header = float(rng.uniform(0.030, 0.034))
    return grid_buttons(labels, cols, radius, bezel, gap, pitch_u, pitch_v, margin, header)


def _glare(rng: np.random.Generator, finish: str) -> Glare:
    peak, sigma_m, tint = GLARE[finish]
    # A ceiling light in front of and above the panel, so that its image lands on the plate.
    light = (
        float(rng.uniform(-0.2, 0.2)),
        float(rng.uniform(0.1, 0.5)),
        float(rng.uniform(0.8, 1.5)),
    )
    return Glare(light, peak * float(rng.uniform(0.7, 1.0)), sigma_m, tint)


def dense_scene(
    rng: np.random.Generator, camera_home: np.ndarray, fx_px: float, size_px: tuple[int, int]
) -> Scene:
    """A dense grid the camera at ``camera_home`` sees whole from 38–48 cm."""
    width_px, height_px = size_px
    finish = FINISHES[int(rng.integers(len(FINISHES)))]
    glare = _glare(rng, finish)
    for _ in range(200):
        labels = _labels(rng, int(rng.integers(20, 51)))
        plate, buttons = _grid(rng, labels)
        distance = float(rng.uniform(0.38, 0.48))
        yaw = float(np.deg2rad(rng.uniform(-8.0, 8.0)))
        pitch = float(np.deg2rad(rng.uniform(-5.0, 5.0)))
        offset = (float(rng.uniform(-0.02, 0.02)), float(rng.uniform(-0.02, 0.02)))
        pose = wall_pose(camera_home, distance, yaw, pitch, offset)
        scene = Scene(pose, plate, buttons, "elevator", finish=finish, glare=glare)
        if fits_in_view(scene, camera_home, fx_px, width_px, height_px):
            return scene
    raise RuntimeError("could not lay out a dense panel that fits the home view")


def finish_plate(
    rng: np.random.Generator, shape: tuple[int, int], finish: str
) -> tuple[np.ndarray, tuple[int, int, int]]:
    """The bare plate of a dense panel's finish (BGR uint8) and its caps' colour."""
    if finish == "stainless":
        return brushed_metal(rng, shape, 178.0), CAPS[finish]
    if finish == "brass":
        metal = brushed_metal(rng, shape, 150.0).astype(np.float32)
        gold = np.array([0.55, 1.0, 1.3], np.float32)
        return np.clip(metal * gold, 0, 255).astype(np.uint8), CAPS[finish]
    # Black anodised: nearly no brushing, a faint mottle and grain.
    h_px, w_px = shape
    lum = 32.0 + fractal_noise(rng, shape, [(3, 2.0), (60, 2.5), (400, 3.0)])
    lum += 1.5 * rng.standard_normal((h_px, w_px), np.float32)
    img = np.clip(lum, 0, 255).astype(np.uint8)
    return np.repeat(img[:, :, None], 3, axis=2), CAPS[finish]
