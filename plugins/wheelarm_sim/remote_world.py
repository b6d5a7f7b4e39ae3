"""The simulated world seen from another process: the sim drivers' calls over a Unix socket."""

from __future__ import annotations

import pickle
import threading
import time
from multiprocessing.connection import Client, Connection
from typing import Any

import numpy as np

from wheelarm.drivers import Frame
from wheelarm.errors import HardwareFaultError
from wheelarm_sim.frame_share import FrameReader
from wheelarm_sim.sample_poses import sample_index_at, sample_time
from wheelarm_sim.world import ArmFeedback, FsrReading

# What a client may call on the world process's SimWorld; nothing else is served.
SERVED = frozenset(
    {
        "advance",
        "arm_feedback",
        "camera_frozen",
        "cached_frame",
        "clear_faults",
        "command_velocity",
        "describe_faults",
        "emergency_stop",
        "fault_active",
        "frame_dropped",
        "frame_index_at",
        "frame_time",
        "fsr_reading",
        "info",
        "next_frame_choice",
        "inject_fault",
        "joint_state",
        "render_frame",
        "set_finger_visible",
        "set_goal_positions",
        "set_joints",
        "set_torque",
        "sonar_reading",
        "sonar_sample_index_at",
        "sonar_sample_time",
        "take_host_stall",
        "torque_on",
        "true_force_n",
        "true_joints",
        "truth",
        "warm_renderer",
    }
)
PICKLE_PROTOCOL = pickle.HIGHEST_PROTOCOL
# Calls whose Frame comes back through the connection's shared memory slot.
FRAME_CALLS = frozenset({"cached_frame", "render_frame"})
# Errors that cross the socket as themselves; any other arrives as a RuntimeError.
ERRORS: dict[str, type[Exception]] = {
    "ValueError": ValueError,
    "TypeError": TypeError,
    "HardwareFaultError": HardwareFaultError,
}


def _floats(values: np.ndarray | list[float]) -> list[float]:
    """Arrays cross the socket as lists: pickling a small ndarray costs ten times as much."""
    return [float(v) for v in np.asarray(values, dtype=float).ravel()]


def plain(value: Any) -> Any:
    """A reply with its arrays as lists (see ``_floats``); tuples and lists looked into."""
    if isinstance(value, np.ndarray):
        return value.tolist()
    if isinstance(value, tuple | list):
        return type(value)(plain(v) for v in value)
    return value


class WorldGoneError(HardwareFaultError):
    """The world process does not answer: for the app, the hardware is gone."""


