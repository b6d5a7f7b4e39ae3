"""Command-line mistakes: one line on stderr, exit status 2, no traceback, nothing started."""

from __future__ import annotations

import pytest

from wheelarm.cli import main


@pytest.fixture(autouse=True)
def _scoped_environment(monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.setenv("OPENBLAS_NUM_THREADS", "1")  # main() sets it; keep it to each test


@pytest.mark.parametrize(
    ("argv", "says"),
    [
        (["run", "--port", "70000"], "a port is 0 (any free one) to 65535"),
        (["run", "--port", "-1"], "a port is 0 (any free one) to 65535"),
        (["run", "--port", "80.5"], "expected a port number"),
        (["calibrate", "camera", "--views", "0"], "must be at least 1"),
        (["calibrate", "camera", "--square-m", "nan"], "a length in metres"),
        (["calibrate", "camera", "--marker-m", "-0.01"], "a length in metres"),
        (["bench", "task", "--trials", "x"], "expected a whole number"),
        (["bench", "task", "--cpu-budget", "2"], "a fraction of one core"),
        (["run", "--nope"], "unrecognized arguments: --nope"),
        (["nope"], "invalid choice: 'nope'"),
    ],
)
def test_a_bad_argument_is_one_line_and_exit_2(
    argv: list[str], says: str, capsys: pytest.CaptureFixture[str]
) -> None:
    with pytest.raises(SystemExit) as exited:
        main(argv)
    assert exited.value.code == 2
    captured = capsys.readouterr()
    lines = captured.err.strip().splitlines()
    assert len(lines) == 1 and says in lines[0], captured.err
    assert captured.out == ""
