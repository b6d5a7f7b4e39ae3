"""Button names: a button's place among the buttons found, in the words the GUI shows."""

from __future__ import annotations

from wheelarm.button_names import button_names, name_at


def grid(columns: int, rows: int) -> list[dict[str, float]]:
    """A panel in reading order, 60 px apart, each button 18 px in radius."""
    return [
        {"x": 100.0 + 60 * c, "y": 80.0 + 60 * r, "radius_px": 18.0}
        for r in range(rows)
        for c in range(columns)
    ]


def test_an_elevator_panel_of_two_columns_names_each_button_by_its_place() -> None:
    assert button_names(grid(2, 4)) == [
        "at the top left",
        "at the top right",
        "second from the top on the left",
        "second from the top on the right",
        "second from the bottom on the left",
        "second from the bottom on the right",
        "at the bottom left",
        "at the bottom right",
    ]


def test_one_row_one_column_and_a_single_button() -> None:
    assert button_names(grid(3, 1)) == ["on the left", "in the middle", "on the right"]
    assert button_names(grid(1, 3)) == ["at the top", "in the middle", "at the bottom"]
    assert button_names(grid(1, 1)) == ["in the picture"]
    assert button_names(grid(5, 1))[1] == "second from the left"


def test_big_grids_say_the_row_then_the_place_in_it() -> None:
    names = button_names(grid(5, 5))
    assert names[1] == "in the top row, second from the left"
    assert names[6] == "in the second row from the top, second from the left"
    assert names[12] == "in the middle"
    assert names[10] == "in the middle on the left"
    assert names[2] == "at the top middle"
    assert len(set(names)) == 25  # no two buttons share a name


def test_a_tilted_row_is_still_one_row_and_the_order_given_does_not_matter() -> None:
    buttons = [
        {"x": 220.0, "y": 95.0, "radius_px": 18.0},
        {"x": 100.0, "y": 80.0, "radius_px": 18.0},
        {"x": 100.0, "y": 160.0, "radius_px": 18.0},
    ]
    assert button_names(buttons) == ["at the top right", "at the top left", "at the bottom"]


def test_name_at_a_point_is_the_button_under_it_or_none() -> None:
    panel = grid(2, 4)
    assert name_at(panel, 162.0, 143.0) == "second from the top on the right"
    assert name_at(panel, 130.0, 110.0) is None  # between buttons
