"""One logging configuration for every command of ``standoff-gcs`` and ``standoff-sim``.

Every module logs through its own ``logging.getLogger(__name__)``; a command calls
:func:`configure` once (through :func:`configure_from_args` with the options of
:func:`add_logging_arguments`: ``--log-level`` and ``--log-json``). Records go to stderr (stdout
stays for the machine lines tools parse, e.g. ``listening HOST:PORT`` and ``progress T K``).

Two formats:

* text (default): ``2026-12-16T14:11:33.123Z WARNING gcs.daemon.runner: uav2 (system 2) left
  GUIDED for LOITER [sysid=2 uav=uav2 t_s=120.0]``;
* JSON lines (``--log-json``): one object per record with ``time`` (ISO 8601 UTC), ``level``,
  ``logger``, ``message``, every extra field the call passed (``log.warning(..., extra={"sysid":
  2, "uav": "uav2", "t_s": 120.0})``; the usual ones are ``sysid``, ``uav``, ``target``, ``t_s``
  mission time in seconds, ``code`` a problem code) and, when there is one, ``exc`` the
  traceback.

Tracebacks: a failure the program survives (a failed step, a refused message's handler error) is
logged with its traceback (``log.exception``) or, where it is expected noise, with the traceback
at debug level only (:func:`exc_info_at_debug`).
"""

from __future__ import annotations

import argparse
import datetime as _dt
import json
import logging
import math
import sys
from typing import IO, Any

LEVELS = ("debug", "info", "warning", "error", "critical")
DEFAULT_LEVEL = "info"

# attributes every LogRecord has: anything else on a record came in through ``extra``
_STANDARD = set(logging.LogRecord("x", 0, "", 0, "", None, None).__dict__) | {
    "message",
    "asctime",
    "taskName",
}
_HANDLER_TAG = "_standoff_handler"


def record_extras(record: logging.LogRecord) -> dict[str, Any]:
    """The ``extra`` fields of ``record`` (everything that is not a standard attribute)."""
    items = record.__dict__.items()
    return {k: v for k, v in items if k not in _STANDARD and not k.startswith("_")}


def _iso_time(created: float) -> str:
    t = _dt.datetime.fromtimestamp(created, tz=_dt.UTC)
    return t.strftime("%Y-%m-%dT%H:%M:%S.") + f"{t.microsecond // 1000:03d}Z"


def _plain(v: Any) -> Any:
    """A JSON-able value (numpy scalars to Python, anything else unknown to its str)."""
    if v is None or isinstance(v, (bool, int, float, str)):
        return v
    if isinstance(v, (list, tuple)):
        return [_plain(x) for x in v]
    if isinstance(v, dict):
        return {str(k): _plain(x) for k, x in v.items()}
    item = getattr(v, "item", None)
    if callable(item):
        try:
            return _plain(item())
        except (TypeError, ValueError):
            pass
    return str(v)


class JsonFormatter(logging.Formatter):
    """One JSON object per record: time, level, logger, message, the extras, exc (traceback)."""

    def format(self, record: logging.LogRecord) -> str:
        out: dict[str, Any] = {
            "time": _iso_time(record.created),
            "level": record.levelname,
            "logger": record.name,
            "message": record.getMessage(),
        }
        for k, v in record_extras(record).items():
            out.setdefault(k, _plain(v))
        if record.exc_info:
            out["exc"] = self.formatException(record.exc_info)
        elif record.exc_text:
            out["exc"] = record.exc_text
        if record.stack_info:
            out["stack"] = self.formatStack(record.stack_info)
        return json.dumps(_nan_free(out), default=str)


def _nan_free(x: Any) -> Any:
    """NaN and inf as None (strict JSON)."""
    if isinstance(x, float) and not math.isfinite(x):
        return None
    if isinstance(x, dict):
        return {k: _nan_free(v) for k, v in x.items()}
    if isinstance(x, list):
        return [_nan_free(v) for v in x]
    return x


