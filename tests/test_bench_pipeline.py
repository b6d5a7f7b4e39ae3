"""The pipeline benchmark's CPU placement: stages on one CPU, everything else on another."""

from __future__ import annotations

import os
import threading

import pytest

from wheelarm.bench.pipeline import TimingClock, one_core

pytestmark = pytest.mark.skipif(
    not hasattr(os, "sched_getaffinity") or len(os.sched_getaffinity(0)) < 2,
    reason="needs CPU affinity and at least two CPUs",
)


def test_stages_get_a_cpu_of_their_own_and_new_threads_the_other() -> None:
    before = os.sched_getaffinity(0)
    with one_core() as cores:
        assert cores.stage is not None and cores.other is not None
        assert cores.stage != cores.other
        assert os.sched_getaffinity(0) == {cores.other}
        seen: list[set[int]] = []
        thread = threading.Thread(target=lambda: seen.append(os.sched_getaffinity(0)))
        thread.start()
        thread.join()
        assert seen == [{cores.other}]  # the mapper's pool starts here
    assert os.sched_getaffinity(0) == before


async def test_timed_jobs_run_on_the_stage_cpu_and_are_timed_by_name() -> None:
    with one_core() as cores:
        clock = TimingClock(cores.stage)

        def sift_step() -> set[int]:
            return os.sched_getaffinity(0)

        assert await clock.run_blocking(sift_step) == {cores.stage}
        assert await clock.run_blocking(sift_step) == {cores.stage}
        assert len(clock.timings["sift_step"]) == 2
        assert len(clock.cpu_timings["sift_step"]) == 2
