"""Test session setup shared by every test."""

import os

# The same single-threaded BLAS as `wheelarm` itself uses (see wheelarm.cli.main).
os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")

pytest_plugins = ["tests.lockstep_pool"]
