"""Tests marked ``lockstep_pool`` run in worker processes, as many at a time as there are cores.

Only for tests that are whole lockstep simulations: their simulated clock moves only when the
test moves it and blocking jobs finish in the event loop's order, so a run's every figure is
fixed by its seed however fast or busy the machine is (test_lockstep_reproducible checks that).
Running them side by side therefore changes how long they take, nothing they see. The tests of
one module are handed to the workers when its first one is due, and the workers are gone when
the module ends. Under pytest-xdist (the README's `-n 2 --dist loadfile`) each of its workers
does this for the files it runs, and another file may run beside them: only the wall time
changes.

A test that fails in a worker is run once more in pytest's own process, so that its report is
pytest's as ever (the values in a failed assert, the captured log); should it pass there, the
worker's failure is reported all the same.
"""

from __future__ import annotations

import asyncio
import importlib
import inspect
import multiprocessing
import os
from concurrent.futures import Future, ProcessPoolExecutor
from typing import Any

import pytest

MARKER = "lockstep_pool"
# The workers run below everything else: their verdicts do not depend on how much CPU they get,
# while a real-clock test running beside them (in the other pytest-xdist worker) does.
POOL_NICE = 10


def run_test(module: str, name: str, params: dict[str, Any]) -> None:
    """The worker's side: the test function called as pytest would, its coroutine run to the end."""
    result = getattr(importlib.import_module(module), name)(**params)
    if inspect.iscoroutine(result):
        asyncio.run(result)


class ModulePool:
    """The workers running one module's marked tests, and each test's outcome to come."""

    def __init__(self, items: list[pytest.Function]) -> None:
        workers = max(1, min(len(items), len(os.sched_getaffinity(0))))
        self.executor = ProcessPoolExecutor(
            workers,
            mp_context=multiprocessing.get_context("spawn"),
            initializer=os.nice,
            initargs=(POOL_NICE,),
        )
        self.futures: dict[str, Future[None]] = {
            item.nodeid: self.executor.submit(
                run_test, item.module.__name__, item.originalname, params(item)
            )
            for item in items
        }

    def close(self) -> None:
        # After an interrupted run, tests not yet started are dropped; running ones finish.
        self.executor.shutdown(wait=True, cancel_futures=True)


def pooled(item: pytest.Item) -> bool:
    return isinstance(item, pytest.Function) and item.get_closest_marker(MARKER) is not None


def params(item: pytest.Function) -> dict[str, Any]:
    """The test's arguments, which must all come from its parametrization (a worker has no
    fixtures)."""
    given = dict(item.callspec.params) if hasattr(item, "callspec") else {}
    missing = set(item._fixtureinfo.argnames) - set(given)
    if missing:
        raise pytest.UsageError(f"{item.nodeid}: a {MARKER} test takes no fixtures: {missing}")
    return given


_pools: dict[str, ModulePool] = {}


@pytest.hookimpl(tryfirst=True)
def pytest_pyfunc_call(pyfuncitem: pytest.Function) -> bool | None:
    if not pooled(pyfuncitem):
        return None
    module = pyfuncitem.module.__name__
    if module not in _pools:
        siblings = [
            item
            for item in pyfuncitem.session.items
            if getattr(item, "module", None) is pyfuncitem.module
        ]
        # A whole module or nothing: a test of the module left in pytest's process would share
        # the machine with the workers.
        if not all(pooled(item) for item in siblings):
            raise pytest.UsageError(f"{module}: mark the whole module {MARKER}, not single tests")
        _pools[module] = ModulePool(
            [item for item in siblings if isinstance(item, pytest.Function)]
        )
    failure = _pools[module].futures[pyfuncitem.nodeid].exception()
    if failure is None:
        return True
    # Once more here, as pytest runs any test, so that the failure has pytest's report.
    pyfuncitem.obj(**{name: pyfuncitem.funcargs[name] for name in pyfuncitem._fixtureinfo.argnames})
    raise AssertionError(
        "failed in a worker process (the traceback above), passed when run again here"
    ) from failure


def pytest_runtest_teardown(item: pytest.Item, nextitem: pytest.Item | None) -> None:
    if not pooled(item) or not isinstance(item, pytest.Function):
        return
    if nextitem is None or getattr(nextitem, "module", None) is not item.module:
        pool = _pools.pop(item.module.__name__, None)
        if pool is not None:
            pool.close()


def pytest_sessionfinish() -> None:
    for pool in _pools.values():
        pool.close()
    _pools.clear()
