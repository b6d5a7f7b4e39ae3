"""What the task asks of the vision before it moves: map, scale and target, as one typed answer."""

from __future__ import annotations

from dataclasses import dataclass

from wheelarm.vision.ptam.tracker import Quality


@dataclass(frozen=True)
class VisionReadiness:
    """The vision's state as the task decides on it (the status dict is built from this too)."""

    map_quality: Quality
    scale_converged: bool
    scale_samples: int  # sonar readings paired with the map's views so far
    tracking: bool  # the selected target is tracked in the newest processed frame

    @property
    def map_good(self) -> bool:
        return self.map_quality == Quality.GOOD

    @property
    def map_lost(self) -> bool:
        return self.map_quality == Quality.LOST
