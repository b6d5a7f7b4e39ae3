"""Issue 18: a tap within the client's reach of a button chooses it, a bare wall is refused,
and /api/buttons lists what the vision finds."""

from __future__ import annotations

import itertools
from typing import Any

import numpy as np
import pytest

from tests.web.conftest import Harness
from wheelarm.vision import button_choice
from wheelarm.vision.button_choice import MAX_SNAP_RADIUS_PX, NO_BUTTON

WALL_PX = (80.0, 420.0)  # bare wall, far from the panel at the home pose


def _pixels(truth: dict[str, Any]) -> dict[int, np.ndarray]:
    return {b["id"]: np.asarray(b["pixel"]) for b in truth["buttons"] if b["pixel"] is not None}


async def _lowest_left_button(harness: Harness) -> np.ndarray:
    """The panel's lowest button (B2, alone in its row): a tap left of it is near it alone."""
    await harness.clock.advance(0.3)
    pixels = _pixels(await harness.get_json("/api/sim/truth"))
    return max(pixels.values(), key=lambda p: float(p[1]))


async def _preview(harness: Harness, x: float, y: float, **extra: Any) -> Any:
    body = {"x": x, "y": y, "confirm": False, **extra}
    return await harness.post("/api/target", body)


async def test_a_tap_within_the_client_s_reach_chooses_the_button(harness: Harness) -> None:
    button = await _lowest_left_button(harness)
    tap = (float(button[0]) - 45.0, float(button[1]) + 4.0)  # outside it, 45 px off its centre
    resp = await _preview(harness, *tap, snap_radius_px=55.0)
    assert resp.status == 200, await resp.text()
    preview = await resp.json()
    assert preview["snapped"] is True and preview["snap_radius_px"] == 55.0
    assert float(np.hypot(preview["x"] - button[0], preview["y"] - button[1])) < 3.0
    assert preview["button"]["x"] == preview["x"] and 10 < preview["button"]["radius_px"] < 30
    # The configured reach (30 px) alone does not get there: the old answer, the tap itself.
    old = await (await _preview(harness, *tap)).json()
    assert old["snapped"] is False and (old["x"], old["y"]) == tap


async def test_a_tap_on_a_bare_wall_is_refused_with_a_hint(harness: Harness) -> None:
    await harness.clock.advance(0.3)
    resp = await _preview(harness, *WALL_PX, snap_radius_px=50)
    assert resp.status == 422
    assert (await resp.json())["error"] == NO_BUTTON
    resp = await harness.post(
        "/api/target", {"x": WALL_PX[0], "y": WALL_PX[1], "snap_radius_px": 50}
    )
    assert resp.status == 422 and (await resp.json())["error"] == NO_BUTTON
    assert not harness.app.task_running()
    # A client that sends no reach keeps the old contract: the bare point, unsnapped.
    resp = await _preview(harness, *WALL_PX)
    assert resp.status == 200 and (await resp.json())["snapped"] is False


async def test_the_reach_is_clamped_and_must_be_a_positive_number(harness: Harness) -> None:
    button = await _lowest_left_button(harness)
    on_it = (float(button[0]), float(button[1]))
    for sent, used in [(5.0, 30.0), (30, 30.0), (90.5, 90.5), (5000.0, MAX_SNAP_RADIUS_PX)]:
        resp = await _preview(harness, *on_it, snap_radius_px=sent)
        assert resp.status == 200, await resp.text()
        assert (await resp.json())["snap_radius_px"] == used, sent
    for bad in [0, -3.0, "40", True, [40]]:
        resp = await _preview(harness, *on_it, snap_radius_px=bad)
        assert resp.status == 400, bad
        assert "snap_radius_px" in (await resp.json())["error"]


async def test_a_confirmed_tap_near_a_button_aims_the_task_at_its_centre(harness: Harness) -> None:
    button = await _lowest_left_button(harness)
    body = {"x": float(button[0]) - 40.0, "y": float(button[1]), "snap_radius_px": 50.0}
    resp = await harness.post("/api/target", body)
    assert resp.status == 202, await resp.text()
    started = await resp.json()
    assert float(np.hypot(started["x"] - button[0], started["y"] - button[1])) < 3.0
    assert harness.app.task_running()
    await harness.post("/api/stop")


async def test_buttons_lists_every_button_in_reading_order(
    harness: Harness, monkeypatch: pytest.MonkeyPatch
) -> None:
    await harness.clock.advance(0.3)
    seq = (await harness.get_json("/api/status"))["frame_seq"]
    listed = await harness.get_json(f"/api/buttons?frame_seq={seq}")
    truth = _pixels(await harness.get_json("/api/sim/truth"))
    assert listed["frame_seq"] == seq and (listed["width"], listed["height"]) == (640, 480)
    found = [np.asarray((b["x"], b["y"])) for b in listed["buttons"]]
    assert len(found) == len(truth)
    for pixel in truth.values():
        assert min(float(np.hypot(*(f - pixel))) for f in found) < 3.0
    rows = [round(f[1] / 40.0) for f in found]
    assert rows == sorted(rows), "rows from the top"
    for a, b in itertools.pairwise(found):
        assert round(a[1] / 40.0) < round(b[1] / 40.0) or a[0] < b[0], "each row from the left"
    assert all(10 < b["radius_px"] < 30 for b in listed["buttons"])
    # The same frame again is not searched again: phones that ask together cost one search.
    monkeypatch.setattr(button_choice, "find_buttons", lambda *_: pytest.fail("searched again"))
    assert await harness.get_json(f"/api/buttons?frame_seq={seq}") == listed


async def test_buttons_of_a_frame_no_longer_kept_are_the_newest_frame_s(harness: Harness) -> None:
    await harness.clock.advance(0.3)
    listed = await harness.get_json("/api/buttons?frame_seq=999999")
    assert listed["frame_seq"] == (await harness.get_json("/api/status"))["frame_seq"]
    assert listed["buttons"]
    assert (await harness.get_json("/api/buttons"))["frame_seq"] == listed["frame_seq"]


async def test_buttons_needs_the_token_and_a_frame_number(harness: Harness) -> None:
    assert (await harness.client.get("/api/buttons")).status == 401
    for seq in ["-1", "x", "1e3", "9" * 40]:
        resp = await harness.client.get(f"/api/buttons?frame_seq={seq}", headers=harness.auth)
        assert resp.status == 400 and "frame_seq" in (await resp.json())["error"], seq
