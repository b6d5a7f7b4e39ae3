"""Logs without the pairing token: redacted from logged URLs and from every log line."""

from __future__ import annotations

import logging
import re

from aiohttp import web
from aiohttp.abc import AbstractAccessLogger

REDACTED = "REDACTED"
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
        self.logger.info(
            '%s "%s %s" %d %d %.3fs',
            request.remote,
            request.method,
            redact_url(request.path_qs),
            response.status,
            response.body_length,
            time,
        )


class SecretFilter(logging.Filter):
    """Replaces ``secret`` in every record a handler emits, whoever logged it."""

    def __init__(self, secret: str) -> None:
        super().__init__()
        self.secret = secret

    def filter(self, record: logging.LogRecord) -> bool:
        if not self.secret:
            return True
        message = record.getMessage()
        if self.secret in message:
            record.msg = message.replace(self.secret, REDACTED)
            record.args = None
        if record.exc_info and record.exc_text is None:
            record.exc_text = logging.Formatter().formatException(record.exc_info)
        if record.exc_text and self.secret in record.exc_text:
            record.exc_text = record.exc_text.replace(self.secret, REDACTED)
        return True


def redact_logs(secret: str) -> SecretFilter:
    """Install the filter on every handler of the root logger (where all records end)."""
    secret_filter = SecretFilter(secret)
    for handler in logging.getLogger().handlers:
        handler.addFilter(secret_filter)
    return secret_filter
