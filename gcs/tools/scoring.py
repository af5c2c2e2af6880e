"""Scoring a flown run: the emulator's truth log and the daemon's log put on one time base
(:func:`assemble_runlog`) and turned into the evaluate row (:func:`demo_metrics`,
:func:`score_run`). Used by ``demo`` and ``report``; it imports neither."""

from __future__ import annotations

import math
from pathlib import Path
from typing import Any

import numpy as np

from gcs.metrics import RunLog, aggregate, run_metrics
from gcs.mission import Mission


# ---- assembling the run log ----------------------------------------------------------------------
def assemble_runlog(
    truth: dict[str, Any], gcs: dict[str, Any], mission: Mission, tol_s: float = 1e-3
) -> RunLog:
    """The :class:`RunLog` of a networked run, aligned by step.

    The daemon's steps run on its own mission clock (t = 0 at its first step), the emulator's on
    simulated time: a daemon step is matched to the truth step whose vehicles' clock readings
    (truth ``uav_clock_s``) equal the stamps of the scans it used (daemon ``scan_clock_s``), so
    boot offsets, drift and latency do not shift the alignment; logs without those keys are
    aligned by step time (``tol_s``).

    UAV and target states, detections, soft threat and hard incursions come from the
    emulator's truth log; estimates, predictions, assignment, cases and associated sensor counts
    from the daemon's log. A truth step the daemon did not run has no estimate (NaN), no
    assignment (-1) and case 0. A prediction counts only when the daemon's previous step was the
    truth's previous step.
    """
    p = mission.params
    t_true = np.asarray(truth["time_s"], float)
    k = t_true.shape[0]
    s, n = mission.n_uavs, mission.n_targets
    t_gcs = np.asarray(gcs["time_s"], float)
    if "uav_clock_s" in truth and "scan_clock_s" in gcs and t_gcs.size:
        t_gcs = align_by_clock(truth, gcs, t_true)
    est = np.full((k, n, 3), np.nan)
    pred = np.full((k, n, 3), np.nan)
    assign = np.full((k, s), -1, np.int64)
    case = np.zeros((k, s), np.int64)
    n_sens = np.zeros((k, n), np.int64)
    if t_gcs.size:
        j = np.clip(np.searchsorted(t_gcs, t_true), 0, t_gcs.size - 1)
        j_lo = np.clip(j - 1, 0, t_gcs.size - 1)
        j = np.where(np.abs(t_gcs[j_lo] - t_true) < np.abs(t_gcs[j] - t_true), j_lo, j)
        hit = np.abs(t_gcs[j] - t_true) <= tol_s
        rows = j[hit]
        est[hit] = gcs["estimate_m"][rows]
        assign[hit] = gcs["assignment"][rows]
        case[hit] = gcs["case"][rows]
        n_sens[hit] = gcs["n_sensors"][rows]
        prev_ok = (rows > 0) & (
            np.abs(t_gcs[np.maximum(rows - 1, 0)] - (t_gcs[rows] - p.dt_s)) <= tol_s
        )
        pr = gcs["predicted_m"][rows]
        pr[~prev_ok] = np.nan
        pred[hit] = pr
    return RunLog(
        time_s=t_true,
        uav_position_m=truth["uav_position_m"],
        uav_heading_rad=truth["uav_heading_rad"],
        uav_speed_mps=truth["uav_speed_mps"],
        target_true_m=truth["target_position_m"],
        target_estimate_m=est,
        target_predicted_m=pred,
        assignment=assign,
        case=case,
        n_sensors=n_sens,
        detected=truth["detected"],
        soft_threat=truth["soft_threat"],
        g_th=p.g_th,
        hard_incursion=truth["hard_incursion"],
        standoff_m=p.standoff_m,
        true_trajectories=False,
    )


