"""A day of use in one app instance: press after press, and what the process holds after each."""

from __future__ import annotations

import asyncio
import os
import sys
import time
from collections.abc import Callable, Sequence
from pathlib import Path
from typing import Any

from wheelarm.app import TaskOutcome
from wheelarm.bench.stream_client import StreamClient
from wheelarm.bench.task import (
    STEP_S,
    PreparedTrial,
    _empty_record,
    _judge,
    _percentile,
    prepare,
)
from wheelarm.config import Config
from wheelarm.errors import TargetRejectedError
from wheelarm.extensions import load_simulator

PRESS_BUDGET_S = 60.0  # from the touch until the press counts as timed out (clock seconds)
BETWEEN_PRESSES_S = 1.0  # the user reads the result before the next touch
WINDOW = 20  # presses compared at the start and the end
RSS_UNIT_MB = 1024.0 * 1024.0


def process_use(pid: int | str = "self") -> dict[str, float | int]:
    """What a process holds now: resident memory (MB), threads, open file descriptors."""
    proc = Path(f"/proc/{pid}")
    rss_kb = next(
        int(line.split()[1])
        for line in (proc / "status").read_text().splitlines()
        if line.startswith("VmRSS:")
    )
    return {
        "rss_mb": round(rss_kb * 1024.0 / RSS_UNIT_MB, 1),
        "threads": len(os.listdir(proc / "task")),
        "fds": len(os.listdir(proc / "fd")),
    }


def _truth_since(truth: dict[str, Any], presses: int, collisions: int) -> dict[str, Any]:
    """The truth log of one press: what happened after the first ``presses`` and ``collisions``."""
    new_presses = truth["presses"][presses:]
    return {
        **truth,
        "presses": new_presses,
        "collisions": truth["collisions"][collisions:],
        "max_force_n": max((p["peak_force_n"] for p in new_presses), default=0.0),
    }


def _press_target(truth: dict[str, Any], targets: list[int], index: int) -> int | None:
    """The ``index``-th press goes to the next button in view, so presses change buttons."""
    visible = [t for t in targets if truth["buttons"][t]["pixel"] is not None]
    return visible[index % len(visible)] if visible else None


def _trim(record: dict[str, Any]) -> dict[str, Any]:
    keys = (
        "press",
        "target",
        "success",
        "outcome",
        "reason",
        "time_s",
        "task_duration_s",
        "contact_error_mm",
        "peak_force_n",
        "wrong_buttons",
        "rss_mb",
        "threads",
        "fds",
        "map_keyframes",
        "map_points",
    )
    return {k: record.get(k) for k in keys}


async def _lockstep_press(app: Any, prepared: PreparedTrial, index: int) -> dict[str, Any]:
    clock, world, config = prepared.clock, prepared.world, prepared.config
    await clock.advance(BETWEEN_PRESSES_S)
    truth = world.truth()
    record = _empty_record(prepared.config.sim.seed, "refused", "")
    target = _press_target(truth, prepared.targets, index)
    record.update(press=index + 1, target=target)
    if target is None:
        record["reason"] = "no button in view"
        return record
    pixel = truth["buttons"][target]["pixel"]
    before = (len(truth["presses"]), len(truth["collisions"]))
    touched_s = clock.now()
    try:
        await app.select_target(float(pixel[0]), float(pixel[1]), truth["frame_seq"])
    except TargetRejectedError as exc:
        record["reason"] = f"touch refused: {exc}"
        return record
    while app.task is not None and clock.now() - touched_s < PRESS_BUDGET_S:
        await clock.advance(STEP_S)
    timed_out = app.task is not None
    if timed_out:
        app.stop_motion()
        while app.task is not None:
            await clock.advance(STEP_S)
    status = app.status()
    last = TaskOutcome.from_status(status["last_task"]) if status["last_task"] else None
    since = _truth_since(world.truth(), *before)
    return _judge(record, config, since, last, touched_s, timed_out, PRESS_BUDGET_S, app.state)


async def _lockstep_soak(
    config: Config, presses: int, seed: int, progress: Callable[[dict[str, Any]], None]
) -> list[dict[str, Any]]:
    from wheelarm.app import App

    prepared = await prepare(config, seed, "home", calibrate_finger=True)
    app = App(prepared.config, clock=prepared.clock, token="soak")
    load_simulator().attach(app.context.shared, prepared.world)
    await app.start()
    records = []
    try:
        for index in range(presses):
            record = await _lockstep_press(app, prepared, index)
            status = app.status()
            record.update(
                process_use(),
                map_keyframes=status["map"]["keyframes"],
                map_points=status["map"]["points"],
            )
            records.append(_trim(record))
            progress(records[-1])
    finally:
        await app.stop()
    return records


