"""What a confirmed touch asks the arm to do: press, hold for a time, or knock a number of times."""

from __future__ import annotations

from dataclasses import dataclass
from typing import Literal

from wheelarm.errors import TargetRejectedError

ActionKind = Literal["press", "hold", "knock"]
ACTION_KINDS: tuple[ActionKind, ...] = ("press", "hold", "knock")
MIN_HOLD_S = 0.5
MAX_HOLD_S = 10.0  # a PC forces itself off after 4–10 s; longer only strains the arm
MIN_KNOCKS = 1
MAX_KNOCKS = 5
DEFAULT_HOLD_S = 4.0
DEFAULT_KNOCKS = 3
# A refusal of the action's fields is no malformed body: the touch was fine, its action is not.
ACTION_STATUS = 422


@dataclass(frozen=True)
class Action:
    """One action; ``hold_s`` only for a hold, ``knocks`` only for a knock."""

    kind: ActionKind = "press"
    hold_s: float | None = None
    knocks: int | None = None

    @property
    def needs_button(self) -> bool:
        """A press or a hold needs a button; a knock takes any flat surface."""
        return self.kind != "knock"

    def label(self) -> str:
        """The plain name the GUI shows: "Press", "Hold 4 s", "Knock 3×"."""
        if self.kind == "hold":
            return f"Hold {self.hold_s:g} s"
        if self.kind == "knock":
            return f"Knock {self.knocks}×"
        return "Press"

    def as_dict(self) -> dict[str, object]:
        return {"action": self.kind, "hold_s": self.hold_s, "knocks": self.knocks}


def parse_action(kind: str, hold_s: float | None, knocks: int | None) -> Action:
    """The action a request names, or a 422 saying in plain words what is wrong with it."""
    if kind not in ACTION_KINDS:
        raise TargetRejectedError(
            f"unknown action {kind[:20]!r}: say press, hold or knock", ACTION_STATUS
        )
    if hold_s is not None and kind != "hold":
        raise TargetRejectedError(f"hold_s goes with the action hold, not {kind}", ACTION_STATUS)
    if knocks is not None and kind != "knock":
        raise TargetRejectedError(f"knocks goes with the action knock, not {kind}", ACTION_STATUS)
    if kind == "hold":
        seconds = DEFAULT_HOLD_S if hold_s is None else hold_s
        if not MIN_HOLD_S <= seconds <= MAX_HOLD_S:
            raise TargetRejectedError(
                f"a hold lasts {MIN_HOLD_S:g} to {MAX_HOLD_S:g} s (got {seconds:g} s)",
                ACTION_STATUS,
            )
        return Action("hold", hold_s=seconds)
    if kind == "knock":
        count = DEFAULT_KNOCKS if knocks is None else knocks
        if not MIN_KNOCKS <= count <= MAX_KNOCKS:
            raise TargetRejectedError(
                f"a knock is {MIN_KNOCKS} to {MAX_KNOCKS} taps (got {count})", ACTION_STATUS
            )
        return Action("knock", knocks=count)
    return Action()


PRESS = Action()  # the action of a touch that names none
