"""What a plugin adds to the core besides drivers: web routes and, for a simulator, its world."""

from __future__ import annotations

from abc import ABC, abstractmethod
from collections.abc import Sequence
from importlib.metadata import entry_points
from typing import TYPE_CHECKING, Any, Protocol

import numpy as np

from wheelarm.errors import WheelarmError

if TYPE_CHECKING:
    from aiohttp import web

    from wheelarm.app import App
    from wheelarm.clock import Clock
    from wheelarm.config import Config

EXTENSION_GROUP = "wheelarm.extensions"


class SimulatorMissingError(WheelarmError):
    """A command needs a simulated world and no installed plugin provides one."""


class SimulatedWorld(Protocol):
    """The calls benchmarks make on a simulated world: its truth, and placing the arm."""

    def truth(self) -> dict[str, Any]: ...

    def joint_state(self) -> tuple[np.ndarray, np.ndarray, bool, float]: ...

    def set_joints(self, q_rad: np.ndarray | list[float]) -> None: ...

    def set_finger_visible(self, visible: bool) -> None: ...

    def true_camera_pose(self) -> np.ndarray: ...

    def project(
        self, points_base: np.ndarray, camera_pose: np.ndarray | None = None
    ) -> list[tuple[float, float] | None]: ...


class RemoteWorld(Protocol):
    """A simulated world in another process, reached through a socket that must be closed."""

    def truth(self) -> dict[str, Any]: ...

    def set_joints(self, q_rad: np.ndarray | list[float]) -> None: ...

    def close(self) -> None: ...


class Extension:
    """A plugin's surface in the core, registered under the ``wheelarm.extensions`` group."""

    def web_routes(self, app: App) -> Sequence[web.AbstractRouteDef]:
        """Routes the web server adds for this plugin (behind the same pairing token)."""
        return ()


class Simulator(Extension, ABC):
    """A simulator plugin: the world its drivers share, as the benchmarks set it up."""

    @abstractmethod
    def new_world(self, config: Config, clock: Clock) -> SimulatedWorld:
        """A world for ``config`` on ``clock``, for drivers to share once attached."""

    @abstractmethod
    def attach(self, shared: dict[str, Any], world: SimulatedWorld) -> None:
        """Make ``world`` the one drivers with this ``DriverContext.shared`` find."""

    @abstractmethod
    def world_in(self, shared: dict[str, Any]) -> SimulatedWorld | None:
        """The world drivers with this ``shared`` state use; None before one exists."""

    @abstractmethod
    def connect(self, address: str) -> RemoteWorld:
        """The world served at ``address`` by a world process."""

    @abstractmethod
    def world_process_argv(self, address: str, config_path: str, sets: Sequence[str]) -> list[str]:
        """The command that serves a world at ``address`` (``sets``: ``--set`` arguments)."""

    @property
    @abstractmethod
    def ready_line(self) -> str:
        """What the world process prints once it serves."""


def load_extensions() -> list[Extension]:
    """Every installed plugin's extension, sorted by entry point name."""
    found = []
    for ep in sorted(entry_points(group=EXTENSION_GROUP), key=lambda e: e.name):
        extension = ep.load()()
        if not isinstance(extension, Extension):
            raise TypeError(f"entry point {ep.name!r} of {EXTENSION_GROUP} is not an Extension")
        found.append(extension)
    return found


def load_simulator() -> Simulator:
    """The installed simulator; a clear error when there is none."""
    for extension in load_extensions():
        if isinstance(extension, Simulator):
            return extension
    raise SimulatorMissingError(
        "no simulator is installed: benchmarks need the simulator plugin (wheelarm_sim)"
    )
