"""Mission files: the shipped missions load, units convert, and every mistake is a clean error."""

from __future__ import annotations

import copy
import math
import re
from importlib import metadata
from pathlib import Path
from typing import Any

import numpy as np
import pytest
import yaml
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from gcs import cli
from gcs.mission_file import MissionError, load_mission, parse_mission
from gcs.threats import ThreatMap
from sim_vehicles import cli as sim_cli

MISSIONS = Path(__file__).resolve().parent.parent / "missions"
SHIPPED = sorted(MISSIONS.glob("*.yaml"))
PAPER4 = MISSIONS / "paper-4uav.yaml"


def _raw() -> dict[str, Any]:
    return yaml.safe_load(PAPER4.read_text())


# ---- shipped missions ---------------------------------------------------------------------------


def test_shipped_missions_exist() -> None:
    names = {p.name for p in SHIPPED}
    assert {"paper-4uav.yaml", "paper-5uav.yaml", "large-12uav.yaml"} <= names


@pytest.mark.parametrize("path", SHIPPED, ids=lambda p: p.stem)
def test_shipped_mission_loads(path: Path) -> None:
    gcs_view = load_mission(path)
    emu_view = load_mission(path, include_truth=True)
    assert gcs_view.truth is None
    assert emu_view.truth is not None
    assert [t.name for t in emu_view.truth] == [t.name for t in emu_view.targets]
    assert gcs_view.name == path.stem
    assert gcs_view.n_uavs >= gcs_view.n_targets * gcs_view.params.coverage_k
    tmap = ThreatMap.from_mission(gcs_view)
    for u in gcs_view.uavs:
        assert not tmap.inside_hard(np.array(u.position_m))
    for tr in emu_view.truth:
        assert tr.waypoints_m.shape[1] == 2 and len(tr.waypoints_m) >= 2
        assert tr.speed_times_s[0] == 0.0 and np.all(np.diff(tr.speed_times_s) > 0)
    # distinct altitudes keep the team vertically separated
    alts = [u.position_m[2] for u in gcs_view.uavs]
    assert len(set(alts)) == len(alts)


def test_paper4_values_in_si() -> None:
    m = load_mission(PAPER4, include_truth=True)
    assert m.n_uavs == 4 and m.n_targets == 2
    assert len(m.hard_threats) == 7 and len(m.soft_threats) == 7
    u = m.uavs[2]
    assert u.position_m == pytest.approx((200.0, 18000.0, 1000.0))
    assert u.speed_mps == pytest.approx(30.0)  # 108 km/h
    assert u.speed_min_mps == pytest.approx(20.0) and u.speed_max_mps == pytest.approx(50.0)
    assert u.turn_rate_max_radps == pytest.approx(math.radians(20.0))
    assert u.turn_rate_min_radps == pytest.approx(-math.radians(20.0))
    assert u.accel_min_mps2 == -3.0 and u.accel_max_mps2 == 3.0
    assert u.sigma_az_rad == pytest.approx(math.radians(1.0))
    assert u.r0_m == pytest.approx(70000.0)
    assert u.heading_tau_s == 0.5 and u.speed_tau_s == 0.01
    assert u.heading_rad == 0.0
    p = m.params
    assert p.dt_s == 3.0 and p.duration_s == 1300.0
    assert p.rho_m == pytest.approx(2000.0) and p.standoff_m == pytest.approx(500.0)
    assert p.r_th_m == pytest.approx(300.0) and p.psi0_rad == pytest.approx(3 * math.pi / 4)
    assert p.coast_speed_max_mps == pytest.approx(45.0) and p.max_pairs is None
    assert m.targets[0].initial_position_m == pytest.approx((3000.0, 17000.0, 0.0))
    t1 = m.truth[0] if m.truth else None
    assert t1 is not None
    assert t1.speeds_mps[1] == pytest.approx(40.0)  # 144 km/h
    assert m.origin.lat_deg == pytest.approx(47.397742)
    h = m.hard_threats[0]
    assert h.semi_axes_m[2] == pytest.approx(1500.0) and h.yaw_rad == pytest.approx(
        math.radians(23)
    )
    s = m.soft_threats[1]  # sigma 1.5 km, no rotation
    assert np.allclose(s.covariance_m2, np.diag([1500.0**2, 1500.0**2]))
    s6 = m.soft_threats[5]  # given as covariance_km2
    assert np.allclose(s6.covariance_m2, np.array([[1.96, 0.3], [0.3, 1.96]]) * 1e6)


