"""Camera frames from the world process through shared memory, as a camera hands over a buffer.

Pickling a 640×480 frame through the socket cost the app two copies and an allocation per frame
(about a third of a 0.3-core budget at 30 frames/s); a real camera driver copies one buffer.
"""

from __future__ import annotations

import itertools
import mmap
import os
import tempfile
import threading
from pathlib import Path
from typing import Any

import numpy as np

from wheelarm.drivers import Frame

SHARED = "shared-frame"  # the first item of a reply that points at a slot instead of pixels
SHM_DIR = Path("/dev/shm") if Path("/dev/shm").is_dir() else Path(tempfile.gettempdir())
_ids = itertools.count()


class FrameSlot:
    """The world side: one file in shared memory per client connection, rewritten per frame.

    A connection's calls are sequential, so the client has copied a frame before it asks
    for the next one and a single slot suffices.
    """

    def __init__(self) -> None:
        self.path = SHM_DIR / f"wheelarm-frame-{os.getpid()}-{next(_ids)}"
        self._map: mmap.mmap | None = None
        self._size = 0

    def describe(self, frame: Frame | None) -> tuple[Any, ...] | None:
        """Write ``frame``'s pixels to the slot; what the client needs to read them back."""
        if frame is None:
            return None
        image = np.ascontiguousarray(frame.image)
        if self._map is None or image.nbytes > self._size:
            self._open(image.nbytes)
        assert self._map is not None
        self._map[: image.nbytes] = image.tobytes()
        return (SHARED, str(self.path), image.shape, image.dtype.str, frame.seq, frame.stamp_s)

    def _open(self, size: int) -> None:
        self.close()
        fd = os.open(self.path, os.O_RDWR | os.O_CREAT | os.O_TRUNC, 0o600)
        try:
            os.ftruncate(fd, size)
            self._map = mmap.mmap(fd, size)
        finally:
            os.close(fd)
        self._size = size

    def close(self) -> None:
        if self._map is not None:
            self._map.close()
            self._map = None
        self.path.unlink(missing_ok=True)


class FrameReader:
    """The app side: maps each slot once (per thread) and copies a frame out of it."""

    def __init__(self) -> None:
        self._local = threading.local()

    def read(self, reply: Any) -> Frame | None:
        if reply is None or isinstance(reply, Frame):
            return reply
        tag, path, shape, dtype, seq, stamp_s = reply
        if tag != SHARED:
            raise ValueError(f"not a shared frame: {tag!r}")
        kind = np.dtype(dtype)
        count = int(np.prod(shape))
        view = self._view(path, count * kind.itemsize)
        image = np.frombuffer(view, kind, count).reshape(shape).copy()
        return Frame(int(seq), float(stamp_s), image)

    def _view(self, path: str, size: int) -> mmap.mmap:
        maps: dict[str, mmap.mmap] = getattr(self._local, "maps", None) or {}
        self._local.maps = maps
        view = maps.get(path)
        if view is None or len(view) < size:
            fd = os.open(path, os.O_RDONLY)
            try:
                view = mmap.mmap(fd, os.fstat(fd).st_size, prot=mmap.PROT_READ)
            finally:
                os.close(fd)
            maps[path] = view
        return view
