"""Test session setup shared by every test."""

import os
from collections import Counter

import pytest

# The same single-threaded BLAS as `wheelarm` itself uses (see wheelarm.cli.main).
os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")

pytest_plugins = ["tests.lockstep_pool"]


def pytest_collection_modifyitems(items: list[pytest.Item]) -> None:
    """Files with the most slow tests first: pytest-xdist hands out whole files in this order,
    and a long file handed out last would leave one worker running it alone at the end."""
    slow_in_file = Counter(item.path for item in items if item.get_closest_marker("slow"))
    items.sort(key=lambda item: -slow_in_file[item.path])
