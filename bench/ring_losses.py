"""Where a guidance law loses PTTR, |d - R_sf| and AASD, per phase of a true-states run.

    python bench/ring_losses.py --mission missions/paper-4uav.yaml [--guidance ring]
        [--alpha 1] [--log OUT.npz] [--from-log OUT.npz] [--per-window]
        [--ring-option NAME=VALUE ...] [--wind-mps 10 --wind-from-deg 180]

Each UAV-step with an allocated target is put in one phase, the first that applies:

* ``approach``: before the UAV first comes within ``--settle-m`` of the standoff ring of its
  (current) target;
* ``hill``: the target is within R_sf + 600 m of a hill's grown edge (a ring that meets or
  nearly meets a hill grown by the margin);
* ``turn``: within 40 s of a waypoint turn of the target (its true heading changes by more than
  20 deg over 12 s);
* ``slow``: the target slower than the UAV's minimum speed;
* ``open``: the rest.

For each phase: its UAV-steps, the PTTR lost there (UAV-steps farther than 1.8 R_sf / all
UAV-steps of the run, so the phases sum to 1 - PTTR), its share of the mean |d - R_sf| (sum over
the phase / all allocated UAV-steps, so the phases sum to the run's mean; per UAV as in
:func:`gcs.metrics.standoff_error_m` when every UAV is always allocated), the mean |d - R_sf| in
the phase, and the AASD deviation there (per target-step, phase of the target's worst follower;
share and mean as for |d - R_sf|). ``--per-window`` lists the runs of consecutive lossy steps
(farther than 1.8 R_sf) per UAV with their phase. ``--ring-option NAME=VALUE`` (repeatable) flies
the ring with one of :class:`RingGuidance`'s options changed (a number, or true / false), so a
variant's losses can be split on the same run without editing the defaults. ``--wind-mps`` /
``--wind-from-deg``: a steady wind, the guidance wind-aware (bench/wind_grid.py's cells).
"""

from __future__ import annotations

import argparse
from dataclasses import replace

import numpy as np

from gcs.metrics import (
    PTTR_FACTOR,
    RunLog,
    aasd_deviation_rad,
    min_hard_clearance_m,
    run_metrics,
)
from gcs.mission import with_wind
from gcs.mission_file import load_mission
from gcs.pipeline.pipeline import Pipeline
from gcs.pipeline.response import ResponseLearner
from gcs.pipeline.ring_guidance import RingGuidance
from gcs.tools.closed_loop import run_closed_loop, with_alpha

PHASES = ("approach", "hill", "turn", "slow", "open")


