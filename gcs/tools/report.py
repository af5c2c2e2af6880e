"""``standoff-gcs report DIR``: metrics and pictures of a flown mission.

    standoff-gcs report out/demo                       # a demo's folder
    standoff-gcs report run1 --truth sim/truth.npz     # a `run` folder and the emulator's truth
    standoff-gcs report run1                           # a `run` against real vehicles (no truth)

DIR is what ``standoff-gcs run --out DIR`` wrote (``gcs_log.npz``, ``mission.yaml``), possibly
with the emulator's truth log beside it (``truth.npz``, as ``demo`` writes it, or ``--truth``).
The mission is ``--mission`` or ``DIR/mission.yaml``. Three cases, by what the folder holds:

* **emulator truth** (``standoff-sim --truth-log``): the daemon's log aligned with the truth by
  step time (:func:`gcs.tools.scoring.assemble_runlog`), every metric of
  :func:`gcs.metrics.run_metrics`;
* **sensors-only truth** (``standoff-sim --sensors-only --truth-log``, recognised by its
  ``t0_usec``): the daemon's steps are on the autopilots' clock, so they are shifted by the
  truth's T0 before aligning (:func:`sensors_only_runlog`);
* **no truth**: what the daemon alone can say (:func:`daemon_only_metrics`: steps, latency,
  complete steps, coverage, estimate availability); no estimation error without truth.

Written to ``--out`` (default DIR): ``metrics.json`` (the evaluate row's keys at the top level,
plus ``mission``, ``source``, ``targets`` (names), ``per_target`` (each per-target list keyed by
target name) and ``glossary``: definition, unit and ideal of every key, see :data:`GLOSSARY`),
``trajectories.png`` (:func:`gcs.plot.plot_trajectories`) and, with truth, ``errors.png``
(:func:`gcs.plot.plot_errors`, the per-target estimation error against time). Exit 0, or 2 when
DIR holds no daemon log or the mission cannot be read.
"""

from __future__ import annotations

import argparse
import json
import logging
import math
from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import Any

import numpy as np

from gcs.metrics import RunLog, aggregate, jsonable, run_metrics
from gcs.mission import Mission

log = logging.getLogger(__name__)

# key -> (definition, unit, ideal, the paper's values (Table 3, 4 UAVs, 50 runs) or "")
GLOSSARY: dict[str, tuple[str, str, str, str]] = {
    "armse_m": (
        "per target: RMS of the 3-D error (estimate - truth) over the steps with an estimate "
        "(mean over runs)",
        "m",
        "as low as the CRB (crb_m)",
        "ARMSE 1: 0.96-1.54, ARMSE 2: 1.05-3.96 (noise 0.5-2 deg; the paper gives no unit)",
    ),
    "armse_median_m": (
        "per target: median of the per-step 3-D estimation error (mean over runs); robust to "
        "the spikes that dominate armse_m",
        "m",
        "low; near crb_m",
        "",
    ),
    "armse_p95_m": (
        "per target: 95th percentile of the per-step 3-D estimation error (mean over runs)",
        "m",
        "low",
        "",
    ),
    "crb_m": (
        "per target: RMS over the steps of the Cramer-Rao bound of one scan's position estimate "
        "(the best any unbiased estimator can do with those bearings)",
        "m",
        "a floor: armse_m cannot be much below it",
        "",
    ),
    "ttlr": (
        "total trajectory length ratio: total UAV path length with estimated target states / the "
        "same with true target states (needs the true-trajectory reference run: evaluate)",
        "1",
        "1",
        "1.22-1.33",
    ),
    "asd_m": (
        "average standoff distance: mean horizontal distance of each allocated UAV to its "
        "target's true position, averaged over UAVs (eq. 51-52)",
        "m",
        "R_sf (the mission's standoff radius)",
        "0.68-1.11 km",
    ),
    "aasd_rad": (
        "average angular spacing deviation: mean absolute (gap - ideal gap) of the azimuths of "
        "a target's followers (ideal gap pi/2 for two, 2 pi/S_n for more), averaged over "
        "targets (eq. 53)",
        "rad",
        "0",
        "0.60-0.73",
    ),
    "pttr": (
        "persistent tracking time ratio: fraction of steps a UAV is within 1.8 R_sf of its "
        "allocated target, averaged over UAVs",
        "1",
        "1",
        "0.65-0.85",
    ),
    "hard_threat_incursions": (
        "(step, UAV) samples inside a hard threat (terrain, no-fly zone)",
        "samples",
        "0 (must be 0)",
        "not reported",
    ),
    "incursion_events": (
        "entries into hard threats (outside -> inside transitions, summed over UAVs)",
        "entries",
        "0",
        "not reported",
    ),
    "steps_above_gth": (
        "(step, UAV) samples with the total soft threat G at the UAV at or above G_TH(alpha)",
        "samples",
        "0",
        "not reported",
    ),
    "min_separation_m": (
        "smallest 3-D distance between two UAVs over the run",
        "m",
        "well above the airframes' safety distance",
        "not reported",
    ),
    "noise_deg": ("bearing noise sigma the run used (null: each sensor's own)", "deg", "", ""),
    "alpha": ("soft-threat tolerance parameter alpha of the run", "1", "", "1.0, 0.9, 0.8"),
    "runs": ("Monte Carlo runs pooled in this row", "runs", "", "50"),
    # the daemon-only keys
    "steps": ("steps the daemon ran", "steps", "duration / dt + 1", ""),
    "latency_ms_p50": (
        "median wall time from a step's last report arriving to its setpoints leaving",
        "ms",
        "low (well under dt)",
        "0.197 s per step in MATLAB (4 UAVs)",
    ),
    "latency_ms_p99": ("99th percentile of the same latency", "ms", "well under dt", ""),
    "complete_fraction": (
        "fraction of steps run with every online vehicle's scan (not on the scan timeout)",
        "1",
        "1",
        "",
    ),
    "covered_fraction": (
        "per target: fraction of steps with at least K followers allocated",
        "1",
        "1",
        "",
    ),
    "estimated_fraction": (
        "per target: fraction of steps with a position estimate",
        "1",
        "1",
        "",
    ),
    "uncertainty_median_m": (
        "per target: median 1-sigma horizontal uncertainty the daemon reported (no truth)",
        "m",
        "low",
        "",
    ),
}
PER_TARGET = (
    "armse_m",
    "armse_median_m",
    "armse_p95_m",
    "crb_m",
    "covered_fraction",
    "estimated_fraction",
    "aasd_per_target_rad",
)


