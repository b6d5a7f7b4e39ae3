"""The simulated scene: a wall plane carrying an elevator-style button panel, laid out by seed."""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import TYPE_CHECKING

import numpy as np

from wheelarm.geometry import invert, make_pose, rot_y, rot_z

if TYPE_CHECKING:
    from wheelarm_sim.door import Door
    from wheelarm_sim.glare import Glare

PLATE_THICKNESS_M = 0.003  # the plate stands this far proud of the wall
CAP_HEIGHT_M = 0.0035  # a released button cap stands this far proud of the plate

SPECIAL_LABELS = ("open", "close", "alarm")


@dataclass(frozen=True)
class Button:
    """One round button; ``center_uv_m`` is in the wall frame (u right, v up)."""

    id: int
    label: str
    center_uv_m: tuple[float, float]
    radius_m: float
    bezel_m: float


@dataclass
class Scene:
    """Wall and panel geometry. Wall frame: u right, v up, n out of the wall toward the arm.

    ``wall_pose`` maps wall coordinates to the base frame; its origin is the panel centre on the
    wall surface, so the plate surface is n = PLATE_THICKNESS_M and the caps n = that + CAP.
    """

    wall_pose: np.ndarray
    plate_size_m: tuple[float, float]
    buttons: list[Button]
    style: str
    plate_thickness_m: float = PLATE_THICKNESS_M
    cap_height_m: float = CAP_HEIGHT_M
    finish: str = "classic"  # the panel's make: classic, stainless, brass, black or photo
    glare: Glare | None = None  # a ceiling light mirrored in the plate, if it shines
    door: Door | None = None  # a door drawn on the wall (the door scene has no plate)
    base_to_wall: np.ndarray = field(init=False)

    def __post_init__(self) -> None:
        self.base_to_wall = invert(self.wall_pose)

    @property
    def normal_base(self) -> np.ndarray:
        return np.asarray(self.wall_pose[:3, 2], dtype=float)

    @property
    def origin_base(self) -> np.ndarray:
        return np.asarray(self.wall_pose[:3, 3], dtype=float)

    def to_wall(self, p_base: np.ndarray) -> np.ndarray:
        return np.asarray(self.base_to_wall[:3, :3] @ p_base + self.base_to_wall[:3, 3])

    def to_base(self, p_wall: np.ndarray) -> np.ndarray:
        return np.asarray(self.wall_pose[:3, :3] @ p_wall + self.wall_pose[:3, 3])

    @property
    def has_plate(self) -> bool:
        return self.plate_size_m[0] > 0 and self.plate_size_m[1] > 0

    def inside_plate(self, u: float, v: float) -> bool:
        half_w, half_h = 0.5 * self.plate_size_m[0], 0.5 * self.plate_size_m[1]
        return self.has_plate and abs(u) <= half_w and abs(v) <= half_h

    def wall_surface(self, u: float, v: float) -> str:
        """What the finger touches at (u, v) off the plate: ``wall``, or a door's part."""
        return "wall" if self.door is None else self.door.surface_at(u, v)

    def plate_corners_wall(self) -> np.ndarray:
        """(4, 3) plate surface corners in wall coordinates: top-left, top-right, bottom-right,
        bottom-left as seen from the arm."""
        hw, hh = 0.5 * self.plate_size_m[0], 0.5 * self.plate_size_m[1]
        t = self.plate_thickness_m
        return np.array([[-hw, hh, t], [hw, hh, t], [hw, -hh, t], [-hw, -hh, t]])

    def button_center_wall(self, button: Button) -> np.ndarray:
        """Centre of the released cap's top surface, in wall coordinates."""
        u, v = button.center_uv_m
        return np.array([u, v, self.plate_thickness_m + self.cap_height_m])

    def button_at(self, u: float, v: float) -> Button | None:
        for b in self.buttons:
            if (u - b.center_uv_m[0]) ** 2 + (v - b.center_uv_m[1]) ** 2 <= b.radius_m**2:
                return b
        return None

    def nearest_button(self, u: float, v: float) -> tuple[Button, float]:
        dists = [np.hypot(u - b.center_uv_m[0], v - b.center_uv_m[1]) for b in self.buttons]
        i = int(np.argmin(dists))
        return self.buttons[i], float(dists[i])


def _labels(rng: np.random.Generator, n: int) -> list[str]:
    n_special = int(rng.integers(0, min(3, n - 2) + 1))
    specials = list(rng.permutation(SPECIAL_LABELS)[:n_special])
    n_floors = n - n_special
    lowest = int(rng.integers(-2, 2))
    floors = [floor_label(f) for f in range(lowest, lowest + n_floors)]
    # Panels read top floor first; specials go at the bottom.
    return [*reversed(floors), *[str(s) for s in specials]]


def _layout(
    rng: np.random.Generator, labels: list[str]
) -> tuple[tuple[float, float], list[Button]]:
    n = len(labels)
    cols = 1 if n <= 4 and rng.random() < 0.5 else (2 if n <= 8 or rng.random() < 0.5 else 3)
    radius = float(rng.uniform(0.010, 0.015))
    bezel = float(rng.uniform(0.0025, 0.004))
    gap = float(rng.uniform(0.014, 0.022))  # room for braille beside each button
    pitch_u = 2 * (radius + bezel) + gap
    pitch_v = 2 * (radius + bezel) + float(rng.uniform(0.010, 0.018))
    margin = float(rng.uniform(0.018, 0.026))
    header = float(rng.uniform(0.030, 0.040))  # engraved maker's plaque at the top
    return grid_buttons(labels, cols, radius, bezel, gap, pitch_u, pitch_v, margin, header)


