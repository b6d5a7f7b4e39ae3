"""Names for the buttons the vision finds: where each sits among the others, as a person says it."""

from __future__ import annotations

from collections.abc import Sequence
from typing import Any

ORDINALS = ("first", "second", "third", "fourth", "fifth", "sixth", "seventh", "eighth", "ninth")


def rows_of(buttons: Sequence[dict[str, Any]]) -> list[list[int]]:
    """The buttons' indexes in rows from the top, each row from the left.

    A button starts a new row when its centre lies lower than the row's first one by more than
    its radius (the rule of ``vision.snap.reading_order``, so a tilted panel reads row by row).
    """
    rows: list[list[int]] = []
    for i in sorted(range(len(buttons)), key=lambda k: buttons[k]["y"]):
        first = buttons[rows[-1][0]] if rows else None
        if first is not None and buttons[i]["y"] - first["y"] <= buttons[i]["radius_px"]:
            rows[-1].append(i)
        else:
            rows.append([i])
    return [sorted(row, key=lambda k: buttons[k]["x"]) for row in rows]


def _along(i: int, n: int, ends: tuple[str, str]) -> tuple[str | None, bool]:
    """Where place ``i`` of ``n`` is along one direction, and whether that is one plain word
    ("top", "middle") rather than a count ("second from the top")."""
    if n == 1:
        return None, True
    if i == 0:
        return ends[0], True
    if i == n - 1:
        return ends[1], True
    if n % 2 == 1 and i == n // 2:
        return "middle", True
    if i < n / 2:
        return f"{_ordinal(i)} from the {ends[0]}", False
    return f"{_ordinal(n - 1 - i)} from the {ends[1]}", False


def _ordinal(i: int) -> str:
    return ORDINALS[i] if i < len(ORDINALS) else f"{i + 1}th"


def place(row: int, rows: int, column: int, columns: int) -> str:
    """Words that finish "the button …": "at the top left", "second from the top on the left"."""
    r, r_word = _along(row, rows, ("top", "bottom"))
    c, c_word = _along(column, columns, ("left", "right"))
    if r is None and c is None:
        return "in the picture"
    if r is None:
        return f"on the {c}" if c in ("left", "right") else (f"in the {c}" if c_word else str(c))
    if c is None:
        return f"at the {r}" if r in ("top", "bottom") else (f"in the {r}" if r_word else r)
    if r_word and c_word:
        if r == c == "middle":
            return "in the middle"
        return f"at the {r} {c}" if r != "middle" else f"in the middle on the {c}"
    if not r_word and c_word:
        return f"{r} on the {c}" if c != "middle" else f"{r} in the middle"
    row_words = f"the {r} row" if r_word else f"the {r.replace(' from', ' row from', 1)}"
    return f"in {row_words}, {c}"


def button_names(buttons: Sequence[dict[str, Any]]) -> list[str]:
    """Each button's place among the buttons found, in the order given."""
    rows = rows_of(buttons)
    names = [""] * len(buttons)
    for r, row in enumerate(rows):
        for c, i in enumerate(row):
            names[i] = place(r, len(rows), c, len(row))
    return names


def name_at(buttons: Sequence[dict[str, Any]], x: float, y: float) -> str | None:
    """The name of the button whose centre is nearest (x, y) and within its radius, else None."""
    near = [
        (dx * dx + dy * dy, i)
        for i, b in enumerate(buttons)
        for dx, dy in [(b["x"] - x, b["y"] - y)]
        if dx * dx + dy * dy <= b["radius_px"] ** 2
    ]
    return button_names(buttons)[min(near)[1]] if near else None