class ReportError(RuntimeError):
    """The folder cannot be reported on (the message says why)."""


def glossary() -> dict[str, dict[str, str]]:
    """:data:`GLOSSARY` as JSON: key -> {definition, unit, ideal, paper}."""
    return {
        k: {"definition": d, "unit": u, "ideal": i, "paper": p}
        for k, (d, u, i, p) in GLOSSARY.items()
    }


def metrics_document(
    row: Mapping[str, Any], mission: Mission, source: str, extra: Mapping[str, Any] | None = None
) -> dict[str, Any]:
    """``metrics.json``: ``row``'s keys as they are, plus ``mission``, ``source``, ``targets``
    (names in mission order), ``per_target`` (every per-target list of ``row`` keyed by target
    name) and ``glossary`` (:func:`glossary`, only the keys present)."""
    names = [t.name for t in mission.targets]
    doc: dict[str, Any] = dict(jsonable(dict(row)))
    per: dict[str, dict[str, Any]] = {n: {} for n in names}
    for k, v in row.items():
        if k in PER_TARGET and isinstance(v, (list, tuple)) and len(v) == len(names):
            for n, x in zip(names, v, strict=True):
                per[n][k] = jsonable(x)
    doc.update(extra or {})
    gl = glossary()
    doc["mission"] = mission.name
    doc["source"] = source
    doc["targets"] = names
    doc["per_target"] = per
    doc["glossary"] = {k: gl[k] for k in doc if k in gl}
    return doc


# ---- the three cases -----------------------------------------------------------------------------
def sensors_only_runlog(
    truth: Mapping[str, Any], gcs: Mapping[str, Any], mission: Mission
) -> RunLog:
    """The :class:`RunLog` of a sensors-only run.

    Seam for the clock mapping: the sensors-only truth's step k is at mission time k dt while
    the daemon's steps carry the autopilots' clock (T0 + k dt, T0 = ``truth["t0_usec"]``), so
    the daemon's times are shifted by -T0 and then aligned like the full emulator's
    (:func:`gcs.tools.scoring.assemble_runlog`). Vehicles without a scan at a step have NaN
    positions there (as in the truth log).
    """
    from gcs.tools.scoring import assemble_runlog

    t0_us = int(np.asarray(truth.get("t0_usec", -1)))
    shifted = dict(gcs)
    if t0_us >= 0:
        shifted["time_s"] = np.asarray(gcs["time_s"], float) - t0_us * 1e-6
    return assemble_runlog(dict(truth), shifted, mission)