def floor_label(floor: int) -> str:
    """How a panel labels a floor: G for the ground floor, B1, B2 … below it."""
    return "G" if floor == 0 else (f"B{-floor}" if floor < 0 else str(floor))


def grid_buttons(
    labels: list[str],
    cols: int,
    radius: float,
    bezel: float,
    gap: float,
    pitch_u: float,
    pitch_v: float,
    margin: float,
    header: float,
) -> tuple[tuple[float, float], list[Button]]:
    """Buttons in rows of ``cols`` from the top left under a header (m); the plate's size."""
    rows = -(-len(labels) // cols)
    width = cols * pitch_u + 2 * margin
    height = rows * pitch_v + header + 2 * margin
    top = 0.5 * height - margin - header
    left = -0.5 * width + margin
    buttons = []
    for i, label in enumerate(labels):
        r, c = divmod(i, cols)
        # Braille sits right of each button, so the button is shifted left inside its cell.
        u = left + (c + 0.5) * pitch_u - 0.25 * gap
        v = top - (r + 0.5) * pitch_v
        buttons.append(Button(i, label, (u, v), radius, bezel))
    return (width, height), buttons


def wall_pose(
    camera_home: np.ndarray,
    distance_m: float,
    yaw_rad: float,
    pitch_rad: float,
    offset_uv_m: tuple[float, float],
) -> np.ndarray:
    # Facing the arm: the normal points back along -x of the base, then tilted a little.
    normal = rot_z(yaw_rad) @ rot_y(pitch_rad) @ np.array([-1.0, 0.0, 0.0])
    up = np.array([0.0, 0.0, 1.0])
    u = np.cross(up, normal)
    u /= np.linalg.norm(u)
    v = np.cross(normal, u)
    c = camera_home[:3, 3]
    axis = camera_home[:3, 2]
    # The wall passes through the point distance_m along the optical axis at home.
    hit = c + axis * distance_m
    origin = hit + offset_uv_m[0] * u + offset_uv_m[1] * v
    # Put the origin exactly on the plane through ``hit``.
    origin = origin - normal * np.dot(origin - hit, normal)
    return make_pose(np.column_stack([u, v, normal]), origin)


def build_scene(
    rng: np.random.Generator,
    camera_home: np.ndarray,
    fx_px: float,
    size_px: tuple[int, int],
    style: str = "elevator",
) -> Scene:
    """Lay out a wall and panel that the camera at ``camera_home`` sees whole from 30–50 cm."""
    width_px, height_px = size_px
    for _ in range(200):
        n = int(rng.integers(4, 13))
        labels = _labels(rng, n)
        plate, buttons = _layout(rng, labels)
        distance = float(rng.uniform(0.34, 0.47))
        yaw = float(np.deg2rad(rng.uniform(-8.0, 8.0)))
        pitch = float(np.deg2rad(rng.uniform(-5.0, 5.0)))
        offset = (float(rng.uniform(-0.04, 0.04)), float(rng.uniform(-0.03, 0.03)))
        pose = wall_pose(camera_home, distance, yaw, pitch, offset)
        scene = Scene(pose, plate, buttons, style)
        if fits_in_view(scene, camera_home, fx_px, width_px, height_px):
            return scene
    raise RuntimeError("could not lay out a panel that fits the home view")


def fits_in_view(
    scene: Scene, camera_home: np.ndarray, fx_px: float, width_px: int, height_px: int
) -> bool:
    corners_base = np.array([scene.to_base(c) for c in scene.plate_corners_wall()])
    cam_from_base = invert(camera_home)
    pts = corners_base @ cam_from_base[:3, :3].T + cam_from_base[:3, 3]
    if np.any(pts[:, 2] < 0.30) or np.any(pts[:, 2] > 0.50):
        return False
    u = fx_px * pts[:, 0] / pts[:, 2]
    v = fx_px * pts[:, 1] / pts[:, 2]
    margin = 0.08
    return bool(
        np.all(np.abs(u) < (0.5 - margin) * width_px)
        and np.all(np.abs(v) < (0.5 - margin) * height_px)
    )


def test_pattern_scene(camera_home: np.ndarray, rng: np.random.Generator) -> Scene:
    """A fixed, head-on layout for geometry tests; only the distance varies with the seed."""
    distance = float(rng.uniform(0.36, 0.44))
    pose = wall_pose(camera_home, distance, np.deg2rad(4.0), np.deg2rad(-3.0), (0.03, 0.0))
    buttons = [
        Button(i, str(i + 1), (u, v), 0.012, 0.003)
        for i, (u, v) in enumerate([(-0.025, 0.04), (0.025, 0.04), (-0.025, -0.02), (0.025, -0.02)])
    ]
    return Scene(pose, (0.10, 0.16), buttons, "test_pattern")
