"""Every command error is a message and exit 2, never a traceback: endpoint URLs, output
folders, values, and Zenoh's own errors without their Rust internals."""

from __future__ import annotations

from pathlib import Path

import pytest

from gcs.cli import main
from gcs.cli_types import output_dir, positive_float
from gcs.link.url import MavlinkUrl, parse_mavlink_url
from sim_vehicles.cli import main as sim_main

ROOT = Path(__file__).resolve().parent.parent
MISSION = str(ROOT / "missions" / "paper-4uav.yaml")


def _exit_2(argv: list[str], capsys: pytest.CaptureFixture[str], sim: bool = False) -> str:
    with pytest.raises(SystemExit) as exc:
        (sim_main if sim else main)(argv)
    assert exc.value.code == 2
    err = capsys.readouterr().err
    assert "Traceback" not in err
    return err


@pytest.mark.parametrize(
    ("url", "why"),
    [
        ("udpin:127.0.0.1:99999", "port 99999 is outside 0..65535"),
        ("udp:127.0.0.1:14550", "unknown scheme"),
        ("udpin:14550", "expected udpin:HOST:PORT"),
        ("udpin:127.0.0.1:x", "port 'x' is not a number"),
        ("udpout:127.0.0.1:0", "port 0 is outside 1..65535"),
    ],
)
def test_bad_mavlink_endpoint_is_refused_by_every_command(
    url: str, why: str, capsys: pytest.CaptureFixture[str]
) -> None:
    err = _exit_2(["run", "--mission", MISSION, "--mavlink", url, "--no-feed"], capsys)
    assert "argument --mavlink" in err and why in err
    err = _exit_2(["--mission", MISSION, "--gcs", url], capsys, sim=True)
    assert "argument --gcs" in err and why in err


def test_good_endpoints_parse() -> None:
    assert parse_mavlink_url("udpin:0.0.0.0:14550") == MavlinkUrl("udpin", "0.0.0.0", 14550)
    assert parse_mavlink_url("udpin:127.0.0.1:0").port == 0  # the OS picks
    assert str(parse_mavlink_url("tcp:[::1]:5760")) == "tcp:[::1]:5760"


def test_output_folder_that_cannot_exist(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    a_file = tmp_path / "file"
    a_file.write_text("x")
    err = _exit_2(["demo", "--mission", MISSION, "--out", str(a_file)], capsys)
    assert "argument --out" in err and "exists and is not a folder" in err
    err = _exit_2(["demo", "--mission", MISSION, "--out", str(a_file / "sub")], capsys)
    assert "cannot create it" in err
    made = tmp_path / "a" / "b"
    assert output_dir(str(made)) == str(made) and made.is_dir()


@pytest.mark.parametrize("value", ["0", "-1", "nan", "inf", "x"])
def test_positive_values(value: str, capsys: pytest.CaptureFixture[str]) -> None:
    argv = ["run", "--mission", MISSION, "--mavlink", "udpin:127.0.0.1:0", "--lost-after", value]
    assert "argument --lost-after" in _exit_2(argv, capsys)
    assert positive_float("2.5") == 2.5


def test_zenoh_errors_read_without_rust_internals() -> None:
    from gcs.feed.publisher import FeedError, feed_config

    with pytest.raises(FeedError) as exc:
        feed_config(connect=["garbage"])
    text = str(exc.value)
    assert text.startswith("bad Zenoh config: Endpoints must be of the form <protocol>/<address>")
    assert text.endswith(": garbage")
    for internal in (".rs:", "Json5Err", "Message {", "/.cargo/"):
        assert internal not in text


@pytest.mark.parametrize(
    "argv",
    [
        ["run", "--mavlink", "udpin:127.0.0.1:0", "--no-feed", "--mission"],
        ["demo", "--out", "OUT", "--mission"],
        ["evaluate", "--runs", "1", "--mission"],
        ["sim", "--gcs", "udpout:127.0.0.1:14550", "--mission"],
    ],
    ids=["run", "demo", "evaluate", "standoff-sim"],
)
def test_a_bad_mission_is_one_line_and_exit_2(
    argv: list[str], tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    bad = tmp_path / "bad.yaml"
    text = (ROOT / "missions" / "paper-4uav.yaml").read_text()
    bad.write_text(text.replace("dt_s: 3", "dt_s: -3", 1))
    argv = [str(tmp_path / "out") if a == "OUT" else a for a in argv] + [str(bad)]
    rc = sim_main(argv[1:]) if argv[0] == "sim" else main(argv)
    err = capsys.readouterr().err
    assert rc == 2
    assert f"{bad}: timing.dt_s: -3" in err and "Traceback" not in err