def daemon_only_runlog(gcs: Mapping[str, Any], mission: Mission) -> RunLog:
    """A :class:`RunLog` of the daemon's own view (no truth: true target states are NaN, the
    UAVs are where their telemetry put them); for the map only."""
    t = np.asarray(gcs["time_s"], float)
    k, s, n = t.size, mission.n_uavs, mission.n_targets
    return RunLog(
        time_s=t,
        uav_position_m=np.asarray(gcs["fleet_position_m"], float).reshape(k, s, 3),
        uav_heading_rad=np.asarray(gcs["fleet_heading_rad"], float).reshape(k, s),
        uav_speed_mps=np.asarray(gcs["fleet_speed_mps"], float).reshape(k, s),
        target_true_m=np.full((k, n, 3), np.nan),
        target_estimate_m=np.asarray(gcs["estimate_m"], float).reshape(k, n, 3),
        target_predicted_m=np.asarray(gcs["predicted_m"], float).reshape(k, n, 3),
        assignment=np.asarray(gcs["assignment"]).reshape(k, s),
        case=np.asarray(gcs["case"]).reshape(k, s),
        n_sensors=np.asarray(gcs["n_sensors"]).reshape(k, n),
        detected=np.zeros((k, s, n), bool),
        soft_threat=np.zeros((k, s)),
        g_th=mission.params.g_th,
        hard_incursion=np.zeros((k, s), bool),
        standoff_m=mission.params.standoff_m,
        true_trajectories=False,
    )


def daemon_only_metrics(gcs: Mapping[str, Any], mission: Mission) -> dict[str, Any]:
    """What the daemon's log alone says: steps, latency p50/p99 (ms), the fraction of complete
    steps, and per target the fraction of steps covered by K followers and with an estimate."""
    t = np.asarray(gcs["time_s"], float)
    k, n = t.size, mission.n_targets
    lat = np.asarray(gcs.get("latency_s", np.zeros(0)), float)
    lat = lat[np.isfinite(lat)]
    a = np.asarray(gcs["assignment"]).reshape(k, mission.n_uavs)
    kk = int(mission.params.coverage_k)
    counts = np.stack([(a == j).sum(axis=1) for j in range(n)], axis=1) if k else np.zeros((0, n))
    est = np.asarray(gcs["estimate_m"], float).reshape(k, n, 3)
    have = np.all(np.isfinite(est), axis=-1)
    complete = np.asarray(gcs.get("complete", np.ones(k, bool)), bool)
    return {
        "steps": int(k),
        "latency_ms_p50": float(np.percentile(lat, 50) * 1e3) if lat.size else None,
        "latency_ms_p99": float(np.percentile(lat, 99) * 1e3) if lat.size else None,
        "complete_fraction": float(np.mean(complete)) if k else None,
        "covered_fraction": [float(np.mean(counts[:, j] >= kk)) if k else None for j in range(n)],
        "estimated_fraction": [float(np.mean(have[:, j])) if k else None for j in range(n)],
    }


def _sigmas(mission: Mission, noise_deg: float | None) -> tuple[Any, Any]:
    if noise_deg is None:
        return (
            np.array([u.sigma_az_rad for u in mission.uavs]),
            np.array([u.sigma_el_rad for u in mission.uavs]),
        )
    s = math.radians(noise_deg)
    return s, s


def _truth_noise_deg(truth: Mapping[str, Any]) -> float | None:
    """The emulator's --noise-deg override if its truth log recorded it (else None)."""
    v = truth.get("noise_sigma_rad")
    if v is None:
        return None
    x = float(np.asarray(v))
    return math.degrees(x) if math.isfinite(x) and x >= 0 else None


def report(
    run_dir: str | Path,
    mission: Mission,
    *,
    truth_path: str | Path | None = None,
    out_dir: str | Path | None = None,
    noise_deg: float | None = None,
    title: str = "",
) -> dict[str, Any]:
    """Write metrics.json, trajectories.png and (with truth) errors.png for ``run_dir``; returns
    ``{"metrics": the metrics.json document, "files": [paths written], "source": ...}``."""
    from gcs.daemon.runner import load_gcs_log
    from gcs.plot import plot_errors, plot_trajectories
    from gcs.threats import ThreatMap

    d = Path(run_dir)
    out = Path(out_dir) if out_dir is not None else d
    out.mkdir(parents=True, exist_ok=True)
    gcs_path = d / "gcs_log.npz"
    if not gcs_path.is_file():
        raise ReportError(f"{d}: no gcs_log.npz (the folder of `standoff-gcs run --out`)")
    gcs, meta = load_gcs_log(gcs_path)
    if meta.get("mission") not in (None, mission.name):
        raise ReportError(
            f"{gcs_path}: flown with mission {meta.get('mission')!r}, not {mission.name!r}"
        )
    tp = Path(truth_path) if truth_path is not None else d / "truth.npz"
    truth: dict[str, Any] | None = None
    if tp.is_file():
        with np.load(tp, allow_pickle=False) as z:
            truth = {k: z[k] for k in z.files}
    elif truth_path is not None:
        raise ReportError(f"{tp}: no such truth log")
    daemon = daemon_only_metrics(gcs, mission)
    files: list[str] = []
    name = mission.name
    if truth is None:
        source = "daemon log only (no truth: no estimation error)"
        runlog = daemon_only_runlog(gcs, mission)
        row: dict[str, Any] = dict(daemon)
        doc = metrics_document(row, mission, source)
        map_title = title or f"{name}: the daemon's view (telemetry and estimates, no truth)"
    else:
        if "t0_usec" in truth:
            source = "sensors-only truth (standoff-sim --sensors-only) + daemon log"
            runlog = sensors_only_runlog(truth, gcs, mission)
        else:
            from gcs.tools.scoring import assemble_runlog

            source = "emulator truth (standoff-sim) + daemon log"
            runlog = assemble_runlog(truth, gcs, mission)
        nd = noise_deg if noise_deg is not None else _truth_noise_deg(truth)
        saz, sel = _sigmas(mission, nd)
        per_run = run_metrics(runlog, saz, sel)
        row = aggregate([per_run], noise_deg=nd, alpha=mission.params.alpha)
        row["aasd_per_target_rad"] = per_run["aasd_per_target_rad"]
        row.update({k: v for k, v in daemon.items()})
        doc = metrics_document(row, mission, source, {"steps_truth": int(runlog.n_steps)})
        map_title = title or f"{name}: {source}"
        plot_errors(runlog, out / "errors.png", f"{name}: estimation error (truth - estimate)")
        files.append(str(out / "errors.png"))
    plot_trajectories(runlog, ThreatMap.from_mission(mission), out / "trajectories.png", map_title)
    files.insert(0, str(out / "trajectories.png"))
    (out / "metrics.json").write_text(json.dumps(doc, indent=2) + "\n")
    files.insert(0, str(out / "metrics.json"))
    return {"metrics": doc, "files": files, "source": source}


