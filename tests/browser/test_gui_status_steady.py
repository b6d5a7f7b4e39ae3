"""Issue 29: a status line that holds still, a picture that never moves with it, a done message
that names the button, and every reason the code can give fitting the status box whole.

Driven by the protocol double replaying a slow press's statuses (the real app held to 0.3 of a
core is too slow for a test on a shared machine): the causes of the slowness alternate from one
status to the next, as the control loop reports them cycle by cycle.
"""

from __future__ import annotations

import re
import time
from collections.abc import Callable
from typing import Any

import pytest
from gui_helpers import Phone
from protocol_double import ProtocolDouble

from tests.test_abort_reasons import REASONS

pytestmark = pytest.mark.browser

TOKEN = "steady-token"
MAX_HEADLINES = 15  # from the touch to the done message (issue 29)
# Everything that must not move while the words change: the picture, its tools, STOP.
STILL = ("video", "zoom", "scan", "stop")

_WATCH = """
(ids) => {
  const box = (id) => {
    const r = document.querySelector(`[data-testid=${id}]`).getBoundingClientRect();
    return [r.x, r.y, r.width, r.height].map((v) => v.toFixed(1)).join(" ");
  };
  const main = document.getElementById("status-main");
  window.__headlines = [main.textContent];
  window.__boxes = [];
  const still = () => window.__boxes.push(ids.map(box).join(" | "));
  new MutationObserver(() => {
    const text = main.textContent;
    if (text !== window.__headlines.at(-1)) window.__headlines.push(text);
    still();
  }).observe(main, { childList: true, characterData: true, subtree: true });
  new MutationObserver(still).observe(document.getElementById("status-details"), {
    childList: true, characterData: true, subtree: true,
  });
}
"""


def open_phone(new_phone: Callable[..., Phone], double: ProtocolDouble, viewport: str) -> Phone:
    p = new_phone(viewport)
    p.page.goto(f"{double.url}/#token={TOKEN}")
    p.wait_frames(2)
    p.page.wait_for_function("document.body.dataset.controller === 'true'")
    return p


def confirm_starts_selecting(double: ProtocolDouble) -> None:
    """As the real server: a confirmed touch starts in "selecting", not straight at the button."""
    original = double._on_command

    async def selecting_first(cid: int, ws: Any, msg: dict[str, Any]) -> None:
        await original(cid, ws, msg)
        if msg.get("type") == "target" and msg.get("confirm"):
            double.s.state = "selecting"

    double._on_command = selecting_first  # type: ignore[method-assign]