def test_paper5_is_paper4_plus_one() -> None:
    m4 = load_mission(PAPER4)
    m5 = load_mission(MISSIONS / "paper-5uav.yaml")
    assert m5.uavs[:4] == m4.uavs
    assert m5.uavs[4].position_m == pytest.approx((0.0, 11000.0, 1500.0))
    assert m5.hard_threats == m4.hard_threats


def test_defaults_merge_and_override() -> None:
    m = load_mission(MISSIONS / "large-12uav.yaml")
    first, last = m.uavs[0], m.uavs[-1]
    assert first.sigma_az_rad == pytest.approx(math.radians(1.0))
    assert last.sigma_az_rad == pytest.approx(math.radians(2.0))  # overridden
    assert last.r0_m == pytest.approx(70000.0)  # sibling key inherited from defaults
    assert last.speed_max_mps == pytest.approx(200 / 3.6)
    assert last.speed_min_mps == pytest.approx(20.0)  # sibling key inherited
    assert m.params.alpha == 0.9 and m.params.eps_m == 1.0  # unlisted -> paper default


def test_optional_sections_default(tmp_path: Path) -> None:
    raw = _raw()
    for k in ("algorithm", "timing", "name", "truth"):
        raw.pop(k)
    p = tmp_path / "minimal.yaml"
    p.write_text(yaml.safe_dump(raw))
    m = load_mission(p)
    assert m.name == "minimal" and m.params.dt_s == 3.0 and m.params.alpha == 1.0
    with pytest.raises(MissionError, match=r"minimal\.yaml: truth: missing"):
        load_mission(p, include_truth=True)


def test_heading_is_paper_psi(tmp_path: Path) -> None:
    raw = _raw()
    raw["fleet"]["uavs"][0]["heading_deg"] = 90.0
    p = tmp_path / "h.yaml"
    p.write_text(yaml.safe_dump(raw))
    m = load_mission(p)
    assert m.uavs[0].heading_rad == pytest.approx(math.pi / 2)  # north, CCW from east
    assert m.uavs[1].heading_rad == 0.0


# ---- broken variants ----------------------------------------------------------------------------

Edit = Any


def _set(path: tuple[Any, ...], value: Any) -> Edit:
    def edit(d: dict[str, Any]) -> None:
        for k in path[:-1]:
            d = d[k]
        d[path[-1]] = value

    return edit


def _del(path: tuple[Any, ...]) -> Edit:
    def edit(d: dict[str, Any]) -> None:
        for k in path[:-1]:
            d = d[k]
        del d[path[-1]]

    return edit


def _dup_uav_sysid(d: dict[str, Any]) -> None:
    d["fleet"]["uavs"][3]["sysid"] = 1


def _dup_target(d: dict[str, Any]) -> None:
    d["targets"][1]["name"] = "target1"


def _too_few_uavs(d: dict[str, Any]) -> None:
    d["fleet"]["uavs"] = d["fleet"]["uavs"][:3]


def _uav_in_hill(d: dict[str, Any]) -> None:
    d["fleet"]["uavs"][1]["position_km"] = [6.5, 18.5, 0.5]


def _bad_truth_name(d: dict[str, Any]) -> None:
    d["truth"][1]["name"] = "target9"


def _speed_min_above_max(d: dict[str, Any]) -> None:
    d["fleet"]["uavs"][2]["speed"] = {"min_kmh": 200.0}


