"""gcs.logs: one configuration, text or JSON lines with the extra fields, tracebacks; the
--log-level/--log-json options on every command of both programs."""

from __future__ import annotations

import io
import json
import logging
import subprocess
import sys
from collections.abc import Iterator
from pathlib import Path

import pytest

from gcs.logs import configure, level_number

ROOT = Path(__file__).resolve().parent.parent
MISSION = ROOT / "missions" / "paper-4uav.yaml"


@pytest.fixture
def restore_root() -> Iterator[None]:
    root = logging.getLogger()
    handlers, level = list(root.handlers), root.level
    yield
    for h in list(root.handlers):
        if h not in handlers:
            root.removeHandler(h)
    root.setLevel(level)


def test_json_lines_carry_time_level_logger_message_extras_and_traceback(
    restore_root: None,
) -> None:
    buf = io.StringIO()
    configure("debug", json_lines=True, stream=buf)
    log = logging.getLogger("gcs.test.logs")
    log.warning("uav2 left GUIDED", extra={"sysid": 2, "uav": "uav2", "t_s": 120.0})
    try:
        raise RuntimeError("step blew up")
    except RuntimeError:
        log.exception("step at t=%.1f s failed", 123.0, extra={"t_s": float("nan")})
    rows = [json.loads(line) for line in buf.getvalue().splitlines()]
    assert len(rows) == 2
    a, b = rows
    assert set(a) == {"time", "level", "logger", "message", "sysid", "uav", "t_s"}
    assert a["time"].endswith("Z") and a["time"][10] == "T"
    assert (a["level"], a["logger"], a["message"]) == (
        "WARNING",
        "gcs.test.logs",
        "uav2 left GUIDED",
    )
    assert (a["sysid"], a["uav"], a["t_s"]) == (2, "uav2", 120.0)
    assert b["level"] == "ERROR" and b["message"] == "step at t=123.0 s failed"
    assert b["t_s"] is None  # strict JSON: NaN as null
    assert "Traceback" in b["exc"] and "RuntimeError: step blew up" in b["exc"]


def test_text_lines_and_level_and_one_handler(restore_root: None) -> None:
    buf = io.StringIO()
    configure("info", stream=io.StringIO())
    configure("warning", stream=buf)  # replaces the first one
    ours = [h for h in logging.getLogger().handlers if getattr(h, "_standoff_handler", False)]
    assert len(ours) == 1
    log = logging.getLogger("gcs.test.text")
    log.info("not shown")
    log.warning("shown", extra={"sysid": 3})
    text = buf.getvalue()
    assert "not shown" not in text
    assert " WARNING gcs.test.text: shown [sysid=3]" in text
    assert level_number("DEBUG") == logging.DEBUG
    with pytest.raises(ValueError, match="unknown log level"):
        level_number("loud")


@pytest.mark.parametrize(
    "argv",
    [
        ["-m", "gcs.cli", "check", str(MISSION), "--log-level", "debug", "--log-json"],
        ["-m", "gcs.cli", "--log-json", "check", str(MISSION)],
        [
            "-m",
            "gcs.cli",
            "run",
            "--mission",
            "nope.yaml",
            "--mavlink",
            "udpin:127.0.0.1:0",
            "--log-json",
        ],
        [
            "-m",
            "sim_vehicles.cli",
            "--mission",
            "nope.yaml",
            "--gcs",
            "udpout:127.0.0.1:9",
            "--log-json",
            "--log-level",
            "warning",
        ],
    ],
)
def test_every_command_takes_the_options(argv: list[str]) -> None:
    p = subprocess.run([sys.executable, *argv], capture_output=True, text=True, timeout=60)
    assert "unrecognized arguments" not in p.stderr, p.stderr
    if "nope.yaml" in argv:  # the error is a JSON log line
        assert p.returncode == 2
        row = json.loads(p.stderr.strip().splitlines()[-1])
        assert row["level"] == "ERROR" and "nope.yaml" in row["message"]
    else:
        assert p.returncode == 0 and ": ok (" in p.stdout


def test_every_gcs_subcommand_has_the_options() -> None:
    from gcs.cli import build_parser

    parser = build_parser()
    sub = next(a for a in parser._actions if a.dest == "command")
    for name, p in sub.choices.items():  # type: ignore[union-attr]
        opts = {s for a in p._actions for s in a.option_strings}
        assert {"--log-level", "--log-json"} <= opts, name


def test_a_failing_command_logs_its_traceback_once_and_exits_1(
    monkeypatch: pytest.MonkeyPatch, capsys: pytest.CaptureFixture[str], restore_root: None
) -> None:
    import gcs.cli

    def boom(args: object) -> int:
        raise RuntimeError("disk on fire")

    monkeypatch.setattr(gcs.cli, "_run_check", boom)
    assert gcs.cli.main(["check", str(MISSION), "--log-json"]) == 1
    rows = [json.loads(x) for x in capsys.readouterr().err.splitlines()]
    assert len(rows) == 1 and rows[0]["level"] == "CRITICAL"
    assert rows[0]["message"] == "standoff-gcs check failed"
    assert "RuntimeError: disk on fire" in rows[0]["exc"]
