"""Structured logs: one JSON object a line (journald keeps stdout), and the run's event file.

Every record has ``t_s`` (``time.monotonic()``, the clock of frames and cues), ``level`` and
``event``; the rest are the event's fields. Messages from the library's own loggers
(``logging``) go through the same writer with ``event: "log"``.
"""

from __future__ import annotations

import json
import logging
import math
import threading
import time
from pathlib import Path
from typing import IO, Any


def _plain(value: Any) -> Any:
    """A JSON-safe version of ``value`` (NaN and inf become None)."""
    if isinstance(value, float):
        return value if math.isfinite(value) else None
    if isinstance(value, dict):
        return {str(k): _plain(v) for k, v in value.items()}
    if isinstance(value, list | tuple):
        return [_plain(v) for v in value]
    if isinstance(value, str | int | bool) or value is None:
        return value
    return str(value)


class JsonLines:
    """Writes records as JSON lines to a stream, from any thread.

    Parameters
    ----------
    stream : an open text stream (stdout, or a file this object then owns if ``owns``)
    owns : close ``stream`` on :meth:`close`
    """

    def __init__(self, stream: IO[str], *, owns: bool = False) -> None:
        self._stream = stream
        self._owns = owns
        self._lock = threading.Lock()
        self.count = 0

    @classmethod
    def to_file(cls, path: Path) -> JsonLines:
        """A new file at ``path`` (parents created)."""
        path.parent.mkdir(parents=True, exist_ok=True)
        return cls(path.open("w", encoding="utf-8"), owns=True)

    def write(self, record: dict[str, Any]) -> None:
        """Write one record (a line) and flush it; a closed stream drops it."""
        line = json.dumps(_plain(record), separators=(",", ":"))
        with self._lock:
            if self._stream.closed:
                return
            self._stream.write(line + "\n")
            self._stream.flush()
            self.count += 1

    def close(self) -> None:
        """Close the stream if owned; safe to call twice."""
        with self._lock:
            if self._owns and not self._stream.closed:
                self._stream.close()


class Log:
    """The daemon's log: ``log.info("frame", index=3, ...)`` writes one JSON line."""

    def __init__(self, out: JsonLines) -> None:
        self.out = out

    def _emit(self, level: str, event: str, fields: dict[str, Any]) -> None:
        self.out.write({"t_s": round(time.monotonic(), 6), "level": level, "event": event,
                        **fields})  # fmt: skip

    def debug(self, event: str, **fields: Any) -> None:
        """A detail (per-frame timings)."""
        self._emit("debug", event, fields)

    def info(self, event: str, **fields: Any) -> None:
        """Something normal happened."""
        self._emit("info", event, fields)

    def warning(self, event: str, **fields: Any) -> None:
        """Degraded but working."""
        self._emit("warning", event, fields)

    def error(self, event: str, **fields: Any) -> None:
        """Something failed (a device, a reload)."""
        self._emit("error", event, fields)


class LogHandler(logging.Handler):
    """Routes the library's ``logging`` records into a :class:`Log`."""

    def __init__(self, log: Log) -> None:
        super().__init__()
        self.log = log

    def emit(self, record: logging.LogRecord) -> None:
        level = {"WARNING": "warning", "ERROR": "error", "CRITICAL": "error"}.get(
            record.levelname, "info"
        )
        self.log._emit(level, "log", {"logger": record.name, "msg": record.getMessage()})
