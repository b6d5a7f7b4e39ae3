"""A picamera2 that is there but breaks on import (the Bookworm numpy clash) says so in one line.

The stand-in OS site folder holds a ``picamera2`` whose import raises what the real one raises
when pip put numpy 2 in front of the OS's numpy 1.24, and optionally that numpy's metadata.
"""

from __future__ import annotations

import importlib
import sys
from pathlib import Path

import numpy as np
import pytest
from wheelarm_rpi import picamera
from wheelarm_rpi.picamera import Picamera2Camera, Picamera2Options

from wheelarm.clock import RealClock
from wheelarm.config import Config
from wheelarm.drivers import DriverContext
from wheelarm.errors import DriverUnavailableError

from .conftest import ROOT

DTYPE_ERROR = (
    "numpy.dtype size changed, may indicate binary incompatibility. "
    "Expected 96 from C header, got 88 from PyObject"
)
# A numpy of the other major version than the one running: the clash, whichever side we are on.
OTHER_NUMPY = "1.24.2" if int(np.__version__.split(".")[0]) >= 2 else "2.2.4"


def os_site(tmp_path: Path, monkeypatch: pytest.MonkeyPatch, numpy_version: str | None) -> Path:
    if importlib.util.find_spec("picamera2") is not None:
        pytest.skip("a real picamera2 is installed here")
    site = tmp_path / "dist-packages"
    (site / "picamera2").mkdir(parents=True)
    (site / "picamera2" / "__init__.py").write_text(
        f"import numpy\nraise ValueError({DTYPE_ERROR!r})\n"
    )
    if numpy_version is not None:
        info = site / f"numpy-{numpy_version}.dist-info"
        info.mkdir()
        info.joinpath("METADATA").write_text(
            f"Metadata-Version: 2.1\nName: numpy\nVersion: {numpy_version}\n"
        )
    monkeypatch.delitem(sys.modules, "picamera2", raising=False)
    # After everything else, as the OS's dist-packages is in a --system-site-packages venv.
    monkeypatch.setattr(sys, "path", [*sys.path, str(site)])
    importlib.invalidate_caches()
    return site


async def test_an_import_that_raises_is_one_clear_line_with_the_numpy_hint(
    config: Config, tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    os_site(tmp_path, monkeypatch, numpy_version=None)
    camera = Picamera2Camera(Picamera2Options(), DriverContext(RealClock(), config, {}))
    with pytest.raises(DriverUnavailableError) as caught:
        await camera.start()
    message = str(caught.value)
    assert "\n" not in message
    assert message.startswith("picamera2 cannot be imported (ValueError: numpy.dtype size")
    assert "numpy 1.x" in message and "deploy/constraints-pi.txt" in message


def test_the_driver_list_names_the_numpy_clash_without_importing(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch, capsys: pytest.CaptureFixture[str]
) -> None:
    from wheelarm.cli import main

    site = os_site(tmp_path, monkeypatch, numpy_version=OTHER_NUMPY)
    reason = Picamera2Camera.availability()
    assert reason is not None
    assert f"built for numpy {OTHER_NUMPY}, not {np.__version__}" in reason
    assert str(site) in reason and picamera.NUMPY_HINT in reason
    assert "picamera2" not in sys.modules  # told from the metadata: the import would raise

    monkeypatch.setenv("OPENBLAS_NUM_THREADS", "1")  # main() sets it; keep it to this test
    assert main(["drivers", "--config", str(ROOT / "config.yaml")]) == 0
    (row,) = [line for line in capsys.readouterr().out.splitlines() if "picamera2" in line]
    assert row.split()[:2] == ["picamera2", "unavailable:"] and reason in row


def test_a_picamera2_beside_its_own_numpy_major_is_available(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    os_site(tmp_path, monkeypatch, numpy_version=np.__version__)
    assert Picamera2Camera.availability() is None


async def test_the_doctor_row_names_the_error_and_the_clash_once(
    config: Config, tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    from wheelarm.doctor import run_doctor

    os_site(tmp_path, monkeypatch, numpy_version=OTHER_NUMPY)
    config.drivers.camera = type(config.drivers.camera)(driver="picamera2")
    (row,) = await run_doctor(config, kinds=("camera",))
    assert row.status == "fail" and "\n" not in row.detail
    assert row.detail.startswith("cannot start: picamera2 cannot be imported (ValueError: numpy")
    assert f"built for numpy {OTHER_NUMPY}" in row.detail
    assert row.detail.count(picamera.NUMPY_HINT) == 1
