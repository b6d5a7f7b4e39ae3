"""Injectable simulator faults: which are active, until when, and what they mean in words."""

from __future__ import annotations

from dataclasses import dataclass

FAULT_KINDS: dict[str, str] = {
    "sonar_dropout": "sonar gets no echo",
    "sonar_outliers": "sonar returns many wild values",
    "camera_freeze": "camera delivers no new frames",
    "camera_drop": "camera drops frames",
    "bus_timeout": "servo bus does not answer",
    "contact_stuck": "finger force sensor output is stuck",
    "host_stall": "the computer running wheelarm stalls",
}


@dataclass
class ActiveFault:
    """One injected fault; ``until_s`` None means until cleared."""

    kind: str
    since_s: float
    until_s: float | None


class FaultBoard:
    """The set of injected faults, each with an optional end time on the simulation clock."""

    def __init__(self) -> None:
        self._active: dict[str, ActiveFault] = {}

    def inject(self, kind: str, now_s: float, duration_s: float | None = None) -> ActiveFault:
        if kind not in FAULT_KINDS:
            known = ", ".join(sorted(FAULT_KINDS))
            raise ValueError(f"unknown fault kind {kind!r}; known kinds: {known}")
        if duration_s is not None and not duration_s > 0:
            raise ValueError(f"fault duration must be positive seconds or None (got {duration_s})")
        until = None if duration_s is None else now_s + float(duration_s)
        fault = ActiveFault(kind, now_s, until)
        self._active[kind] = fault
        return fault

    def clear(self, kind: str | None = None) -> None:
        if kind is None:
            self._active.clear()
        else:
            self._active.pop(kind, None)

    def active(self, kind: str, now_s: float) -> bool:
        fault = self._active.get(kind)
        if fault is None:
            return False
        if fault.until_s is not None and now_s >= fault.until_s:
            del self._active[kind]
            return False
        return True

    def describe(self, kinds: tuple[str, ...], now_s: float) -> str:
        """Plain-words summary of the active faults among ``kinds``; empty when none."""
        parts = []
        for kind in kinds:
            if not self.active(kind, now_s):
                continue
            fault = self._active[kind]
            if fault.until_s is None:
                left = "until cleared"
            else:
                left = f"{fault.until_s - now_s:.1f} s left"
            parts.append(f"{FAULT_KINDS[kind]} (injected fault {kind}, {left})")
        return "; ".join(parts)

    def snapshot(self, now_s: float) -> list[dict[str, float | str | None]]:
        return [
            {"kind": f.kind, "since_s": f.since_s, "until_s": f.until_s}
            for f in list(self._active.values())
            if self.active(f.kind, now_s)
        ]
