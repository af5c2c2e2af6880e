"""docs/mission-file.md against the loader (gcs/mission_file.py), so the reference cannot drift.

The set of keys the loader accepts is not copied from anywhere: it is *probed*. An unknown key
in any mapping makes the loader list the keys it expects there ("expected one of: ..."), so
the test puts a bogus key into every mapping of a valid mission, collects those lists and
recurses into every key whose value is a mapping. That set must equal the keys documented in
the tables of docs/mission-file.md. The ``algorithm`` rows' default and limits, and the UAV
defaults, are rendered from the loader's own tables (``_ALGO``, ``AlgorithmParams``,
``_UAV_FLAT_DEFAULTS``); "required"/optional claims are checked by deleting keys; units are
checked against the key-name suffixes the loader converts by.

``python tests/test_docs.py`` prints the ``algorithm`` table as the loader would have it (the
"Meaning" column taken from the current document), to paste after changing the loader.
"""

from __future__ import annotations

import copy
import io
import re
from contextlib import redirect_stdout
from pathlib import Path
from typing import Any

import pytest
import yaml

from gcs.mission import AlgorithmParams
from gcs.mission_file import (
    _ALGO,
    _ALGO_RANGE,
    _UAV_FLAT_DEFAULTS,
    GUIDANCE_CHOICES,
    MissionError,
    parse_mission,
)

ROOT = Path(__file__).resolve().parent.parent
DOC = ROOT / "docs" / "mission-file.md"
SAMPLE = ROOT / "missions" / "paper-4uav.yaml"
BOGUS = "zz_not_a_key"
UAV_OWN = ("name", "sysid", "position_km")  # the keys fleet.defaults may not give

Path_ = list[str | int]


# ---- the document ------------------------------------------------------------------------------


def doc_rows() -> dict[str, dict[str, str]]:
    """Key -> {unit, default, limits, meaning} of every table row whose first cell is a key."""
    rows: dict[str, dict[str, str]] = {}
    for line in DOC.read_text(encoding="utf-8").splitlines():
        m = re.match(r"^\|\s*`([^`]+)`\s*\|(.*)\|\s*$", line)
        if not m:
            continue
        cells = [c.strip() for c in m.group(2).split("|")]
        assert len(cells) == 4, f"row of {len(cells) + 1} cells: {line}"
        key = m.group(1)
        assert key not in rows, f"{key} documented twice"
        rows[key] = dict(zip(("unit", "default", "limits", "meaning"), cells, strict=True))
    return rows


# ---- the loader, probed -------------------------------------------------------------------------


def _sample() -> dict[str, Any]:
    data = yaml.safe_load(SAMPLE.read_text(encoding="utf-8"))
    assert isinstance(data, dict)
    return data


def _node(doc: Any, path: Path_) -> Any:
    for p in path:
        doc = doc[p]
    return doc


def _norm(path: Path_) -> str:
    out = ""
    for p in path:
        out += "[]" if isinstance(p, int) else ("." if out else "") + str(p)
    return out


def _load(doc: Any, include_truth: bool = True) -> None:
    parse_mission(doc, file="probe.yaml", include_truth=include_truth)


def _accepted_here(doc: dict[str, Any], path: Path_) -> list[str]:
    probe = copy.deepcopy(doc)
    _node(probe, path)[BOGUS] = 1
    try:
        _load(probe)
    except MissionError as exc:
        assert exc.key.endswith(BOGUS) and "expected one of: " in exc.problem, (path, str(exc))
        return exc.problem.split("expected one of: ", 1)[1].split(", ")
    raise AssertionError(f"{_norm(path)}: the loader accepted an unknown key")


def _is_mapping_key(doc: dict[str, Any], path: Path_, key: str) -> bool:
    """Does the loader treat ``key`` at ``path`` as a mapping of keys it checks?"""
    probe = copy.deepcopy(doc)
    _node(probe, path)[key] = {BOGUS: 1}
    try:
        _load(probe)
    except MissionError as exc:
        return exc.key.endswith(f"{key}.{BOGUS}")
    return False


def loader_keys() -> set[str]:
    keys: set[str] = set()

    def walk(doc: dict[str, Any], path: Path_) -> None:
        here = _node(doc, path)
        for key in _accepted_here(doc, path):
            sub = [*path, key]
            keys.add(_norm(sub))
            value = here.get(key)
            if isinstance(value, dict):
                walk(doc, sub)
            elif isinstance(value, list) and value and isinstance(value[0], dict):
                walk(doc, [*sub, 0])
            elif not isinstance(value, list) and _is_mapping_key(doc, path, key):
                grown = copy.deepcopy(doc)
                _node(grown, path)[key] = {}
                walk(grown, sub)

    walk(_sample(), [])
    return keys


@pytest.fixture(scope="module")
def probed() -> set[str]:
    return loader_keys()


