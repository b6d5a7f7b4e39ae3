"""The mapper's orchestration: one keyframe in flight, global BA interrupted by a new one."""

from __future__ import annotations

import threading
import time
from collections.abc import Callable, Iterator
from concurrent.futures import ThreadPoolExecutor
from typing import Any, cast

import numpy as np
import pytest

from wheelarm.config import PtamConfig
from wheelarm.vision.ptam.map import MapSnapshot, MapStore
from wheelarm.vision.ptam.mapmaker import KeyFrameCandidate, MapMaker
from wheelarm.vision.ptam.mapper import Mapper

GUARD_S = 30.0  # a broken mapper fails the test instead of hanging it


class FakeMaker:
    """Stands in for MapMaker: instant keyframes, a global BA that runs until aborted."""

    def __init__(
        self, hold_keyframe: bool = False, fail: bool = False, spin_global: bool = False
    ) -> None:
        self.cfg = PtamConfig(global_ba_iterations=50)
        self.keyframe_gate = threading.Event()
        if not hold_keyframe:
            self.keyframe_gate.set()
        self.in_global = threading.Event()
        self.fail = fail
        self.spin_global = spin_global
        self.global_calls = 0

    def add_keyframe(self, snap: MapSnapshot, cand: KeyFrameCandidate) -> tuple[MapSnapshot, int]:
        assert self.keyframe_gate.wait(GUARD_S)
        if self.fail:
            raise RuntimeError("triangulation exploded")
        return snap, 0

    def bundle(
        self,
        snap: MapSnapshot,
        newest: int | None,
        iterations: int,
        should_abort: Callable[[], bool] | None = None,
    ) -> tuple[MapSnapshot, bool]:
        if newest is not None:
            return snap, False
        self.global_calls += 1
        if not self.spin_global or self.global_calls > 1:
            return snap, False  # finishes by itself
        self.in_global.set()
        deadline = time.monotonic() + GUARD_S
        assert should_abort is not None
        while not should_abort():
            assert time.monotonic() < deadline, "global BA was never aborted"
        return snap, True


def snapshot() -> MapSnapshot:
    return MapSnapshot(
        epoch=0,
        version=0,
        keyframes=(),
        point_ids=np.arange(3),
        points=np.eye(3),
        obs_kf=np.zeros(0, np.int64),
        obs_pt=np.zeros(0, np.int64),
        obs_px=np.zeros((0, 2)),
        plane_n=np.array([0.0, 0.0, 1.0]),
        plane_d=1.0,
        units_per_m=None,
        next_point_id=3,
        next_kf_id=0,
    )


def candidate() -> KeyFrameCandidate:
    empty = np.zeros(0, np.int64)
    return KeyFrameCandidate(
        np.zeros((4, 4), np.uint8),
        np.eye(4),
        0.0,
        None,
        empty,
        np.zeros((0, 2)),
        empty,
        empty,
        empty,
    )


@pytest.fixture
def pool() -> Iterator[ThreadPoolExecutor]:
    executor = ThreadPoolExecutor(1)
    yield executor
    executor.shutdown()


def make_mapper(maker: FakeMaker, pool: ThreadPoolExecutor) -> Mapper:
    store = MapStore()
    store.install(snapshot())
    return Mapper(store, cast(MapMaker, cast(Any, maker)), pool)


def test_a_new_keyframe_interrupts_global_bundle_adjustment(pool: ThreadPoolExecutor) -> None:
    maker = FakeMaker(spin_global=True)
    mapper = make_mapper(maker, pool)
    assert mapper.submit(candidate())
    assert maker.in_global.wait(GUARD_S)
    assert mapper.accepts_keyframe  # refining globally is no reason to refuse a keyframe
    assert mapper.submit(candidate())
    assert mapper.wait_idle(GUARD_S)
    stats = mapper.stats
    assert (stats.keyframes, stats.global_runs, stats.global_aborted) == (2, 2, 1)
    assert mapper.accepts_keyframe and mapper.last_error is None


def test_only_one_keyframe_is_in_flight(pool: ThreadPoolExecutor) -> None:
    maker = FakeMaker(hold_keyframe=True)
    mapper = make_mapper(maker, pool)
    assert mapper.submit(candidate())
    assert not mapper.accepts_keyframe
    assert not mapper.submit(candidate())  # refused, not queued: the tracker moves on
    maker.keyframe_gate.set()
    assert mapper.wait_idle(GUARD_S)
    assert mapper.stats.keyframes == 1


def test_a_failing_job_is_kept_and_the_mapper_carries_on(
    pool: ThreadPoolExecutor, caplog: pytest.LogCaptureFixture
) -> None:
    mapper = make_mapper(FakeMaker(fail=True), pool)
    assert mapper.submit(candidate())
    assert mapper.wait_idle(GUARD_S)
    assert isinstance(mapper.last_error, RuntimeError)
    assert mapper.stats.failures == 1 and mapper.stats.keyframes == 0
    assert "mapping job failed" in caplog.text
    assert mapper.accepts_keyframe


def test_a_reset_drops_the_result_of_a_running_job(pool: ThreadPoolExecutor) -> None:
    maker = FakeMaker(hold_keyframe=True)
    store = MapStore()
    store.install(snapshot())
    mapper = Mapper(store, cast(MapMaker, cast(Any, maker)), pool)
    assert mapper.submit(candidate())
    store.reset()
    maker.keyframe_gate.set()
    assert mapper.wait_idle(GUARD_S)
    assert store.current() is None and mapper.stats.keyframes == 0


def test_the_map_keeps_at_most_its_point_budget_the_newest_view_first() -> None:
    from wheelarm.vision.ptam.mapmaker import _Work

    work = object.__new__(_Work)
    n = 10
    work.points = np.arange(3 * n, dtype=float).reshape(n, 3)
    work.point_ids = np.arange(100, 100 + n, dtype=np.int64)
    # Keyframe 0 sees every point, keyframe 1 the first six, keyframe 2 (the newest) points 8, 9.
    obs_kf = [0] * n + [1] * 6 + [2, 2]
    obs_pt = list(range(n)) + list(range(6)) + [8, 9]
    work.obs_kf = np.array(obs_kf, dtype=np.int64)
    work.obs_pt = np.array(obs_pt, dtype=np.int64)
    work.obs_px = np.zeros((len(obs_kf), 2))
    work.cap_points(4, newest=2)
    assert sorted(work.point_ids.tolist()) == [104, 105, 108, 109]  # 8, 9 seen now; 4, 5 newest
    assert work.points.shape == (4, 3) and work.obs_pt.max() == 3
    assert np.array_equal(work.points[work.point_ids == 108][0], [24.0, 25.0, 26.0])
    before = work.point_ids.copy()
    work.cap_points(10, newest=2)  # within the budget: nothing changes
    assert np.array_equal(work.point_ids, before)
