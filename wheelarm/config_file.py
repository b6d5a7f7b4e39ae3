"""The config file rewritten by calibrations: YAML edits that keep comments, written safely."""

from __future__ import annotations

import contextlib
import math
import os
import tempfile
import time
from collections.abc import Callable
from pathlib import Path
from typing import Any

import yaml

from wheelarm.durable_write import create_durably, replace_durably
from wheelarm.errors import WheelarmError

YamlPath = tuple[str | int, ...]


class ConfigWriteError(WheelarmError):
    """The config file cannot be rewritten (folder not writable, disk full, …)."""


def _flow(value: Any) -> str:
    if isinstance(value, bool):
        return "true" if value else "false"
    if isinstance(value, int):
        return str(value)
    if isinstance(value, float):
        if not math.isfinite(value):
            return ".nan" if math.isnan(value) else (".inf" if value > 0 else "-.inf")
        mantissa, e, exponent = f"{value:.10g}".partition("e")
        # YAML 1.1 (PyYAML) reads 5e-05 as a string: the mantissa needs its decimal point.
        return (mantissa if "." in mantissa else mantissa + ".0") + e + exponent
    if isinstance(value, list | tuple):
        return "[" + ", ".join(_flow(v) for v in value) + "]"
    if value is None:
        return "null"
    return yaml.safe_dump(value, default_flow_style=True).strip().removesuffix("...").strip()


def _find(node: yaml.Node, path: YamlPath) -> tuple[yaml.Node | None, yaml.Node, int]:
    """Walk ``path``; return (node or None, deepest existing node, how many keys matched)."""
    current = node
    for depth, key in enumerate(path):
        nxt: yaml.Node | None = None
        if isinstance(current, yaml.MappingNode):
            nxt = next((v for k, v in current.value if k.value == str(key)), None)
        elif isinstance(current, yaml.SequenceNode) and isinstance(key, int):
            nxt = current.value[key] if 0 <= key < len(current.value) else None
        if nxt is None:
            return None, current, depth
        current = nxt
    return current, current, len(path)


def set_yaml_values(text: str, updates: dict[YamlPath, Any]) -> str:
    """Set values in a YAML document's text, keeping its comments and layout.

    Existing scalars and lists are replaced where they stand; a missing key is added to its
    mapping (block or flow style); a missing top-level section is appended at the end.
    """
    root = yaml.compose(text) or yaml.compose("{}")
    assert root is not None
    spans, missing = [], []
    for path, value in updates.items():
        node, _, _ = _find(root, path)
        if node is None:
            missing.append((path, value))
        else:
            spans.append((node.start_mark.index, node.end_mark.index, _flow(value)))
    for start, end, new in sorted(spans, reverse=True):  # back to front: indexes stay valid
        text = text[:start] + new + text[end:]
    for path, value in missing:
        root = yaml.compose(text) or yaml.compose("{}")
        assert root is not None
        _, parent, depth = _find(root, path)
        if not isinstance(parent, yaml.MappingNode):
            raise KeyError(f"{'.'.join(map(str, path))}: no such list item in the file")
        text = _insert_key(text, parent, path[depth:], value)
    return text


def _nest(keys: YamlPath, value: Any) -> Any:
    for key in reversed(keys[1:]):
        value = {str(key): value}
    return value


def _insert_key(text: str, mapping: yaml.MappingNode, keys: YamlPath, value: Any) -> str:
    inner = _nest(keys, value)
    if mapping.flow_style:
        close = mapping.end_mark.index - 1  # the closing brace
        entry = f"{keys[0]}: {_flow(inner)}"
        sep = ", " if mapping.value else ""
        return text[:close].rstrip() + sep + entry + text[close:]
    if not mapping.value:  # an empty block mapping is written as {} or nothing
        raise KeyError(f"cannot add {keys[0]!r} to an empty mapping")
    first_key = mapping.value[0][0]
    indent = " " * first_key.start_mark.column
    last_value = mapping.value[-1][1]
    line_end = text.find("\n", last_value.end_mark.index - 1)
    if isinstance(inner, dict):
        body = yaml.safe_dump({str(keys[0]): inner}, default_flow_style=False, sort_keys=False)
        block = "".join(f"\n{indent}{line}" for line in body.rstrip("\n").split("\n"))
    else:
        block = f"\n{indent}{keys[0]}: {_flow(inner)}"
    if line_end < 0:
        return text + block + "\n"
    return text[:line_end] + block + text[line_end:]