@pytest.fixture(scope="module")
def rows() -> dict[str, dict[str, str]]:
    return doc_rows()


# ---- tests --------------------------------------------------------------------------------------


def test_the_sample_mission_has_every_section() -> None:
    data = _sample()
    for section in ("timing", "algorithm", "truth", "hard_threats", "soft_threats"):
        assert data.get(section), f"{SAMPLE.name} lacks {section}: the probe would not reach it"
    assert data["fleet"].get("defaults")


def test_fleet_defaults_take_every_uav_key_but_name_sysid_position(probed: set[str]) -> None:
    uav = {k.removeprefix("fleet.uavs[].") for k in probed if k.startswith("fleet.uavs[].")}
    dflt = {k.removeprefix("fleet.defaults.") for k in probed if k.startswith("fleet.defaults.")}
    assert dflt == uav - set(UAV_OWN), "docs/mission-file.md's fleet.defaults row says so"


def test_every_key_the_loader_accepts_is_documented_and_vice_versa(
    probed: set[str], rows: dict[str, dict[str, str]]
) -> None:
    accepted = {k for k in probed if not k.startswith("fleet.defaults.")}
    documented = set(rows)
    missing = sorted(accepted - documented)
    extra = sorted(documented - accepted)
    assert not missing, f"accepted by the loader but not in {DOC.name}: {missing}"
    assert not extra, f"in {DOC.name} but refused by the loader: {extra}"


_SUFFIX_UNITS = (
    ("_km2", "km²"),
    ("_kmh", "km/h"),
    ("_km", "km"),
    ("_mps2", "m/s²"),
    ("_mps", "m/s"),
    ("_m", "m"),
    ("_degps", "deg/s"),
    ("_deg", "deg"),
    ("_per_s", "1/s"),
    ("_s", "s"),
)


def test_units_follow_the_key_names(rows: dict[str, dict[str, str]]) -> None:
    for key, row in rows.items():
        leaf = key.rsplit(".", 1)[-1].removesuffix("[]")
        want = next((unit for suffix, unit in _SUFFIX_UNITS if leaf.endswith(suffix)), None)
        if want is None:
            if leaf == "speed_profile":
                continue
            want = "—"
        assert row["unit"] == want, f"{key}: unit {row['unit']!r}, expected {want!r}"


def _fmt(x: float | int | None) -> str:
    if x is None:
        return "null"
    return f"{float(f'{x:.12g}'):g}"


def algorithm_row(key: str) -> tuple[str, str, str]:
    """(unit, default, limits) of ``algorithm.<key>`` as the loader's tables give them."""
    field, scale, kind, bound = _ALGO[key]
    default = getattr(AlgorithmParams, field)
    if kind == "choice":  # a name out of GUIDANCE_CHOICES
        return "—", str(default), " or ".join(f"`{c}`" for c in GUIDANCE_CHOICES)
    shown = _fmt(None if default is None else default / scale)
    if kind == "bool":
        shown = str(default).lower()
    limits = {
        "gt": f"> {_fmt(bound)}",
        "ge": f">= {_fmt(bound)}",
        "int": f"integer >= {_fmt(bound)}",
        "int_or_null": f"integer >= {_fmt(bound)}, or null",
        "alpha": "0 < alpha <= 1",
        "bool": "true or false",
        "any": "any",
    }[kind]
    lo, hi = _ALGO_RANGE.get(key, (None, None))
    if kind == "any" and lo is not None:
        limits = f"{_fmt(lo)} ..= {_fmt(hi)}"
    elif hi is not None:
        limits = limits.replace(", or null", f", <= {_fmt(hi)}, or null")
        limits = limits if limits.endswith("or null") else f"{limits}, <= {_fmt(hi)}"
    unit = next((u for suffix, u in _SUFFIX_UNITS if key.endswith(suffix)), "—")
    return unit, shown, limits


def test_algorithm_defaults_and_limits_match_the_loader(rows: dict[str, dict[str, str]]) -> None:
    for key in _ALGO:
        row = rows[f"algorithm.{key}"]
        assert (row["unit"], row["default"], row["limits"]) == algorithm_row(key), key


def test_timing_defaults_match_the_loader(rows: dict[str, dict[str, str]]) -> None:
    assert rows["timing.dt_s"]["default"] == _fmt(AlgorithmParams.dt_s)
    assert rows["timing.duration_s"]["default"] == _fmt(AlgorithmParams.duration_s)


def test_uav_defaults_match_the_loader(rows: dict[str, dict[str, str]]) -> None:
    for key, default in _UAV_FLAT_DEFAULTS.items():
        want = "UAV or defaults" if default is None else _fmt(default)
        assert rows[f"fleet.uavs[].{key}"]["default"] == want, key


