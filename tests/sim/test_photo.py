"""Photo panels: a synthesised panel photo with VOC or JSON boxes, pressable, and its errors."""

from __future__ import annotations

import json
from pathlib import Path

import cv2
import numpy as np
import pytest
from wheelarm_sim.world import SimWorld

from wheelarm.clock import LockstepClock
from wheelarm.config import load_config
from wheelarm.errors import ConfigError

from .conftest import CONFIG, Rig
from .test_contact import place_finger_before, push_until, retract

BOX_PX = 40  # each synthesised button's box side
LABELS = ("5", "6", "3", "4", "1", "2")


def synthesise_panel(folder: Path) -> tuple[Path, list[tuple[str, list[int]]]]:
    """A 300×400 photo of a brushed plate with two columns of round buttons; their boxes."""
    rng = np.random.default_rng(7)
    grain = cv2.GaussianBlur(rng.normal(0, 1, (400, 300)).astype(np.float32), (0, 0), 8, 0.6)
    plate = np.clip(160 + 20 * grain / grain.std(), 0, 255).astype(np.uint8)
    image = cv2.cvtColor(plate, cv2.COLOR_GRAY2BGR)
    boxes = []
    for i, label in enumerate(LABELS):
        row, col = divmod(i, 2)
        cx, cy = 100 + 100 * col, 100 + 90 * row
        cv2.circle(image, (cx, cy), BOX_PX // 2, (40, 40, 40), -1, cv2.LINE_AA)
        cv2.putText(
            image, label, (cx - 8, cy + 9), cv2.FONT_HERSHEY_SIMPLEX, 0.8, (230, 230, 230), 2
        )
        half = BOX_PX // 2
        boxes.append((label, [cx - half, cy - half, cx + half, cy + half]))
    path = folder / "panel.jpg"
    cv2.imwrite(str(path), image)
    return path, boxes


def write_voc(path: Path, boxes: list[tuple[str, list[int]]], size: tuple[int, int]) -> Path:
    objects = "".join(
        f"<object><name>{label}</name><bndbox><xmin>{b[0]}</xmin><ymin>{b[1]}</ymin>"
        f"<xmax>{b[2]}</xmax><ymax>{b[3]}</ymax></bndbox></object>"
        for label, b in boxes
    )
    path.write_text(
        f"<annotation><filename>panel.jpg</filename><size><width>{size[0]}</width>"
        f"<height>{size[1]}</height><depth>3</depth></size>{objects}</annotation>"
    )
    return path


@pytest.fixture
def photo(tmp_path: Path) -> tuple[Path, Path, Path]:
    image, boxes = synthesise_panel(tmp_path)
    voc = write_voc(tmp_path / "panel.xml", boxes, (300, 400))
    listed = tmp_path / "panel.json"
    listed.write_text(json.dumps([{"label": label, "box": box} for label, box in boxes]))
    return image, voc, listed


def photo_overrides(image: Path, buttons: Path, *more: str) -> list[str]:
    return ["sim.scene=photo", f"sim.photo.image={image}", f"sim.photo.buttons={buttons}", *more]


def test_annotated_boxes_become_buttons_of_the_given_diameter(photo) -> None:
    image, voc, listed = photo
    worlds = [
        SimWorld(
            load_config(CONFIG, ["sim.clock=lockstep", *photo_overrides(image, b)]), LockstepClock()
        )
        for b in (voc, listed)
    ]
    for world in worlds:
        buttons = world.scene.buttons
        assert [b.label for b in buttons] == list(LABELS)
        assert [b.id for b in buttons] == list(range(len(LABELS)))
        for b in buttons:
            assert 2 * b.radius_m == pytest.approx(0.025)
        # 100 px between the columns is 100 / 40 button diameters.
        assert buttons[1].center_uv_m[0] - buttons[0].center_uv_m[0] == pytest.approx(0.0625)
        assert world.scene.plate_size_m == pytest.approx((300 / 40 * 0.025, 400 / 40 * 0.025))
    assert worlds[0].scene.buttons == worlds[1].scene.buttons
    bigger = SimWorld(
        load_config(
            CONFIG,
            [
                "sim.clock=lockstep",
                *photo_overrides(image, voc, "sim.photo.button_diameter_m=0.03"),
            ],
        ),
        LockstepClock(),
    )
    assert 2 * bigger.scene.buttons[0].radius_m == pytest.approx(0.03)


def test_the_photo_is_rendered_with_its_buttons_where_the_truth_says(photo) -> None:
    image, voc, _ = photo
    config = load_config(
        CONFIG, ["sim.clock=lockstep", "sim.image_noise=0", *photo_overrides(image, voc)]
    )
    world = SimWorld(config, LockstepClock())
    frame = world.render_now()
    truth = world.truth()
    assert all(b["pixel"] is not None for b in truth["buttons"]), "every button in the home view"
    grey = cv2.cvtColor(frame, cv2.COLOR_BGR2GRAY).astype(float)
    angles = np.linspace(0, 2 * np.pi, 24, endpoint=False)
    for b in truth["buttons"]:
        u, v = b["pixel"]
        depth_m = float(np.linalg.inv(world.true_camera_pose())[2, :3] @ b["center_base_m"])
        depth_m += float(np.linalg.inv(world.true_camera_pose())[2, 3])
        r_px = world.lens.K[0, 0] * b["radius_m"] / depth_m

        def ring(radius_px: float, u: float = u, v: float = v) -> float:
            xs = np.round(u + radius_px * np.cos(angles)).astype(int)
            ys = np.round(v + radius_px * np.sin(angles)).astype(int)
            return float(grey[ys, xs].mean())

        # The dark cap's rim inside, the light plate outside: the button is where the truth says.
        assert ring(0.8 * r_px) < 90
        assert ring(1.4 * r_px) > 130


async def test_a_photo_button_is_pressable(rig_factory, photo) -> None:
    image, voc, _ = photo
    rig: Rig = await rig_factory(*photo_overrides(image, voc))
    world = rig.world
    for button in (world.scene.buttons[3], world.scene.buttons[0]):
        place_finger_before(world, button.center_uv_m, 0.003)
        await push_until(rig, 3.0)
        await retract(rig)
        press = world.truth()["presses"][-1]
        assert press["button"] == button.id and press["label"] == button.label
        assert press["registered"] and press["duration_s"] > 0.0
    assert [c["surface"] for c in world.truth()["contacts"]] == ["cap", "cap"]


def config_error(*overrides: str) -> str:
    with pytest.raises(ConfigError) as info:
        load_config(CONFIG, list(overrides))
    return str(info.value)


def test_bad_photo_input_is_a_config_error_naming_file_and_reason(photo, tmp_path) -> None:
    image, voc, _ = photo
    missing = tmp_path / "nope.jpg"
    assert f"{missing}: no such image file" in config_error(*photo_overrides(missing, voc))
    junk = tmp_path / "junk.png"
    junk.write_bytes(b"not an image at all")
    assert f"{junk}: not a readable JPEG or PNG image" in config_error(*photo_overrides(junk, voc))
    broken = tmp_path / "broken.xml"
    broken.write_text("<annotation><object><name>1</name></annotation>")
    assert f"{broken}: malformed XML" in config_error(*photo_overrides(image, broken))
    outside = write_voc(tmp_path / "outside.xml", [("7", [250, 10, 320, 60])], (300, 400))
    message = config_error(*photo_overrides(image, outside))
    assert f"{outside}: button 0 ('7'): box [250.0, 10.0, 320.0, 60.0] lies outside" in message
    none = write_voc(tmp_path / "none.xml", [], (300, 400))
    assert f"{none}: no button boxes" in config_error(*photo_overrides(image, none))
    other_size = write_voc(tmp_path / "size.xml", [("1", [1, 1, 20, 20])], (640, 480))
    assert "annotates a 640×480 image, the photo is 300×400" in config_error(
        *photo_overrides(image, other_size)
    )
    bad_json = tmp_path / "bad.json"
    bad_json.write_text('[{"label": "1", "box": [1, 2, 3]}]')
    assert f"{bad_json}: item 0: needs" in config_error(*photo_overrides(image, bad_json))
    assert "scene photo needs photo.image and photo.buttons" in config_error("sim.scene=photo")
    assert "sim.photo" in config_error(*photo_overrides(image, broken))
