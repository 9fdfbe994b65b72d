"""Structured logs on stderr, one line per event, that journald files under the right priority.

Text form: ``LEVEL message key=value ...`` (values with spaces, quotes or ``=`` are double-quoted
with JSON escapes; a traceback becomes one escaped ``exc=...`` field).  JSON form: one object per
line with ``ts`` (Unix time, s), ``level``, ``logger``, ``message``, then the fields.

Under systemd (``JOURNAL_STREAM`` set, and naming the stream's device and inode when the stream
has a file descriptor) every line starts with an sd-daemon(3) ``<N>`` prefix, the syslog
priority, which journald strips and stores as PRIORITY, so ``journalctl -p warning`` works.
"""

from __future__ import annotations

import json as jsonlib
import logging
import math
import os
import sys
from collections.abc import Mapping
from typing import Any, TextIO

JOURNAL_STREAM_VAR = "JOURNAL_STREAM"
FIELDS_ATTR = "ssmp_fields"  # LogRecord attribute holding log_event's fields
_JSON_KEYS = ("ts", "level", "logger", "message", "exc")
LEVELS = ("DEBUG", "INFO", "WARNING", "ERROR", "CRITICAL")


class LogConfigError(ValueError):
    """Bad logging set-up (the message names the level or variable)."""


_PRIORITIES = ((logging.CRITICAL, 2), (logging.ERROR, 3), (logging.WARNING, 4), (logging.INFO, 6))


def syslog_priority(levelno: int) -> int:
    """The sd-daemon(3) / syslog priority for a logging level: 2 crit ... 7 debug."""
    return next((priority for level, priority in _PRIORITIES if levelno >= level), 7)


def parse_level(level: int | str) -> int:
    """A logging level from a number or a name (any case); raises :class:`LogConfigError`."""
    if isinstance(level, int) and not isinstance(level, bool):
        if level < 0:
            raise LogConfigError(f"log level {level!r}: must be >= 0")
        return level
    if isinstance(level, str) and level.upper() in LEVELS:
        return logging.getLevelNamesMapping()[level.upper()]
    raise LogConfigError(f"log level {level!r}: expected one of {', '.join(LEVELS)}")


def stream_is_journal(stream: TextIO, env: Mapping[str, str] = os.environ) -> bool:
    """True when ``stream`` is connected to journald according to ``JOURNAL_STREAM``.

    The variable is ``DEVICE:INODE`` of the stream systemd connected; a child process may inherit
    it with stderr redirected elsewhere, so a stream with a file descriptor must match it.  A
    stream without one (an in-memory buffer) trusts the variable.
    """
    value = env.get(JOURNAL_STREAM_VAR, "")
    if not value:
        return False
    device, sep, inode = value.partition(":")
    if not sep or not device.isdigit() or not inode.isdigit():
        raise LogConfigError(f"{JOURNAL_STREAM_VAR}={value!r}: expected DEVICE:INODE")
    try:
        fd = stream.fileno()
    except (AttributeError, OSError, ValueError):
        return True
    try:
        info = os.fstat(fd)
    except OSError:
        return False
    return info.st_dev == int(device) and info.st_ino == int(inode)


def _plain(value: Any) -> Any:
    """A JSON-able form: numpy scalars to Python, non-finite floats to strings, others to str."""
    if isinstance(value, bool | int | str) or value is None:
        return value
    if isinstance(value, float):
        return value if math.isfinite(value) else repr(value)
    item = getattr(value, "item", None)
    if callable(item):
        try:
            return _plain(item())
        except (TypeError, ValueError):
            pass
    if isinstance(value, list | tuple):
        return [_plain(v) for v in value]
    if isinstance(value, Mapping):
        return {str(k): _plain(v) for k, v in value.items()}
    return str(value)


def format_value(value: Any) -> str:
    """One logfmt value: bare when safe, else a JSON string; floats as repr, bools true/false."""
    value = _plain(value)
    if value is None:
        return "null"
    if isinstance(value, bool):
        return "true" if value else "false"
    if isinstance(value, int | float):
        return repr(value)
    text = value if isinstance(value, str) else jsonlib.dumps(value, ensure_ascii=False)
    if text and text.isprintable() and not any(c in text for c in ' "=\\'):
        return text
    return jsonlib.dumps(text, ensure_ascii=False)


def _one_line(text: str) -> str:
    return text.replace("\r", "\\r").replace("\n", "\\n")


class EventFormatter(logging.Formatter):
    """Formats a record as one text or JSON line, with the ``<N>`` prefix when ``journal``."""

    def __init__(self, *, json: bool = False, journal: bool = False) -> None:
        super().__init__()
        self.json = json
        self.journal = journal

    def format(self, record: logging.LogRecord) -> str:
        fields: dict[str, Any] = dict(getattr(record, FIELDS_ATTR, None) or {})
        exc_text = None
        if record.exc_info:
            exc_text = self.formatException(record.exc_info)
        elif record.exc_text:
            exc_text = record.exc_text
        if record.stack_info:
            exc_text = (exc_text + "\n" if exc_text else "") + self.formatStack(record.stack_info)
        message = record.getMessage()
        if self.json:
            out: dict[str, Any] = {
                "ts": round(record.created, 6),
                "level": record.levelname,
                "logger": record.name,
                "message": message,
            }
            if exc_text:
                out["exc"] = exc_text
            for key, value in fields.items():
                out[f"field.{key}" if key in _JSON_KEYS else key] = _plain(value)
            line = jsonlib.dumps(out, ensure_ascii=False)
        else:
            parts = [record.levelname, _one_line(message)]
            parts.extend(f"{key}={format_value(value)}" for key, value in fields.items())
            if exc_text:
                parts.append(f"exc={jsonlib.dumps(exc_text, ensure_ascii=False)}")
            line = " ".join(parts)
        if self.journal:
            line = f"<{syslog_priority(record.levelno)}>{line}"
        return line


class _EventHandler(logging.StreamHandler):
    """Marks the handler configure_logging installed, so a second call replaces it."""


def configure_logging(
    level: int | str = "INFO",
    *,
    stream: TextIO | None = None,
    json: bool = False,
    journal: bool | None = None,
    env: Mapping[str, str] = os.environ,
    logger: logging.Logger | None = None,
) -> logging.Handler:
    """Install one event handler on ``logger`` (default: the root logger) at ``level``.

    ``stream`` defaults to ``sys.stderr`` (looked up at call time); ``journal`` None decides from
    ``JOURNAL_STREAM`` (:func:`stream_is_journal`).  Calling again replaces the handler installed
    before; other handlers are left alone.  Returns the handler.
    """
    levelno = parse_level(level)
    target = logger if logger is not None else logging.getLogger()
    stream = stream if stream is not None else sys.stderr
    use_journal = stream_is_journal(stream, env) if journal is None else journal
    for old in [h for h in target.handlers if isinstance(h, _EventHandler)]:
        target.removeHandler(old)
        old.close()
    handler = _EventHandler(stream)
    handler.setFormatter(EventFormatter(json=json, journal=use_journal))
    target.addHandler(handler)
    target.setLevel(levelno)
    return handler


def log_event(logger: logging.Logger, level: int | str, event: str, /, **fields: Any) -> None:
    """Log ``event`` (a short message) with ``fields`` as ``key=value`` pairs / JSON members.

    Cheap when the level is disabled; the record points at the caller's line.
    """
    levelno = level if type(level) is int else parse_level(level)
    if logger.isEnabledFor(levelno):
        logger.log(levelno, event, extra={FIELDS_ATTR: fields}, stacklevel=2)
