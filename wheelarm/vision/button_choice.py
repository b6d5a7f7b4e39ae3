"""Choosing a button in a frame: the tap's reach, the refusal of a bare wall, the button list."""

from __future__ import annotations

import asyncio

from wheelarm.clock import Clock
from wheelarm.drivers import Frame
from wheelarm.errors import TargetRejectedError
from wheelarm.vision.sift_tracker import to_gray
from wheelarm.vision.snap import ButtonBlob, find_buttons, nearest_button, reading_order

# A client may widen the tap's reach up to this (a quarter of a 640 px frame): beyond it a
# tap between two panels would pick whichever button happens to be nearest.
MAX_SNAP_RADIUS_PX = 160.0
NO_BUTTON = "No button there: tap on a button in the picture, or zoom in."


def blob_json(blob: ButtonBlob) -> dict[str, float]:
    """A button as the web API gives it: centre and radius in image pixels, rounded to 0.1."""
    x, y = blob.center_px
    return {"x": round(x, 1), "y": round(y, 1), "radius_px": round(blob.radius_px, 1)}


class ButtonChoice:
    """Finds buttons on demand (never per frame: the CPU is the vision's) for taps and lists."""

    def __init__(self, clock: Clock, min_snap_radius_px: float) -> None:
        self.clock = clock
        self.min_snap_radius_px = min_snap_radius_px
        self._lock = asyncio.Lock()
        self._listed: tuple[int, list[dict[str, float]]] | None = None

    def snap_radius_px(self, requested_px: float | None) -> float:
        """The reach of a tap: the client's (its finger's size at its zoom), clamped."""
        if requested_px is None:
            return self.min_snap_radius_px
        return min(max(requested_px, self.min_snap_radius_px), MAX_SNAP_RADIUS_PX)

    async def nearest(
        self, frame: Frame, pixel: tuple[float, float], radius_px: float
    ) -> ButtonBlob | None:
        """The button a tap at ``pixel`` of ``frame`` means, or None on a bare wall."""
        return await self.clock.run_blocking(nearest_button, to_gray(frame.image), pixel, radius_px)

    async def button_at(
        self, frame: Frame, pixel: tuple[float, float], radius_px: float
    ) -> ButtonBlob:
        """The button a tap at ``pixel`` of ``frame`` means; refused (422) on a bare wall."""
        blob = await self.nearest(frame, pixel, radius_px)
        if blob is None:
            raise TargetRejectedError(NO_BUTTON, status=422)
        return blob

    async def buttons_in(self, frame: Frame) -> list[dict[str, float]]:
        """Every button in ``frame``, in reading order; one search per frame however many ask."""
        async with self._lock:
            if self._listed is not None and self._listed[0] == frame.seq:
                return self._listed[1]
            blobs = await self.clock.run_blocking(find_buttons, to_gray(frame.image))
            listed = [blob_json(b) for b in reading_order(blobs)]
            self._listed = (frame.seq, listed)
            return listed
