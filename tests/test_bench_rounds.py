"""The pipeline benchmark's rounds: each side reported from its own fastest round."""

from __future__ import annotations

from typing import Any

import pytest

from wheelarm.bench.pipeline import fastest_rounds


def a_round(fps: float, baseline_fps: float, cpu_fps: float, cpu_baseline_fps: float) -> dict:
    def block(f: float, b: float) -> dict[str, Any]:
        return {"fps": f, "baseline_fps": b, "speedup": f / b, "total": {"p99_ms": 1000 / f}}

    result = block(fps, baseline_fps)
    result["baseline_sift_only_fps"] = 2 * baseline_fps
    result["baseline_sift"] = {"p50_ms": 1000 / (2 * baseline_fps)}
    result["cpu_time"] = block(cpu_fps, cpu_baseline_fps)
    return result


def test_each_side_comes_from_its_fastest_round() -> None:
    rounds = [a_round(40, 9, 44, 9.5), a_round(42, 7, 46, 7.2), a_round(39, 10, 43, 10.2)]
    best = fastest_rounds(rounds)
    cpu = best["cpu_time"]
    assert cpu["fps"] == 46 and cpu["baseline_fps"] == 10.2
    assert cpu["speedup"] == pytest.approx(46 / 10.2)
    # Wall time: the stages' figures of the same round as the CPU ones, the baseline's fastest.
    assert best["fps"] == 42 and best["baseline_fps"] == 10
    assert best["speedup"] == pytest.approx(4.2)
    assert best["baseline_sift_only_fps"] == 20 and best["baseline_sift"] == {"p50_ms": 50.0}
    assert [r["cpu_speedup"] for r in best["rounds"]] == pytest.approx(
        [44 / 9.5, 46 / 7.2, 43 / 10.2]
    )
    assert [r["cpu_p99_ms"] for r in best["rounds"]] == pytest.approx(
        [1000 / 44, 1000 / 46, 1000 / 43]
    )
