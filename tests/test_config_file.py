"""Calibration write-back: atomic, mode and owner kept, unique backups, failures lose nothing."""

from __future__ import annotations

import asyncio
import errno
import os
import stat
import tempfile
from pathlib import Path
from typing import Any

import pytest
import yaml

from wheelarm import config_file
from wheelarm.config import load_config
from wheelarm.config_file import (
    ConfigWriteError,
    check_writable,
    save_updates,
    update_config_file,
)
from wheelarm.finger_calibration import calibrate_finger_command

ROOT = Path(__file__).resolve().parents[1]
UPDATES: dict[tuple[str | int, ...], Any] = {
    ("robot", "mounts", "finger", "xyz"): [0.081, 0.002, -0.001],
    ("control", "rate_hz"): 60,
}


@pytest.fixture
def config_path(tmp_path: Path) -> Path:
    path = tmp_path / "config.yaml"
    path.write_text((ROOT / "config.yaml").read_text())
    return path


def deny_writes_in(folder: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    """The kernel's answer for a folder this user may not write (root ignores chmod)."""
    real_open, real_mkstemp = os.open, tempfile.mkstemp

    def denied(path: Any) -> None:
        if Path(path).resolve().parent == folder.resolve():
            raise PermissionError(errno.EACCES, "Permission denied", str(path))

    def guarded_open(path: Any, flags: int, *args: Any, **kwargs: Any) -> int:
        if flags & os.O_CREAT:
            denied(path)
        return real_open(path, flags, *args, **kwargs)

    def guarded_mkstemp(*args: Any, dir: Any = None, **kwargs: Any) -> tuple[int, str]:
        denied(Path(dir) / "probe")
        return real_mkstemp(*args, dir=dir, **kwargs)

    monkeypatch.setattr(os, "open", guarded_open)
    monkeypatch.setattr(tempfile, "mkstemp", guarded_mkstemp)


def test_a_rewrite_keeps_mode_and_owner_and_reads_back(config_path: Path) -> None:
    config_path.chmod(0o640)
    before = config_path.stat()
    backup = update_config_file(config_path, UPDATES)
    after = config_path.stat()
    assert stat.S_IMODE(after.st_mode) == 0o640
    assert (after.st_uid, after.st_gid) == (before.st_uid, before.st_gid)
    assert stat.S_IMODE(backup.stat().st_mode) == 0o640  # it may hold web.token too
    config = load_config(config_path)
    assert config.control.rate_hz == 60
    assert list(config.robot.mounts.finger.xyz) == UPDATES[("robot", "mounts", "finger", "xyz")]
    assert [p.name for p in config_path.parent.iterdir() if p.name.endswith(".tmp")] == []


def test_two_updates_in_one_second_keep_both_backups(config_path: Path) -> None:
    original = config_path.read_text()
    first = update_config_file(config_path, {("control", "rate_hz"): 60})
    second = update_config_file(config_path, {("control", "rate_hz"): 70})
    assert first != second
    assert first.read_text() == original
    assert "rate_hz: 60" in second.read_text()
    assert load_config(config_path).control.rate_hz == 70


def test_the_new_text_is_on_disk_before_the_rename_and_the_rename_after(
    config_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    events: list[str] = []
    real_fsync, real_replace = os.fsync, os.replace

    def fsync(fd: int) -> None:
        events.append(f"fsync {os.readlink(f'/proc/self/fd/{fd}')}")
        real_fsync(fd)

    def replace(src: Any, dst: Any) -> None:
        events.append(f"replace {src}")
        real_replace(src, dst)

    monkeypatch.setattr(os, "fsync", fsync)
    monkeypatch.setattr(os, "replace", replace)
    update_config_file(config_path, UPDATES)
    (renamed,) = [i for i, e in enumerate(events) if e.startswith("replace")]
    tmp = events[renamed].removeprefix("replace ")
    assert f"fsync {tmp}" in events[:renamed]  # the temporary file's bytes first
    assert f"fsync {config_path.parent}" in events[renamed:]  # then the folder's entry


def test_an_unwritable_folder_is_refused_before_the_calibration_starts(
    config_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    deny_writes_in(config_path.parent, monkeypatch)
    with pytest.raises(ConfigWriteError, match=r"cannot write in .*Permission denied"):
        check_writable(config_path)
    said: list[str] = []
    config = load_config(config_path, ["sim.clock=lockstep"])
    with pytest.raises(ConfigWriteError):
        asyncio.run(calibrate_finger_command(config, config_path, out=said.append))
    assert said == []  # nothing moved, nothing measured


@pytest.mark.skipif(os.geteuid() == 0, reason="root writes through chmod; covered above")
def test_a_read_only_folder_is_refused(config_path: Path) -> None:
    config_path.parent.chmod(0o555)
    try:
        with pytest.raises(ConfigWriteError, match="cannot write in"):
            check_writable(config_path)
    finally:
        config_path.parent.chmod(0o755)


def test_a_failed_write_prints_the_result_and_keeps_the_old_file(
    config_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    original = config_path.read_text()

    def disk_full(src: Any, dst: Any) -> None:
        raise OSError(errno.ENOSPC, "No space left on device")

    monkeypatch.setattr(config_file.os, "replace", disk_full)
    said: list[str] = []
    assert save_updates(config_path, UPDATES, "robot.mounts.finger", said.append) == 1
    assert "NOT written" in said[0] and "No space left on device" in said[0]
    printed = yaml.safe_load(said[-1])
    assert printed["robot"]["mounts"]["finger"]["xyz"] == [0.081, 0.002, -0.001]
    assert printed["control"]["rate_hz"] == 60
    assert config_path.read_text() == original
    assert [p.name for p in config_path.parent.iterdir() if p.name.endswith(".tmp")] == []
