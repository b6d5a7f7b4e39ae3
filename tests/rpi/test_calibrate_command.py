"""``wheelarm calibrate camera`` from the command line: a recording of a board someone moves.

The recording (lossless, one board pose per frame) replays through the ``video`` camera driver
on the lockstep clock the command drives itself, so nothing waits on wall time.
"""

from __future__ import annotations

import shutil
from pathlib import Path

import cv2
import numpy as np
import pytest
import yaml

from wheelarm.calibration import CharucoSpec, Chessboard, charuco_supported
from wheelarm.cli import main

from .board_render import BoardRenderer, board_poses
from .conftest import ROOT

TRUE_K = np.array([[508.0, 0, 324.0], [0, 503.0, 236.5], [0, 0, 1]])
TRUE_DIST = np.array([-0.12, 0.06, 0.0008, -0.0006, 0.0])
SIZE = (640, 480)


def record(path: Path, board: Chessboard | CharucoSpec, board_m: tuple[float, float]) -> Path:
    writer = cv2.VideoWriter(str(path), cv2.VideoWriter.fourcc(*"FFV1"), 10.0, SIZE)
    assert writer.isOpened(), "this OpenCV build cannot write FFV1 .avi"
    renderer = BoardRenderer(TRUE_K, TRUE_DIST, SIZE, board)
    rng = np.random.default_rng(4)
    for rvec, tvec in board_poses(*board_m, 16, seed=9):
        writer.write(renderer.render(rvec, tvec, rng))
    writer.release()
    return path


def calibrate(tmp_path: Path, video: Path, *board_args: str) -> tuple[int, Path]:
    config = tmp_path / "config.yaml"
    shutil.copy(ROOT / "config.yaml", config)
    camera = f"{{driver: video, path: '{video}', realtime: false, loop: false}}"
    sets = ["--set", f"drivers.camera={camera}", "--set", "sim.clock=lockstep"]
    code = main(
        ["calibrate", "camera", "--config", str(config), "--views", "10", *board_args, *sets]
    )
    return code, config


@pytest.fixture(autouse=True)
def _single_thread_blas(monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.setenv("OPENBLAS_NUM_THREADS", "1")  # main() sets it; keep it to these tests


@pytest.mark.parametrize(
    ("board", "board_m", "args"),
    [
        (Chessboard(9, 6, 0.025), (0.25, 0.175), ["--board", "9x6", "--square-m", "0.025"]),
        (
            CharucoSpec(7, 5, 0.03, 0.022),
            (0.21, 0.15),
            ["--charuco", "7x5", "--square-m", "0.03", "--marker-m", "0.022"],
        ),
    ],
    ids=["chessboard", "charuco"],
)
def test_the_command_writes_the_true_intrinsics_from_a_recorded_board(
    tmp_path: Path,
    capsys: pytest.CaptureFixture[str],
    board: Chessboard | CharucoSpec,
    board_m: tuple[float, float],
    args: list[str],
) -> None:
    if isinstance(board, CharucoSpec) and not charuco_supported():
        pytest.skip("OpenCV without ChArUco")
    video = record(tmp_path / "board.avi", board, board_m)
    code, config = calibrate(tmp_path, video, *args)
    out = capsys.readouterr().out
    assert code == 0, out
    assert "ChArUco 7×5" in out if isinstance(board, CharucoSpec) else "chessboard, 9×6" in out
    assert "view 10/10" in out and "reprojection error" in out
    model = yaml.safe_load(config.read_text())["camera_model"]
    assert (model["width"], model["height"]) == SIZE
    for key, want in (("fx", 508.0), ("fy", 503.0), ("cx", 324.0), ("cy", 236.5)):
        assert model[key] == pytest.approx(want, rel=0.01), key
    assert model["dist"][0] == pytest.approx(TRUE_DIST[0], abs=0.02)
    assert len(list(tmp_path.glob("config.yaml.bak-*"))) == 1


def test_charuco_without_its_marker_size_is_refused_before_any_camera_starts(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    code, config = calibrate(tmp_path, tmp_path / "none.avi", "--charuco", "7x5")
    assert code == 2
    assert "--charuco needs --marker-m" in capsys.readouterr().err
    assert config.read_text() == (ROOT / "config.yaml").read_text()


def test_a_chessboard_and_a_charuco_board_together_are_a_usage_error(tmp_path: Path) -> None:
    with pytest.raises(SystemExit) as done:
        calibrate(tmp_path, tmp_path / "none.avi", "--board", "9x6", "--charuco", "7x5")
    assert done.value.code == 2


def test_a_charuco_board_with_an_unknown_dictionary_is_refused(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    args = ["--charuco", "7x5", "--marker-m", "0.02", "--charuco-dict", "DICT_9X9_1"]
    code, _ = calibrate(tmp_path, tmp_path / "none.avi", *args)
    assert code == 2 and "no ArUco dictionary 'DICT_9X9_1'" in capsys.readouterr().out