def _delete(doc: dict[str, Any], key: str) -> tuple[dict[str, Any], bool]:
    """Remove a documented key (in the first item of each list) from a copy; False if absent."""
    out = copy.deepcopy(doc)
    path: Path_ = []
    for part in key.split("."):
        path.append(part.removesuffix("[]"))
        if part.endswith("[]"):
            path.append(0)
    if path[-1] == 0:
        path.pop()  # `targets[]`-style keys name the list itself
    try:
        parent = _node(out, path[:-1])
    except (KeyError, IndexError, TypeError):
        return out, False
    if not isinstance(parent, dict) or path[-1] not in parent:
        return out, False
    del parent[path[-1]]
    return out, True


def test_required_and_optional_claims_hold(rows: dict[str, dict[str, str]]) -> None:
    sample = _sample()
    for key, row in rows.items():
        default = row["default"]
        if default == "one of the two" or key == "fleet.defaults":
            continue  # (the minimal example has no fleet.defaults: see the test below)
        if default == "UAV or defaults":
            doc, present = _delete(sample, key.replace("fleet.uavs[].", "fleet.defaults.", 1))
            assert present, f"{SAMPLE.name} has no fleet.defaults value for {key}"
            with pytest.raises(MissionError, match="missing"):
                _load(doc)
            continue
        doc, present = _delete(sample, key)
        if default == "required":
            assert present, f"{SAMPLE.name} lacks required {key}"
            with pytest.raises(MissionError, match="missing") as err:
                _load(doc)
            assert re.sub(r"\[\d+\]", "[]", err.value.key) == key, str(err.value)
        else:
            if key.startswith("fleet.uavs[]."):  # the sample gives these in fleet.defaults
                doc, _ = _delete(doc, key.replace("fleet.uavs[].", "fleet.defaults.", 1))
            try:
                _load(doc, include_truth=key != "truth")  # truth is optional to the GCS only
            except MissionError as exc:
                pytest.fail(f"{key} is documented as optional but leaving it out fails: {exc}")


def test_the_minimal_example_loads() -> None:
    text = DOC.read_text(encoding="utf-8")
    blocks = re.findall(r"```yaml\n(.*?)```", text, flags=re.S)
    assert blocks, "no yaml example in the document"
    for block in blocks:
        mission = parse_mission(yaml.safe_load(block), include_truth=True)
        assert mission.n_uavs >= 1


def test_the_shown_check_output_and_error_are_real(tmp_path: Path) -> None:
    from gcs.cli import main

    text = DOC.read_text(encoding="utf-8")
    rel = SAMPLE.relative_to(ROOT)
    out = io.StringIO()
    with redirect_stdout(out):
        assert main(["check", str(SAMPLE)]) == 0
    line = out.getvalue().strip().replace(str(SAMPLE), str(rel))
    assert line in text, f"the document shows another check output than: {line}"
    data = _sample()
    data["fleet"]["uavs"][2]["sysid"] = data["fleet"]["uavs"][0]["sysid"]
    with pytest.raises(MissionError) as err:
        parse_mission(data, file="m.yaml")
    assert f"`{err.value}`" in text, f"the document's example error is not: {err.value}"


if __name__ == "__main__":
    meanings = doc_rows()
    print("| Key | Unit | Default | Limits | Meaning |")
    print("| --- | --- | --- | --- | --- |")
    for key in _ALGO:
        unit, default, limits = algorithm_row(key)
        meaning = meanings.get(f"algorithm.{key}", {}).get("meaning", "TODO")
        print(f"| `algorithm.{key}` | {unit} | {default} | {limits} | {meaning} |")


# ---- the method lives in the repository ---------------------------------------------------------


def test_code_cites_the_method_in_the_repo_not_outside() -> None:
    """Docstrings and comments cite docs/method.md; no source cites a file outside the repo."""
    method = ROOT / "docs" / "method.md"
    assert method.is_file()
    sources = [
        p
        for d in ("gcs", "sim_vehicles", "tests", "missions", "bench")
        for p in (ROOT / d).rglob("*")
        if p.suffix in {".py", ".yaml"} and p.name != Path(__file__).name
    ]
    outside = [str(p.relative_to(ROOT)) for p in sources if "ALGORITHM.md" in p.read_text("utf-8")]
    assert outside == []
    citing = {p.name for p in sources if "docs/method.md" in p.read_text("utf-8")}
    for stage in ("anlse.py", "tracker.py", "case_guidance.py", "dummy_targets.py"):
        assert stage in citing, stage


def test_the_method_names_every_pipeline_stage_module() -> None:
    text = (ROOT / "docs" / "method.md").read_text("utf-8")
    stages = sorted(
        p.name
        for p in (ROOT / "gcs" / "pipeline").glob("*.py")
        if p.name not in {"__init__.py", "bearings.py"}
    )
    missing = [s for s in stages if f"`{s}`" not in text]
    assert missing == []
