"""``standoff-gcs check`` on separation: warn where UAVs share an altitude band, refuse where
the altitudes allow neither vertical nor horizontal separation."""

from __future__ import annotations

from dataclasses import replace
from pathlib import Path

import pytest

from gcs.cli import main
from gcs.separation import ring_capacity, separation_findings
from gcs.tools.scenarios import write_mission_yaml
from tests.test_guidance_stage import small_mission


def test_ring_capacity() -> None:
    # chord 2 R sin(pi / K) >= 150 m on R = 500 m: K <= pi / asin(0.15) = 20.8
    assert ring_capacity(500.0, 150.0) == 20
    assert ring_capacity(500.0, 1000.0) == 1
    assert ring_capacity(500.0, 707.2) == 3  # pi/2 spacing needs 707.1 m


def test_distinct_altitudes_are_clean(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    m = small_mission("ring", [(0.0, 0.0, 500.0), (0.0, 900.0, 750.0)], [(3000.0, 0.0)])
    assert separation_findings(m).warnings == ()
    path = write_mission_yaml(m, tmp_path / "ok.yaml")
    assert main(["check", str(path)]) == 0
    assert "warning" not in capsys.readouterr().err


def test_shared_band_warns_and_overfull_band_refuses(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    m = small_mission("ring", [(0.0, 0.0, 500.0), (0.0, 900.0, 550.0)], [(3000.0, 0.0)])
    path = write_mission_yaml(m, tmp_path / "band.yaml")
    assert main(["check", str(path)]) == 0
    err = capsys.readouterr().err
    assert "warning: fleet.uavs: u0 and u1 hold altitudes 50 m apart" in err
    # the paper's guidance keeps no horizontal separation: said too
    paper = write_mission_yaml(
        replace(m, params=replace(m.params, guidance="paper")), tmp_path / "p.yaml"
    )
    assert main(["check", str(paper)]) == 0
    assert "nothing keeps them apart horizontally" in capsys.readouterr().err
    # a 1000 m separation on a 500 m ring: one UAV per ring, two in one band -> refused
    wide = replace(m, params=replace(m.params, horizontal_separation_m=1000.0))
    assert separation_findings(wide).errors
    path = write_mission_yaml(wide, tmp_path / "wide.yaml")
    assert main(["check", str(path)]) == 2
    assert "standoff ring(s) hold at most 1 UAVs" in capsys.readouterr().err
