"""Request bodies shared by the REST API and the WebSocket, validated with pydantic."""

from __future__ import annotations

import math
from typing import Annotated

from pydantic import BaseModel, ConfigDict, Field, ValidationError, field_validator

from wheelarm.actions import Action, parse_action

Axis = Annotated[float, Field(ge=-1.0, le=1.0)]


class Message(BaseModel):
    """Base: unknown fields are errors, nothing is coerced silently."""

    model_config = ConfigDict(extra="forbid", strict=True)


class EmptyRequest(Message):
    """A command without parameters: any field is an error."""


class TargetRequest(Message):
    """A touch on the frame the user saw: pixel coordinates in that frame."""

    x: float
    y: float
    frame_seq: int | None = None
    confirm: bool = True
    # How far from a button the tap may land (image px, the finger's reach at the client's
    # zoom); given, a tap on no button is refused. The server clamps it to a sane range.
    snap_radius_px: float | None = Field(None, gt=0)
    # What to do there (wheelarm/actions.py); the values are checked by ``action_asked``.
    action: str = "press"
    hold_s: float | None = None
    knocks: int | None = None

    def action_asked(self) -> Action:
        """The action named, or TargetRejectedError (422) saying what is wrong with it."""
        return parse_action(self.action, self.hold_s, self.knocks)

    @field_validator("x", "y", "snap_radius_px", "hold_s", mode="before")
    @classmethod
    def _number(cls, value: object) -> object:
        if isinstance(value, int) and not isinstance(value, bool):
            return float(value)
        return value

    @field_validator("x", "y", "snap_radius_px", "hold_s")
    @classmethod
    def _finite(cls, value: float | None) -> float | None:
        if value is not None and not math.isfinite(value):
            raise ValueError("must be a finite number")
        return value


class PowerRequest(Message):
    on: bool


class JogRequest(Message):
    """Normalised joystick deflection in the camera frame."""

    linear: tuple[Axis, Axis, Axis] = (0.0, 0.0, 0.0)
    angular: tuple[Axis, Axis, Axis] = (0.0, 0.0, 0.0)

    @field_validator("linear", "angular", mode="before")
    @classmethod
    def _floats(cls, value: object) -> object:
        if isinstance(value, list | tuple):
            return tuple(
                float(v) if isinstance(v, int) and not isinstance(v, bool) else v for v in value
            )
        return value


def describe(exc: ValidationError) -> str:
    """One readable line for a rejected request."""
    parts = []
    for err in exc.errors():
        where = ".".join(str(p) for p in err["loc"]) or "body"
        parts.append(f"{where}: {err['msg']}")
    return "; ".join(parts)
