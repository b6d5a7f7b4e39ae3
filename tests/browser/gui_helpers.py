"""A phone in the browser tests: a Playwright page plus touch, geometry and socket recording."""

from __future__ import annotations

import json
import shutil
import time
from pathlib import Path
from typing import Any

_CHROMIUM_ARGS = [
    "--headless",
    "--no-sandbox",
    "--disable-gpu",
    "--disable-quic",
    "--no-first-run",
    "--disable-background-networking",
    "--disable-component-update",
    "--disable-sync",
]

# CSS-pixel viewports of common devices; touch on, as on the phone.
VIEWPORTS: dict[str, dict[str, int]] = {
    "phone_portrait": {"width": 390, "height": 664},  # the browser's bars take the rest
    "phone_tall": {"width": 390, "height": 844},  # the same phone, the page as a home-screen app
    "phone_landscape": {"width": 844, "height": 390},
    "phone_large": {"width": 412, "height": 915},  # a large Android phone, as a home-screen app
    "tablet_portrait": {"width": 768, "height": 1024},
    "tablet_tall": {"width": 820, "height": 1180},
    "tablet_landscape": {"width": 1024, "height": 768},
}


def chromium_path() -> str | None:
    for candidate in ("/usr/bin/chromium", shutil.which("chromium")):
        if candidate and Path(candidate).exists():
            return candidate
    return None


def launch_args() -> list[str]:
    """Flags for Debian's chromium in a container: no sandbox, no GPU, no background traffic."""
    return list(_CHROMIUM_ARGS)


class Phone:
    """One browser context = one paired phone; records every WebSocket message the page sends."""

    def __init__(self, page: Any) -> None:
        self.page = page
        self.js_errors: list[str] = []
        self.sent: list[tuple[float, dict[str, Any]]] = []
        self.received: list[tuple[float, dict[str, Any]]] = []
        self.sockets: list[Any] = []
        self._cdp: Any = None
        page.on("pageerror", lambda exc: self.js_errors.append(str(exc)))
        page.on("websocket", self._on_socket)

    def _on_socket(self, ws: Any) -> None:
        self.sockets.append(ws)
        ws.on("framesent", lambda payload: self._record(self.sent, payload))
        ws.on("framereceived", lambda payload: self._record(self.received, payload))

    @staticmethod
    def _record(into: list[tuple[float, dict[str, Any]]], payload: Any) -> None:
        if isinstance(payload, str):
            into.append((time.monotonic(), json.loads(payload)))

    def sent_of(self, kind: str) -> list[dict[str, Any]]:
        return [msg for _, msg in self.sent if msg.get("type") == kind]

    def received_of(self, kind: str) -> list[dict[str, Any]]:
        return [msg for _, msg in self.received if msg.get("type") == kind]

    # geometry -----------------------------------------------------------------------------

    def center(self, testid: str) -> tuple[float, float]:
        """The middle of the element with that test id, in CSS px of the page."""
        box = self.page.locator(f"[data-testid={testid}]").bounding_box()
        assert box is not None, f"{testid} is not laid out"
        return box["x"] + box["width"] / 2, box["y"] + box["height"] / 2

    def video_box(self) -> dict[str, float]:
        box = self.page.locator("[data-testid=video]").bounding_box()
        assert box is not None, "the video element is not laid out"
        return box

    def zoom(self) -> tuple[float, float, float]:
        """The picture's zoom and the frame pixel at its top-left corner (``data-zoom``)."""
        text = self.attr("video", "data-zoom") or "1 0 0"
        zoom, x0, y0 = (float(v) for v in text.split())
        return zoom, x0, y0

    def video_point(self, u: float, v: float, width: int, height: int) -> tuple[float, float]:
        """Client point over frame pixel (u, v): the video element maps linearly to the part of
        the frame it shows (all of it, unless zoomed)."""
        box = self.video_box()
        zoom, x0, y0 = self.zoom()
        fx, fy = (u - x0) * zoom / width, (v - y0) * zoom / height
        return box["x"] + fx * box["width"], box["y"] + fy * box["height"]

    def image_px_per_css_px(self) -> float:
        """Frame pixels per CSS pixel of the picture, at its zoom."""
        width = self.video_box()["width"]
        return float(self.attr("video", "width") or 0) / self.zoom()[0] / width

    def stick(self, testid: str) -> tuple[float, float, float]:
        """Centre x, y and radius of a joystick zone, in client pixels."""
        box = self.page.locator(f"[data-testid={testid}]").bounding_box()
        assert box is not None, f"{testid} is not laid out"
        return box["x"] + box["width"] / 2, box["y"] + box["height"] / 2, box["width"] / 2

    # input --------------------------------------------------------------------------------

    def touch(self, kind: str, points: list[tuple[float, float]], first_id: int = 0) -> None:
        """Raw multi-touch through the DevTools protocol (Playwright's touchscreen has one finger).

        kind: touchStart, touchMove (points: every finger down, ids from ``first_id``),
        touchEnd or touchCancel (points: the fingers that lift; none = all of them).
        """
        if self._cdp is None:
            self._cdp = self.page.context.new_cdp_session(self.page)
        touch_points = [{"x": x, "y": y, "id": first_id + i} for i, (x, y) in enumerate(points)]
        self._cdp.send("Input.dispatchTouchEvent", {"type": kind, "touchPoints": touch_points})

    def drag_stick(self, testid: str, fx: float, fy: float, steps: int = 5) -> None:
        """Put a finger on a stick and move it to (fx, fy) of its radius; the finger stays down."""
        cx, cy, r = self.stick(testid)
        self.touch("touchStart", [(cx, cy)])
        for i in range(1, steps + 1):
            self.touch("touchMove", [(cx + fx * r * i / steps, cy + fy * r * i / steps)])

    def attr(self, testid: str, name: str) -> str | None:
        return self.page.get_attribute(f"[data-testid={testid}]", name)

    def wait_attr(self, testid: str, name: str, value: str, timeout_ms: float = 10000) -> None:
        self.page.wait_for_function(
            "([sel, name, value]) => document.querySelector(sel)?.getAttribute(name) === value",
            arg=[f"[data-testid={testid}]", name, value],
            timeout=timeout_ms,
        )

    def wait_frames(self, count: int = 3, timeout_ms: float = 15000) -> int:
        """Wait until the frame number on screen has advanced ``count`` times; returns it."""
        self.wait_attr("video", "data-live", "true", timeout_ms)
        first = int(self.attr("video", "data-frame-seq") or -1)
        self.page.wait_for_function(
            "([first, count]) => Number(document.querySelector('[data-testid=video]')"
            ".dataset.frameSeq) >= first + count",
            arg=[first, count],
            timeout=timeout_ms,
        )
        return int(self.attr("video", "data-frame-seq") or -1)

    def wait_until(self, predicate: Any, what: str, timeout_s: float = 5.0) -> None:
        """Pump the browser's events until ``predicate()`` holds (a condition, not a sleep)."""
        deadline = time.monotonic() + timeout_s
        while not predicate():
            assert time.monotonic() < deadline, f"timed out waiting for {what}"
            self.page.wait_for_timeout(20)

    def wait_jog(self, predicate: Any, what: str, timeout_s: float = 5.0) -> dict[str, Any]:
        """Wait for a jog command sent after this call that satisfies ``predicate``; return it."""
        start = len(self.sent_of("jog"))

        def found() -> bool:
            return any(predicate(j) for j in self.sent_of("jog")[start:])

        self.wait_until(found, what, timeout_s)
        return next(j for j in self.sent_of("jog")[start:] if predicate(j))
