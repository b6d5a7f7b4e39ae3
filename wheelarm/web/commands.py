"""Every command of the web API, validated, authorised and run in one place for REST and WS."""

from __future__ import annotations

import logging
from collections.abc import Awaitable, Callable
from dataclasses import dataclass
from typing import TYPE_CHECKING, Any

from pydantic import ValidationError

from wheelarm.errors import HardwareFaultError, TargetRejectedError
from wheelarm.web.json_input import BadInputError
from wheelarm.web.messages import EmptyRequest, JogRequest, PowerRequest, TargetRequest, describe

if TYPE_CHECKING:
    from wheelarm.app import App
    from wheelarm.web.control_registry import Client, ControlRegistry

log = logging.getLogger(__name__)

VIEW_ONLY = "view only: another phone controls the arm; take over control first"


class CommandError(Exception):
    """A command refused: ``message`` is one line for the sender, ``status`` its HTTP status."""

    def __init__(self, message: str, status: int) -> None:
        super().__init__(message)
        self.message = message
        self.status = status


@dataclass(frozen=True)
class Reply:
    """What a command answers: the body, its HTTP status, the WebSocket reply's type (or none)."""

    body: dict[str, Any]
    http_status: int = 200
    ws_type: str | None = "ack"


@dataclass(frozen=True)
class Caller:
    """Who sent a command: a connected GUI, or a REST request naming none (``client`` None)."""

    client: Client | None


Handler = Callable[[Any, Caller], Awaitable[Reply]]


@dataclass(frozen=True)
class Command:
    model: type[Any]
    handler: Handler
    anyone: bool = False  # True: any paired caller, always (STOP); False: the controller only
    needs_client: bool = False  # only a connected GUI can send it


class CommandLayer:
    """Runs a command by name for a caller; every failure becomes a CommandError."""

    def __init__(
        self,
        app: App,
        registry: ControlRegistry,
        on_control_change: Callable[[], Awaitable[None]] | None = None,
    ) -> None:
        self.app = app
        self.registry = registry
        self.on_control_change = on_control_change
        self.commands: dict[str, Command] = {
            "stop": Command(EmptyRequest, self._stop, anyone=True),
            "takeover": Command(EmptyRequest, self._takeover, anyone=True, needs_client=True),
            "target": Command(TargetRequest, self._target),
            "cancel": Command(EmptyRequest, self._cancel),
            "power": Command(PowerRequest, self._power),
            "jog": Command(JogRequest, self._jog),
        }

    async def run(self, kind: str, body: Any, caller: Caller) -> Reply:
        command = self.commands.get(kind)
        if command is None:
            known = ", ".join(sorted(self.commands))
            raise CommandError(f"unknown command {kind!r} (known: {known})", 400)
        if command.needs_client and caller.client is None:
            raise CommandError(f"{kind}: only a connected GUI can send it", 400)
        if not command.anyone and not self.may_command(caller):
            raise CommandError(VIEW_ONLY, 403)
        try:
            request = command.model.model_validate(body)
            return await command.handler(request, caller)
        except ValidationError as exc:
            raise CommandError(f"{kind}: {describe(exc)}", 400) from None
        except BadInputError as exc:
            raise CommandError(f"{kind}: {exc}", 400) from None
        except TargetRejectedError as exc:
            raise CommandError(str(exc), exc.status) from None
        except HardwareFaultError as exc:
            raise CommandError(f"the arm did not answer: {exc}", 503) from None
        except Exception as exc:
            # A bug, not the user's doing: the arm stops, the log keeps the traceback.
            log.exception("command %s failed", kind)
            self.app.halt(f"internal error in {kind}")
            reason = f"{kind}: internal error ({type(exc).__name__}); arm stopped"
            raise CommandError(reason, 500) from exc

    def may_command(self, caller: Caller) -> bool:
        """The controlling GUI; a REST caller naming no GUI only while no GUI controls."""
        if caller.client is None:
            return self.registry.controller_id is None
        return self.registry.is_controller(caller.client)

    async def _stop(self, _: EmptyRequest, caller: Caller) -> Reply:
        self.app.stop_motion()
        return Reply({"ok": True, "command": "stop", "state": self.app.state})

    async def _takeover(self, _: EmptyRequest, caller: Caller) -> Reply:
        assert caller.client is not None  # needs_client
        self.registry.take_over(caller.client)
        if self.on_control_change is not None:
            await self.on_control_change()
        return Reply({"ok": True, "command": "takeover"}, ws_type=None)

    async def _target(self, req: TargetRequest, caller: Caller) -> Reply:
        action = req.action_asked()
        if req.confirm:
            started = await self.app.select_target(
                req.x, req.y, req.frame_seq, req.snap_radius_px, action
            )
            return Reply({**started, **action.as_dict()}, 202, "target_started")
        preview = await self.app.preview_target(
            req.x, req.y, req.frame_seq, req.snap_radius_px, action
        )
        return Reply(preview, 200, "target_preview")

    async def _cancel(self, _: EmptyRequest, caller: Caller) -> Reply:
        self.app.cancel_task()
        return Reply({"ok": True, "command": "cancel"})

    async def _power(self, req: PowerRequest, caller: Caller) -> Reply:
        await self.app.set_power(req.on)
        return Reply({"ok": True, "command": "power", "on": req.on})

    async def _jog(self, req: JogRequest, caller: Caller) -> Reply:
        if caller.client is not None:
            caller.client.jogging = any(req.linear) or any(req.angular)
        self.app.jog(req.linear, req.angular)
        # Jogs stream at the stick's rate; the WebSocket answers only a refusal.
        return Reply({"ok": True, "command": "jog"}, ws_type=None)