def _same(got: Any, want: Any) -> bool:
    if isinstance(want, list | tuple):
        return isinstance(got, list) and len(got) == len(want) and all(map(_same, got, want))
    if isinstance(want, float) and isinstance(got, int | float):
        return math.isclose(got, want, rel_tol=1e-9, abs_tol=1e-12)
    return bool(got == want)


def check_writable(path: Path) -> None:
    """Fail now, before a calibration's work, when ``path`` could not be rewritten later."""
    if not path.is_file():
        raise ConfigWriteError(f"{path} is not a file: the result would have nowhere to go")
    if not os.access(path, os.R_OK):
        raise ConfigWriteError(f"{path} is not readable by this user")
    folder = path.resolve().parent
    try:
        # A real file, not os.access: root, read-only mounts and ACLs all answer truthfully.
        fd, probe = tempfile.mkstemp(dir=folder, prefix=f".{path.name}.", suffix=".probe")
    except OSError as exc:
        raise ConfigWriteError(
            f"cannot write in {folder} ({exc.strerror}): the calibration could not be saved; "
            "fix the folder's permissions or pass --config with a writable copy"
        ) from None
    os.close(fd)
    os.unlink(probe)


def _backup_path(path: Path) -> Path:
    """A backup name no other file has: the time stamp, then -2, -3 … within one second."""
    stem = f"{path.name}.bak-{time.strftime('%Y%m%d-%H%M%S')}"
    for n in range(1, 1000):
        candidate = path.with_name(stem if n == 1 else f"{stem}-{n}")
        if not candidate.exists():
            return candidate
    raise ConfigWriteError(f"too many backups of {path.name} in one second")


def replace_file(path: Path, text: str) -> Path:
    """Replace ``path``'s content atomically, keeping its mode and owner; return the backup.

    The backup is made first, whole or not at all; then the new text replaces the file
    (``wheelarm.durable_write``). On any failure the file is as it was, no new backup is left
    and ConfigWriteError says why.
    """
    backup: Path | None = None
    try:
        info = path.stat()
        candidate = _backup_path(path)
        owner = (info.st_uid, info.st_gid)
        create_durably(candidate, path.read_bytes(), info.st_mode & 0o7777, owner)
        backup = candidate
        replace_durably(path, text.encode("utf-8"))
    except OSError as exc:
        if backup is not None:
            # The file is unchanged, so its fresh copy only clutters the folder.
            with contextlib.suppress(OSError):
                backup.unlink()
        raise ConfigWriteError(f"could not rewrite {path}: {exc.strerror or exc}") from None
    return backup


def update_config_file(path: Path, updates: dict[YamlPath, Any]) -> Path:
    """Edit the config file in place with a unique timestamped backup beside it; return it."""
    original = path.read_text(encoding="utf-8")
    edited = set_yaml_values(original, updates)
    data = yaml.safe_load(edited)
    for key_path, value in updates.items():
        got: Any = data
        for key in key_path:
            got = got[key]
        if not _same(got, value):  # a safety net: never write a file that reads back wrong
            raise RuntimeError(f"editing {path} went wrong at {key_path} (reads {got!r})")
    return replace_file(path, edited)


def updates_as_yaml(updates: dict[YamlPath, Any]) -> str:
    """``updates`` as the YAML a person pastes into the config."""
    tree: dict[str, Any] = {}
    for key_path, value in updates.items():
        node: Any = tree
        for key in key_path[:-1]:
            node = node.setdefault(str(key), {})
        node[str(key_path[-1])] = list(value) if isinstance(value, tuple) else value
    return yaml.safe_dump(tree, default_flow_style=None, sort_keys=False).rstrip()


def save_updates(
    path: Path, updates: dict[YamlPath, Any], what: str, out: Callable[[str], None]
) -> int:
    """Write a finished calibration; when that fails, print it so it is never lost (exit 1)."""
    try:
        backup = update_config_file(path, updates)
    except ConfigWriteError as exc:
        out(f"{what} NOT written: {exc}")
        out(f"The result, to copy into {path.name} by hand:")
        out(updates_as_yaml(updates))
        return 1
    out(f"{what} written to {path} (previous file kept as {backup.name})")
    return 0
