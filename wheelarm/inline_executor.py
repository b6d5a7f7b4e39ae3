"""An executor that runs each job inside ``submit``: lockstep runs stay a function of the seed."""

from __future__ import annotations

from collections.abc import Callable
from concurrent.futures import Executor, Future
from typing import Any


class InlineExecutor(Executor):
    """Runs the job at once in the caller's thread and returns its finished future.

    Under the lockstep clock the caller is a blocking job the clock waits for, so mapping then
    takes no simulated time and lands at the same frame in every run.
    """

    def submit(self, fn: Callable[..., Any], /, *args: Any, **kwargs: Any) -> Future[Any]:
        future: Future[Any] = Future()
        try:
            future.set_result(fn(*args, **kwargs))
        except BaseException as exc:
            future.set_exception(exc)
        return future
