"""Photo panels: a photo of a real panel and its annotated button boxes, mapped onto the wall."""

from __future__ import annotations

import json
import math
import xml.etree.ElementTree as ET
from dataclasses import dataclass
from pathlib import Path
from typing import TypeGuard

import cv2
import numpy as np

from wheelarm_sim.scene import Button, Scene, wall_pose
from wheelarm_sim.textures import PANEL_RES_M, Texture, pyramid

MAX_TEXTURE_PX = 4096  # a photo is shrunk to fit this, whatever its resolution
VIEW_FILL = 0.42  # the buttons' span may fill this fraction of the image each side of centre


class PhotoError(ValueError):
    """A photo panel's image or button file cannot be used; the message names file and reason."""


@dataclass(frozen=True)
class PhotoButton:
    """One annotated button: its label and its box in photo pixels (xmin, ymin, xmax, ymax)."""

    label: str
    box_px: tuple[float, float, float, float]


@dataclass(frozen=True)
class Photo:
    """A decoded photo (BGR) with its buttons, in the file's order."""

    image: np.ndarray
    buttons: tuple[PhotoButton, ...]


def read_photo(image_path: str, buttons_path: str) -> Photo:
    """Read and check a photo and its button boxes (Pascal VOC XML or a JSON list)."""
    image = _read_image(Path(image_path))
    buttons = _read_buttons(Path(buttons_path), image.shape[1], image.shape[0])
    return Photo(image, buttons)


def _read_image(path: Path) -> np.ndarray:
    if not path.is_file():
        raise PhotoError(f"{path}: no such image file")
    data = np.fromfile(path, np.uint8)
    image = cv2.imdecode(data, cv2.IMREAD_COLOR) if data.size else None
    if image is None:
        raise PhotoError(f"{path}: not a readable JPEG or PNG image")
    return image


def _read_buttons(path: Path, width_px: int, height_px: int) -> tuple[PhotoButton, ...]:
    if not path.is_file():
        raise PhotoError(f"{path}: no such button file")
    text = path.read_text(encoding="utf-8", errors="replace")
    if path.suffix.lower() == ".xml":
        buttons = _voc_buttons(path, text, width_px, height_px)
    elif path.suffix.lower() == ".json":
        buttons = _json_buttons(path, text)
    else:
        raise PhotoError(f"{path}: expected Pascal VOC (.xml) or a JSON list (.json)")
    if not buttons:
        raise PhotoError(f"{path}: no button boxes")
    for i, button in enumerate(buttons):
        xmin, ymin, xmax, ymax = button.box_px
        if not (xmin < xmax and ymin < ymax):
            raise PhotoError(
                f"{path}: button {i} ({button.label!r}): empty box {list(button.box_px)}"
            )
        if xmin < 0 or ymin < 0 or xmax > width_px or ymax > height_px:
            raise PhotoError(
                f"{path}: button {i} ({button.label!r}): box {list(button.box_px)} lies outside "
                f"the {width_px}×{height_px} image"
            )
    return tuple(buttons)


def _voc_buttons(path: Path, text: str, width_px: int, height_px: int) -> list[PhotoButton]:
    try:
        root = ET.fromstring(text)
    except ET.ParseError as exc:
        raise PhotoError(f"{path}: malformed XML ({exc})") from exc
    if root.tag != "annotation":
        raise PhotoError(f"{path}: not a Pascal VOC annotation (root <{root.tag}>)")
    size = root.find("size")
    if size is not None:
        declared = (_number(path, size, "width", "size"), _number(path, size, "height", "size"))
        if declared != (width_px, height_px):
            raise PhotoError(
                f"{path}: annotates a {declared[0]:g}×{declared[1]:g} image, the photo is "
                f"{width_px}×{height_px}"
            )
    buttons = []
    for i, obj in enumerate(root.iter("object")):
        box = obj.find("bndbox")
        if box is None:
            raise PhotoError(f"{path}: object {i} has no <bndbox>")
        xmin, ymin, xmax, ymax = (
            _number(path, box, k, f"object {i}") for k in ("xmin", "ymin", "xmax", "ymax")
        )
        label = (obj.findtext("name") or str(i)).strip()
        buttons.append(PhotoButton(label, (xmin, ymin, xmax, ymax)))
    return buttons


def _number(path: Path, element: ET.Element, tag: str, where: str) -> float:
    text = element.findtext(tag)
    try:
        value = float(text) if text is not None else math.nan
    except ValueError:
        value = math.nan
    if not math.isfinite(value):
        raise PhotoError(f"{path}: {where}: <{tag}> must be a number (got {text!r})")
    return value


