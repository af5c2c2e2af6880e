"""standoff-gcs report (a demo folder, a run folder without truth, a sensors-only truth) and
standoff-gcs replay (a recorded tlog through a fresh daemon); run stops at the mission's end."""

from __future__ import annotations

import json
import shutil
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from gcs.mission import Mission
from gcs.mission_file import load_mission

ROOT = Path(__file__).resolve().parent.parent
MISSION = ROOT / "missions" / "paper-4uav.yaml"
DURATION = 30.0


@pytest.fixture(scope="module")
def mission() -> Mission:
    return load_mission(MISSION, include_truth=False)


@pytest.fixture(scope="module")
def demo_dir(tmp_path_factory: pytest.TempPathFactory) -> Path:
    from gcs.tools.demo import run_demo

    d = tmp_path_factory.mktemp("demo")
    run_demo(str(MISSION), d, duration_s=DURATION, show_progress=False, gcs_args=["--no-feed"])
    return d


def test_report_on_a_demo_folder(demo_dir: Path, tmp_path: Path, mission: Mission) -> None:
    from gcs.tools.report import GLOSSARY

    p = subprocess.run(
        [sys.executable, "-m", "gcs.cli", "report", str(demo_dir), "--out", str(tmp_path)],
        capture_output=True,
        text=True,
        timeout=120,
    )
    assert p.returncode == 0, p.stderr
    for name in ("metrics.json", "trajectories.png", "errors.png"):
        assert (tmp_path / name).stat().st_size > 1000, name
    doc = json.loads((tmp_path / "metrics.json").read_text())
    names = [t.name for t in mission.targets]
    assert doc["targets"] == names and doc["source"].startswith("emulator truth")
    assert set(doc["per_target"]) == set(names)
    for i, n in enumerate(names):
        assert doc["per_target"][n]["armse_m"] == pytest.approx(doc["armse_m"][i])
    for key in ("armse_m", "asd_m", "aasd_rad", "pttr", "ttlr", "crb_m", "steps_above_gth"):
        assert key in doc and doc["glossary"][key]["unit"] == GLOSSARY[key][1]
    assert doc["steps"] == doc["steps_truth"] == int(DURATION / mission.params.dt_s) + 1
    # the same numbers as the demo's own metrics.json (same truth, same daemon log)
    demo = json.loads((demo_dir / "metrics.json").read_text())
    assert demo["targets"] == names and "glossary" in demo
    assert doc["armse_m"] == pytest.approx(demo["armse_m"])
    assert doc["pttr"] == pytest.approx(demo["pttr"])


def test_report_without_truth_and_with_a_sensors_only_truth(
    demo_dir: Path, tmp_path: Path, mission: Mission
) -> None:
    from gcs.daemon.runner import GcsLog, load_gcs_log
    from gcs.tools.report import report

    # a `run` folder: the daemon's log and the mission copy, no truth
    run = tmp_path / "run"
    run.mkdir()
    for name in ("gcs_log.npz", "mission.yaml"):
        shutil.copy(demo_dir / name, run / name)
    res = report(run, mission)
    doc = res["metrics"]
    assert doc["source"].startswith("daemon log only")
    assert "armse_m" not in doc and not (run / "errors.png").exists()
    assert doc["steps"] == int(DURATION / mission.params.dt_s) + 1
    assert 0.0 <= doc["complete_fraction"] <= 1.0 and len(doc["covered_fraction"]) == 2
    assert (run / "trajectories.png").stat().st_size > 1000
    # a sensors-only truth: the daemon's steps on the autopilots' clock (T0 = 1234.5 s)
    so = tmp_path / "so"
    so.mkdir()
    with np.load(demo_dir / "truth.npz") as z:
        truth = {k: z[k] for k in z.files}
    t0_us = 1_234_500_000
    truth["t0_usec"] = np.asarray(t0_us)
    np.savez(so / "truth.npz", **truth)
    arrays, meta = load_gcs_log(demo_dir / "gcs_log.npz")
    g = GcsLog(mission)
    g.rows = {k: list(np.asarray(arrays[k])) for k in GcsLog.KEYS}
    g.rows["time_s"] = list(np.asarray(arrays["time_s"]) + t0_us * 1e-6)
    g.meta = meta
    g.save(so / "gcs_log.npz")
    res = report(so, mission)
    sdoc = res["metrics"]
    assert sdoc["source"].startswith("sensors-only truth")
    full = report(demo_dir, mission, out_dir=tmp_path / "full")["metrics"]
    assert sdoc["armse_m"] == pytest.approx(full["armse_m"])
    assert sdoc["asd_m"] == pytest.approx(full["asd_m"])
    assert (so / "errors.png").stat().st_size > 1000


def test_report_refuses_a_folder_without_a_daemon_log(tmp_path: Path) -> None:
    p = subprocess.run(
        [sys.executable, "-m", "gcs.cli", "report", str(tmp_path), "--mission", str(MISSION)],
        capture_output=True,
        text=True,
        timeout=60,
    )
    assert p.returncode == 2 and "no gcs_log.npz" in p.stderr