def replay_a_slow_press(double: ProtocolDouble, button: str) -> None:
    """A 0.3-core press in 24 s: every 0.2 s a status whose pacing cause differs from the last."""
    s = double.s
    causes = ["waiting_for_vision", "slow_vision", "ok", "waiting_for_vision", "slow_vision"]

    def run(state: str, seconds: float, step: Callable[[int], None]) -> None:
        s.state = state
        for i in range(int(seconds / 0.2)):
            step(i)
            time.sleep(0.2)

    def mapping(i: int) -> None:
        s.motion_mode, s.motion = "guarded", causes[i % len(causes)]
        s.range_status = "no_echo" if i < 10 and i % 3 == 0 else "ok"  # a flickering sonar
        s.scale_samples, s.scale_converged = min(i // 3, 9), i >= 27
        s.task = {"action": "press", "knocked": 0, "busy": i >= 12, "button": button}

    def approaching(i: int) -> None:
        s.motion_mode, s.motion = "pbvs", causes[(i * 7) % len(causes)]
        s.camera_m = [0.0, 0.0, 0.30 - 0.004 * i]
        s.task = {"action": "press", "knocked": 0, "busy": 15 <= i < 40, "button": button}

    def steady(i: int) -> None:
        s.motion_mode, s.motion = "guarded", "ok"
        s.task = {"action": "press", "knocked": 0, "busy": False, "button": button}

    run("selecting", 0.6, steady)
    run("mapping", 6.0, mapping)
    run("approaching", 10.0, approaching)
    s.camera_m = [0.0, 0.0, 0.09]
    run("pressing", 3.0, steady)
    run("retracting", 3.0, steady)
    s.task, s.motion_mode, s.motion = None, "hold", "ok"
    s.last_task = {"outcome": "done", "reason": None, "duration_s": 24.4, "button": button}
    s.state = "done"


@pytest.mark.slow
@pytest.mark.parametrize("viewport", ["phone_tall", "phone_landscape"])
def test_a_slow_press_changes_the_headline_rarely_and_the_picture_never_moves(
    new_phone: Callable[..., Phone], double: ProtocolDouble, viewport: str
) -> None:
    confirm_starts_selecting(double)
    phone = open_phone(new_phone, double, viewport)
    phone.page.evaluate(_WATCH, list(STILL))
    phone.page.touchscreen.tap(*phone.video_point(320, 240, 640, 480))
    phone.page.wait_for_selector("[data-testid=confirm]:not([disabled])")
    phone.page.click("[data-testid=confirm]")
    phone.page.wait_for_function("document.getElementById('status-main').textContent")
    # The double's buttons lie one under another: the middle one, by its place.
    replay_a_slow_press(double, "in the middle")
    phone.wait_attr("status", "data-state", "done")
    main = phone.page.inner_text("#status-main")
    assert main == "Done: pressed the button in the middle in 24 s."
    headlines = phone.page.evaluate("window.__headlines")[1:]  # from the touch on
    assert headlines[-1] == main
    assert len(headlines) <= MAX_HEADLINES, headlines
    # Alternating causes never reached the headline, nor the screen reader that reads it.
    assert not [h for h in headlines if re.search("catch up|Vision is slow", h)], headlines
    assert "Ready: tap a button in the picture." not in headlines, headlines  # no flash of it
    boxes = phone.page.evaluate("window.__boxes")
    assert len(boxes) > 20  # the facts changed often: each time the boxes were measured
    assert len(set(boxes)) == 1, sorted(set(boxes))
    # Only the headline is a live region: the facts under it change without being announced.
    assert phone.page.get_attribute("#status-main", "aria-live") == "polite"
    assert phone.page.get_attribute("#status-details", "aria-live") is None
    assert phone.js_errors == []


def filled(template: str) -> str:
    """A reason as the user reads it: numbers where numbers go, else a device's fault text."""
    numbered = re.sub(r"\{\}(?= (N|mm|cm|s|frames/s|sonar)\b)", "12.3", template)
    return numbered.replace("{}", "arm read failed: servo bus timeout")


@pytest.mark.parametrize("viewport", ["phone_portrait", "phone_landscape"])
def test_every_reason_in_the_code_fits_the_status_box_whole(
    new_phone: Callable[..., Phone], double: ProtocolDouble, viewport: str
) -> None:
    phone = open_phone(new_phone, double, viewport)
    still = [phone.page.locator(f"[data-testid={t}]").bounding_box() for t in STILL]
    for template in sorted(REASONS):
        reason = filled(template)
        double.s.state = "idle"
        phone.page.wait_for_function(
            "document.getElementById('status-main').textContent.startsWith('Ready')"
        )
        double.s.state = "aborted"
        double.s.last_task = {"outcome": "aborted", "reason": reason, "duration_s": 31.0}
        phone.page.wait_for_function(
            "document.getElementById('status-main').textContent.startsWith('Gave up')"
        )
        assert phone.page.inner_text("#status-main") == f"Gave up on the press: {reason}."
        fits = phone.page.locator("[data-testid=status]").evaluate(
            "el => el.scrollHeight <= el.clientHeight + 1 && el.scrollWidth <= el.clientWidth + 1"
        )
        assert fits, f"cut off in {viewport}: {reason}"
        now = [phone.page.locator(f"[data-testid={t}]").bounding_box() for t in STILL]
        assert now == still, f"{reason!r} moved the picture or its tools"
