"""The tap preview: snapped to the button of the frame the user saw, the tap echoed."""

from __future__ import annotations

from typing import Any

import numpy as np

from tests.web.conftest import Harness

# A turn shifts the image sideways; the buttons of the sim panel sit ~50 px apart.
MIN_SHIFT_PX = 12.0


def _pixels(truth: dict[str, Any]) -> dict[int, np.ndarray]:
    return {b["id"]: np.asarray(b["pixel"]) for b in truth["buttons"] if b["pixel"] is not None}


def _central(pixels: dict[int, np.ndarray]) -> int:
    return min(pixels, key=lambda i: float(np.hypot(*(pixels[i] - (320.0, 240.0)))))


async def test_preview_snaps_on_the_frame_the_user_saw(harness: Harness) -> None:
    await harness.clock.advance(0.3)
    seen_seq = (await harness.get_json("/api/status"))["frame_seq"]
    seen = _pixels(await harness.get_json("/api/sim/truth"))
    button = _central(seen)
    # Turn the camera until no button sits near where that button was in the seen frame.
    for _ in range(40):
        resp = await harness.post("/api/jog", {"linear": [0, 0, 0], "angular": [0, 0.3, 0]})
        assert resp.status == 200, await resp.text()
        await harness.clock.advance(0.03)
        now = _pixels(await harness.get_json("/api/sim/truth"))
        if all(np.hypot(*(p - seen[button])) > MIN_SHIFT_PX + 3 for p in now.values()):
            break
    await harness.post("/api/jog", {"linear": [0, 0, 0], "angular": [0, 0, 0]})
    await harness.clock.advance(0.2)
    now = _pixels(await harness.get_json("/api/sim/truth"))
    assert all(np.hypot(*(p - seen[button])) > MIN_SHIFT_PX for p in now.values())
    assert (await harness.get_json("/api/status"))["frame_seq"] > seen_seq

    tap = seen[button] + (5.0, -3.0)  # a shaky tap on the button as it was on screen
    body = {"x": float(tap[0]), "y": float(tap[1]), "frame_seq": seen_seq, "confirm": False}
    resp = await harness.post("/api/target", body)
    assert resp.status == 200, await resp.text()
    preview = await resp.json()
    assert preview["snapped"] is True
    miss = float(np.hypot(preview["x"] - seen[button][0], preview["y"] - seen[button][1]))
    assert miss < 3.0, f"snapped {miss:.1f} px from the button in the frame the user saw"
    assert preview["tap"] == [body["x"], body["y"]] and preview["frame_seq"] == seen_seq
    assert not harness.app.task_running()  # a preview starts nothing


async def test_preview_of_a_frame_no_longer_kept_uses_the_newest(harness: Harness) -> None:
    await harness.clock.advance(0.3)
    pixels = _pixels(await harness.get_json("/api/sim/truth"))
    u, v = pixels[_central(pixels)]
    body = {"x": float(u) + 4.0, "y": float(v), "frame_seq": 1_000_000, "confirm": False}
    resp = await harness.post("/api/target", body)
    assert resp.status == 200, await resp.text()
    preview = await resp.json()
    assert preview["snapped"] is True
    assert float(np.hypot(preview["x"] - u, preview["y"] - v)) < 3.0


async def test_the_vision_hands_out_the_frames_it_keeps_by_number(harness: Harness) -> None:
    await harness.clock.advance(0.3)
    seen = harness.app.topics.frames.latest()
    assert seen is not None
    await harness.clock.advance(5.0 / harness.app.config.sim.camera_fps)
    newest = harness.app.topics.frames.latest()
    assert newest is not None and newest.seq > seen.seq
    vision = harness.app.vision
    # The very frames published: the one the user saw is still there after newer ones came.
    assert vision.frame(seen.seq) is seen and vision.frame(newest.seq) is newest
    assert vision.frame(newest.seq + 1_000) is None
