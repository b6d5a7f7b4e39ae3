"""Write the README's GUI screenshots (docs/gui-*.png) from the real app on the simulator.

Run: python tests/browser/take_screenshots.py [NAME ...]   (needs playwright and Debian's
chromium); with names (``gui-portrait-failed``) only those shots are taken again.

Each shot is a fresh phone: paired, live picture, round-trip time shown. ``confirm`` taps the
button nearest the image centre and waits for the server's snapped answer; ``task`` confirms it
too and waits until the arm approaches the button, so the stream shows the vision's overlays and
the planned finger path; ``power-off`` taps the Arm button, which asks before switching off;
``keyboard`` tabs to the left stick, to show the focus ring a keyboard user sees;
``zoom-confirm`` zooms in 2× and then taps, to show the close-up of the chosen button;
``scanning`` turns the scan on and shows the first button on offer; ``failed`` confirms, then
freezes the simulated camera during the approach until the task gives up. The ``task`` and
``failed`` shots run on simulated lockstep time, which waits for the vision: on a busy machine
the real-time simulator may not map the panel before the task's timeout.
"""

from __future__ import annotations

import sys
from pathlib import Path
from typing import Any

from app_server import REPO, AppServer
from gui_helpers import Phone, chromium_path, launch_args

TOKEN = "screenshot-token"
DOCS = REPO / "docs"
PORTRAIT = {"width": 390, "height": 844}  # a common phone (CSS pixels)
LANDSCAPE = {"width": 844, "height": 390}
TABLET = {"width": 1024, "height": 768}
REALTIME_SHOTS = [
    ("gui-portrait", PORTRAIT, ""),
    ("gui-landscape", LANDSCAPE, ""),
    ("gui-portrait-confirm", PORTRAIT, "confirm"),
    ("gui-portrait-power-off", PORTRAIT, "power-off"),
    ("gui-landscape-keyboard", LANDSCAPE, "keyboard"),
    ("gui-portrait-zoom-confirm", PORTRAIT, "zoom-confirm"),
    ("gui-portrait-scanning", PORTRAIT, "scanning"),
    ("gui-tablet", TABLET, ""),
]
LOCKSTEP_SHOTS = [
    ("gui-portrait-task", PORTRAIT, "task"),
    ("gui-portrait-failed", PORTRAIT, "failed"),
]
TASK_WAIT_MS = 90000


def tap_central_button(phone: Phone, app: AppServer) -> None:
    truth = app.truth()
    seen = [b for b in truth["buttons"] if b["pixel"] is not None]
    button = min(seen, key=lambda b: (b["pixel"][0] - 320) ** 2 + (b["pixel"][1] - 240) ** 2)
    phone.page.touchscreen.tap(*phone.video_point(*button["pixel"], 640, 480))
    phone.page.wait_for_function(
        "document.getElementById('task-title').textContent === 'Press this button?'"
    )


def shoot(browser: Any, app: AppServer, name: str, viewport: dict[str, int], action: str) -> Path:
    context = browser.new_context(
        viewport=viewport, has_touch=True, is_mobile=True, device_scale_factor=2
    )
    phone = Phone(context.new_page())
    phone.page.goto(f"{app.url}/?token={TOKEN}")
    phone.wait_frames(5)
    phone.page.wait_for_function("/\\d+ ms/.test(document.getElementById('conn-text').textContent)")
    if action == "zoom-confirm":
        phone.page.click("[data-testid=zoom]")
        phone.page.wait_for_function("document.querySelector('[data-testid=video]').dataset.zoom")
    if action in ("confirm", "task", "zoom-confirm", "failed"):
        tap_central_button(phone, app)
    if action == "scanning":
        phone.page.click("[data-testid=scan]")
        phone.page.wait_for_function(
            "document.querySelector('[data-testid=video]').dataset.highlight"
        )
    if action == "power-off":
        phone.page.click("[data-testid=power]")
        phone.page.wait_for_selector("[data-testid=power-off]", state="visible")
    if action == "keyboard":
        for _ in range(5):  # pair, power, zoom, scan, the left stick
            phone.page.keyboard.press("Tab")
        assert phone.page.evaluate("document.activeElement.id") == "joystick-translate"
    if action == "task":
        phone.page.click("[data-testid=confirm]")
        phone.wait_attr("status", "data-state", "approaching", TASK_WAIT_MS)
        phone.page.wait_for_function(
            "document.querySelector('[data-testid=status]').innerText.includes('cm away')"
        )
    if action == "failed":
        # The camera freezing mid-approach: the task gives up and says why and what to do.
        phone.page.click("[data-testid=confirm]")
        phone.wait_attr("status", "data-state", "approaching", TASK_WAIT_MS)
        key = phone.received_of("hello")[-1]["client_key"]  # the controller's to inject
        app.post("/api/sim/fault", {"kind": "camera_freeze", "duration_s": 3600}, client_key=key)
        phone.wait_attr("status", "data-state", "aborted", TASK_WAIT_MS)
        app.request("DELETE", "/api/sim/fault", client_key=key)
        phone.page.wait_for_function(
            "!document.querySelector('[data-testid=status]').innerText.includes('injected fault')"
        )
    else:
        phone.wait_frames(2)
    path = DOCS / f"{name}.png"
    phone.page.screenshot(path=str(path))
    if action == "task":
        app.post("/api/stop")
    context.close()
    if action == "task":
        app.post("/api/power", {"on": True})  # the phone is gone: a script may switch again
    return path


def main(names: list[str]) -> int:
    from playwright.sync_api import sync_playwright

    known = {shot[0] for shot in REALTIME_SHOTS + LOCKSTEP_SHOTS}
    unknown = sorted(set(names) - known)
    if unknown:
        print(f"no such shot: {', '.join(unknown)} (known: {', '.join(sorted(known))})")
        return 2

    path = chromium_path()
    if path is None:
        print("chromium is not installed (apt-get install chromium)", file=sys.stderr)
        return 1
    DOCS.mkdir(exist_ok=True)
    with sync_playwright() as pw:
        browser = pw.chromium.launch(executable_path=path, args=launch_args())
        for overrides, all_shots in [
            ((), REALTIME_SHOTS),
            (("sim.clock=lockstep",), LOCKSTEP_SHOTS),
        ]:
            shots = [shot for shot in all_shots if not names or shot[0] in names]
            if not shots:
                continue
            app = AppServer(TOKEN, overrides).start()
            try:
                for name, viewport, action in shots:
                    print(shoot(browser, app, name, viewport, action))
            finally:
                app.stop()
        browser.close()
    return 0


if __name__ == "__main__":
    sys.exit(main(sys.argv[1:]))