BROKEN: list[tuple[str, Edit, str]] = [
    (
        "speed_min_above_max",
        _speed_min_above_max,
        "fleet.uavs[2].speed.min_kmh: 200 is above max_kmh 180",
    ),
    (
        "start_speed_outside",
        _set(("fleet", "uavs", 0, "speed_kmh"), 200.0),
        "fleet.uavs[0].speed_kmh: 200 is outside",
    ),
    (
        "bool_is_not_number",
        _set(("timing", "dt_s"), True),
        "timing.dt_s: is boolean true, expected a number",
    ),
    ("string_number", _set(("algorithm", "rho_km"), "2 km"), "algorithm.rho_km: is string"),
    ("nan", _set(("algorithm", "standoff_km"), float("nan")), "algorithm.standoff_km: is nan"),
    ("inf", _set(("origin", "alt_m"), float("inf")), "origin.alt_m: is inf"),
    ("missing_origin_lat", _del(("origin", "lat_deg")), "origin.lat_deg: missing"),
    ("missing_fleet", _del(("fleet",)), ": fleet: missing"),
    (
        "unknown_key_typo",
        _set(("algorithm", "standof_km"), 0.5),
        "algorithm.standof_km: unknown key (did you mean 'standoff_km'?)",
    ),
    ("unknown_top_key", _set(("targetz",), []), "targetz: unknown key (did you mean 'targets'?)"),
    (
        "unknown_truth_key",
        _set(("truth", 0, "lop"), True),
        "truth[0].lop: unknown key (did you mean 'loop'?)",
    ),
    (
        "negative_sigma",
        _set(("fleet", "defaults", "sensor", "sigma_az_deg"), -1.0),
        "fleet.defaults.sensor.sigma_az_deg: -1 is below 0",
    ),
    (
        "zero_r0",
        _set(("fleet", "uavs", 1, "sensor"), {"r0_km": 0}),
        "fleet.uavs[1].sensor.r0_km: 0 is not above 0",
    ),
    ("zero_dt", _set(("timing", "dt_s"), 0), "timing.dt_s: 0 is not above 0"),
    (
        "negative_duration",
        _set(("timing", "duration_s"), -5),
        "timing.duration_s: -5 is not above 0",
    ),
    (
        "accel_min_positive",
        _set(("fleet", "defaults", "accel", "min_mps2"), 1.0),
        "fleet.defaults.accel.min_mps2: 1 is not negative",
    ),
    (
        "accel_max_zero",
        _set(("fleet", "defaults", "accel", "max_mps2"), 0.0),
        "fleet.defaults.accel.max_mps2: 0 is not positive",
    ),
    (
        "turn_min_zero",
        _set(("fleet", "defaults", "turn_rate", "min_degps"), 0.0),
        "fleet.defaults.turn_rate.min_degps: 0 is not negative",
    ),
    (
        "turn_max_negative",
        _set(("fleet", "defaults", "turn_rate", "max_degps"), -5.0),
        "fleet.defaults.turn_rate.max_degps: -5 is not positive",
    ),
    (
        "cov_not_pd",
        _set(("soft_threats", 5, "covariance_km2"), [[1.0, 2.0], [2.0, 1.0]]),
        "soft_threats[5].covariance_km2: is not positive definite",
    ),
    (
        "cov_not_symmetric",
        _set(("soft_threats", 5, "covariance_km2"), [[1.0, 0.2], [0.1, 1.0]]),
        "soft_threats[5].covariance_km2[0][1]",
    ),
    (
        "cov_and_sigma",
        _set(("soft_threats", 5, "sigma_km"), [1.0, 1.0]),
        "soft_threats[5].sigma_km: both",
    ),
    (
        "soft_sigma_zero",
        _set(("soft_threats", 0, "sigma_km"), [0.0, 1.0]),
        "soft_threats[0].sigma_km[0]: 0 is not positive",
    ),
    (
        "semi_axis_zero",
        _set(("hard_threats", 2, "semi_axes_km"), [1.0, 0.0, 1.0]),
        "hard_threats[2].semi_axes_km[1]: 0 is not positive",
    ),
    (
        "semi_axes_short",
        _set(("hard_threats", 2, "semi_axes_km"), [1.0, 1.0]),
        "hard_threats[2].semi_axes_km: has 2 numbers, expected 3",
    ),
    ("alpha_zero", _set(("algorithm", "alpha"), 0.0), "algorithm.alpha: 0 is outside (0, 1]"),
    (
        "alpha_above_one",
        _set(("algorithm", "alpha"), 1.2),
        "algorithm.alpha: 1.2 is outside (0, 1]",
    ),
    ("coverage_zero", _set(("algorithm", "coverage_k"), 0), "algorithm.coverage_k: 0 is below 1"),
    (
        "coverage_float",
        _set(("algorithm", "coverage_k"), 2.5),
        "algorithm.coverage_k: is 2.5, expected an integer",
    ),
    (
        "max_pairs_bool",
        _set(("algorithm", "max_pairs"), False),
        "algorithm.max_pairs: is boolean false, expected an integer",
    ),
    ("dup_sysid", _dup_uav_sysid, "fleet.uavs[3].sysid: duplicate sysid 1"),
    ("dup_target_name", _dup_target, "targets[1].name: duplicate target name 'target1'"),
    ("sysid_zero", _set(("fleet", "uavs", 0, "sysid"), 0), "fleet.uavs[0].sysid: 0 is below 1"),
    (
        "sysid_256",
        _set(("fleet", "uavs", 0, "sysid"), 256),
        "fleet.uavs[0].sysid: 256 is above 254",
    ),
    ("too_few_uavs", _too_few_uavs, "fleet.uavs: 3 UAVs cannot cover 2 targets with coverage_k 2"),
    (
        "coverage_3",
        _set(("algorithm", "coverage_k"), 3),
        "fleet.uavs: 4 UAVs cannot cover 2 targets with coverage_k 3",
    ),
    ("truth_name", _bad_truth_name, "truth[1].name: 'target9' is not a target"),
    (
        "profile_not_from_0",
        _set(("truth", 0, "speed_profile"), [[5, 10], [100, 20]]),
        "truth[0].speed_profile[0][0]: first time is 5, expected 0",
    ),
    (
        "profile_not_increasing",
        _set(("truth", 1, "speed_profile"), [[0, 10], [100, 20], [100, 30]]),
        "truth[1].speed_profile[2][0]: time 100 is not after 100",
    ),
    (
        "one_waypoint",
        _set(("truth", 0, "waypoints_km"), [[3.0, 17.0]]),
        "truth[0].waypoints_km: has 1 waypoints, expected at least 2",
    ),
    (
        "uav_in_hill",
        _uav_in_hill,
        "fleet.uavs[1].position_km: [6.5, 18.5, 0.5] km is inside hard threat 'hill-west'",
    ),
    (
        "position_2d",
        _set(("fleet", "uavs", 0, "position_km"), [0.0, 6.0]),
        "fleet.uavs[0].position_km: has 2 numbers, expected 3",
    ),
    (
        "uav_underground",
        _set(("fleet", "uavs", 0, "position_km"), [0.0, 6.0, 0.0]),
        "fleet.uavs[0].position_km[2]",
    ),
    ("lat_out_of_range", _set(("origin", "lat_deg"), 95.0), "origin.lat_deg: 95 is above 90"),
    (
        "uavs_not_list",
        _set(("fleet", "uavs"), {"a": 1}),
        "fleet.uavs: is a mapping, expected a list of UAVs",
    ),
    (
        "loop_not_bool",
        _set(("truth", 0, "loop"), "yes please"),
        "truth[0].loop: is string 'yes please', expected true or false",
    ),
    (
        "missing_speed_everywhere",
        _del(("fleet", "defaults", "speed_kmh")),
        "fleet.uavs[0].speed_kmh: missing, expected it in the UAV or in fleet.defaults",
    ),
]