class TextFormatter(logging.Formatter):
    """``TIME LEVEL logger: message [k=v ...]`` and the traceback on the following lines."""

    def format(self, record: logging.LogRecord) -> str:
        head = f"{_iso_time(record.created)} {record.levelname} {record.name}"
        line = f"{head}: {record.getMessage()}"
        extras = record_extras(record)
        if extras:
            line += " [" + " ".join(f"{k}={_fmt(v)}" for k, v in extras.items()) + "]"
        if record.exc_info:
            line += "\n" + self.formatException(record.exc_info)
        elif record.exc_text:
            line += "\n" + record.exc_text
        return line


def _fmt(v: Any) -> str:
    v = _plain(v)
    if isinstance(v, float):
        return f"{v:g}"
    return str(v)


class _StderrHandler(logging.StreamHandler):  # type: ignore[type-arg]
    """A stream handler on whatever ``sys.stderr`` is at the time of each record (so a test's
    captured stderr, or a redirected one, gets the records)."""

    def __init__(self) -> None:
        super().__init__(sys.stderr)

    @property  # type: ignore[override]
    def stream(self) -> IO[str]:
        return sys.stderr

    @stream.setter
    def stream(self, value: IO[str]) -> None:
        pass


def level_number(level: str | int) -> int:
    """``"warning"`` (any case) or a number -> the logging level number (ValueError if bad)."""
    if isinstance(level, int):
        return level
    n = logging.getLevelName(str(level).upper())
    if not isinstance(n, int):
        raise ValueError(f"unknown log level {level!r}, expected one of {', '.join(LEVELS)}")
    return n


def configure(
    level: str | int = DEFAULT_LEVEL, json_lines: bool = False, stream: IO[str] | None = None
) -> logging.Handler:
    """Set up the root logger once: one handler (replacing the one a previous call installed)
    writing text or JSON lines to ``stream`` (default: the current ``sys.stderr``) at ``level``.
    Returns the handler."""
    root = logging.getLogger()
    for h in list(root.handlers):
        if getattr(h, _HANDLER_TAG, False):
            root.removeHandler(h)
            h.close()
    handler: logging.Handler = (
        logging.StreamHandler(stream) if stream is not None else _StderrHandler()
    )
    handler.setFormatter(JsonFormatter() if json_lines else TextFormatter())
    setattr(handler, _HANDLER_TAG, True)
    root.addHandler(handler)
    root.setLevel(level_number(level))
    logging.captureWarnings(True)
    return handler


def add_logging_arguments(parser: argparse.ArgumentParser, *, suppress: bool = False) -> None:
    """``--log-level LEVEL`` and ``--log-json`` on ``parser``. ``suppress``: leave the values
    unset when not given (for subcommand parsers, so the main parser's defaults stand)."""
    parser.add_argument(
        "--log-level",
        type=str.lower,
        choices=LEVELS,
        default=argparse.SUPPRESS if suppress else DEFAULT_LEVEL,
        help=f"least severe level logged to stderr (default {DEFAULT_LEVEL})",
    )
    parser.add_argument(
        "--log-json",
        action="store_true",
        default=argparse.SUPPRESS if suppress else False,
        help="log JSON lines (time, level, logger, message, sysid, uav, t_s, ...) to stderr",
    )


def configure_from_args(args: argparse.Namespace) -> logging.Handler:
    """:func:`configure` with ``args.log_level`` / ``args.log_json`` (defaults when absent)."""
    return configure(
        getattr(args, "log_level", DEFAULT_LEVEL) or DEFAULT_LEVEL,
        bool(getattr(args, "log_json", False)),
    )


def logging_argv(args: argparse.Namespace) -> list[str]:
    """The ``--log-level``/``--log-json`` options of ``args`` again, for a child process."""
    out = ["--log-level", str(getattr(args, "log_level", DEFAULT_LEVEL) or DEFAULT_LEVEL)]
    if getattr(args, "log_json", False):
        out.append("--log-json")
    return out


def exc_info_at_debug(logger: logging.Logger) -> bool:
    """``exc_info=`` value that attaches the traceback only when ``logger`` logs debug."""
    return logger.isEnabledFor(logging.DEBUG)


__all__ = [
    "DEFAULT_LEVEL",
    "LEVELS",
    "JsonFormatter",
    "TextFormatter",
    "add_logging_arguments",
    "configure",
    "configure_from_args",
    "exc_info_at_debug",
    "level_number",
    "logging_argv",
    "record_extras",
]
