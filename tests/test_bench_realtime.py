"""``wheelarm bench task --realtime``: the app as a user runs it, its world in another process."""

from __future__ import annotations

import json
from pathlib import Path

import pytest

from wheelarm.bench import realtime
from wheelarm.bench.cpu_budget import CpuBudget, CpuBudgetError
from wheelarm.bench.jog import run_jog_bench
from wheelarm.bench.realtime import APP_CORE, app_cpu, run_realtime_bench
from wheelarm.cli import main
from wheelarm.config import load_config

pytestmark = pytest.mark.slow

CONFIG = Path(__file__).resolve().parents[1] / "config.yaml"
BUDGET = 1.0  # of one core: the whole core, but only it, whatever the world costs


def _budget_available() -> bool:
    try:
        CpuBudget.create(BUDGET, APP_CORE, "wheelarm-test-probe").remove()
    except (CpuBudgetError, ValueError):
        return False
    return True


def test_a_trial_on_the_wall_clock_presses_within_its_cpu_budget() -> None:
    if not _budget_available():
        pytest.skip("no Linux cgroup CPU quota here (needs root); the budget is not testable")
    config = load_config(CONFIG)
    result = run_realtime_bench(config, str(CONFIG), [], trials=1, cpu_budget=BUDGET)
    json.dumps(result, allow_nan=False)
    trial = result["per_trial"][0]
    assert trial["outcome"] == "done", trial
    assert result["peak_force_n"]["max"] <= config.task.max_force_n
    assert result["wrong_buttons"] == 0
    # The app's own CPU, all its threads, measured from outside: within the quota, while the
    # world (rendering, physics) ran in its own process and is not in it.
    assert 0.05 < trial["app_cpu"] <= BUDGET + 0.05
    assert result["cpu_budget"] == BUDGET
    assert trial["vision_fps"] > 0 and trial["vision_latency_s"] > 0
    assert trial["control_rate_hz"] > 0
    assert set(result["stalls"]) == {"watchdog_trips", "overruns", "throttled_periods"}


def test_the_whole_app_cpu_is_measured_idle_and_tracking(monkeypatch: pytest.MonkeyPatch) -> None:
    # No budget (no root needed): what `bench pipeline` adds as its "app" block.
    # Idle, the app uses about a seventh of what it does tracking: 5 s of it tell the two apart
    # as well as the bench's 20 s, which are for a steady figure (/proc counts in 10 ms ticks).
    monkeypatch.setattr(realtime, "IDLE_S", 5.0)
    config = load_config(CONFIG)
    result = app_cpu(config, str(CONFIG), [])
    assert result["trial"]["outcome"] == "done", result
    # Measured from outside over all the app's threads; the world's rendering is elsewhere.
    assert 0.0 < result["idle_cpu"] < result["tracking_cpu_per_video_s"] < 2.0
    assert result["camera_fps"] == config.sim.camera_fps
    assert result["vision_fps"] > 0


@pytest.mark.parametrize(
    ("args", "message"),
    [
        (["--cpu-budget", "0.5"], "needs --realtime"),
        (["--realtime", "--cpu-budget", "1.5"], "fraction of one core"),
        (["--watch"], "--watch belongs to"),
    ],
)
def test_bench_refuses_a_budget_it_cannot_hold(
    args: list[str], message: str, capsys: pytest.CaptureFixture[str]
) -> None:
    with pytest.raises(SystemExit) as exc:
        main(["bench", "task", "--config", str(CONFIG), *args])
    assert message in str(exc.value) + capsys.readouterr().err


def test_a_cpu_budget_is_a_fraction_of_one_core() -> None:
    with pytest.raises(ValueError, match="fraction of one core"):
        CpuBudget.create(0.0, APP_CORE, "wheelarm-test-zero")


def test_the_jog_bench_times_the_first_true_motion_of_a_jog() -> None:
    config = load_config(CONFIG)
    result = run_jog_bench(config, str(CONFIG), [], trials=2, cpu_budget=None)
    json.dumps(result, allow_nan=False)
    # Each jog moved the simulated finger (its truth, not what the app believes), some time
    # after the message went out: at least one writer period on the servos.
    assert result["moved"] == 2
    assert all(ms > 0 for ms in result["per_trial_ms"])
    assert result["first_motion_ms"]["max"] == max(result["per_trial_ms"])
    assert result["within_goal"] == sum(ms <= result["goal_ms"] for ms in result["per_trial_ms"])
