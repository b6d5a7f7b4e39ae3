"""Scheduling for the control path: the event loop's thread above the app's workers.

The control loop, the servo writer and the finger sensor run as coroutines on the event loop's
thread; vision, rendering and JPEG work run in worker threads. On Linux the nice value is per
thread and new threads inherit it, so the loop's thread is raised (when the OS allows: root
or CAP_SYS_NICE, as the systemd unit grants) and every worker thread lowers itself back when
it starts. A shorter GIL switch interval bounds how long a worker holding the GIL delays the
loop when it wants to run.
"""

from __future__ import annotations

import logging
import os
import sys
from concurrent.futures import ThreadPoolExecutor

log = logging.getLogger(__name__)

LOOP_NICE = -10  # the event loop's thread (control path, web server)
WORKER_NICE = 0  # worker threads (vision, rendering, encoding)
SWITCH_INTERVAL_S = 0.002  # GIL hand-over interval (Python's default is 5 ms)


def _set_thread_nice(nice: int) -> bool:
    # PRIO_PROCESS with who=0 is the calling thread on Linux (nice is per thread there).
    try:
        os.setpriority(os.PRIO_PROCESS, 0, nice)
    except (OSError, AttributeError):
        return False
    return True


def lower_worker() -> None:
    """Initializer of worker threads: back to the normal priority."""
    _set_thread_nice(WORKER_NICE)


def worker_pool(max_workers: int | None = None, name: str = "worker") -> ThreadPoolExecutor:
    """A thread pool whose threads run below the event loop's thread."""
    return ThreadPoolExecutor(max_workers, thread_name_prefix=name, initializer=lower_worker)


def raise_control_path() -> str:
    """Call on the event loop's thread before any worker starts; says what it could do."""
    sys.setswitchinterval(SWITCH_INTERVAL_S)
    if _set_thread_nice(LOOP_NICE):
        return f"control path at nice {LOOP_NICE}, workers at {WORKER_NICE}"
    return "control path at normal priority (raising it needs root or CAP_SYS_NICE)"
