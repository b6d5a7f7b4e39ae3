"""The one writer of every file the app writes: all bytes or none, on disk, the old file intact."""

from __future__ import annotations

import contextlib
import errno
import os
from pathlib import Path

Owner = tuple[int, int]


def write_all(fd: int, data: bytes) -> None:
    """Write every byte of ``data`` to ``fd``: a full disk may accept only part of a write."""
    view = memoryview(data)
    while view:
        written = os.write(fd, view)
        if written <= 0:
            # A write that moves nothing would loop for ever; the kernel's usual cause is this.
            raise OSError(errno.ENOSPC, os.strerror(errno.ENOSPC))
        view = view[written:]


def fsync_folder(folder: Path) -> None:
    """Make a rename or a new name in ``folder`` survive a power cut."""
    fd = os.open(folder, os.O_RDONLY | os.O_DIRECTORY)
    try:
        os.fsync(fd)
    finally:
        os.close(fd)


def _write_temporary(folder: Path, name: str, data: bytes, mode: int, owner: Owner | None) -> Path:
    """A new hidden file in ``folder`` holding ``data`` on disk; removed again on any failure."""
    tmp = folder / f".{name}.{os.getpid()}.tmp"
    fd = os.open(tmp, os.O_WRONLY | os.O_CREAT | os.O_EXCL, mode)
    try:
        try:
            os.fchmod(fd, mode)  # the umask may have narrowed it
            if owner is not None:
                with contextlib.suppress(PermissionError):  # only root may give a file away
                    os.fchown(fd, *owner)
            write_all(fd, data)
            os.fsync(fd)
        finally:
            os.close(fd)
    except BaseException:
        with contextlib.suppress(FileNotFoundError):
            tmp.unlink()
        raise
    return tmp


def _mode_and_owner(path: Path, mode: int | None) -> tuple[int, Owner | None]:
    try:
        info = path.stat()
    except FileNotFoundError:
        return (0o644 if mode is None else mode), None
    return (info.st_mode & 0o7777 if mode is None else mode), (info.st_uid, info.st_gid)


def replace_durably(path: Path, data: bytes, mode: int | None = None) -> None:
    """Make ``path`` hold ``data``, or leave it as it was and raise OSError.

    The bytes go to a temporary file beside it, every one checked and fsynced, which is then
    renamed over ``path``; the folder is fsynced so the rename outlives a power cut. An existing
    file's mode and owner are kept (``mode`` overrides the mode).
    """
    target = path.resolve()
    file_mode, owner = _mode_and_owner(target, mode)
    tmp = _write_temporary(target.parent, target.name, data, file_mode, owner)
    try:
        os.replace(tmp, target)
    except BaseException:
        with contextlib.suppress(FileNotFoundError):
            tmp.unlink()
        raise
    fsync_folder(target.parent)


def create_durably(path: Path, data: bytes, mode: int, owner: Owner | None = None) -> None:
    """Create ``path`` holding ``data`` (never overwriting one): whole, or not at all.

    A hard link from a complete temporary file gives the name only once every byte is on disk,
    so a full disk or a power cut never leaves a cut file under that name.
    """
    target = path.resolve()
    tmp = _write_temporary(target.parent, target.name, data, mode, owner)
    try:
        os.link(tmp, target)
    finally:
        with contextlib.suppress(FileNotFoundError):
            tmp.unlink()
    fsync_folder(target.parent)
