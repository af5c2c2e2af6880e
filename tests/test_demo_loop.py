"""The closed loop over real UDP on loopback: daemon and emulator in separate processes.

The demo's metrics (truth log + daemon log) must match the offline evaluation
(:func:`gcs.tools.closed_loop.run_closed_loop`, same mission, seed and noise) within 10%: same
pipeline, a faithful link. paper-4uav, sigma 1 deg, alpha 0.8.
"""

from __future__ import annotations

import json
import math
from pathlib import Path
from typing import Any

import pytest

from gcs.cli import main
from gcs.link import open_tlog
from gcs.metrics import RunLog, run_metrics
from gcs.mission_file import load_mission
from gcs.tools.closed_loop import run_closed_loop, with_alpha
from gcs.tools.demo import run_demo

ROOT = Path(__file__).resolve().parent.parent
MISSION = ROOT / "missions" / "paper-4uav.yaml"
SEED, NOISE_DEG, ALPHA = 1, 1.0, 0.8


def _offline(n_steps: int, seed: int = SEED) -> dict[str, Any]:
    m = with_alpha(load_mission(MISSION, include_truth=True), ALPHA)
    log, _ = run_closed_loop(m, seed=seed, noise_sigma_rad=math.radians(NOISE_DEG), steps=n_steps)
    return run_metrics(log)


def _close(a: float, b: float, rel: float = 0.10) -> bool:
    return abs(a - b) <= rel * abs(b)


