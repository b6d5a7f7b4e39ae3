"""Log records that cannot be used against the Pi: no token in any form, bounded, rate-limited."""

from __future__ import annotations

import base64
import logging
import re
import time
import urllib.parse

REDACTED = "REDACTED"
# One line a request is plenty; a stranger's bytes never fill the SD card through a message.
MAX_MESSAGE_CHARS = 400
# Our own tracebacks stay whole enough to debug; a few frames of aiohttp's are not ours to keep.
MAX_TRACEBACK_CHARS = 8000
# Loggers that speak for strangers (request parsing, the accept loop): their tracebacks tell us
# nothing we can fix and may echo request bytes, so they keep one line, and repeats are limited.
STRANGER_LOGGERS = ("aiohttp", "asyncio")
REPEATS_PER_INTERVAL = 5
REPEAT_INTERVAL_S = 10.0
MAX_REPEAT_KEYS = 256
TOKEN_IN_QUERY = re.compile(r"(?i)((?:^|[?&#;\s\"'])token=)[^&#\s\"']*")
# A record's ``extra`` key naming its kind for the repeat limit (the access log's refusals).
REPEAT_KEY = "wheelarm_repeat_key"
UNPRINTABLE = re.compile(r"[^\x20-\x7e]")


def token_forms(token: str) -> list[str]:
    """Every spelling of ``token`` a log line may carry: raw, percent-encoded, base64 (the
    WebSocket subprotocol's and the standard alphabet), padded or not."""
    if not token:
        return []
    raw = token.encode()
    forms = {token, urllib.parse.quote(token, safe=""), urllib.parse.quote_plus(token)}
    for encoded in (base64.urlsafe_b64encode(raw), base64.b64encode(raw)):
        text = encoded.decode()
        forms.update({text, text.rstrip("=")})
    # Longest first: a form that contains another is replaced whole.
    return sorted((f for f in forms if f), key=len, reverse=True)


def printable(text: str, limit: int) -> str:
    """``text`` on one line of plain ASCII, at most ``limit`` characters (bytes escaped)."""
    one_line = text.replace("\r\n", "\n").replace("\n", " | ")
    escaped = UNPRINTABLE.sub(lambda m: m.group().encode("unicode_escape").decode(), one_line)
    if len(escaped) <= limit:
        return escaped
    return f"{escaped[: limit - 30]}... ({len(text)} chars in all)"


class LogGuard(logging.Filter):
    """On every handler of the root logger: redacts, bounds and rate-limits every record."""

    def __init__(self, secret: str) -> None:
        super().__init__()
        self.forms = token_forms(secret)
        self._repeats: dict[tuple[str, str], tuple[float, int]] = {}

    def redact(self, text: str) -> str:
        for form in self.forms:
            text = text.replace(form, REDACTED)
        return TOKEN_IN_QUERY.sub(rf"\g<1>{REDACTED}", text)

    def filter(self, record: logging.LogRecord) -> bool:
        if getattr(record, "wheelarm_guarded", False):
            return True  # a second handler: already done
        stranger = record.name.startswith(STRANGER_LOGGERS)
        repeat_key = getattr(record, REPEAT_KEY, None)
        limited = repeat_key is not None or (stranger and record.levelno >= logging.WARNING)
        if limited and not self._allowed(record, repeat_key):
            return False
        message = self.redact(record.getMessage())
        if stranger and record.exc_info and record.exc_info[1] is not None:
            error = record.exc_info[1]
            message += f": {type(error).__name__}: {self.redact(str(error))}"
            record.exc_info = None
            record.exc_text = None
        record.msg = printable(message, MAX_MESSAGE_CHARS)
        record.args = None
        if record.exc_info and record.exc_text is None:
            record.exc_text = logging.Formatter().formatException(record.exc_info)
        if record.exc_text:
            text = self.redact(record.exc_text)
            if len(text) > MAX_TRACEBACK_CHARS:
                text = f"{text[: MAX_TRACEBACK_CHARS // 2]}\n... cut ...\n"
                text += self.redact(record.exc_text)[-MAX_TRACEBACK_CHARS // 2 :]
            record.exc_text = text
        record.stack_info = None
        record.wheelarm_guarded = True
        return True

    def _allowed(self, record: logging.LogRecord, repeat_key: object) -> bool:
        """At most ``REPEATS_PER_INTERVAL`` records of one kind per interval; then a count."""
        key = (record.name, str(record.msg)[:80] if repeat_key is None else str(repeat_key))
        now = time.monotonic()
        started_s, count = self._repeats.get(key, (now, 0))
        if now - started_s >= REPEAT_INTERVAL_S:
            if count > REPEATS_PER_INTERVAL:
                record.msg = f"{record.msg} (and {count - REPEATS_PER_INTERVAL} more like it)"
            started_s, count = now, 0
        if len(self._repeats) >= MAX_REPEAT_KEYS and key not in self._repeats:
            self._repeats.clear()  # many kinds at once: start counting afresh, still bounded
        self._repeats[key] = (started_s, count + 1)
        return count < REPEATS_PER_INTERVAL


def guard_logs(secret: str) -> LogGuard:
    """Install the guard on every handler of the root logger (where all records end)."""
    guard = LogGuard(secret)
    for handler in logging.getLogger().handlers:
        handler.addFilter(guard)
    return guard
