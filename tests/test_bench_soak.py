"""bench soak's summary: first and last presses compared, from the per-press records."""

from __future__ import annotations

from typing import Any

from wheelarm.bench.soak import WINDOW, _truth_since, process_use, summarise_soak


def record(press: int, time_s: float | None, rss_mb: float, success: bool = True) -> dict[str, Any]:
    return {
        "press": press,
        "success": success,
        "time_s": time_s,
        "rss_mb": rss_mb,
        "threads": 9,
        "fds": 21,
        "map_keyframes": 15,
        "map_points": 3000,
        "wrong_buttons": [],
        "peak_force_n": 3.0,
    }


def test_the_summary_compares_the_first_and_last_presses() -> None:
    n = 3 * WINDOW
    records = [record(i + 1, 6.0 + (i >= n - WINDOW), 200.0 + 0.1 * i) for i in range(n)]
    records[5] = record(6, None, 201.0, success=False)
    summary = summarise_soak(records)
    assert summary["presses"] == n and summary["success_rate"] == round((n - 1) / n, 4)
    assert summary["time_s"][f"first_{WINDOW}_p50"] == 6.0
    assert summary["time_s"][f"last_{WINDOW}_p50"] == 7.0
    assert summary["time_s"]["ratio"] == round(7.0 / 6.0, 3)
    assert summary["rss_mb"]["after_first"] == 200.0
    assert summary["rss_mb"]["growth"] == round(0.1 * (n - 1), 1)


def test_one_press_sees_only_its_own_part_of_the_truth_log() -> None:
    truth: dict[str, Any] = {
        "presses": [{"peak_force_n": 7.5}, {"peak_force_n": 2.5}, {"peak_force_n": 3.0}],
        "collisions": [{"detail": "old"}],
        "max_force_n": 7.5,
    }
    since = _truth_since(truth, 1, 1)
    assert since["presses"] == truth["presses"][1:] and since["collisions"] == []
    assert since["max_force_n"] == 3.0  # an earlier press's peak is not this one's


def test_process_use_reads_this_process() -> None:
    use = process_use()
    assert use["rss_mb"] > 10 and use["threads"] >= 1 and use["fds"] >= 3
