"""Mapping in a thread pool: one keyframe job at a time, global refinement when idle.

Jobs (`wheelarm.vision.ptam.mapmaker`) read one snapshot and commit a new one through the
`MapStore`; the tracker keeps using the old snapshot until the swap, so it never waits. Global
bundle adjustment runs after each keyframe while nothing else is queued and stops at its next
iteration when a keyframe arrives.
"""

from __future__ import annotations

import logging
import threading
from collections.abc import Callable
from concurrent.futures import Executor, Future, ThreadPoolExecutor
from concurrent.futures import wait as wait_futures
from dataclasses import dataclass, replace
from typing import Any, TypeVar

from wheelarm.vision.ptam.map import MapStore
from wheelarm.vision.ptam.mapmaker import KeyFrameCandidate, MapMaker

log = logging.getLogger(__name__)
T = TypeVar("T")


@dataclass
class MapperStats:
    """What the mapper has done so far (for logs, the GUI and tests)."""

    keyframes: int = 0  # keyframes added to the map
    global_runs: int = 0  # global bundle adjustments started
    global_aborted: int = 0  # ... of which a new keyframe (or reset) cut short
    failures: int = 0  # jobs that raised (see Mapper.last_error)


class Mapper:
    """Runs `MapMaker` jobs in an executor; at most one keyframe is in flight at a time."""

    def __init__(self, store: MapStore, maker: MapMaker, executor: Executor | None = None) -> None:
        self.store = store
        self.maker = maker
        self._own_executor = executor is None
        self._executor = executor or ThreadPoolExecutor(1, thread_name_prefix="ptam-mapper")
        self._lock = threading.Lock()
        self._futures: list[Future[Any]] = []
        self._job = 0
        self._phase = "idle"
        self._abort = threading.Event()
        self.last_error: BaseException | None = None
        self._stats = MapperStats()

    @property
    def stats(self) -> MapperStats:
        with self._lock:
            return replace(self._stats)

    @property
    def accepts_keyframe(self) -> bool:
        """True when idle or only refining globally (which a new keyframe interrupts)."""
        with self._lock:
            return self._phase in ("idle", "global")

    def submit(self, cand: KeyFrameCandidate) -> bool:
        with self._lock:
            if self._phase not in ("idle", "global"):
                return False
            self._abort.set()
            self._job += 1
            job = self._job
            previous = [f for f in self._futures if not f.done()]
            self._phase = "queued"
        # Outside the lock: an executor may run the job inline (tests, single-core setups).
        self.run(self._run, cand, job, previous)
        return True

    def run(self, fn: Callable[..., T], *args: object) -> Future[T]:
        """Run other mapping work (the map's initialisation) in the mapper's pool; ``close``
        and ``wait_idle`` wait for it like for keyframes."""
        future = self._executor.submit(fn, *args)
        with self._lock:
            self._futures = [f for f in self._futures if not f.done()] + [future]
        return future

    def _run(self, cand: KeyFrameCandidate, job: int, previous: list[Future[None]]) -> None:
        wait_futures(previous)
        try:
            self._abort.clear()
            with self._lock:
                if job == self._job:
                    self._phase = "keyframe"
            base = self.store.current()
            if base is None:
                return
            snap, k = self.maker.add_keyframe(base, cand)
            snap, _ = self.maker.bundle(snap, k, self.maker.cfg.ba_iterations)
            committed = self.store.commit(snap, base)
            if committed is None:
                return
            with self._lock:
                self._stats.keyframes += 1
                if job != self._job or self.maker.cfg.global_ba_iterations == 0:
                    return
                self._phase = "global"
                self._stats.global_runs += 1
            snap, aborted = self.maker.bundle(
                committed, None, self.maker.cfg.global_ba_iterations, self._abort.is_set
            )
            self.store.commit(snap, committed)
            if aborted:
                with self._lock:
                    self._stats.global_aborted += 1
        except Exception as exc:  # the tracker must keep going; the failure is kept and logged
            self.last_error = exc
            with self._lock:
                self._stats.failures += 1
            log.exception("mapping job failed")
        finally:
            with self._lock:
                if job == self._job:
                    self._phase = "idle"

    def wait_idle(self, timeout_s: float | None = None) -> bool:
        """Block until every queued job finished (tests, shutdown); False on timeout."""
        with self._lock:
            pending = list(self._futures)
        _, not_done = wait_futures(pending, timeout=timeout_s)
        return not not_done

    def abort(self) -> None:
        self._abort.set()

    def close(self) -> None:
        self._abort.set()
        self.wait_idle()
        if self._own_executor:
            self._executor.shutdown(wait=True)
