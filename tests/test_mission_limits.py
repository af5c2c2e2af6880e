"""Mission files that are not files, too big, or mistyped by orders of magnitude (issue 14.6):
each refused by ``check`` and ``run`` alike, in the ``FILE: key: message`` form, quickly."""

from __future__ import annotations

import copy
import os
import threading
import time
from pathlib import Path
from typing import Any

import pytest
import yaml

from gcs.mission_file import MissionError, load_mission

ROOT = Path(__file__).resolve().parent.parent
MISSION = ROOT / "missions" / "paper-4uav.yaml"


def _raw() -> dict[str, Any]:
    data = yaml.safe_load(MISSION.read_text())
    assert isinstance(data, dict)
    return data


def _write(tmp_path: Path, edit: Any, name: str = "m.yaml") -> Path:
    raw = copy.deepcopy(_raw())
    edit(raw)
    p = tmp_path / name
    p.write_text(yaml.safe_dump(raw, sort_keys=False))
    return p


def _set(path: tuple[Any, ...], value: Any) -> Any:
    def edit(d: dict[str, Any]) -> None:
        for k in path[:-1]:
            d = d[k]
        d[path[-1]] = value

    return edit


def _refused(path: Path, expect: str, timeout_s: float = 10.0) -> str:
    """load_mission(path) raises MissionError containing ``expect`` within ``timeout_s``."""
    box: dict[str, Any] = {}

    def load() -> None:
        try:
            load_mission(path, include_truth=True)
            box["ok"] = True
        except MissionError as exc:
            box["err"] = str(exc)
        except BaseException as exc:  # noqa: BLE001 - the point is that nothing else escapes
            box["other"] = repr(exc)

    th = threading.Thread(target=load, daemon=True)
    th.start()
    th.join(timeout_s)
    assert not th.is_alive(), f"{path}: not refused within {timeout_s} s"
    assert "err" in box, box
    msg = str(box["err"])
    assert msg.startswith(f"{path}: "), msg
    assert expect in msg, msg
    return msg


# ---- not files ---------------------------------------------------------------------------------
@pytest.mark.parametrize("dev", ["/dev/zero", "/dev/urandom", "/dev/null"])
def test_devices_are_refused_without_being_read(dev: str) -> None:
    if not os.path.exists(dev):
        pytest.skip(f"{dev} does not exist on this system")
    _refused(Path(dev), "(file): is a device, expected a regular mission YAML file", 5.0)


def test_a_fifo_is_refused_without_hanging(tmp_path: Path) -> None:
    fifo = tmp_path / "mission.yaml"
    os.mkfifo(fifo)
    _refused(fifo, "(file): is a FIFO, expected a regular mission YAML file", 5.0)


def test_a_file_over_10_mb_is_refused(tmp_path: Path) -> None:
    p = tmp_path / "big.yaml"
    with open(p, "w") as fh:
        fh.write(MISSION.read_text())
        fh.write("junk: [" + "1, " * (4 * 1024 * 1024) + "1]\n")
    _refused(p, "(file): is ", 5.0)
    assert "expected a mission file of at most 10485760 bytes" in _refused(p, "(file)")


def test_a_huge_list_under_an_unknown_key_is_refused_quickly(tmp_path: Path) -> None:
    p = tmp_path / "junk.yaml"
    p.write_text(MISSION.read_text() + "zz_junk:\n" + "  - 123456\n" * 900_000)  # 9.9 MB
    t0 = time.monotonic()
    _refused(p, "zz_junk: unknown key", 20.0)
    print(f"refused in {time.monotonic() - t0:.2f} s")


def test_too_many_yaml_values_are_refused_quickly(tmp_path: Path) -> None:
    def edit(d: dict[str, Any]) -> None:
        d["description"] = "x"
        d["hard_threats"][0]["semi_axes_km"] = [[1.0] * 10] * 30_000

    _refused(_write(tmp_path, edit), "(yaml): more than 200000 values", 20.0)


def test_aliases_count_as_what_they_stand_for(tmp_path: Path) -> None:
    lines = ["a0: &a0 [" + ", ".join(["1"] * 100) + "]"]
    for i in range(1, 6):
        lines.append(f"a{i}: &a{i} [" + ", ".join([f"*a{i - 1}"] * 10) + "]")
    p = tmp_path / "laughs.yaml"
    p.write_text("description:\n  " + "\n  ".join(lines) + "\n" + MISSION.read_text())
    _refused(p, "(yaml): more than 200000 values", 10.0)


