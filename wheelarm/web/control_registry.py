"""The connected GUIs and which one controls the arm: the first, until another takes over."""

from __future__ import annotations

import asyncio
import itertools
import secrets
from dataclasses import dataclass, field

from aiohttp import web


@dataclass
class Client:
    """One connected GUI; ``key`` names it on REST requests (the WebSocket's hello gives it)."""

    id: int
    ws: web.WebSocketResponse
    allowance: float
    last_refill_s: float
    key: str = field(default_factory=lambda: secrets.token_urlsafe(16))
    jogging: bool = False
    tasks: list[asyncio.Task[None]] = field(default_factory=list)


class ControlRegistry:
    """Who may move the arm: the first client, until another one explicitly takes over."""

    def __init__(self) -> None:
        self.clients: dict[int, Client] = {}
        self.controller_id: int | None = None
        self._ids = itertools.count(1)

    def new_id(self) -> int:
        return next(self._ids)

    def add(self, client: Client) -> None:
        self.clients[client.id] = client
        if self.controller_id is None:
            self.controller_id = client.id

    def remove(self, client: Client) -> None:
        self.clients.pop(client.id, None)
        if self.controller_id == client.id:
            self.controller_id = None

    def take_over(self, client: Client) -> None:
        self.controller_id = client.id

    def is_controller(self, client: Client) -> bool:
        return self.controller_id == client.id

    def by_key(self, key: str | None) -> Client | None:
        """The connected client a REST request names, if any (compared in constant time)."""
        if not key:
            return None
        given = key.encode("utf-8", "surrogateescape")  # a header's stray bytes are no key
        for client in self.clients.values():
            if secrets.compare_digest(client.key.encode(), given):
                return client
        return None
