"""Raspberry Pi camera module through picamera2 (libcamera): newest frame, sensor timestamp."""

from __future__ import annotations

import importlib.machinery
import importlib.metadata
import importlib.util
import sys
import time
from pathlib import Path
from typing import Any, ClassVar

import numpy as np
from pydantic import BaseModel, Field

from wheelarm.errors import DriverUnavailableError
from wheelarm_rpi.frame_feed import CaptureOptions, ThreadedCamera

INSTALL_HINT = (
    "picamera2 is not installed: it comes with Raspberry Pi OS (sudo apt install "
    "python3-picamera2) and the venv must be made with --system-site-packages"
)
NUMPY_HINT = (
    "the OS's picamera2 needs the OS's numpy 1.x in the venv: reinstall with "
    "pip install -c deploy/constraints-pi.txt (sudo deploy/install-pi.sh does)"
)


def numpy_mismatch(spec: importlib.machinery.ModuleSpec) -> str | None:
    """Why the picamera2 found would fail to import for its numpy, told without importing it.

    The OS's picamera2 sits beside the numpy it was built with; another major version first on
    the path (pip's numpy 2 in a --system-site-packages venv) breaks its compiled modules.
    """
    if spec.origin is None:
        return None
    site = Path(spec.origin).parent.parent
    beside = next(iter(importlib.metadata.distributions(name="numpy", path=[str(site)])), None)
    if beside is None or beside.version.split(".")[0] == np.__version__.split(".")[0]:
        return None
    built = f"picamera2 in {site} is built for numpy {beside.version}, not {np.__version__}"
    return f"{built}: {NUMPY_HINT}"


def import_failure(exc: BaseException, known_cause: str | None = None) -> str:
    """One line for a picamera2 that is there but raises on import."""
    lines = str(exc).strip().splitlines()
    first = f"{type(exc).__name__}: {lines[0]}" if lines else type(exc).__name__
    other = "check python3-picamera2 and python3-libcamera, and --system-site-packages"
    hint = known_cause or (NUMPY_HINT if "numpy" in str(exc).lower() else other)
    return f"picamera2 cannot be imported ({first}): {hint}"


class Picamera2Options(CaptureOptions):
    """Options of the ``picamera2`` camera driver."""

    camera_num: int = Field(0, ge=0, description="which CSI camera (0: the first)")
    exposure_us: int | None = Field(
        None, gt=0, description="fixed exposure time (µs); null: auto exposure"
    )
    analogue_gain: float | None = Field(
        None, ge=1.0, description="fixed analogue gain with exposure_us; null: 1.0"
    )
    buffer_count: int = Field(4, ge=2, le=8, description="libcamera buffers in the queue")
    rotate_180: bool = Field(False, description="the camera is mounted upside down")


class Picamera2Camera(ThreadedCamera):
    """``picamera2``: frames in "RGB888" (BGR in memory, what OpenCV wants).

    The capture thread takes every request as soon as it is ready and releases it at once, so
    the queue stays empty and the newest frame is at most one frame old; a request's capture
    time comes from its SensorTimestamp, not from when Python got it.
    """

    Options: ClassVar[type[BaseModel]] = Picamera2Options
    _camera: Any = None

    @classmethod
    def availability(cls) -> str | None:
        if "picamera2" in sys.modules:
            return None
        spec = importlib.util.find_spec("picamera2")
        return INSTALL_HINT if spec is None else numpy_mismatch(spec)

    def _controls(self) -> dict[str, Any]:
        opts = self.options
        assert isinstance(opts, Picamera2Options)
        frame_us = round(1e6 / opts.fps)
        controls: dict[str, Any] = {"FrameDurationLimits": (frame_us, frame_us)}
        if opts.exposure_us is not None:
            controls.update(
                AeEnable=False,
                ExposureTime=min(opts.exposure_us, frame_us),
                AnalogueGain=opts.analogue_gain or 1.0,
            )
        return controls

    def _open(self) -> None:
        opts = self.options
        assert isinstance(opts, Picamera2Options)
        try:
            from picamera2 import Picamera2  # lazily: hardware library
        except ModuleNotFoundError as exc:
            if exc.name != "picamera2":
                raise DriverUnavailableError(import_failure(exc)) from exc
            raise DriverUnavailableError(INSTALL_HINT) from exc
        except Exception as exc:  # compiled parts built for another numpy raise ValueError
            raise DriverUnavailableError(import_failure(exc, self.availability())) from exc
        try:
            camera = Picamera2(opts.camera_num)
        except (IndexError, RuntimeError) as exc:
            raise DriverUnavailableError(
                f"no camera {opts.camera_num} on the CSI port ({exc}): check the ribbon cable"
            ) from exc
        config = camera.create_video_configuration(
            main={"size": (opts.width, opts.height), "format": "RGB888"},
            buffer_count=opts.buffer_count,
            controls=self._controls(),
        )
        camera.configure(config)
        camera.start()
        self._camera = camera

    def _grab(self) -> tuple[np.ndarray, float] | None:
        camera = self._camera
        if camera is None:
            return None
        request = camera.capture_request()
        try:
            image = request.make_array("main")
            metadata = request.get_metadata()
        finally:
            request.release()
        now_ns = time.monotonic_ns()
        sensor_ns = metadata.get("SensorTimestamp")
        # SensorTimestamp is CLOCK_MONOTONIC ns; anything implausible falls back to now.
        if isinstance(sensor_ns, int) and 0 <= now_ns - sensor_ns < 1_000_000_000:
            taken = sensor_ns / 1e9
        else:
            taken = now_ns / 1e9
        opts = self.options
        assert isinstance(opts, Picamera2Options)
        if opts.rotate_180:
            image = np.ascontiguousarray(image[::-1, ::-1])
        return image, taken

    def _close(self) -> None:
        camera, self._camera = self._camera, None
        if camera is not None:
            camera.stop()
            camera.close()
