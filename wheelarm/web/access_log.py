"""The access log: one bounded line per request, without the pairing token or the Referer."""

from __future__ import annotations

import re

from aiohttp import web
from aiohttp.abc import AbstractAccessLogger

from wheelarm.web.log_guard import REDACTED, REPEAT_KEY, printable

MAX_PATH_CHARS = 200
# Polled all day by every open phone: logged only when they fail, or a day of use would put
# hundreds of thousands of lines in the journal.
QUIET_PATHS = ("/api/status", "/snapshot.jpg", "/static/", "/favicon.ico")
TOKEN_IN_QUERY = re.compile(r"(?i)([?&#]token=)[^&#\s]*")


def redact_url(url: str) -> str:
    """``url`` with the value of any ``token=`` parameter replaced."""
    return TOKEN_IN_QUERY.sub(rf"\g<1>{REDACTED}", url)


class AccessLogger(AbstractAccessLogger):
    """One line per request (polls only when they fail): client, method, path (token
    redacted), status, size, duration. No Referer: on the first visit it is the pairing link."""

    def log(self, request: web.BaseRequest, response: web.StreamResponse, time: float) -> None:
        routine = request.method == "GET" and response.status < 400
        if routine and request.path.startswith(QUIET_PATHS):
            return
        # Refusals are a stranger's to repeat: limited per client and status (log_guard).
        kind = f"{request.remote} {response.status}" if response.status >= 400 else None
        self.logger.info(
            '%s "%s %s" %d %d %.3fs',
            request.remote,
            printable(request.method, 16),
            printable(redact_url(request.path_qs), MAX_PATH_CHARS),
            response.status,
            response.body_length,
            time,
            extra={REPEAT_KEY: kind} if kind else None,
        )
