"""What a plugin adds to the core besides drivers: web routes and, for a simulator, its world."""

from __future__ import annotations

from abc import ABC, abstractmethod
from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from importlib.metadata import entry_points
from typing import TYPE_CHECKING, Any, Protocol, TypeVar

import numpy as np
from pydantic import BaseModel

from wheelarm.errors import WheelarmError

if TYPE_CHECKING:
    from aiohttp import web

    from wheelarm.app import App
    from wheelarm.clock import Clock
    from wheelarm.config import Config

EXTENSION_GROUP = "wheelarm.extensions"
M = TypeVar("M", bound=BaseModel)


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


@dataclass(frozen=True)
class WorldSetup:
    """What the benchmarks need to know of a simulated world's configuration."""

    camera_fps: float
    home_joints_rad: tuple[float, ...]  # where the arm starts in a new world


class Extension:
    """A plugin's surface in the core, registered under the ``wheelarm.extensions`` group."""

    def config_sections(self) -> Mapping[str, type[BaseModel]]:
        """Config sections this plugin validates, each a subclass of the core's section model."""
        return {}

    def web_routes(self, app: App) -> Sequence[web.AbstractRouteDef]:
        """Routes the web server adds for this plugin (behind the same pairing token)."""
        return ()

    async def prepare(self, config: Config) -> Config:
        """The config ``wheelarm run`` starts the app with, once this plugin has set itself up
        (the simulator measures its finger, as ``wheelarm calibrate finger`` does an arm's)."""
        return config


class Simulator(Extension, ABC):
    """A simulator plugin: the world its drivers share, as the benchmarks set it up."""

    @abstractmethod
    def new_world(self, config: Config, clock: Clock) -> SimulatedWorld:
        """A world for ``config`` on ``clock``, for drivers to share once attached."""

    @abstractmethod
    def setup(self, config: Config) -> WorldSetup:
        """The world ``config`` describes, as far as the benchmarks need to know it."""

    @abstractmethod
    def draw_finger(self, config: Config) -> None:
        """Make worlds built from ``config`` draw the finger into the camera image."""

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


def config_section(name: str, base: type[M]) -> type[M]:
    """The model a plugin registered for config section ``name``, else the core's ``base``."""
    for extension in load_extensions():
        model = extension.config_sections().get(name)
        if model is not None:
            if not issubclass(model, base):
                raise TypeError(f"the {name!r} section model does not extend {base.__name__}")
            return model
    return base