def phases(log: RunLog, mission: object, settle_m: float) -> np.ndarray:
    """(K, S) phase index into PHASES (-1: not allocated)."""
    m = mission
    r = log.standoff_m
    a = log.assignment
    k_n, s_n = a.shape
    valid = (a >= 0) & (a < log.n_targets)
    idx = np.where(valid, a, 0)
    tgt = log.target_true_m[..., :2]
    rel = log.uav_position_m[..., :2] - np.take_along_axis(tgt, idx[..., None], axis=1)
    d = np.hypot(rel[..., 0], rel[..., 1])
    # approach: until first within settle_m of the ring (reset when the allocation changes)
    appr = np.zeros((k_n, s_n), bool)
    for s in range(s_n):
        settled = False
        for k in range(k_n):
            if k and a[k, s] != a[k - 1, s]:
                settled = False
            if valid[k, s] and abs(d[k, s] - r) <= settle_m:
                settled = True
            appr[k, s] = valid[k, s] and not settled
    # hills near each target
    near_hill = np.zeros((k_n, log.n_targets), bool)
    margin = m.params.threat_margin_m  # type: ignore[attr-defined]
    for h in m.hard_threats:  # type: ignore[attr-defined]
        c = np.asarray(h.center_m[:2])
        reach = max(h.semi_axes_m[0], h.semi_axes_m[1]) + margin
        gap = np.hypot(*(tgt - c).transpose(2, 0, 1)) - reach
        near_hill |= gap <= r + 600.0
    # waypoint turns: heading change over 12 s > 20 deg, widened by 40 s
    dt = float(np.median(np.diff(log.time_s)))
    vel = np.gradient(tgt, dt, axis=0)
    spd = np.hypot(vel[..., 0], vel[..., 1])
    hd = np.unwrap(np.arctan2(vel[..., 1], vel[..., 0]), axis=0)
    lag = max(int(round(12.0 / dt)), 1)
    dh = np.zeros_like(hd)
    dh[lag:] = np.abs(hd[lag:] - hd[:-lag])
    turning = (dh > np.deg2rad(20.0)) & (spd > 2.0)
    wid = int(round(40.0 / dt))
    turn = np.zeros_like(turning)
    for k in np.argwhere(turning):
        turn[max(k[0] - wid - lag, 0) : k[0] + wid + 1, k[1]] = True
    v_min = np.array([u.speed_min_mps for u in m.uavs])  # type: ignore[attr-defined]
    ph = np.full((k_n, s_n), -1)
    tg = idx
    rows = np.arange(k_n)[:, None]
    slow = spd[rows, tg] < v_min[None, :]
    for i, mask in enumerate([appr, near_hill[rows, tg], turn[rows, tg], slow, np.ones_like(appr)]):
        ph = np.where(valid & (ph < 0) & mask, i, ph)
    return ph


def report(log: RunLog, mission: object, settle_m: float, per_window: bool) -> None:
    r = log.standoff_m
    ph = phases(log, mission, settle_m)
    a = log.assignment
    valid = ph >= 0
    idx = np.where(valid, a, 0)
    tgt = log.target_true_m[..., :2]
    rel = log.uav_position_m[..., :2] - np.take_along_axis(tgt, idx[..., None], axis=1)
    d = np.hypot(rel[..., 0], rel[..., 1])
    err = np.where(valid, np.abs(d - r), 0.0)
    lost = ~valid | (d > PTTR_FACTOR * r)
    n_all = a.size
    n_val = max(int(valid.sum()), 1)
    # AASD per target-step, phase of its worst follower (the lowest phase index: approach first)
    dev_rows = []
    for n in range(log.n_targets):
        for k in range(log.n_steps):
            f = np.flatnonzero(a[k] == n)
            if f.size < 2:
                continue
            dv = log.uav_position_m[k, f, :2] - tgt[k, n]
            dev_rows.append(
                (int(ph[k, f].min()), aasd_deviation_rad(np.arctan2(dv[:, 1], dv[:, 0])))
            )
    dev = np.array(dev_rows) if dev_rows else np.zeros((0, 2))
    met = run_metrics(log)
    print(
        f"PTTR {met['pttr']:.4f}  |d-R| {met['standoff_error_m']:.1f} m  AASD "
        f"{met['aasd_rad']:.4f} (on station {met['aasd_on_station_rad']:.4f})  ASD "
        f"{met['asd_m']:.1f} m  steps>G_TH {met['steps_above_gth']}  incursions "
        f"{met['hard_threat_incursions']}  min hsep {met['min_horizontal_separation_m']:.0f} m"
        f"  least hill clearance {min_hard_clearance_m(log):.1f} m"
    )
    print(
        f"{'phase':9s} {'UAV-steps':>9s} {'PTTR lost':>9s} {'|d-R| share':>11s} "
        f"{'|d-R| mean':>10s} {'tgt-steps':>9s} {'AASD share':>10s} {'AASD mean':>9s}"
    )
    for i, name in enumerate(PHASES):
        m_ = ph == i
        nd = dev[:, 0] == i if dev.size else np.zeros(0, bool)
        print(
            f"{name:9s} {int(m_.sum()):9d} {np.sum(lost & m_) / n_all:9.4f} "
            f"{err[m_].sum() / n_val:11.1f} {err[m_].mean() if m_.any() else 0:10.1f} "
            f"{int(nd.sum()):9d} {dev[nd, 1].sum() / max(len(dev), 1):10.4f} "
            f"{dev[nd, 1].mean() if nd.any() else 0:9.4f}"
        )
    print(f"{'unalloc':9s} {int((~valid).sum()):9d} {np.sum(~valid) / n_all:9.4f}")
    if per_window:
        for s in range(a.shape[1]):
            lk = lost[:, s]
            k = 0
            while k < lk.size:
                if not lk[k]:
                    k += 1
                    continue
                j = k
                while j < lk.size and lk[j]:
                    j += 1
                seg = ph[k:j, s]
                names = ",".join(sorted({PHASES[q] if q >= 0 else "unalloc" for q in seg}))
                print(
                    f"uav{s + 1} t {log.time_s[k]:6.0f}-{log.time_s[j - 1]:6.0f} s "
                    f"({j - k:3d} steps) target {a[k, s] + 1} max d {np.nanmax(d[k:j, s]):5.0f} m "
                    f"{names}"
                )
                k = j


