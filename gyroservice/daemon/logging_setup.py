"""stderr logging for journald: one JSON object per line, or plain text.

``setup_logging(level, fmt)`` installs one handler on the root logger.

JSON (``fmt="json"``), one object per line::

    {"ts": "2025-01-02T03:04:05.678Z", "level": "INFO", "logger": "gyroservice.align",
     "msg": "aligned", "heading_deg": 123.4}

Fields: ``ts`` (UTC, ISO 8601, ms), ``level``, ``logger``, ``msg`` and every
``extra={...}`` field of the call; ``exc`` holds a traceback if any.

Timestamps and journald: journald stamps every line it receives itself, so
``journalctl`` shows its own time in front of each line. To avoid showing two
times, the *text* format leaves its timestamp out when stderr is connected to
the journal (``$JOURNAL_STREAM`` names stderr's device:inode, as systemd sets
it), and keeps it otherwise (a terminal, a file). The JSON ``ts`` field is
always written: it is the event time taken in the process (journald's
``__REALTIME_TIMESTAMP`` is the receive time), and a JSON consumer needs it when
the lines are exported without journal metadata. Pass ``timestamps=`` to force
either behaviour.

Under journald each line is also prefixed with the syslog priority (``<3>`` for
ERROR, ...): journald strips the prefix (``SyslogLevelPrefix=yes``, the default)
and files the line at that priority, so ``journalctl -p warning`` works and the
stored MESSAGE is still pure JSON. Without journald no prefix is written.
"""

from __future__ import annotations

import json
import logging
import os
import sys
import time
from typing import IO, Any

from ..jsonsafe import dumps, nonfinite_paths

__all__ = ["JsonFormatter", "TextFormatter", "setup_logging", "stderr_is_journal"]

# Attributes every LogRecord has; anything else came in through ``extra=``.
_STANDARD_ATTRS = frozenset(vars(logging.LogRecord("x", logging.INFO, "x", 0, "x", None, None)).keys()) | {
    "message",
    "asctime",
    "taskName",
}

_SYSLOG_PRIORITY = {
    logging.CRITICAL: 2,
    logging.ERROR: 3,
    logging.WARNING: 4,
    logging.INFO: 6,
    logging.DEBUG: 7,
}


def _priority(levelno: int) -> int:
    for lvl in (logging.CRITICAL, logging.ERROR, logging.WARNING, logging.INFO):
        if levelno >= lvl:
            return _SYSLOG_PRIORITY[lvl]
    return 7


def stderr_is_journal(stream: IO[str] | None = None) -> bool:
    """True when ``stream`` (default stderr) is the journald stream systemd connected."""
    val = os.environ.get("JOURNAL_STREAM")
    if not val:
        return False
    stream = sys.stderr if stream is None else stream
    try:
        dev, ino = (int(x) for x in val.split(":", 1))
        st = os.fstat(stream.fileno())
    except (ValueError, OSError, AttributeError):
        return False
    return st.st_dev == dev and st.st_ino == ino


def _extras(record: logging.LogRecord) -> dict[str, Any]:
    return {k: v for k, v in vars(record).items() if k not in _STANDARD_ATTRS and not k.startswith("_")}


def _iso_utc(created: float) -> str:
    secs = int(created)
    ms = int((created - secs) * 1000)
    return time.strftime("%Y-%m-%dT%H:%M:%S", time.gmtime(secs)) + f".{ms:03d}Z"


class _Formatter(logging.Formatter):
    """``timestamps``: ISO-8601 UTC time first; ``syslog_prefix``: ``<priority>`` for journald."""

    def __init__(self, timestamps: bool = True, syslog_prefix: bool = False) -> None:
        super().__init__()
        self.timestamps = timestamps
        self.syslog_prefix = syslog_prefix


class JsonFormatter(_Formatter):
    """One JSON object per line; non-JSON extra values are written with ``str()``."""

    def format(self, record: logging.LogRecord) -> str:
        obj: dict[str, Any] = {}
        if self.timestamps:
            obj["ts"] = _iso_utc(record.created)
        obj["level"] = record.levelname
        obj["logger"] = record.name
        obj["msg"] = record.getMessage()
        for key, v in _extras(record).items():
            obj[f"extra_{key}" if key in obj else key] = v
        if record.exc_info:
            obj["exc"] = self.formatException(record.exc_info)
        elif record.exc_text:
            obj["exc"] = record.exc_text
        if record.stack_info:
            obj["stack"] = self.formatStack(record.stack_info)
        bad = nonfinite_paths(obj)
        if bad:  # strict JSON: written as null, and the record says which
            obj["nonfinite_nulled"] = bad
        line = dumps(obj, nonfinite="null", default=str, ensure_ascii=False)
        return f"<{_priority(record.levelno)}>{line}" if self.syslog_prefix else line


class TextFormatter(_Formatter):
    """``[ts ]LEVEL logger: msg key=value ...``; multi-line tracebacks are indented."""

    def format(self, record: logging.LogRecord) -> str:
        parts = []
        if self.timestamps:
            parts.append(_iso_utc(record.created))
        parts.append(f"{record.levelname} {record.name}: {record.getMessage()}")
        extras = _extras(record)
        if extras:
            parts.append(" ".join(f"{k}={_text_value(v)}" for k, v in extras.items()))
        line = " ".join(parts)
        if record.exc_info:
            line += "\n" + self.formatException(record.exc_info)
        if self.syslog_prefix:
            pfx = f"<{_priority(record.levelno)}>"
            # journald treats each line separately: give every line the priority
            line = "\n".join(pfx + ln for ln in line.splitlines())
        return line


def _text_value(v: Any) -> str:
    s = str(v)
    return json.dumps(s) if (not s or any(c.isspace() for c in s) or '"' in s) else s


_HANDLER_MARK = "_gyroservice_handler"


def setup_logging(
    level: str | int = "INFO",
    fmt: str = "json",
    stream: IO[str] | None = None,
    timestamps: bool | None = None,
) -> logging.Handler:
    """Configure the root logger to write ``fmt`` ("json" | "text") lines to ``stream`` (stderr).

    Idempotent: a handler installed by an earlier call is replaced, handlers
    installed by others are left alone. ``timestamps=None`` decides by whether
    stderr is the journal (see module docstring). Returns the handler.
    """
    if fmt not in ("json", "text"):
        raise ValueError(f"log format must be 'json' or 'text' (got {fmt!r})")
    stream = sys.stderr if stream is None else stream
    journal = stderr_is_journal(stream)
    ts = (True if fmt == "json" else not journal) if timestamps is None else timestamps
    formatter: logging.Formatter = (
        JsonFormatter(timestamps=ts, syslog_prefix=journal)
        if fmt == "json"
        else TextFormatter(timestamps=ts, syslog_prefix=journal)
    )
    handler = logging.StreamHandler(stream)
    handler.setFormatter(formatter)
    setattr(handler, _HANDLER_MARK, True)

    root = logging.getLogger()
    for h in list(root.handlers):
        if getattr(h, _HANDLER_MARK, False):
            root.removeHandler(h)
    root.addHandler(handler)
    if isinstance(level, str):
        lvl = logging.getLevelName(level.upper())
        if not isinstance(lvl, int):
            raise ValueError(f"unknown log level {level!r}")
        level = lvl
    root.setLevel(level)
    logging.captureWarnings(True)
    return handler
