"""The config loader refuses ambiguity: duplicate keys, non-UTF-8, alias bombs, one line each."""

from __future__ import annotations

import subprocess
import sys
from pathlib import Path

import pytest

from wheelarm.config import load_config
from wheelarm.config_yaml import parse_document
from wheelarm.errors import ConfigError

ROOT = Path(__file__).resolve().parents[1]


def messages(path: Path) -> list[str]:
    with pytest.raises(ConfigError) as raised:
        load_config(path)
    return raised.value.messages


def line_of(text: str, needle: str, nth: int = 1) -> int:
    lines = [i + 1 for i, line in enumerate(text.splitlines()) if line.startswith(needle)]
    return lines[nth - 1]


def test_a_second_task_section_is_refused_naming_both_lines(tmp_path: Path) -> None:
    path = tmp_path / "config.yaml"
    text = (ROOT / "config.yaml").read_text() + "\ntask:\n  max_force_n: 8.0\n"
    path.write_text(text)
    first, second = line_of(text, "task:"), line_of(text, "task:", 2)
    assert messages(path) == [
        f"{path}:{second}: task: given twice, first at {path}:{first}: keep one (the later "
        "would silently win)"
    ]


def test_duplicate_keys_anywhere_are_all_reported(tmp_path: Path) -> None:
    path = tmp_path / "config.yaml"
    path.write_text(
        "task:\n  max_force_n: 5.0\n  max_force_n: 8.0\n"
        "drivers:\n  arm: {driver: sim, driver: sim}\n"
    )
    assert messages(path) == [
        f"{path}:3: task.max_force_n: given twice, first at {path}:2: keep one (the later "
        "would silently win)",
        f"{path}:5: drivers.arm.driver: given twice, first at {path}:5: keep one (the later "
        "would silently win)",
    ]


def test_a_merge_key_and_aliases_still_load() -> None:
    data, _ = parse_document(
        "base: &base {port: 8081, host: a}\nweb:\n  <<: *base\n  host: 127.0.0.1\n", "c.yaml"
    )
    assert data["web"] == {"port": 8081, "host": "127.0.0.1"}


def test_text_that_is_not_utf8_gets_one_line(tmp_path: Path) -> None:
    path = tmp_path / "config.yaml"
    path.write_bytes(b"web:\n  host: caf\xe9\n")
    assert messages(path) == [
        f"{path}:2: not UTF-8 text (byte 0xe9 at column 12): save the file as UTF-8"
    ]


def test_an_alias_bomb_is_refused_without_expanding_it(tmp_path: Path) -> None:
    path = tmp_path / "config.yaml"
    lines = ['a: &a ["lol","lol","lol","lol","lol","lol","lol","lol","lol"]']
    for level, name in enumerate("bcdefghi"):
        prev = "abcdefghi"[level]
        lines.append(f"{name}: &{name} [" + ",".join([f"*{prev}"] * 9) + "]")
    path.write_text("\n".join(lines) + "\n")
    # Counted, never built: this returns at once however deep the bomb (no timing asserted).
    assert messages(path) == [
        f"{path}:1: aliases expand to over 100000 values: not a config (an alias bomb?)"
    ]


def test_deep_nesting_and_control_bytes_are_one_line(tmp_path: Path) -> None:
    path = tmp_path / "config.yaml"
    path.write_text("a: " + "[" * 5000 + "]" * 5000 + "\n")
    (message,) = messages(path)
    assert "\n" not in message and message.startswith(str(path))
    path.write_text("web:\n  host: \x00\n")
    (message,) = messages(path)
    assert message.startswith(f"{path}:") and "not valid YAML" in message and "\n" not in message


def test_a_huge_file_is_refused_unread(tmp_path: Path) -> None:
    path = tmp_path / "config.yaml"
    path.write_bytes(b"#" * 2_000_000)
    assert messages(path) == [f"{path}: over 1000000 bytes: not a config file (it holds a few KB)"]


def test_wheelarm_run_refuses_to_start_with_a_duplicate_section(tmp_path: Path) -> None:
    path = tmp_path / "config.yaml"
    text = (ROOT / "config.yaml").read_text() + "\ntask:\n  max_force_n: 8.0\n"
    path.write_text(text)
    done = subprocess.run(
        [sys.executable, "-m", "wheelarm.cli", "run", "--config", str(path), "--port", "0"],
        capture_output=True,
        text=True,
        timeout=120,
        cwd=ROOT,
    )
    assert done.returncode == 2
    first, second = line_of(text, "task:"), line_of(text, "task:", 2)
    assert done.stderr.strip().splitlines() == [
        f"{path}:{second}: task: given twice, first at {path}:{first}: keep one (the later "
        "would silently win)"
    ]
    assert "serving" not in done.stdout