def _json_buttons(path: Path, text: str) -> list[PhotoButton]:
    try:
        items = json.loads(text)
    except json.JSONDecodeError as exc:
        raise PhotoError(f"{path}: not valid JSON ({exc})") from exc
    if not isinstance(items, list):
        raise PhotoError(f'{path}: expected a list of {{"label": ..., "box": [...]}}')
    buttons = []
    for i, item in enumerate(items):
        box = item.get("box") if isinstance(item, dict) else None
        if not _is_box(box):
            raise PhotoError(f'{path}: item {i}: needs "box": [xmin, ymin, xmax, ymax] in pixels')
        xmin, ymin, xmax, ymax = (float(c) for c in box)
        buttons.append(PhotoButton(str(item.get("label", i)), (xmin, ymin, xmax, ymax)))
    return buttons


def _is_box(box: object) -> TypeGuard[list[float]]:
    if not isinstance(box, list) or len(box) != 4:
        return False
    return all(
        isinstance(c, int | float) and not isinstance(c, bool) and math.isfinite(c) for c in box
    )


@dataclass(frozen=True)
class PhotoPanel:
    """A photo scaled for the wall: the texture image, its texel size (m), the buttons."""

    image: np.ndarray
    res_m: float
    buttons: list[Button]

    @property
    def size_m(self) -> tuple[float, float]:
        return self.image.shape[1] * self.res_m, self.image.shape[0] * self.res_m


def photo_panel(photo: Photo, button_diameter_m: float) -> PhotoPanel:
    """Scale the photo so that its buttons have ``button_diameter_m`` on average; a photo finer
    than the panel texture's texel is shrunk to it (no detail would show anyway)."""
    sizes = [
        0.5 * ((b.box_px[2] - b.box_px[0]) + (b.box_px[3] - b.box_px[1])) for b in photo.buttons
    ]
    res_m = button_diameter_m / float(np.mean(sizes))
    h_px, w_px = photo.image.shape[:2]
    shrink = min(1.0, res_m / PANEL_RES_M, MAX_TEXTURE_PX / max(w_px, h_px))
    image = photo.image
    if shrink < 1.0:
        size = (max(1, round(w_px * shrink)), max(1, round(h_px * shrink)))
        image = cv2.resize(image, size, interpolation=cv2.INTER_AREA)
    scale_x = image.shape[1] / w_px
    res_m *= w_px / image.shape[1]
    width_m, height_m = image.shape[1] * res_m, image.shape[0] * res_m
    buttons = []
    for i, b in enumerate(photo.buttons):
        xmin, ymin, xmax, ymax = (c * scale_x for c in b.box_px)
        u = -0.5 * width_m + 0.5 * (xmin + xmax) * res_m
        v = 0.5 * height_m - 0.5 * (ymin + ymax) * res_m
        radius = 0.25 * ((xmax - xmin) + (ymax - ymin)) * res_m
        buttons.append(Button(i, b.label, (u, v), radius, 0.0))
    return PhotoPanel(image, res_m, buttons)


def photo_scene(
    panel: PhotoPanel,
    rng: np.random.Generator,
    camera_home: np.ndarray,
    fx_px: float,
    size_px: tuple[int, int],
) -> Scene:
    """The photo on a plate on the wall; the camera at home looks at the middle of its buttons
    from 36–44 cm, or from as far as 50 cm when the buttons need it to be seen whole."""
    us = [b.center_uv_m[0] for b in panel.buttons]
    vs = [b.center_uv_m[1] for b in panel.buttons]
    r = max(b.radius_m for b in panel.buttons)
    middle = (0.5 * (min(us) + max(us)), 0.5 * (min(vs) + max(vs)))
    half_span = (0.5 * (max(us) - min(us)) + r, 0.5 * (max(vs) - min(vs)) + r)
    needed_m = max(half_span[i] * fx_px / (VIEW_FILL * size_px[i]) for i in (0, 1))
    distance = min(0.5, max(float(rng.uniform(0.36, 0.44)), needed_m))
    yaw = float(np.deg2rad(rng.uniform(-6.0, 6.0)))
    pitch = float(np.deg2rad(rng.uniform(-4.0, 4.0)))
    pose = wall_pose(camera_home, distance, yaw, pitch, (-middle[0], -middle[1]))
    return Scene(pose, panel.size_m, panel.buttons, "photo", finish="photo")


def photo_texture(panel: PhotoPanel) -> tuple[Texture, np.ndarray]:
    """The photo as the plate's texture, and its cap mask (button id + 1 inside each button)."""
    h_px, w_px = panel.image.shape[:2]
    width_m, height_m = panel.size_m
    origin = (-0.5 * width_m + 0.5 * panel.res_m, 0.5 * height_m - 0.5 * panel.res_m)
    tex = Texture(pyramid(panel.image), origin, panel.res_m)
    mask = np.zeros((h_px, w_px), np.uint8)
    for b in panel.buttons:
        x, y = tex.texel(*b.center_uv_m)
        centre = (round(float(x) * 16), round(float(y) * 16))
        cv2.circle(mask, centre, round(b.radius_m / panel.res_m * 16), b.id + 1, -1, cv2.LINE_8, 4)
    return tex, mask
