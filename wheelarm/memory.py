"""glibc allocator settings that keep a long-running process's memory flat."""

from __future__ import annotations

import ctypes
import ctypes.util

M_MMAP_THRESHOLD = -3  # mallopt parameters, from glibc's malloc.h
M_ARENA_MAX = -8
# Frames, grey images and map arrays are 0.3-1 MB: above this they are mapped and unmapped on
# their own, so freeing one gives the memory back. Setting it also stops glibc's dynamic
# threshold, which rose after the first big frees and then kept such arrays on fragmented heaps.
MMAP_THRESHOLD_BYTES = 256 * 1024
ARENAS = 2  # the threads share two heaps instead of up to eight per core


def settle_allocator() -> bool:
    """Apply the settings (before threads start); False where the C library is not glibc."""
    name = ctypes.util.find_library("c")
    if name is None:
        return False
    try:
        libc = ctypes.CDLL(name)
        mallopt = libc.mallopt
    except (OSError, AttributeError):
        return False
    mallopt.argtypes = (ctypes.c_int, ctypes.c_int)
    mallopt.restype = ctypes.c_int
    return bool(mallopt(M_MMAP_THRESHOLD, MMAP_THRESHOLD_BYTES) and mallopt(M_ARENA_MAX, ARENAS))
