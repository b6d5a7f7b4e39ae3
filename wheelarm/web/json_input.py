"""Untrusted JSON from phones and scripts, parsed within bounds of size, depth and numbers."""

from __future__ import annotations

import json
import math
from typing import Any

MAX_BODY_BYTES = 16384  # the largest command is a few hundred bytes
MAX_DEPTH = 8  # commands nest two levels (an object holding lists)
MAX_NUMBER_CHARS = 32  # digits, sign, point and exponent of one number


class BadInputError(ValueError):
    """The request or message cannot be a command; the text is one line for the sender."""


def _reject_constant(name: str) -> Any:
    raise BadInputError(f"{name} is not a number JSON allows")


def _parse_int(text: str) -> int:
    if len(text) > MAX_NUMBER_CHARS:
        raise BadInputError(f"a number of {len(text)} digits is too long")
    return int(text)


def _parse_float(text: str) -> float:
    if len(text) > MAX_NUMBER_CHARS:
        raise BadInputError(f"a number of {len(text)} characters is too long")
    value = float(text)
    if not math.isfinite(value):
        raise BadInputError(f"{text} is too large a number")
    return value


def _no_duplicates(pairs: list[tuple[str, Any]]) -> dict[str, Any]:
    body: dict[str, Any] = {}
    for key, value in pairs:
        if key in body:
            raise BadInputError(f"field {key!r} is given twice")
        body[key] = value
    return body


def nesting_depth(text: str, limit: int) -> int:
    """How deep ``text``'s arrays and objects nest, counting stops just past ``limit``."""
    depth = deepest = 0
    in_string = escaped = False
    for char in text:
        if in_string:
            if escaped:
                escaped = False
            elif char == "\\":
                escaped = True
            elif char == '"':
                in_string = False
        elif char == '"':
            in_string = True
        elif char in "[{":
            depth += 1
            if depth > deepest:
                deepest = depth
                if deepest > limit:
                    break
        elif char in "]}":
            depth -= 1
    return deepest


def parse_json(data: bytes | str) -> Any:
    """The JSON value in ``data``, or BadInputError saying in one line why there is none."""
    if len(data) > MAX_BODY_BYTES:
        raise BadInputError(f"body of {len(data)} bytes is over the limit of {MAX_BODY_BYTES}")
    if isinstance(data, bytes):
        try:
            text = data.decode("utf-8")
        except UnicodeDecodeError:
            raise BadInputError("body is not UTF-8 text") from None
    else:
        text = data
    if nesting_depth(text, MAX_DEPTH) > MAX_DEPTH:
        raise BadInputError(f"JSON nests deeper than {MAX_DEPTH} levels")
    try:
        return json.loads(
            text,
            parse_int=_parse_int,
            parse_float=_parse_float,
            parse_constant=_reject_constant,
            object_pairs_hook=_no_duplicates,
        )
    except json.JSONDecodeError as exc:
        raise BadInputError(f"not valid JSON ({exc.msg} at character {exc.pos})") from None


def parse_object(data: bytes | str) -> dict[str, Any]:
    """A JSON object from ``data``; an empty body is the empty object."""
    if not data.strip():
        return {}
    value = parse_json(data)
    if not isinstance(value, dict):
        raise BadInputError("body must be a JSON object")
    return value
