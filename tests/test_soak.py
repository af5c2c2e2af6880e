"""The soak (bench/soak.py) as a test: one hour of mission time with 20 % loss each way, uav2
silent 600-900 s and hostile injections; no hard-threat incursion, flat memory, every injected
input counted. Slow (about 8 minutes): ``pytest -m slow tests/test_soak.py``."""

from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parent.parent


@pytest.mark.slow
def test_soak_one_hour(tmp_path: Path) -> None:
    out = tmp_path / "soak"
    proc = subprocess.run(
        [sys.executable, str(ROOT / "bench" / "soak.py"), "--out", str(out)],
        capture_output=True,
        text=True,
        timeout=2400,
    )
    report = json.loads((out / "soak.json").read_text())
    assert proc.returncode == 0, proc.stdout[-3000:] + proc.stderr[-3000:]
    assert report["hard_incursions"] == 0
    assert report["last_step_s"] == pytest.approx(3600.0)
    assert report["rejections_not_matching_injection"] == {}
    assert report["events"].get("lost") == 1 and report["events"].get("rejoined") == 1
    for name in ("daemon", "sim"):
        assert report["rss"][name]["second_half_growth_mb"] <= 20.0