class RemoteWorld:
    """The same calls as :class:`SimWorld`, answered by ``python -m wheelarm_sim.world_server``.

    Each calling thread has its own connection, so a frame being rendered for the vision never
    holds up the control loop's joint reads.
    """

    def __init__(self, address: str) -> None:
        self.address = address
        self._local = threading.local()
        self._connections: list[Connection] = []
        self._lock = threading.Lock()
        self._frames = FrameReader()
        info = self.info()
        self.n_joints: int = int(info["n_joints"])
        self.coast_s: float = float(info["coast_s"])
        # The ping schedule is fixed at the world's start: reckoned here, not asked per ping.
        self._t0_s = float(info["t0_s"])
        self._sonar_hz = float(info["sonar_hz"])

    def _connection(self) -> Connection:
        conn: Connection | None = getattr(self._local, "conn", None)
        if conn is None:
            try:
                conn = Client(self.address, family="AF_UNIX")
            except OSError as exc:
                raise WorldGoneError(
                    f"the simulated world at {self.address} does not answer: {exc}"
                ) from exc
            self._local.conn = conn
            with self._lock:
                self._connections.append(conn)
        return conn

    def call(self, name: str, *args: Any) -> Any:
        conn = self._connection()
        try:
            # Plain pickle on raw bytes: Connection.send builds a new pickler (and copies the
            # reducer table) per message, which at hundreds of calls a second is most of the
            # app's cost of talking to the world.
            conn.send_bytes(pickle.dumps((name, args), PICKLE_PROTOCOL))
            ok, value = pickle.loads(conn.recv_bytes())
        except (OSError, EOFError) as exc:
            self._local.conn = None
            raise WorldGoneError(f"the simulated world process went away: {exc}") from exc
        if ok:
            return value
        kind, message = value
        raise ERRORS.get(kind, RuntimeError)(message)

    def close(self) -> None:
        with self._lock:
            connections, self._connections = self._connections, []
        for conn in connections:
            conn.close()

    # the calls the drivers and the web routes make ------------------------------------------

    def info(self) -> dict[str, Any]:
        result: dict[str, Any] = self.call("info")
        return result

    def now(self) -> float:
        # The world process runs on the same monotonic clock (RealClock) as this one.
        return time.monotonic()

    def advance(self) -> None:
        self.call("advance")

    def frame_index_at(self, t_s: float) -> int:
        return int(self.call("frame_index_at", t_s))

    def frame_time(self, k: int) -> float:
        return float(self.call("frame_time", k))

    def frame_dropped(self, k: int) -> bool:
        return bool(self.call("frame_dropped", k))

    def camera_frozen(self) -> bool:
        return bool(self.call("camera_frozen"))

    def next_frame_choice(self, candidate: int, now_s: float) -> tuple[int, float | None]:
        k, wait_until = self.call("next_frame_choice", candidate, now_s)
        return int(k), None if wait_until is None else float(wait_until)

    def cached_frame(self, k: int) -> Frame | None:
        return self._frames.read(self.call("cached_frame", k))

    def render_frame(self, k: int) -> Frame:
        frame = self._frames.read(self.call("render_frame", k))
        assert frame is not None
        return frame

    def warm_renderer(self) -> None:
        self.call("warm_renderer")

    def set_finger_visible(self, visible: bool) -> None:
        self.call("set_finger_visible", visible)

    def sonar_sample_index_at(self, t_s: float) -> int:
        return sample_index_at(t_s, self._t0_s, self._sonar_hz)

    def sonar_sample_time(self, k: int) -> float:
        return sample_time(k, self._t0_s, self._sonar_hz)

    def sonar_reading(self, k: int) -> tuple[float | None, str]:
        distance, status = self.call("sonar_reading", k)
        return distance, status

    def fsr_reading(self) -> FsrReading:
        reading: FsrReading = self.call("fsr_reading")
        return reading

    def joint_state(self) -> tuple[np.ndarray, np.ndarray, bool, float]:
        q, qdot, torque_on, stamp = self.call("joint_state")
        return np.asarray(q, dtype=float), np.asarray(qdot, dtype=float), bool(torque_on), stamp

    def arm_feedback(self) -> ArmFeedback:
        stall_s, bus_down, state = self.call("arm_feedback")
        if state is not None:
            q, qdot, torque_on, stamp = state
            state = (np.asarray(q, dtype=float), np.asarray(qdot, dtype=float), torque_on, stamp)
        return stall_s, bus_down, state

    def command_velocity(self, qdot_rps: np.ndarray | list[float]) -> bool:
        return bool(self.call("command_velocity", _floats(qdot_rps)))

    def set_goal_positions(self, q_rad: np.ndarray | list[float]) -> None:
        self.call("set_goal_positions", _floats(q_rad))

    def set_torque(self, on: bool) -> None:
        self.call("set_torque", on)

    def torque_on(self) -> bool:
        return bool(self.call("torque_on"))

    def emergency_stop(self) -> None:
        self.call("emergency_stop")

    def set_joints(self, q_rad: np.ndarray | list[float]) -> None:
        self.call("set_joints", _floats(q_rad))

    def true_joints(self) -> np.ndarray:
        return np.asarray(self.call("true_joints"), dtype=float)

    def true_force_n(self) -> float:
        return float(self.call("true_force_n"))

    def take_host_stall(self) -> float | None:
        stall: float | None = self.call("take_host_stall")
        return stall

    def inject_fault(self, kind: str, duration_s: float | None = None) -> None:
        self.call("inject_fault", kind, duration_s)

    def clear_faults(self) -> None:
        self.call("clear_faults")

    def fault_active(self, kind: str) -> bool:
        return bool(self.call("fault_active", kind))

    def describe_faults(self, *kinds: str) -> str:
        return str(self.call("describe_faults", *kinds))

    def truth(self) -> dict[str, Any]:
        truth: dict[str, Any] = self.call("truth")
        return truth
