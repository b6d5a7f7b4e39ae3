"""A Linux CPU quota for one process: the fraction of one core a benchmarked app may use."""

from __future__ import annotations

import contextlib
import os
from dataclasses import dataclass
from pathlib import Path

from wheelarm.errors import WheelarmError

CGROUP_ROOT = Path("/sys/fs/cgroup")
PERIOD_US = 10_000  # the quota is enforced per this period


class CpuBudgetError(WheelarmError):
    """No CPU quota can be set up here (no cgroups, or not allowed to write them)."""


@dataclass(frozen=True)
class CpuBudget:
    """A cgroup limited to ``fraction`` of one core, on ``core``; processes join it at exec."""

    fraction: float
    core: int
    path: Path
    version: int

    @classmethod
    def create(cls, fraction: float, core: int, name: str) -> CpuBudget:
        if not 0.0 < fraction <= 1.0:
            raise ValueError(f"a CPU budget is a fraction of one core in (0, 1], not {fraction}")
        if core not in os.sched_getaffinity(0):
            raise CpuBudgetError(f"core {core} is not available to this process")
        quota_us = max(1000, round(fraction * PERIOD_US))
        try:
            if (CGROUP_ROOT / "cgroup.controllers").exists():
                path = CGROUP_ROOT / name
                path.mkdir(exist_ok=True)
                (path / "cpu.max").write_text(f"{quota_us} {PERIOD_US}")
                return cls(fraction, core, path, 2)
            path = CGROUP_ROOT / "cpu" / name
            path.mkdir(exist_ok=True)
            (path / "cpu.cfs_period_us").write_text(str(PERIOD_US))
            (path / "cpu.cfs_quota_us").write_text(str(quota_us))
            return cls(fraction, core, path, 1)
        except OSError as exc:
            raise CpuBudgetError(
                f"cannot set up a CPU quota under {CGROUP_ROOT} ({exc.strerror}): "
                "the budget needs Linux cgroups and root (or a delegated cgroup)"
            ) from exc

    def enter(self) -> None:
        """Move the calling process into the budget and onto its core (a child before exec:
        everything it starts later is inside too)."""
        (self.path / "cgroup.procs").write_text(str(os.getpid()))
        os.sched_setaffinity(0, {self.core})

    def throttled_periods(self) -> int:
        """Periods in which the group used up its quota and had to wait."""
        for line in (self.path / "cpu.stat").read_text().splitlines():
            key, _, value = line.partition(" ")
            if key == "nr_throttled":
                return int(value)
        return 0

    def remove(self) -> None:
        """Delete the group (once its processes have exited)."""
        # Still busy or already gone: the kernel frees it with its last process.
        with contextlib.suppress(OSError):
            self.path.rmdir()