# ---- numbers mistyped by orders of magnitude -----------------------------------------------------
U0 = ("fleet", "uavs", 0)
CASES: list[tuple[str, Any, str]] = [
    ("speed_max", _set((*U0, "speed"), {"min_kmh": 72.0, "max_kmh": 1e308}), "max_kmh: 1e+308"),
    ("accel_max", _set((*U0, "accel"), {"min_mps2": -3.0, "max_mps2": 1e308}), "max_mps2"),
    ("accel_min", _set((*U0, "accel"), {"min_mps2": -1e308, "max_mps2": 3.0}), "min_mps2"),
    ("turn_max", _set((*U0, "turn_rate"), {"min_degps": -20.0, "max_degps": 1e308}), "max_degps"),
    ("dt_tiny", _set(("timing", "dt_s"), 1e-308), "timing.dt_s: 1e-308 is below 0.01"),
    ("dt_huge", _set(("timing", "dt_s"), 1e6), "timing.dt_s: 1e+06 is above 3600"),
    (
        "steps",
        _set(("timing",), {"dt_s": 0.5, "duration_s": 2e6}),
        "timing.duration_s: 2e+06 is 4000000 steps of dt_s 0.5, expected at most 1000000 steps",
    ),
    ("lost_after", _set(("algorithm", "lost_after_s"), 1e308), "algorithm.lost_after_s: 1e+308"),
    ("window", _set(("algorithm", "window"), 100_000_000), "algorithm.window: 100000000 is above"),
    ("psi0", _set(("algorithm", "psi0_deg"), 1e12), "algorithm.psi0_deg: 1e+12 is above 360"),
    ("standoff", _set(("algorithm", "standoff_km"), 3000.0), "algorithm.standoff_km: 3000"),
    ("sysid_gcs", _set((*U0, "sysid"), 255), "fleet.uavs[0].sysid: 255 is above 254"),
    ("far_uav", _set((*U0, "position_km"), [5e4, 0.0, 0.5]), "position_km[0]: 50000 is above"),
    ("high_uav", _set((*U0, "position_km"), [0.0, 0.0, 500.0]), "position_km[2]: 500 is above"),
    ("tau", _set((*U0, "heading_tau_s"), 1e9), "heading_tau_s: 1e+09 is above 600"),
    (
        "sigma",
        _set((*U0, "sensor"), {"sigma_az_deg": 1e3, "sigma_el_deg": 1, "r0_km": 70}),
        "sigma_az_deg",
    ),
    ("truth_speed", _set(("truth", 0, "speed_profile"), [[0, 1e9]]), "speed_profile[0][1]: 1e+09"),
    ("semi_axes", _set(("hard_threats", 0, "semi_axes_km"), [1e9, 1.0, 1.0]), "semi_axes_km[0]"),
    ("intensity", _set(("soft_threats", 0, "intensity"), 1e300), "intensity: 1e+300 is above"),
    ("origin_alt", _set(("origin", "alt_m"), 1e7), "origin.alt_m: 1e+07 is above 10000"),
]


@pytest.mark.parametrize(("case", "edit", "expect"), CASES, ids=[c[0] for c in CASES])
def test_orders_of_magnitude_are_refused(case: str, edit: Any, expect: str, tmp_path: Path) -> None:
    _refused(_write(tmp_path, edit), expect)


# ---- names -------------------------------------------------------------------------------------
NAMES: list[tuple[str, Any, str]] = [
    ("nul", _set((*U0, "name"), "uav\x001"), "fleet.uavs[0].name: 'uav\\x001' has characters"),
    ("rlo", _set((*U0, "name"), "uav\u202e1"), "fleet.uavs[0].name: 'uav\\u202e1' has char"),
    ("slash", _set(("targets", 0, "name"), "t/1"), "targets[0].name: 't/1' has characters"),
    ("star", _set((*U0, "name"), "uav*1"), "fleet.uavs[0].name: 'uav*1' has characters"),
    ("long", _set(("name",), "m" * 50_000_000), "name: has 50000000 characters, expected"),
    ("space_edge", _set((*U0, "name"), " uav1"), "fleet.uavs[0].name: ' uav1' has characters"),
]


@pytest.mark.parametrize(("case", "edit", "expect"), NAMES, ids=[c[0] for c in NAMES])
def test_unsafe_names_are_refused(case: str, edit: Any, expect: str, tmp_path: Path) -> None:
    if case == "long":  # 50 MB: over the file size limit before the name is looked at
        big = tmp_path / "long.yaml"
        text = MISSION.read_text()
        big.write_text("name: " + "m" * 50_000_000 + "\n" + text.replace("name: ", "# ", 1))
        _refused(big, "(file): is ", 10.0)
        edit = _set(("name",), "m" * 65)
        expect = "name: has 65 characters, expected a name of at most 64"
    _refused(_write(tmp_path, edit), expect)


def test_names_must_differ_after_the_feed_cleans_them(tmp_path: Path) -> None:
    def edit(d: dict[str, Any]) -> None:
        d["fleet"]["uavs"][0]["name"] = "uav 1"
        d["fleet"]["uavs"][1]["name"] = "uav_1"

    _refused(_write(tmp_path, edit), "fleet.uavs[1].name: UAV name 'uav_1' and 'uav 1'")
    m = load_mission(_write(tmp_path, _set((*U0, "name"), "uav one")), include_truth=True)
    assert m.uavs[0].name == "uav one"


def test_check_and_run_agree(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    """What ``check`` refuses ``run`` refuses with the same message (exit 2 both)."""
    from gcs.cli import main

    p = _write(tmp_path, _set(("algorithm", "window"), 100_000_000))
    assert main(["check", str(p)]) == 2
    err_check = capsys.readouterr().err
    assert main(["run", "--mission", str(p), "--mavlink", "udpin:127.0.0.1:0", "--no-feed"]) == 2
    err_run = capsys.readouterr().err
    assert "algorithm.window: 100000000 is above 1000" in err_check
    assert err_check.strip() in err_run