def align_by_clock(truth: dict[str, Any], gcs: dict[str, Any], t_true: Any) -> Any:
    """Each daemon step's truth time: that of the truth step whose vehicle clocks match the
    step's scan stamps (median over the step's scans; NaN: no scan matched within 1 ms)."""
    clk = np.asarray(truth["uav_clock_s"], float)  # (K, S)
    stamps = np.asarray(gcs["scan_clock_s"], float)  # (R, S)
    out = np.full(stamps.shape[0], np.nan)
    for r in range(stamps.shape[0]):
        ks = []
        for i in np.flatnonzero(np.isfinite(stamps[r])):
            col = clk[:, i]
            j = int(np.clip(np.searchsorted(col, stamps[r, i]), 0, col.size - 1))
            cand = [x for x in (j - 1, j) if 0 <= x < col.size]
            best = min(cand, key=lambda x: abs(col[x] - stamps[r, i]))
            if abs(col[best] - stamps[r, i]) <= 1e-3:
                ks.append(best)
        if ks:
            out[r] = t_true[int(np.median(ks))]
    return out


def score_run(
    out_dir: str | Path,
    truth_path: str | Path | None = None,
    mission: Mission | str | Path | None = None,
    noise_deg: float | None = None,
) -> dict[str, Any]:
    """Score a finished run: ``out_dir/gcs_log.npz`` against the emulator's truth log
    (``truth_path``, default ``out_dir/truth.npz``; the full emulator's or the sensors-only
    one's). ``mission``: a Mission or its YAML path (default: the path the daemon recorded in
    the log's meta, ``mission_path``, with the ``alpha`` it flew). ``noise_deg``: the sensors'
    sigma the run used, for the bound (default: the mission's). Returns the evaluate row
    (:func:`demo_metrics`) plus ``complete_share`` (share of the
    daemon's steps with every scan complete) and ``steps_truth``/``steps_daemon``."""
    from gcs.daemon.runner import load_gcs_log
    from gcs.mission_file import load_mission

    d = Path(out_dir)
    gcs, meta = load_gcs_log(d / "gcs_log.npz")
    if mission is None:
        mission = meta.get("mission_path")
        if mission is None:
            raise ValueError(f"{d}/gcs_log.npz: no mission_path recorded; pass the mission")
    if not isinstance(mission, Mission):
        mission = load_mission(mission, include_truth=True)
        if meta.get("alpha") is not None:
            from gcs.daemon.runner import mission_with_alpha

            mission = mission_with_alpha(mission, float(meta["alpha"]))
    tp = Path(truth_path) if truth_path is not None else d / "truth.npz"
    with np.load(tp, allow_pickle=False) as z:
        truth = {k: z[k] for k in z.files}
    if "scanned" in truth:  # a sensors-only truth log: positions are NaN where not scanned
        truth = _sensors_only_truth(truth)
    log = assemble_runlog(truth, gcs, mission)
    row, _ = demo_metrics(log, mission, noise_deg, mission.params.alpha)
    comp = np.asarray(gcs["complete"], bool)
    row = dict(row)
    row["complete_share"] = float(comp.mean()) if comp.size else 0.0
    row["steps_truth"] = int(log.n_steps)
    row["steps_daemon"] = int(comp.size)
    return row


def _sensors_only_truth(truth: dict[str, Any]) -> dict[str, Any]:
    """A sensors-only truth log in the emulator's layout: ``uav_clock_s`` from its scan stamps."""
    out = dict(truth)
    st = np.asarray(truth["scan_time_usec"], float)
    out["uav_clock_s"] = np.where(st >= 0, st * 1e-6, np.nan)
    return out


def demo_metrics(
    log: RunLog, mission: Mission, noise_deg: float | None, alpha: float
) -> tuple[dict[str, Any], dict[str, Any]]:
    """(evaluate row, per-run metrics) of the demo's run."""
    if noise_deg is None:
        saz: Any = np.array([u.sigma_az_rad for u in mission.uavs])
        sel: Any = np.array([u.sigma_el_rad for u in mission.uavs])
    else:
        saz = sel = math.radians(noise_deg)
    row = run_metrics(log, saz, sel)
    return aggregate([row], noise_deg=noise_deg, alpha=alpha), row
