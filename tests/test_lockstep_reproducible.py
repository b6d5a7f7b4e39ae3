"""On the lockstep clock a seed fixes the run: the same benchmark twice gives the same figures."""

from __future__ import annotations

from pathlib import Path

import pytest

from wheelarm.bench.accuracy import run_accuracy_bench
from wheelarm.config import load_config

pytestmark = pytest.mark.slow

CONFIG = Path(__file__).resolve().parents[1] / "config.yaml"


def test_the_accuracy_benchmark_gives_identical_figures_twice() -> None:
    config = load_config(CONFIG, ["sim.seed=424242"])
    first = run_accuracy_bench(config, 3)
    second = run_accuracy_bench(config, 3)
    assert first["n"] == 3
    assert first == second