def _write(tmp_path: Path, edit: Edit) -> Path:
    raw = copy.deepcopy(_raw())
    edit(raw)
    p = tmp_path / "broken.yaml"
    p.write_text(yaml.safe_dump(raw, sort_keys=False))
    return p


@pytest.mark.parametrize(("case", "edit", "expect"), BROKEN, ids=[b[0] for b in BROKEN])
def test_broken_variant(
    case: str, edit: Edit, expect: str, tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    p = _write(tmp_path, edit)
    with pytest.raises(MissionError) as info:
        load_mission(p, include_truth=True)
    msg = str(info.value)
    assert msg.startswith(f"{p}: "), msg
    assert expect in msg, msg
    assert "expected" in msg, msg
    assert cli.main(["check", str(p)]) == 2
    out, err = capsys.readouterr()
    assert out == ""
    assert expect in err and "Traceback" not in err
    assert err.strip() == msg


def test_yaml_syntax_error_has_line(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    p = tmp_path / "syntax.yaml"
    p.write_text("name: x\norigin: {lat_deg: 1, lon_deg: 2\nfleet: []\n")
    assert cli.main(["check", str(p)]) == 2
    err = capsys.readouterr().err
    assert re.match(rf"{re.escape(str(p))}: line \d+ column \d+: YAML syntax error", err), err
    assert "Traceback" not in err


def test_duplicate_yaml_key(tmp_path: Path) -> None:
    p = tmp_path / "dup.yaml"
    p.write_text(PAPER4.read_text() + "\ntiming: {dt_s: 1.0}\n")
    with pytest.raises(
        MissionError, match=r"line \d+ column 1: YAML syntax error: duplicate key 'timing'"
    ):
        load_mission(p)


def test_missing_file_and_empty_file(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    missing = tmp_path / "nope.yaml"
    assert cli.main(["check", str(missing)]) == 2
    assert f"{missing}: (file): no such file" in capsys.readouterr().err
    empty = tmp_path / "empty.yaml"
    empty.write_text("")
    with pytest.raises(MissionError, match="the file is empty"):
        load_mission(empty)
    with pytest.raises(MissionError, match="is a directory"):
        load_mission(tmp_path)


def test_check_ok_output(capsys: pytest.CaptureFixture[str]) -> None:
    files = [str(p) for p in SHIPPED]
    assert cli.main(["check", *files]) == 0
    out = capsys.readouterr().out.splitlines()
    assert f"{PAPER4}: ok (4 uavs, 2 targets, 7 hard, 7 soft threats, 1300 s)" in out
    assert len(out) == len(files)


def test_check_mixed_good_and_bad(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    bad = _write(tmp_path, _set(("timing", "dt_s"), -1))
    assert cli.main(["check", str(PAPER4), str(bad)]) == 2
    cap = capsys.readouterr()
    assert "ok (4 uavs" in cap.out and "timing.dt_s" in cap.err


def test_registry_refuses_an_absent_module(monkeypatch: pytest.MonkeyPatch) -> None:
    """A listed subcommand whose module is missing is a broken install, not something to hide."""
    monkeypatch.setattr(cli, "SUBCOMMANDS", [*cli.SUBCOMMANDS, "gcs.tools.not_written_yet"])
    with pytest.raises(ModuleNotFoundError, match="gcs.tools.not_written_yet"):
        cli.build_parser()


@pytest.mark.parametrize(
    ("main", "prog"), [(cli.main, "standoff-gcs"), (sim_cli.main, "standoff-sim")]
)
def test_version(main: Any, prog: str, capsys: pytest.CaptureFixture[str]) -> None:
    with pytest.raises(SystemExit) as exc:
        main(["--version"])
    assert exc.value.code == 0
    assert capsys.readouterr().out.strip() == f"{prog} {metadata.version('standoff')}"


# ---- fuzz ---------------------------------------------------------------------------------------

_BASE = _raw()


def _leaf_paths(node: Any, prefix: tuple[Any, ...] = ()) -> list[tuple[Any, ...]]:
    out = [prefix] if prefix else []
    if isinstance(node, dict):
        for k, v in node.items():
            out += _leaf_paths(v, (*prefix, k))
    elif isinstance(node, list):
        for i, v in enumerate(node):
            out += _leaf_paths(v, (*prefix, i))
    return out


_PATHS = _leaf_paths(_BASE)
_JUNK = st.one_of(
    st.none(),
    st.booleans(),
    st.integers(min_value=-(10**30), max_value=10**30),
    st.floats(allow_nan=True, allow_infinity=True),
    st.text(max_size=5),
    st.lists(st.floats(allow_nan=True), max_size=4),
    st.dictionaries(st.text(max_size=4), st.integers(), max_size=2),
    st.just([[1.0, 2.0], [3.0]]),
    st.just(float("nan")),
)


@st.composite
def _mutations(draw: st.DrawFn) -> dict[str, Any]:
    d = copy.deepcopy(_BASE)
    for _ in range(draw(st.integers(1, 3))):
        path = draw(st.sampled_from(_PATHS))
        parent: Any = d
        try:
            for k in path[:-1]:
                parent = parent[k]
            kind = draw(st.sampled_from(["replace", "delete", "extra"]))
            if kind == "replace":
                parent[path[-1]] = draw(_JUNK)
            elif kind == "delete":
                del parent[path[-1]]
            elif isinstance(parent, dict):
                parent[draw(st.text(min_size=1, max_size=8))] = draw(_JUNK)
            else:
                parent.append(draw(_JUNK))
        except (KeyError, IndexError, TypeError, AttributeError):
            continue  # an earlier mutation removed this path
    return d


@settings(max_examples=300, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(_mutations(), st.booleans())
def test_fuzz_only_mission_errors(data: dict[str, Any], include_truth: bool) -> None:
    try:
        parse_mission(data, file="fuzz.yaml", include_truth=include_truth)
    except MissionError as exc:
        assert str(exc).startswith("fuzz.yaml: ")
