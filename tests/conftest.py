"""Test session setup shared by every test."""

import os

import pytest

# The same single-threaded BLAS as `wheelarm` itself uses (see wheelarm.cli.main).
os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")

pytest_plugins = ["tests.lockstep_pool"]


def pytest_collection_modifyitems(items: list[pytest.Item]) -> None:
    """Files with the most slow tests first: pytest-xdist hands out whole files in this order,
    and a long file handed out last would leave one worker running it alone at the end."""
    slow_in_file: dict[object, int] = {}
    for item in items:
        slow_in_file[item.path] = slow_in_file.get(item.path, 0) + bool(
            item.get_closest_marker("slow")
        )
    items.sort(key=lambda item: -slow_in_file[item.path])