def _realtime_soak(
    config: Config,
    config_path: str,
    overrides: Sequence[str],
    presses: int,
    seed: int,
    progress: Callable[[dict[str, Any]], None],
) -> tuple[list[dict[str, Any]], int]:
    from wheelarm.bench.realtime import (
        POLL_S,
        TOKEN,
        _ended,
        first_view,
        prepare_trial,
        served_app,
    )

    prepared = prepare_trial(config, seed)
    records = []
    with served_app(config_path, overrides, seed, prepared, None) as (api, app, _):
        watcher = StreamClient(api.base, TOKEN)
        try:
            for index in range(presses):
                time.sleep(BETWEEN_PRESSES_S)
                truth, _ = first_view(api, prepared.targets)
                record = _empty_record(seed, "refused", "")
                target = _press_target(truth, prepared.targets, index)
                record.update(press=index + 1, target=target)
                assert target is not None  # first_view waited for one
                pixel = truth["buttons"][target]["pixel"]
                before = (len(truth["presses"]), len(truth["collisions"]))
                touched_s = time.monotonic()
                body = {"x": pixel[0], "y": pixel[1], "frame_seq": truth["frame_seq"]}
                code, answer = api.call("POST", "/api/target", body)
                status: dict[str, Any] = api.get("/api/status")
                if code != 202:
                    record["reason"] = f"touch refused: {answer}"
                else:
                    while time.monotonic() - touched_s < PRESS_BUDGET_S:
                        time.sleep(POLL_S)
                        status = api.get("/api/status")
                        if _ended(status):
                            break
                    timed_out = not _ended(status)
                    if timed_out:
                        api.call("POST", "/api/stop", {})
                    last = (
                        TaskOutcome.from_status(status["last_task"])
                        if status["last_task"]
                        else None
                    )
                    since = _truth_since(api.get("/api/sim/truth"), *before)
                    record = _judge(
                        record,
                        prepared.config,
                        since,
                        last,
                        touched_s,  # the world's clock is this monotonic clock
                        timed_out,
                        PRESS_BUDGET_S,
                        str(status["state"]),
                    )
                record.update(
                    process_use(app.proc.pid),
                    map_keyframes=status["map"]["keyframes"],
                    map_points=status["map"]["points"],
                )
                records.append(_trim(record))
                progress(records[-1])
        finally:
            watcher.close()
    return records, watcher.bytes_read


def summarise_soak(records: list[dict[str, Any]]) -> dict[str, Any]:
    """The soak's JSON: success, memory and resources after the first press and at the end."""
    n = len(records)
    first, last = records[0], records[-1]
    times = [r["time_s"] for r in records]
    head = [t for t in times[:WINDOW] if t is not None]
    tail = [t for t in times[-WINDOW:] if t is not None]
    head_p50, tail_p50 = _percentile(head, 50), _percentile(tail, 50)
    return {
        "presses": n,
        "success_rate": round(sum(1 for r in records if r["success"]) / n, 4),
        "rss_mb": {
            "after_first": first["rss_mb"],
            "end": last["rss_mb"],
            "growth": round(last["rss_mb"] - first["rss_mb"], 1),
            "max": max(r["rss_mb"] for r in records),
        },
        "threads": {"after_first": first["threads"], "end": last["threads"]},
        "fds": {"after_first": first["fds"], "end": last["fds"]},
        "time_s": {
            f"first_{WINDOW}_p50": head_p50,
            f"last_{WINDOW}_p50": tail_p50,
            "ratio": round(tail_p50 / head_p50, 3) if head_p50 and tail_p50 else None,
        },
        "map": {
            "keyframes_max": max(r["map_keyframes"] for r in records),
            "points_max": max(r["map_points"] for r in records),
        },
        "wrong_buttons": sum(len(r["wrong_buttons"]) for r in records),
        "peak_force_n": {"max": max((r["peak_force_n"] or 0.0) for r in records)},
        "per_press": records,
    }


def _line(record: dict[str, Any]) -> str:
    verdict = "ok  " if record["success"] else "FAIL"
    return (
        f"[{record['press']}] {verdict} button {record['target']}: {record['outcome']}, "
        f"{record['time_s']} s, {record['rss_mb']} MB, {record['threads']} threads, "
        f"{record['fds']} fds, map {record['map_keyframes']} keyframes / "
        f"{record['map_points']} points" + ("" if record["success"] else f" — {record['reason']}")
    )


def run_soak_bench(
    config: Config,
    config_path: str,
    overrides: Sequence[str],
    presses: int,
    realtime: bool = False,
) -> dict[str, Any]:
    """``presses`` presses in one app instance; the benchmark's JSON object."""
    if presses < 1:
        raise ValueError("presses must be at least 1")
    clock = "real time, with a stream client" if realtime else "lockstep"
    print(f"soak bench ({clock}): {presses} presses in one app", file=sys.stderr)

    def progress(record: dict[str, Any]) -> None:
        print(_line(record), file=sys.stderr, flush=True)

    seed = config.sim.seed
    streamed = None
    if realtime:
        records, streamed = _realtime_soak(config, config_path, overrides, presses, seed, progress)
    else:
        records = asyncio.run(_lockstep_soak(config, presses, seed, progress))
    result = summarise_soak(records)
    result.update(clock="realtime" if realtime else "lockstep", seed=seed)
    if streamed is not None:
        result["stream_mb"] = round(streamed / RSS_UNIT_MB, 1)
    return result
