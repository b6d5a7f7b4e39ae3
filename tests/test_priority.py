"""The control path's thread above the worker threads it starts (where the OS allows it)."""

from __future__ import annotations

import os
import sys
import threading

from wheelarm.priority import LOOP_NICE, WORKER_NICE, raise_control_path, worker_pool


def thread_nice() -> int:
    return os.getpriority(os.PRIO_PROCESS, threading.get_native_id())


def test_workers_run_below_the_loop_thread_they_were_started_from() -> None:
    seen: dict[str, object] = {}
    switch = sys.getswitchinterval()

    def loop_thread() -> None:  # stands in for the event loop's thread
        seen["note"] = raise_control_path()
        seen["loop"] = thread_nice()
        with worker_pool(1, "test") as pool:
            seen["worker"] = pool.submit(thread_nice).result()

    try:
        thread = threading.Thread(target=loop_thread)
        thread.start()
        thread.join()
    finally:
        sys.setswitchinterval(switch)
    assert seen["worker"] == WORKER_NICE
    if seen["loop"] == LOOP_NICE:
        assert "nice -10" in str(seen["note"])
    else:  # no permission here: the app says so and runs at the normal priority
        assert "needs root or CAP_SYS_NICE" in str(seen["note"])