def ring_options(items: list[str]) -> dict[str, float | bool]:
    """``NAME=VALUE`` items as RingGuidance keyword arguments (numbers, or true / false)."""
    out: dict[str, float | bool] = {}
    names = set(RingGuidance.__dataclass_fields__)
    for item in items:
        name, sep, value = item.partition("=")
        if not sep or name not in names or name.startswith("_"):
            raise SystemExit(
                f"--ring-option: {item!r}: expected NAME=VALUE, NAME a RingGuidance option"
            )
        low = value.strip().lower()
        out[name] = low == "true" if low in ("true", "false") else float(value)
    return out


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--mission", required=True)
    ap.add_argument("--guidance", default="ring")
    ap.add_argument("--alpha", type=float, default=1.0)
    ap.add_argument("--seed", type=int, default=1)
    ap.add_argument("--noise-deg", type=float, default=None, help="estimates at this sigma "
                    "instead of true target states")  # fmt: skip
    ap.add_argument("--settle-m", type=float, default=150.0)
    ap.add_argument("--log", default=None, help="save the run's RunLog here (.npz)")
    ap.add_argument("--from-log", default=None, help="report on a saved RunLog instead")
    ap.add_argument("--per-window", action="store_true")
    ap.add_argument("--ring-option", action="append", default=[], metavar="NAME=VALUE")
    ap.add_argument("--wind-mps", type=float, default=0.0, help="steady wind speed (m/s)")
    ap.add_argument("--wind-from-deg", type=float, default=0.0, help="where it blows from")
    args = ap.parse_args()
    m = load_mission(args.mission, include_truth=True)
    m = with_alpha(replace(m, params=replace(m.params, guidance=args.guidance)), args.alpha)
    if args.wind_mps > 0.0:
        m = with_wind(m, args.wind_mps, args.wind_from_deg, True)
    # the evaluator's pipeline (learned response), the ring's options changed where asked
    pipe = Pipeline(m, response=ResponseLearner.from_mission(m, True))
    opts = ring_options(args.ring_option)
    if opts:
        if not isinstance(pipe.stage, RingGuidance):
            raise SystemExit("--ring-option: the guidance is not the ring")
        pipe.stage = replace(pipe.stage, **opts)  # type: ignore[arg-type]
    if args.from_log:
        log = RunLog.load(args.from_log)
    elif args.noise_deg is None:
        log, _ = run_closed_loop(
            m, args.seed, noise_sigma_rad=0.0, true_trajectories=True, pipeline=pipe
        )
    else:
        sigma = np.deg2rad(args.noise_deg)
        log, _ = run_closed_loop(m, args.seed, noise_sigma_rad=sigma, pipeline=pipe)
    if args.log:
        log.save(args.log)
    report(log, m, args.settle_m, args.per_window)


if __name__ == "__main__":
    main()
