"""The end-to-end press benchmark: start poses, the JSON it reports, a 2-trial smoke run."""

from __future__ import annotations

import json
import math
from pathlib import Path
from typing import Any

import numpy as np
import pytest
from wheelarm_sim.world import SimWorld

from wheelarm.bench.task import (
    DISTANCE_RANGE_M,
    EDGE_MARGIN_PX,
    camera_ik,
    choose_start,
    run_task_bench,
    summarise,
    visible_targets,
)
from wheelarm.clock import LockstepClock
from wheelarm.config import Config, load_config
from wheelarm.geometry import invert, rot_x, rot_y
from wheelarm.kinematics import ArmModel

CONFIG = Path(__file__).resolve().parents[1] / "config.yaml"
HOME = np.array([0.0, 1.755, -2.41, 0.655, 0.0])
# The true arm differs from the nominal one by a few mm and mrad (sim.errors).
MODEL_SLACK_M = 0.01


@pytest.fixture(scope="module")
def config() -> Config:
    return load_config(CONFIG, ["sim.clock=lockstep"])


def test_camera_ik_puts_the_camera_where_asked(config: Config) -> None:
    model = ArmModel.from_config(config.robot)
    home = model.forward(HOME, "camera")
    goal = home.copy()
    goal[:3, 3] += [0.03, -0.04, 0.05]
    goal[:3, :3] = home[:3, :3] @ rot_x(0.12) @ rot_y(-0.08)
    q, pos_err, axis_err = camera_ik(model, HOME, goal[:3, 3], goal[:3, 2], 0.1)
    reached = model.forward(q, "camera")
    assert pos_err < 1e-4 and axis_err < 1e-3
    assert np.linalg.norm(reached[:3, 3] - goal[:3, 3]) < 1e-4
    assert reached[:3, 2] @ goal[:3, 2] > math.cos(1e-3)
    assert model.within_limits(q, 0.1 - 1e-9)


def test_camera_ik_reports_an_unreachable_pose(config: Config) -> None:
    model = ArmModel.from_config(config.robot)
    far = np.array([2.0, 0.0, 0.3])
    _, pos_err, _ = camera_ik(model, HOME, far, np.array([1.0, 0.0, 0.0]), 0.1)
    assert pos_err > 0.5


@pytest.mark.parametrize("seed", [3, 17, 29])
def test_start_pose_shows_the_panel_from_30_to_50_cm(config: Config, seed: int) -> None:
    cfg = config.model_copy(deep=True)
    cfg.sim.seed = seed
    world = SimWorld(cfg, LockstepClock())
    rng = np.random.default_rng(seed)
    start = choose_start(cfg, world.truth(), HOME, rng)
    world.set_joints(start.q)
    truth = world.truth()
    camera = np.asarray(truth["camera_pose_base"])
    wall = truth["wall"]
    normal = np.asarray(wall["normal_base"])
    # Along the optical axis to the wall plane: the view distance the user starts from.
    axis = camera[:3, 2]
    depth = float((np.asarray(wall["point_base_m"]) - camera[:3, 3]) @ normal / (axis @ normal))
    lo, hi = DISTANCE_RANGE_M
    assert lo - MODEL_SLACK_M < depth < hi + MODEL_SLACK_M
    assert -axis @ normal > math.cos(math.radians(16.0))  # looking at the panel
    centre = invert(camera) @ np.append(np.asarray(wall["point_base_m"]), 1.0)
    assert centre[2] > 0
    targets = visible_targets(cfg, truth, start.q)
    assert targets, "no button to touch from the start pose"
    for i in targets:
        u, v = truth["buttons"][i]["pixel"]
        assert EDGE_MARGIN_PX <= u <= cfg.camera_model.width - EDGE_MARGIN_PX
        assert EDGE_MARGIN_PX <= v <= cfg.camera_model.height - EDGE_MARGIN_PX


def _record(
    seed: int, ok: bool, t: float | None, err: float | None, force: float
) -> dict[str, Any]:
    return {
        "seed": seed,
        "target": 0,
        "success": ok,
        "outcome": "done" if ok else "aborted",
        "reason": None if ok else "lost sight of the button",
        "time_s": t,
        "contact_error_mm": err,
        "peak_force_n": force,
        "wrong_buttons": [] if ok else [2],
        "collisions": 0,
    }


def test_summary_is_computed_from_the_per_trial_list() -> None:
    records = [
        _record(1, True, 9.0, 1.0, 3.1),
        _record(2, True, 11.0, 2.0, 3.4),
        _record(3, False, None, None, 0.0),
        _record(4, True, 10.0, 3.0, 3.2),
    ]
    result = summarise(records)
    assert result["trials"] == 4
    assert result["success_rate"] == 0.75
    assert result["time_s"]["p50"] == 10.0
    assert result["time_s"]["p95"] == pytest.approx(np.percentile([9.0, 11.0, 10.0], 95))
    assert result["contact_error_mm"] == {"p50": 2.0, "p95": 2.9, "max": 3.0}
    assert result["peak_force_n"]["max"] == 3.4
    assert result["wrong_buttons"] == 1
    assert result["per_trial"] == records


