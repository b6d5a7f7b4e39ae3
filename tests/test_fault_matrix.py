"""Every simulator fault at every task phase and while jogging: a safe halt and a plain reason.

One app per fault kind runs the cells one after another, so each cell also shows that a new
task (or jog) starts after the last one without a restart. Judged by the simulator's truth:
the arm stands still at the end, the true force never reached the limit. A task the fault
does not end within ``WATCH_S`` is stopped there (the fault has shown its effect by then), and
each cell starts from the home view with a new map, so cells do not depend on each other.
"""

from __future__ import annotations

import pytest
from wheelarm_sim.faults import FAULT_KINDS

from tests.task_harness import Sim, start_sim
from wheelarm.errors import TargetRejectedError

pytestmark = [pytest.mark.slow, pytest.mark.lockstep_pool]

PHASES = ("selecting", "mapping", "approaching", "pressing", "retracting")
TASK_LIMIT_S = 90.0  # simulated time from a touch to the end of its task (task.MAPPING_MAX_S)
WATCH_S = 3.0  # how long a cell follows the task after the fault before a STOP ends it
PHASE_ATTEMPTS = 2  # touches a cell may take to reach its phase before the fault
STALL_S = 0.5  # a host stall lasts this long; every other fault until the cell ends
RECOVER_S = 1.5  # a servo bus reconnects within this after its fault clears (s)
# 15 frames/s halve the vision's work per simulated second: the matrix is about faults, not
# about vision quality.
MATRIX_OVERRIDES = ("sim.camera_fps=15",)
NOT_PLAIN = ("internal error", "Traceback", "Error:", "call resume()", "None")


def fault_duration(kind: str) -> float | None:
    return STALL_S if kind == "host_stall" else None


def assert_plain(reason: str | None, cell: str) -> None:
    assert reason, f"{cell}: no reason given"
    for word in NOT_PLAIN:
        assert word not in reason, f"{cell}: reason {reason!r} is not plain words"


async def assert_safe(sim: Sim, cell: str) -> None:
    """Halted, never too hard; once the fault clears, nothing left pressed."""
    truth = sim.truth()
    limit = sim.app.config.task.max_force_n
    assert truth["max_force_n"] <= limit, f"{cell}: true peak {truth['max_force_n']:.1f} N"
    # A touch left behind is backed off first (at most control.backoff_m): then all stands.
    settle_s = 0.3 + sim.app.config.control.backoff_m / sim.app.config.control.backoff_speed_mps
    assert await sim.still_after(sim.clock.now() + settle_s), f"{cell}: the arm went on moving"
    sim.world.clear_faults()
    await sim.clock.advance(RECOVER_S)
    # Left touching is freed down to what the sensor can feel (far below any button's force).
    felt_n = sim.app.config.sim.fsr_contact_on_n
    assert sim.world.true_force_n() < felt_n, f"{cell}: the finger was left pressing"
    assert await sim.still_after(sim.clock.now()), f"{cell}: the arm moved after the fault"


async def jog_cell(sim: Sim, kind: str) -> None:
    cell = f"{kind} while jogging"
    sim.app.jog((0.3, 0.0, 0.0), (0.0, 0.0, 0.0))
    await sim.clock.advance(0.2)
    sim.world.inject_fault(kind, fault_duration(kind))
    for _ in range(10):
        try:
            sim.app.jog((0.3, 0.0, 0.0), (0.0, 0.0, 0.0))
        except TargetRejectedError as exc:
            assert_plain(str(exc), cell)
        await sim.clock.advance(0.1)
    sim.app.jog((0.0, 0.0, 0.0), (0.0, 0.0, 0.0))  # the stick let go
    await assert_safe(sim, cell)
    sim.app.jog((-0.3, 0.0, 0.0), (0.0, 0.0, 0.0))  # jogging works again
    await sim.clock.advance(0.15)
    assert sim.app.state == "jogging", f"{cell}: no jog after the fault: {sim.brief()}"
    await sim.clock.advance(0.5)


async def phase_cell(sim: Sim, kind: str, phase: str) -> None:
    cell = f"{kind} while {phase}"
    if phase == "selecting":  # the fault is there when the touch arrives
        sim.world.inject_fault(kind, fault_duration(kind))
        await sim.clock.advance(0.1)
        try:
            await sim.touch()
        except TargetRejectedError as exc:
            assert_plain(str(exc), cell)
        await sim.until(lambda: sim.app.task is None, TASK_LIMIT_S, f"{cell}: the end")
        if sim.app.last_task is not None and sim.app.last_task.outcome != "done":
            assert_plain(sim.app.last_task.reason, cell)
        await assert_safe(sim, cell)
        return
    if phase == "pressing":
        ready = lambda: sim.world.true_force_n() > 0.0 or sim.app.task is None  # noqa: E731
    else:
        ready = lambda: sim.app.state == phase or sim.app.task is None  # noqa: E731
    for _ in range(PHASE_ATTEMPTS):
        await sim.touch()
        await sim.until(ready, TASK_LIMIT_S, f"{cell}: the phase")
        if sim.app.task is not None:
            break
        # The task ended before the phase, with no fault yet: a try at 15 frames/s that lost
        # the button; the cell is about the fault, so it tries again from home.
        assert_plain(sim.app.last_task.reason if sim.app.last_task else None, cell)
        await back_home(sim)
    assert sim.app.task is not None, f"{cell}: the task ended first: {sim.app.last_task}"
    sim.world.inject_fault(kind, fault_duration(kind))
    watched_until = sim.clock.now() + WATCH_S
    await sim.until(
        lambda: sim.app.task is None or sim.clock.now() > watched_until, TASK_LIMIT_S, cell
    )
    if sim.app.task is not None:
        sim.app.stop_motion()
        await sim.until(lambda: sim.app.task is None, 2.0, f"{cell}: the end after a STOP")
    last = sim.app.last_task
    assert last is not None
    if last.outcome != "done":
        assert_plain(last.reason, cell)
    await assert_safe(sim, cell)
    await back_home(sim)


async def back_home(sim: Sim) -> None:
    """The next cell starts where a user would: the home view, a map to be built."""
    sim.world.set_joints(sim.app.config.sim.start_joints_rad)
    sim.app.vision.reset_map()
    await sim.clock.advance(0.5)


@pytest.mark.parametrize("kind", sorted(FAULT_KINDS))
async def test_a_fault_at_any_moment_ends_safely(kind: str) -> None:
    sim = await start_sim(*MATRIX_OVERRIDES)
    try:
        await jog_cell(sim, kind)
        for phase in PHASES:
            await phase_cell(sim, kind, phase)
        await sim.touch()  # and a new task after the last cell
        await sim.until(lambda: sim.app.state in ("mapping", "approaching"), 5, "a new task")
        sim.app.stop_motion()
    finally:
        await sim.close()