def test_replay_reproduces_the_recorded_setpoints(demo_dir: Path, mission: Mission) -> None:
    from dataclasses import replace

    from gcs.tools.replay import replay

    steps = int(DURATION / mission.params.dt_s) + 1
    same = replay(demo_dir / "flight.tlog", mission).summary(1e-3)
    assert same["steps_replayed"] == steps and same["steps_recorded"] == steps
    assert same["setpoints_compared"] == 3 * mission.n_uavs * steps
    # another mission parameter: the replayed setpoints differ, and the summary says so
    other = replace(
        mission, params=replace(mission.params, standoff_m=2 * mission.params.standoff_m)
    )
    diff = replay(demo_dir / "flight.tlog", other).summary(1e-3)
    assert diff["heading_deg"]["over_tol"] > 0
    p = subprocess.run(
        [
            sys.executable,
            "-m",
            "gcs.cli",
            "replay",
            str(demo_dir / "flight.tlog"),
            "--mission",
            str(MISSION),
        ],
        capture_output=True,
        text=True,
        timeout=120,
    )
    assert p.returncode == 0, p.stderr
    assert f"replayed {steps} steps" in p.stdout and "heading  difference: max" in p.stdout


def test_replay_reproduces_the_recorded_setpoints_exactly(demo_dir: Path, mission: Mission) -> None:
    """The tlog holds the ground time of every turn of the recorded daemon (the stamps, offset
    by what its TIMESYNC requests carry): the replayed daemon, on those times, sends every
    recorded setpoint bit for bit, and none that was not recorded."""
    from gcs.tools.replay import replay

    same = replay(demo_dir / "flight.tlog", mission).summary(1e-3)
    assert same["ground_time"] == "exact"
    assert same["recorded_only"] == 0 and same["replayed_only"] == 0
    for kind in ("heading_deg", "speed_mps", "altitude_m"):
        assert same[kind]["n"] > 0
        assert same[kind]["over_tol"] == 0 and same[kind]["max_abs"] == 0.0, (kind, same[kind])


def test_replay_on_per_frame_wall_stamps_is_not_exact(
    demo_dir: Path, mission: Mission, tmp_path: Path
) -> None:
    """The same flight re-stamped as tlogs were before the ground clock (each frame with its own
    arrival time, a few ms apart, not its turn's ground time): the replay cannot know the
    recorded daemon's turns and times, and its setpoints differ (the exact test above can fail)."""
    import struct

    from gcs.tools.replay import replay, tlog_records

    rng = np.random.default_rng(1)
    out = bytearray()
    for stamp, msg in tlog_records(demo_dir / "flight.tlog"):
        jitter = 4 * int(rng.integers(0, 500))  # 0-2 ms later, on the tlog's 4 us grid
        out += struct.pack(">Q", stamp + jitter) + bytes(msg.get_msgbuf())
    restamped = tmp_path / "per-frame.tlog"
    restamped.write_bytes(bytes(out))
    s = replay(restamped, mission).summary(1e-3)
    assert s["ground_time"] == "approximate"
    worst = max(s[k]["max_abs"] or 0.0 for k in ("heading_deg", "speed_mps", "altitude_m"))
    assert worst > 0.0, s


def test_run_exits_0_when_the_missions_duration_is_flown(tmp_path: Path) -> None:
    """No --duration: the daemon stops after the mission's last step, by itself, exit 0; the
    fleet going quiet afterwards is not reported as vehicles lost."""
    text = MISSION.read_text().replace("duration_s: 1300.0", "duration_s: 12.0")
    assert "duration_s: 12.0" in text
    m = tmp_path / "short.yaml"
    m.write_text(text)
    gcs = subprocess.Popen(
        [
            sys.executable,
            "-m",
            "gcs.cli",
            "run",
            "--mission",
            str(m),
            "--mavlink",
            "udpin:127.0.0.1:0",
            "--out",
            str(tmp_path / "out"),
            "--no-feed",
            "--log-json",
        ],
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        text=True,
    )
    sim = None
    try:
        assert gcs.stdout is not None
        line = gcs.stdout.readline()
        assert line.startswith("listening "), line
        port = line.split()[1].rsplit(":", 1)[1]
        sim = subprocess.Popen(
            [
                sys.executable,
                "-m",
                "sim_vehicles.cli",
                "--mission",
                str(m),
                "--gcs",
                f"udpout:127.0.0.1:{port}",
                "--speedup",
                "20",
                "--lockstep",
                "--quiet",
            ],
            stdout=subprocess.DEVNULL,
            stderr=subprocess.DEVNULL,
        )
        rc = gcs.wait(timeout=60)
        err = gcs.stderr.read() if gcs.stderr else ""
    finally:
        for p in (gcs, sim):
            if p is not None and p.poll() is None:
                p.kill()
                p.wait()
    assert rc == 0, err
    rows = [json.loads(x) for x in err.splitlines() if x.startswith("{")]
    assert any("mission flown after 5 steps" in r["message"] for r in rows), err
    assert not [r for r in rows if r.get("code") == "vehicle_lost"]
    assert (tmp_path / "out" / "mission.yaml").read_text() == text


def test_readme_glossary_matches_the_report_glossary() -> None:
    from gcs.tools.report import GLOSSARY

    readme = (ROOT / "README.md").read_text()
    section = readme.split("### Metrics glossary", 1)[1].split("\n## ", 1)[0]
    rows = {
        r.split("|")[1].strip().strip("`"): [c.strip() for c in r.split("|")[1:-1]]
        for r in section.splitlines()
        if r.startswith("| `")
    }
    assert set(rows) == set(GLOSSARY)
    for key, (definition, unit, ideal, paper) in GLOSSARY.items():
        assert rows[key][1:] == [definition, unit, ideal or "-", paper or "-"], key
