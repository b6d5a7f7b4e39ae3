"""JPEG encoding of the newest frame with overlays, the MJPEG stream and the snapshot."""

from __future__ import annotations

import asyncio
import contextlib
import math
import socket
from collections.abc import Callable
from dataclasses import dataclass

import cv2
import numpy as np
from aiohttp import web

from wheelarm.clock import Clock
from wheelarm.drivers import Frame
from wheelarm.give_way import GiveWay
from wheelarm.topics import Topic

Overlay = Callable[[np.ndarray, Frame], None]

BOUNDARY = "wheelarmframe"
# The stream is shed before tracking: while the vision takes a frame every interval, the stream
# encodes one every this many intervals.
STREAM_SHED_FACTOR = 2.0


@dataclass(frozen=True)
class EncodedFrame:
    """A JPEG of one frame, overlays drawn, ready to send to any number of clients."""

    seq: int
    stamp_s: float
    jpeg: bytes


def encode_frame(frame: Frame, overlays: list[Overlay], quality: int) -> EncodedFrame:
    image = frame.image.copy() if overlays else frame.image
    for draw in overlays:
        draw(image, frame)
    ok, buf = cv2.imencode(".jpg", image, [cv2.IMWRITE_JPEG_QUALITY, quality])
    if not ok:
        raise RuntimeError("JPEG encoding failed")
    return EncodedFrame(frame.seq, frame.stamp_s, buf.tobytes())


class FrameEncoder:
    """Encodes each new frame once, only while someone watches, newest frame only."""

    def __init__(
        self,
        frames: Topic[Frame],
        clock: Clock,
        quality: int,
        overlays: list[Overlay] | None = None,
        give_way: GiveWay | None = None,
    ) -> None:
        self.frames = frames
        self.give_way = give_way
        self._encoded_stamp_s = -math.inf
        self.clock = clock
        self.quality = quality
        self.overlays: list[Overlay] = overlays if overlays is not None else []
        self.encoded: Topic[EncodedFrame] = Topic("jpeg")
        self.viewers = 0
        self.streams: set[asyncio.Task[object]] = set()
        self._viewer_added = asyncio.Event()

    def add_viewer(self) -> None:
        self.viewers += 1
        self._viewer_added.set()

    def remove_viewer(self) -> None:
        self.viewers = max(0, self.viewers - 1)

    def end_streams(self) -> None:
        """Server shutdown: streams never end by themselves, so end them."""
        for task in list(self.streams):
            task.cancel()

    async def encode_latest(self) -> EncodedFrame | None:
        """Encode the newest frame now (for a snapshot) unless it already is."""
        frame = self.frames.latest()
        done = self.encoded.latest()
        if frame is None:
            return None
        if done is not None and done.seq == frame.seq:
            return done
        encoded = await self.clock.run_blocking(encode_frame, frame, self.overlays, self.quality)
        self.encoded.publish(encoded)
        return encoded

    def _shed(self, frame: Frame) -> bool:
        """While the vision gives way, the stream gives more: one frame per two of its gaps."""
        gap_s = 0.0 if self.give_way is None else STREAM_SHED_FACTOR * self.give_way.interval_s
        return frame.stamp_s - self._encoded_stamp_s < gap_s

    async def run(self) -> None:
        version = self.frames.version
        while True:
            if self.viewers == 0:
                self._viewer_added.clear()
                await self._viewer_added.wait()
            version, frame = await self.frames.next(version)
            done = self.encoded.latest()
            if (done is not None and done.seq == frame.seq) or self._shed(frame):
                continue
            self._encoded_stamp_s = frame.stamp_s
            encoded = await self.clock.run_blocking(
                encode_frame, frame, self.overlays, self.quality
            )
            self.encoded.publish(encoded)


async def mjpeg_handler(request: web.Request, encoder: FrameEncoder) -> web.StreamResponse:
    """multipart/x-mixed-replace: one frame in flight per client, older frames skipped."""
    response = web.StreamResponse(
        headers={
            "Content-Type": f"multipart/x-mixed-replace; boundary={BOUNDARY}",
            "Cache-Control": "no-store",
            "X-Accel-Buffering": "no",
        }
    )
    await response.prepare(request)
    _limit_send_buffer(request)
    encoder.add_viewer()
    task = asyncio.current_task()
    if task is not None:
        encoder.streams.add(task)
    try:
        version = 0
        while True:
            version, encoded = await encoder.encoded.next(version)
            head = (
                f"--{BOUNDARY}\r\nContent-Type: image/jpeg\r\n"
                f"Content-Length: {len(encoded.jpeg)}\r\nX-Frame-Seq: {encoded.seq}\r\n\r\n"
            ).encode()
            await response.write(head + encoded.jpeg + b"\r\n")
            # Wait until this frame has left for the kernel before picking the next one, so a
            # slow client skips to the newest frame instead of receiving a backlog.
            await _sent(request)
    except ConnectionResetError:
        pass
    finally:
        encoder.remove_viewer()
        if task is not None:
            encoder.streams.discard(task)
    return response


STREAM_SNDBUF_BYTES = 16 * 1024
SEND_POLL_S = 0.005


def _limit_send_buffer(request: web.Request) -> None:
    """A small kernel send buffer keeps at most about one frame in flight per client."""
    transport = request.transport
    sock = transport.get_extra_info("socket") if transport is not None else None
    if sock is not None:
        with contextlib.suppress(OSError):
            sock.setsockopt(socket.SOL_SOCKET, socket.SO_SNDBUF, STREAM_SNDBUF_BYTES)


async def _sent(request: web.Request) -> None:
    transport = request.transport
    while transport is not None and not transport.is_closing():
        if transport.get_write_buffer_size() == 0:
            return
        # Wall-clock polling: this waits for the network, not for simulated time.
        await asyncio.sleep(SEND_POLL_S)


async def snapshot_handler(request: web.Request, encoder: FrameEncoder) -> web.Response:
    encoded = await encoder.encode_latest()
    if encoded is None:
        return web.json_response({"error": "no camera image yet"}, status=503)
    return web.Response(
        body=encoded.jpeg,
        content_type="image/jpeg",
        headers={"X-Frame-Seq": str(encoded.seq), "Cache-Control": "no-store"},
    )
