"""The command line: common options on both sides of the command, the drivers listing."""

from __future__ import annotations

from pathlib import Path

import pytest

from tests.test_config import expected_messages
from wheelarm.cli import main, parse_args
from wheelarm.drivers import GROUPS, entry_points

ROOT = Path(__file__).resolve().parent.parent
SEVERAL = ROOT / "tests" / "configs" / "several_errors.yaml"


@pytest.fixture(autouse=True)
def _scoped_environment(monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.setenv("OPENBLAS_NUM_THREADS", "1")  # main() sets it; keep it to each test


@pytest.mark.parametrize(
    "argv",
    [["--config", str(SEVERAL), "doctor"], ["doctor", "--config", str(SEVERAL)]],
    ids=["before", "after"],
)
def test_config_is_honoured_before_and_after_the_command(
    argv: list[str], capsys: pytest.CaptureFixture[str]
) -> None:
    assert main(argv) == 2
    captured = capsys.readouterr()
    assert captured.err.strip().splitlines() == expected_messages(SEVERAL)
    assert "PASS" not in captured.out  # stopped before any device was checked


def test_set_items_from_both_sides_accumulate_top_level_first(
    capsys: pytest.CaptureFixture[str],
) -> None:
    args = parse_args(["--set", "a=1", "-v", "run", "--set", "b=2", "--set", "c=3"])
    assert args.overrides == ["a=1", "b=2", "c=3"]
    assert args.verbose is True and args.config == "config.yaml"
    assert "sub_overrides" not in vars(args)
    # Both reach the config; for one key set on both sides the later (after the command) wins.
    argv = ["--set", "control.nonsense=1", "--set", "web.port=-1", "doctor", "--set", "web.port=-2"]
    assert main(argv) == 2
    assert capsys.readouterr().err.strip().splitlines() == [
        "--set control.nonsense=1: control.nonsense: unknown key (got 1)",
        "--set web.port=-2: web.port: Input should be greater than or equal to 0 (got -2)",
    ]


def test_config_after_the_command_wins_over_the_one_before() -> None:
    args = parse_args(["--config", "a.yaml", "drivers", "--config", "b.yaml"])
    assert args.config == "b.yaml"
    assert parse_args(["drivers"]).config == "config.yaml"


def _listed(out: str) -> dict[str, list[str]]:
    """Driver rows of ``wheelarm drivers`` per group header."""
    rows: dict[str, list[str]] = {}
    current = ""
    for line in out.splitlines():
        if not line.startswith(" "):
            current = line.split(" ")[0]
            rows[current] = []
        else:
            rows[current].append(line)
    return rows


def test_drivers_lists_every_driver_and_marks_the_chosen_ones(
    capsys: pytest.CaptureFixture[str],
) -> None:
    assert main(["drivers", "--config", str(ROOT / "config.yaml")]) == 0
    captured = capsys.readouterr()
    assert captured.err == ""
    rows = _listed(captured.out)
    for kind in GROUPS:
        names = [line[2:].split()[0] for line in rows[kind]]
        assert names == sorted(entry_points(kind)), kind
        chosen = [line for line in rows[kind] if line.startswith(" *")]
        assert [line[2:].split()[0] for line in chosen] == ["sim"]
        assert chosen[0].split()[-1] == "ok"


def test_drivers_with_a_bad_config_still_lists_then_reports_and_exits_2(
    capsys: pytest.CaptureFixture[str],
) -> None:
    assert main(["--set", "control.rate=1", "drivers"]) == 2
    captured = capsys.readouterr()
    assert captured.err.strip().splitlines() == [
        "--set control.rate=1: control.rate: unknown key (did you mean 'rate_hz'?) (got 1)"
    ]
    rows = _listed(captured.out)
    for kind in GROUPS:
        assert len(rows[kind]) == len(entry_points(kind)), kind
        assert not any(line.startswith(" *") for line in rows[kind])
    assert "(config invalid: no driver marked as chosen)" in captured.out


@pytest.mark.parametrize("value", ["0", "-3", "three"])
def test_bench_trials_must_be_a_positive_count(
    value: str, capsys: pytest.CaptureFixture[str]
) -> None:
    with pytest.raises(SystemExit) as exc:
        parse_args(["bench", "pipeline", "--trials", value])
    assert exc.value.code == 2
    assert f"argument --trials: '{value}'" in capsys.readouterr().err
    assert parse_args(["bench", "pipeline", "--trials", "5"]).trials == 5