# ---- command line --------------------------------------------------------------------------------
def register(subparsers: Any) -> None:
    p = subparsers.add_parser(
        "report",
        help="metrics.json, trajectories.png and errors.png of a run/demo/sensors-only folder",
        description="Turn what `run` (and the emulator's truth log, when there is one) wrote "
        "into metrics.json (with target names and a glossary), trajectories.png and the "
        "estimation-error plot errors.png.",
    )
    p.add_argument("dir", metavar="DIR", help="the folder of `standoff-gcs run --out` or `demo`")
    p.add_argument("--mission", default=None, help="mission YAML (default DIR/mission.yaml)")
    p.add_argument(
        "--truth", default=None, metavar="FILE", help="emulator truth log (default DIR/truth.npz)"
    )
    p.add_argument("--out", default=None, help="where to write (default DIR)")
    p.add_argument(
        "--noise-deg",
        type=float,
        default=None,
        help="the emulator's --noise-deg, if it overrode the sensors' sigma (for crb_m)",
    )
    p.set_defaults(func=run)


def _fmt(v: Any) -> str:
    if v is None:
        return "-"
    if isinstance(v, list):
        return ", ".join(_fmt(x) for x in v)
    if isinstance(v, float):
        return f"{v:.4g}"
    return str(v)


def print_report(result: Mapping[str, Any], keys: Sequence[str] | None = None) -> None:
    from rich.console import Console
    from rich.table import Table

    doc = result["metrics"]
    table = Table(title=f"{doc['mission']}: {doc['source']}")
    table.add_column("metric")
    table.add_column("value", justify="right")
    table.add_column("unit")
    table.add_column("ideal")
    gl = doc.get("glossary", {})
    for k, v in doc.items():
        if k in ("mission", "source", "targets", "per_target", "glossary", "aasd_per_target_rad"):
            continue
        if keys is not None and k not in keys:
            continue
        g = gl.get(k, {})
        table.add_row(k, _fmt(v), g.get("unit", ""), g.get("ideal", ""))
    Console().print(table)
    print(f"targets: {', '.join(doc['targets'])}")
    for f in result["files"]:
        print(f"wrote {f}")


def run(args: argparse.Namespace) -> int:
    from gcs.mission_file import MissionError, load_mission

    d = Path(args.dir)
    mpath = Path(args.mission) if args.mission else d / "mission.yaml"
    if not mpath.is_file():
        log.error(
            "standoff-gcs report: %s: no mission file (pass --mission, or run `standoff-gcs run "
            "--out DIR`, which keeps a copy in DIR/mission.yaml)",
            mpath,
        )
        return 2
    try:
        mission = load_mission(mpath, include_truth=False)
    except MissionError as exc:
        log.error("%s", exc)
        return 2
    try:
        result = report(
            d, mission, truth_path=args.truth, out_dir=args.out, noise_deg=args.noise_deg
        )
    except ReportError as exc:
        log.error("standoff-gcs report: %s", exc)
        return 2
    print_report(result)
    return 0


__all__ = [
    "GLOSSARY",
    "ReportError",
    "daemon_only_metrics",
    "daemon_only_runlog",
    "glossary",
    "metrics_document",
    "register",
    "report",
    "run",
    "sensors_only_runlog",
]