def test_demo_cli_short_run_matches_offline(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    out = tmp_path / "demo"
    rc = main(
        [
            "demo",
            "--mission",
            str(MISSION),
            "--out",
            str(out),
            "--duration",
            "150",
            "--speedup",
            "50",
            "--seed",
            str(SEED),
            "--noise-deg",
            str(NOISE_DEG),
            "--alpha",
            str(ALPHA),
            "--no-progress",
        ]
    )
    printed = capsys.readouterr().out
    assert rc == 0
    assert "asd_m" in printed and "pttr" in printed
    for name in ("metrics.json", "trajectories.png", "flight.tlog"):
        assert (out / name).stat().st_size > 0, name
    row = json.loads((out / "metrics.json").read_text())
    for key in (
        "noise_deg",
        "alpha",
        "runs",
        "armse_m",
        "asd_m",
        "aasd_rad",
        "pttr",
        "hard_threat_incursions",
        "steps_above_gth",
        "min_separation_m",
        "crb_m",
    ):
        assert key in row, key
    assert row["alpha"] == ALPHA and row["noise_deg"] == NOISE_DEG
    log = RunLog.load(out / "runlog.npz")
    assert log.n_steps == 51
    assert (log.assignment >= 0).all()  # the daemon ran every step
    off = _offline(log.n_steps)
    assert _close(row["asd_m"], off["asd_m"]), (row["asd_m"], off["asd_m"])
    assert _close(row["pttr"], off["pttr"]), (row["pttr"], off["pttr"])
    # the tlog holds what went in and out
    conn = open_tlog(out / "flight.tlog")
    seen = set()
    while (m := conn.recv_match(blocking=False)) is not None:
        seen.add(m.get_type())
    conn.close()
    assert {
        "BEARING_REPORT",
        "COMMAND_INT",
        "COMMAND_ACK",
        "GLOBAL_POSITION_INT",
        "HEARTBEAT",
    } <= seen


@pytest.mark.slow
@pytest.mark.parametrize("lockstep", [True, False], ids=["lockstep", "free-run"])
def test_full_mission_demo_within_10_percent_of_offline(tmp_path: Path, lockstep: bool) -> None:
    summary = run_demo(
        str(MISSION),
        tmp_path / "demo",
        # free-running, the daemon must keep up with the emulator's clock: 20x leaves a loaded
        # 2-core machine 150 ms of wall time per 3 s step (at 50x, 60 ms was missed under load)
        speedup=50.0 if lockstep else 20.0,
        seed=SEED,
        noise_deg=NOISE_DEG,
        alpha=ALPHA,
        lockstep=lockstep,
        show_progress=False,
    )
    row = summary["metrics"]
    assert summary["steps_truth"] == 434
    if lockstep:  # the daemon steps with the world: the same run as offline, to within 10%
        off = _offline(summary["steps_truth"])
        assert _close(row["asd_m"], off["asd_m"]), (row["asd_m"], off["asd_m"])
        assert _close(row["pttr"], off["pttr"]), (row["pttr"], off["pttr"])
        return
    # Free-running, wall-clock jitter decides which telemetry sample each step sees, so the run
    # is another realisation of the same mission rather than the offline run itself: it must lie
    # within the spread of offline runs over seeds (with 10% beyond), not at one seed's value.
    spread = [_offline(summary["steps_truth"], seed) for seed in range(1, 6)]
    asd = [m["asd_m"] for m in spread]
    pttr = [m["pttr"] for m in spread]
    assert row["asd_m"] <= 1.1 * max(asd), (row["asd_m"], asd)
    assert row["pttr"] >= 0.9 * min(pttr), (row["pttr"], pttr)
    assert row["hard_threat_incursions"] == 0


def test_demo_with_real_clocks_matches_offline_and_scores_again(tmp_path: Path) -> None:
    """Boot clocks hours apart, drifting, behind a 0-200 ms link: the daemon still steps with
    every scan (main grouped scans by exact time_usec: every step held one scan) and the demo's
    metrics stay within 10% of the offline loop; :func:`score_run` re-scores the folder the same."""
    from gcs.tools.scoring import score_run

    out = tmp_path / "demo"
    summary = run_demo(
        str(MISSION),
        out,
        speedup=50.0,
        duration_s=150.0,
        seed=SEED,
        noise_deg=NOISE_DEG,
        alpha=ALPHA,
        show_progress=False,
        boot_offsets_s="0,5,3600,7200",
        clock_drift_ppm="50,-50,20,-20",
        latency_ms="0-200",
        gcs_args=["--no-feed"],
    )
    row = summary["metrics"]
    assert summary["complete_share"] >= 0.9, summary["complete_share"]
    off = _offline(summary["steps_truth"])
    assert _close(row["asd_m"], off["asd_m"]), (row["asd_m"], off["asd_m"])
    assert _close(row["pttr"], off["pttr"]), (row["pttr"], off["pttr"])
    clocks = summary["daemon"]["clocks"]
    assert {c["source"] for c in clocks.values()} == {"timesync"}
    again = score_run(out, noise_deg=NOISE_DEG)  # the mission and alpha the daemon recorded
    assert again["asd_m"] == pytest.approx(row["asd_m"])
    assert again["pttr"] == pytest.approx(row["pttr"])
    assert again["complete_share"] == pytest.approx(summary["complete_share"])


def test_demo_warms_every_kernel_module_before_the_daemon_starts() -> None:
    """The daemon loads the pipeline's kernels before it reports its port; on a cold numba
    cache (a fresh install) that compile took 76 s of one core here, past the demo's old 30 s
    wait. ``warm_kernels`` fills the cache first (it builds the daemon's pipeline, which warms
    every module its stages and the ring use), says so, and leaves each module warm here."""
    import io

    from gcs.kernel_config import enabled
    from gcs.pipeline import (
        fusion_kernels,
        guidance_kernels,
        kernels,
        response_kernels,
        ring_kernels,
    )
    from gcs.tools.demo import PORT_WAIT_S, warm_kernels

    buf = io.StringIO()
    dt = warm_kernels(load_mission(MISSION), buf)  # paper-4uav flies the ring (the default)
    lines = buf.getvalue().splitlines()
    assert lines[0].startswith("loading the pipeline's compiled kernels"), lines
    assert lines[1] == f"kernels ready in {dt:.1f} s", lines
    modules = (kernels, fusion_kernels, guidance_kernels, response_kernels, ring_kernels)
    if enabled():
        assert all(m._WARM for m in modules), [m.__name__ for m in modules if not m._WARM]
    assert PORT_WAIT_S >= 60.0  # a loaded 2-core machine's cached load has taken over 10 s
