"""The simulator's surface in the core: its /api/sim routes and its world for the benchmarks."""

from __future__ import annotations

import sys
from collections.abc import Mapping, Sequence
from typing import TYPE_CHECKING, Annotated, Any

from aiohttp import web
from pydantic import BaseModel, Field, ValidationError, field_validator, model_validator

from wheelarm.extensions import RemoteWorld, SimulatedWorld, Simulator, WorldSetup
from wheelarm.web.messages import Message, describe
from wheelarm_sim.sim_config import sim_config

if TYPE_CHECKING:
    from wheelarm.app import App
    from wheelarm.clock import Clock
    from wheelarm.config import Config
    from wheelarm_sim.world import SimWorld

NO_SIMULATOR = "no simulator: the configured drivers are real hardware"
WORLD_READY = "world: serving at "
MAX_HOST_STALL_S = 10.0  # the world process's first line once it serves


class FaultRequest(Message):
    """``POST /api/sim/fault``: a fault of the fault matrix, for ``duration_s`` or until cleared."""

    kind: str
    duration_s: Annotated[float, Field(gt=0, le=3600)] | None = None

    @field_validator("duration_s", mode="before")
    @classmethod
    def _float(cls, value: object) -> object:
        return float(value) if isinstance(value, int) and not isinstance(value, bool) else value

    @model_validator(mode="after")
    def _stall_bounded(self) -> FaultRequest:
        # A stall blocks the whole loop on the real clock: the web server and STOP with it.
        if self.kind == "host_stall" and (self.duration_s or 0.0) > MAX_HOST_STALL_S:
            raise ValueError(f"a host_stall lasts at most {MAX_HOST_STALL_S:g} s")
        return self


class SimExtension(Simulator):
    """Registered as the ``sim`` entry point of ``wheelarm.extensions``."""

    def config_sections(self) -> Mapping[str, type[BaseModel]]:
        from wheelarm_sim.sim_config import SimConfig

        return {"sim": SimConfig}

    def web_routes(self, app: App) -> Sequence[web.AbstractRouteDef]:
        # The server's own helpers: the same body limits and error shape as every route.
        from wheelarm.web.server import error, read_object, require_control

        def world() -> SimWorld | None:
            from wheelarm_sim.world import SHARED_KEY

            found: SimWorld | None = app.context.shared.get(SHARED_KEY)
            return found

        routes = web.RouteTableDef()

        @routes.get("/api/sim/truth")
        async def sim_truth(request: web.Request) -> web.Response:
            sim = world()
            if sim is None:
                return error(NO_SIMULATOR, 404)
            return web.json_response(sim.truth())

        @routes.post("/api/sim/fault")
        async def sim_fault(request: web.Request) -> web.Response:
            sim = world()
            if sim is None:
                return error(NO_SIMULATOR, 404)
            require_control(request)  # a view-only phone must not stall or blind the arm
            try:
                req = FaultRequest.model_validate(await read_object(request))
                sim.inject_fault(req.kind, req.duration_s)
            except ValidationError as exc:
                return error(describe(exc), 400)
            except ValueError as exc:
                return error(str(exc), 400)
            return web.json_response({"ok": True, "kind": req.kind, "duration_s": req.duration_s})

        @routes.delete("/api/sim/fault")
        async def sim_clear(request: web.Request) -> web.Response:
            sim = world()
            if sim is None:
                return error(NO_SIMULATOR, 404)
            require_control(request)
            sim.clear_faults()
            return web.json_response({"ok": True})

        return list(routes)

    async def prepare(self, config: Config) -> Config:
        from wheelarm_sim.self_calibration import calibrated_config, needs_calibration

        return await calibrated_config(config) if needs_calibration(config) else config

    def new_world(self, config: Config, clock: Clock) -> SimulatedWorld:
        from wheelarm_sim.world import SimWorld

        return SimWorld(config, clock)

    def setup(self, config: Config) -> WorldSetup:
        sim = sim_config(config)
        return WorldSetup(sim.camera_fps, tuple(float(q) for q in sim.start_joints_rad))

    def draw_finger(self, config: Config) -> None:
        sim_config(config).render_finger = True

    def attach(self, shared: dict[str, Any], world: SimulatedWorld) -> None:
        from wheelarm_sim.world import SHARED_KEY

        shared[SHARED_KEY] = world

    def world_in(self, shared: dict[str, Any]) -> SimulatedWorld | None:
        from wheelarm_sim.world import SHARED_KEY

        found: SimulatedWorld | None = shared.get(SHARED_KEY)
        return found

    def connect(self, address: str) -> RemoteWorld:
        from wheelarm_sim.remote_world import RemoteWorld as SocketWorld

        return SocketWorld(address)

    def world_process_argv(self, address: str, config_path: str, sets: Sequence[str]) -> list[str]:
        return [
            sys.executable,
            "-m",
            "wheelarm_sim.world_server",
            "--address",
            address,
            "--config",
            config_path,
            *sets,
        ]

    @property
    def ready_line(self) -> str:
        return WORLD_READY
