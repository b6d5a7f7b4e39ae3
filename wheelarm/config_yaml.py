"""The config file's YAML read strictly: UTF-8, each key once, no alias bombs, one-line errors."""

from __future__ import annotations

from pathlib import Path
from typing import Any

import yaml

from wheelarm.errors import ConfigError

YamlPath = tuple[str | int, ...]
# A config is a few hundred values (the repository's has about 700); aliases that expand to
# far more are a "billion laughs", refused before anything walks the expanded tree.
MAX_VALUES = 100_000
MAX_FILE_BYTES = 1_000_000
MERGE_KEY = "tag:yaml.org,2002:merge"


def read_text(path: Path) -> str:
    """The file's text; ConfigError with one line when it cannot be read or is not UTF-8."""
    source = str(path)
    try:
        with path.open("rb") as file:
            raw = file.read(MAX_FILE_BYTES + 1)
    except OSError as exc:
        raise ConfigError([f"{source}: cannot read config file ({exc.strerror})"]) from None
    if len(raw) > MAX_FILE_BYTES:
        raise ConfigError(
            [f"{source}: over {MAX_FILE_BYTES} bytes: not a config file (it holds a few KB)"]
        )
    try:
        return raw.decode("utf-8")
    except UnicodeDecodeError as exc:
        line = raw.count(b"\n", 0, exc.start) + 1
        column = exc.start - (raw.rfind(b"\n", 0, exc.start) + 1) + 1
        raise ConfigError(
            [
                f"{source}:{line}: not UTF-8 text (byte 0x{raw[exc.start]:02x} at column "
                f"{column}): save the file as UTF-8"
            ]
        ) from None


def _expanded_size(root: yaml.Node) -> int:
    """How many values the document has once aliases are expanded, counted without expanding."""
    sizes: dict[int, int] = {}
    # Post-order without recursion: a deeply nested document must not overflow the stack.
    stack: list[tuple[yaml.Node, bool]] = [(root, False)]
    while stack:
        node, children_done = stack.pop()
        if id(node) in sizes:
            continue
        children = _children(node)
        if children_done or not children:
            sizes[id(node)] = min(MAX_VALUES + 1, 1 + sum(sizes[id(c)] for c in children))
            continue
        stack.append((node, True))
        stack.extend((child, False) for child in children if id(child) not in sizes)
    return sizes[id(root)]


def _children(node: yaml.Node) -> list[yaml.Node]:
    if isinstance(node, yaml.MappingNode):
        return [n for pair in node.value for n in pair]
    if isinstance(node, yaml.SequenceNode):
        return list(node.value)
    return []


def _duplicates(root: yaml.Node, source: str) -> list[str]:
    """One line per key given twice in one mapping, naming both places."""
    problems: list[str] = []
    seen_nodes: set[int] = set()
    stack: list[tuple[yaml.Node, YamlPath]] = [(root, ())]
    while stack:
        node, path = stack.pop()
        if id(node) in seen_nodes:
            continue  # an alias: already checked where its anchor stands
        seen_nodes.add(id(node))
        if isinstance(node, yaml.SequenceNode):
            stack.extend((item, (*path, i)) for i, item in enumerate(node.value))
        if not isinstance(node, yaml.MappingNode):
            continue
        first_line: dict[str, int] = {}
        for key, value in node.value:
            if key.tag == MERGE_KEY or not isinstance(key, yaml.ScalarNode):
                continue
            line = key.start_mark.line + 1
            if key.value in first_line:
                dotted = ".".join(str(p) for p in (*path, key.value))
                problems.append(
                    f"{source}:{line}: {dotted}: given twice, first at {source}:"
                    f"{first_line[key.value]}: keep one (the later would silently win)"
                )
            else:
                first_line[key.value] = line
            stack.append((value, (*path, key.value)))
    return sorted(problems, key=lambda p: int(p.removeprefix(source + ":").split(":")[0]))


def _not_yaml(exc: yaml.YAMLError, source: str) -> ConfigError:
    mark = getattr(exc, "problem_mark", None) or getattr(exc, "context_mark", None)
    line = mark.line + 1 if mark is not None else 1
    problem = " ".join(str(getattr(exc, "problem", None) or exc).split())
    return ConfigError([f"{source}:{line}: not valid YAML: {problem}"])


def parse_document(text: str, source: str) -> tuple[Any, yaml.Node | None]:
    """The document's data and its node tree (for line numbers), or ConfigError."""
    try:
        loader = yaml.SafeLoader(text)
    except yaml.reader.ReaderError as exc:
        line = text.count("\n", 0, exc.position) + 1
        raise ConfigError(
            [f"{source}:{line}: not valid YAML: character #x{exc.character:04x} is not allowed"]
        ) from None
    try:
        root = loader.get_single_node()
        if root is None:
            return None, None
        if _expanded_size(root) > MAX_VALUES:
            raise ConfigError(
                [
                    f"{source}:{root.start_mark.line + 1}: aliases expand to over {MAX_VALUES} "
                    "values: not a config (an alias bomb?)"
                ]
            )
        problems = _duplicates(root, source)
        if problems:
            raise ConfigError(problems)
        return loader.construct_document(root), root
    except yaml.YAMLError as exc:
        raise _not_yaml(exc, source) from None
    except RecursionError:
        raise ConfigError([f"{source}: not a config: nested too deeply"]) from None
    finally:
        loader.dispose()


def line_map(root: yaml.Node | None) -> dict[YamlPath, int]:
    """Map each path in the document to its 1-based line."""
    lines: dict[YamlPath, int] = {}
    if root is None:
        return lines
    lines[()] = root.start_mark.line + 1
    stack: list[tuple[yaml.Node, YamlPath]] = [(root, ())]
    while stack:
        node, path = stack.pop()
        if isinstance(node, yaml.MappingNode):
            for key, value in node.value:
                sub = (*path, str(key.value))
                lines.setdefault(sub, key.start_mark.line + 1)
                stack.append((value, sub))
        elif isinstance(node, yaml.SequenceNode):
            for i, item in enumerate(node.value):
                sub = (*path, i)
                lines.setdefault(sub, item.start_mark.line + 1)
                stack.append((item, sub))
    return lines
