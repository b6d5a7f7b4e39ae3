"""A full disk never cuts a file: every byte written or the old file intact, on a real tiny disk."""

from __future__ import annotations

import errno
import os
import shutil
import subprocess
import sys
from collections.abc import Iterator
from pathlib import Path
from typing import Any

import pytest
import yaml

from wheelarm import durable_write
from wheelarm.config import load_config
from wheelarm.config_file import save_updates, set_yaml_values
from wheelarm.durable_write import create_durably, replace_durably

ROOT = Path(__file__).resolve().parents[1]
DISK_BYTES = 64 * 1024
PAGE_BYTES = 4096  # tmpfs counts whole pages
FINGER: dict[tuple[str | int, ...], Any] = {("robot", "mounts", "finger", "xyz"): [0.081, 0.0, 0.0]}


@pytest.fixture
def tiny_disk(tmp_path: Path) -> Iterator[Path]:
    """A 64 KB tmpfs of its own: the kernel's own answers when a disk fills up."""
    folder = tmp_path / "disk"
    folder.mkdir()
    try:
        mounted = subprocess.run(
            ["mount", "-t", "tmpfs", "-o", f"size={DISK_BYTES}", "tmpfs", str(folder)],
            capture_output=True,
            timeout=30,
        )
    except (OSError, subprocess.TimeoutExpired):
        pytest.skip("cannot run mount here")
    if mounted.returncode != 0:
        pytest.skip(f"cannot mount a tmpfs here: {mounted.stderr.decode().strip()}")
    try:
        yield folder
    finally:
        subprocess.run(["umount", "-l", str(folder)], capture_output=True, timeout=30)


def fill(folder: Path, free_bytes: int) -> None:
    """Leave about ``free_bytes`` free: fill the disk to the last page, then give some back."""
    filler = folder / "filler"
    fd = os.open(filler, os.O_WRONLY | os.O_CREAT | os.O_TRUNC, 0o600)
    try:
        chunk = b"\0" * PAGE_BYTES
        while True:
            try:
                if os.write(fd, chunk) < len(chunk):
                    break
            except OSError as exc:
                assert exc.errno == errno.ENOSPC
                break
        size = os.fstat(fd).st_size
        os.ftruncate(fd, max(0, size - size % PAGE_BYTES - free_bytes))
    finally:
        os.close(fd)


def snapshot(folder: Path) -> dict[str, bytes]:
    return {p.name: p.read_bytes() for p in sorted(folder.iterdir()) if p.name != "filler"}


def test_a_calibration_on_a_nearly_full_disk_is_whole_or_not_written(tiny_disk: Path) -> None:
    config = tiny_disk / "config.yaml"
    original = (ROOT / "config.yaml").read_bytes()
    edited = set_yaml_values(original.decode(), FINGER).encode()
    outcomes = {0: 0, 1: 0}
    for free_bytes in range(0, 12 * PAGE_BYTES, PAGE_BYTES // 2):
        for leftover in tiny_disk.iterdir():
            leftover.unlink()
        config.write_bytes(original)
        (tiny_disk / "config.yaml.bak-20240101-000000").write_bytes(b"an older backup\n")
        before = snapshot(tiny_disk)
        fill(tiny_disk, free_bytes)
        said: list[str] = []
        code = save_updates(config, FINGER, "robot.mounts.finger", said.append)
        outcomes[code] += 1
        after = snapshot(tiny_disk)
        assert not [name for name in after if name.endswith((".tmp", ".probe"))], after.keys()
        if code == 0:
            assert after["config.yaml"] == edited, free_bytes
            (new_backup,) = set(after) - set(before)
            assert after[new_backup] == original
            assert "written to" in said[0]
        else:
            assert after == before, free_bytes  # the config and every backup as they were
            assert "NOT written" in said[0] and "No space left on device" in said[0]
            assert yaml.safe_load(said[-1])["robot"]["mounts"]["finger"]["xyz"] == [0.081, 0, 0]
    assert outcomes[0] and outcomes[1], outcomes  # the sweep saw both sides of the edge


def test_calibrate_finger_on_a_full_disk_exits_1_and_prints_the_result(tiny_disk: Path) -> None:
    config = tiny_disk / "config.yaml"
    shutil.copy(ROOT / "config.yaml", config)
    # Room for the backup but not for the new file: the case that used to cut the config.
    fill(tiny_disk, 6 * PAGE_BYTES)
    before = snapshot(tiny_disk)
    sets = ["--set", "sim.render_finger=true", "--set", "sim.clock=lockstep", "--set", "sim.seed=2"]
    command = [sys.executable, "-m", "wheelarm.cli", "calibrate", "finger", "--config", str(config)]
    done = subprocess.run(
        [*command, *sets],
        capture_output=True,
        text=True,
        timeout=300,
        cwd=ROOT,
    )
    assert done.returncode == 1, done.stdout + done.stderr
    assert "robot.mounts.finger NOT written" in done.stdout
    assert "finger:" in done.stdout.split("by hand:")[-1]  # the measured mount, to paste
    assert "Traceback" not in done.stderr
    assert snapshot(tiny_disk) == before
    load_config(config)


def test_short_writes_are_completed(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    real_write = os.write

    def dribble(fd: int, data: Any) -> int:
        return real_write(fd, bytes(data)[:7])  # a kernel may accept any part of a write

    monkeypatch.setattr(durable_write.os, "write", dribble)
    path = tmp_path / "file"
    data = bytes(range(256)) * 40
    replace_durably(path, data)
    assert path.read_bytes() == data


@pytest.mark.parametrize("failure", ["zero", "enospc"])
def test_a_write_that_stops_leaves_the_old_file_and_no_new_name(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch, failure: str
) -> None:
    real_write = os.write
    written = [0]

    def full_after_100(fd: int, data: Any) -> int:
        room = 100 - written[0]
        if room <= 0:
            if failure == "zero":
                return 0
            raise OSError(errno.ENOSPC, "No space left on device")
        n = real_write(fd, bytes(data)[:room])
        written[0] += n
        return n

    path = tmp_path / "file"
    path.write_bytes(b"old")
    path.chmod(0o600)
    monkeypatch.setattr(durable_write.os, "write", full_after_100)
    with pytest.raises(OSError) as raised:
        replace_durably(path, b"x" * 1000)
    assert raised.value.errno == errno.ENOSPC
    with pytest.raises(OSError):
        create_durably(tmp_path / "backup", b"y" * 1000, 0o600)
    assert path.read_bytes() == b"old"
    assert sorted(p.name for p in tmp_path.iterdir()) == ["file"]


def test_a_new_file_never_replaces_one_of_the_same_name(tmp_path: Path) -> None:
    path = tmp_path / "backup"
    path.write_bytes(b"first")
    with pytest.raises(FileExistsError):
        create_durably(path, b"second", 0o600)
    assert path.read_bytes() == b"first"
    assert sorted(p.name for p in tmp_path.iterdir()) == ["backup"]
