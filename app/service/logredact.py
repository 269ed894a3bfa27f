"""A logging filter that blanks anything token-like, on uvicorn's access and error loggers.

The service takes no token from a URL any more (:mod:`app.service.api.auth`), but a client may still
put one there (an old dashboard, a hand-written ``?token=``), and uvicorn's access log writes
every request line. This is the second line of defence: a record whose message holds
``token=…``, ``access_token=…``, an ``Authorization`` header or ``Bearer …`` is rewritten
with the secret replaced by ``[redacted]`` before any handler sees it.
"""

from __future__ import annotations

import logging
import re

REDACTED = "[redacted]"
LOGGERS = ("uvicorn.access", "uvicorn.error", "uvicorn")

_PATTERNS = (
    # ?token=… &access_token=… session=… (up to the next separator)
    re.compile(r"(?i)((?:access_|api_|auth_)?token|session|pickpoint_session)=[^&\s\"';]+"),
    # Authorization: Bearer abc / "authorization": "Basic abc"
    re.compile(r"(?i)(authorization[\"']?\s*[:=]\s*[\"']?)(?:(bearer|basic)\s+)?[^\s\"',;]+"),
    re.compile(r"(?i)(bearer)\s+[^\s\"',;]+"),
)


def redact(text: str) -> str:
    text = _PATTERNS[0].sub(lambda m: f"{m.group(1)}={REDACTED}", text)
    text = _PATTERNS[1].sub(
        lambda m: f"{m.group(1)}{m.group(2) + ' ' if m.group(2) else ''}{REDACTED}", text
    )
    return _PATTERNS[2].sub(lambda m: f"{m.group(1)} {REDACTED}", text)


class RedactTokens(logging.Filter):
    """Rewrites a record's message with its token-like parts redacted (never drops it)."""

    def filter(self, record: logging.LogRecord) -> bool:
        try:
            message = record.getMessage()
        except Exception:  # a broken format string is the handler's to report
            return True
        clean = redact(message)
        if clean != message:
            record.msg, record.args = clean, None
        return True


def install(names: tuple[str, ...] = LOGGERS) -> RedactTokens:
    """Put the one :class:`RedactTokens` on each of these loggers (once; returns it)."""
    for name in names:
        logger = logging.getLogger(name)
        if _FILTER not in logger.filters:
            logger.addFilter(_FILTER)
    return _FILTER


_FILTER = RedactTokens()