def test_summary_without_any_press_has_no_statistics() -> None:
    result = summarise([_record(1, False, None, None, 0.0)])
    assert result["success_rate"] == 0.0
    assert result["time_s"] == {"p50": None, "p95": None}
    assert result["contact_error_mm"]["max"] is None
    json.dumps(result, allow_nan=False)


def test_two_trial_smoke_run(config: Config) -> None:
    # A short budget: the trials time out while mapping, which exercises the whole path
    # (processes, start pose, a GUI-path touch, judging) without the minutes a press takes.
    result = run_task_bench(config, trials=2, seed=5, budget_s=0.5)
    json.dumps(result, allow_nan=False)
    assert set(result) == {
        "trials",
        "success_rate",
        "time_s",
        "contact_error_mm",
        "peak_force_n",
        "surface_error_mm",
        "wrong_buttons",
        "per_trial",
    }
    assert set(result["time_s"]) == {"p50", "p95"}
    assert set(result["surface_error_mm"]) == {"p50", "p95", "max"}
    assert set(result["contact_error_mm"]) == {"p50", "p95", "max"}
    assert set(result["peak_force_n"]) == {"max"}
    trials = result["per_trial"]
    assert result["trials"] == len(trials) == 2
    assert [t["seed"] for t in trials] == [5, 6]
    for t in trials:
        assert {"seed", "target", "outcome", "reason", "time_s"} <= set(t)
        assert {"contact_error_mm", "peak_force_n", "success"} <= set(t)
        assert isinstance(t["target"], int)
        assert t["outcome"] == "timeout", t
        assert t["success"] is False and t["reason"]
        assert t["timeline"][0][1] in ("selecting", "mapping")
        # Each trial's arm was calibrated first: a measured, plausible finger correction.
        correction = t["finger_correction_mm"]
        assert len(correction) == 3 and 0 < np.linalg.norm(correction) < 10
    assert result["success_rate"] == sum(t["success"] for t in trials) / len(trials)
    assert result["wrong_buttons"] == sum(len(t["wrong_buttons"]) for t in trials)
    times = [t["time_s"] for t in trials if t["time_s"] is not None]
    assert (result["time_s"]["p50"] is None) == (not times)
    forces = [t["peak_force_n"] for t in trials]
    assert result["peak_force_n"]["max"] == max(forces)


def _children(pid: int) -> list[int]:
    out = []
    for entry in Path("/proc").iterdir():
        if not entry.name.isdigit():
            continue
        try:
            stat = (entry / "stat").read_text()
        except OSError:
            continue
        # Field 4 (after the parenthesised name, which may hold spaces) is the parent pid.
        if int(stat.rsplit(")", 1)[1].split()[1]) == pid:
            out.append(int(entry.name))
    return out


@pytest.mark.skipif(not Path("/proc/self/stat").exists(), reason="needs Linux /proc")
def test_workers_end_when_the_bench_is_killed() -> None:
    import signal
    import subprocess
    import sys
    import time

    script = (
        "from wheelarm.bench.task import run_task_bench\n"
        "from wheelarm.config import load_config\n"
        f"run_task_bench(load_config({str(CONFIG)!r}), trials=2, workers=2)\n"
    )
    bench = subprocess.Popen([sys.executable, "-c", script], stderr=subprocess.DEVNULL)
    try:
        deadline = time.monotonic() + 120
        workers: list[int] = []
        while len(workers) < 2 and time.monotonic() < deadline:
            # The pool also starts a resource tracker; workers are the ones running trials.
            workers = [p for p in _children(bench.pid) if "spawn_main" in _cmdline(p)]
            time.sleep(0.2)
        assert len(workers) == 2, "the bench never started its two workers"
        bench.send_signal(signal.SIGKILL)
        bench.wait()
        deadline = time.monotonic() + 30
        while any(Path(f"/proc/{p}").exists() for p in workers) and time.monotonic() < deadline:
            time.sleep(0.2)
        left = [p for p in workers if Path(f"/proc/{p}").exists() and "spawn" in _cmdline(p)]
        assert not left, f"workers {left} outlived the bench"
    finally:
        if bench.poll() is None:
            bench.kill()


def _cmdline(pid: int) -> str:
    try:
        return Path(f"/proc/{pid}/cmdline").read_bytes().replace(b"\0", b" ").decode()
    except OSError:
        return ""
