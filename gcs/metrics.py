"""Run log of one closed-loop run and the evaluation metrics of the paper's Sec. IV-C.

Frames and units: local ENU metres (x east, y north, z up), seconds, radians (azimuths CCW from
+x, as the paper's psi). Every metric below states its exact definition; where the paper is
garbled or open (eq. 53, the pooling over Monte Carlo runs) the choice made is written down.

A :class:`RunLog` is plain numpy arrays so that the daemon can write a truth log
(:meth:`RunLog.save`) and offline tools can read it back (:meth:`RunLog.load`) without pickling.

The per-run values come from :func:`run_metrics` (a JSON-friendly dict, NaN written as ``None``)
and are pooled over Monte Carlo runs by :func:`aggregate` into one row of the evaluate table.
"""

from __future__ import annotations

import math
import os
import warnings
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, fields
from typing import Any

import numpy as np
from numpy.typing import NDArray

from gcs import kernel_config, metrics_kernels
from gcs.crb import bounds_for_log

FloatArray = NDArray[np.float64]
IntArray = NDArray[np.int64]
BoolArray = NDArray[np.bool_]

PTTR_FACTOR = 1.8  # a UAV "tracks" its target within 1.8 R_sf (paper, Sec. IV-C)

_SCALARS = {"g_th": float, "standoff_m": float, "true_trajectories": bool}


@dataclass
class RunLog:
    """The record of one closed-loop run: K steps, S UAVs, N targets (all numpy arrays).

    Attributes (shapes, units):
        time_s: (K,) mission time of each step, s.
        uav_position_m: (K, S, 3) UAV positions, ENU m.
        uav_heading_rad: (K, S) paper psi, rad CCW from east.
        uav_speed_mps: (K, S) airspeed, m/s.
        target_true_m: (K, N, 3) true target positions, ENU m.
        target_estimate_m: (K, N, 3) ANLSE estimate at t_k; NaN where no estimate that step.
        target_predicted_m: (K, N, 3) prediction for t_k made at step k-1; NaN at k = 0.
        assignment: (K, S) allocated target index of each UAV, -1 for none.
        case: (K, S) guidance case 1..4 of Table 1 (0: inactive).
        n_sensors: (K, N) detections associated with each target by the pipeline.
        detected: (K, S, N) truth: sensor s really detected target n at step k.
        soft_threat: (K, S) total soft threat G at the UAV (eq. 4).
        g_th: soft-threat threshold G_TH(alpha) of the run.
        hard_incursion: (K, S) truth: the UAV is inside a hard threat (F >= 0, eq. 1).
        standoff_m: R_sf, m.
        true_trajectories: True for the reference mode (true target states replace estimates).
        hard_clearance_m: (K, S) truth: least hard-threat clearance of the UAV's path during
            step k (m, :meth:`gcs.threats.ThreatMap.hard_clearance_m`: the growth of the
            threat's semi-axes that reaches it, the guidance's margin sense); NaN: not recorded.
    """

    time_s: FloatArray
    uav_position_m: FloatArray
    uav_heading_rad: FloatArray
    uav_speed_mps: FloatArray
    target_true_m: FloatArray
    target_estimate_m: FloatArray
    target_predicted_m: FloatArray
    assignment: IntArray
    case: IntArray
    n_sensors: IntArray
    detected: BoolArray
    soft_threat: FloatArray
    g_th: float
    hard_incursion: BoolArray
    standoff_m: float
    true_trajectories: bool
    hard_clearance_m: FloatArray | None = None
    # (K, S) |estimated - true| wind at each UAV (m/s, gcs.pipeline.wind); NaN: not recorded
    wind_error_mps: FloatArray | None = None

    def __post_init__(self) -> None:
        f = np.float64
        if self.hard_clearance_m is None:
            self.hard_clearance_m = np.full(np.shape(self.hard_incursion), np.nan)
        if self.wind_error_mps is None:
            self.wind_error_mps = np.full(np.shape(self.hard_incursion), np.nan)
        self.wind_error_mps = np.asarray(self.wind_error_mps, f)
        self.hard_clearance_m = np.asarray(self.hard_clearance_m, f)
        self.time_s = np.asarray(self.time_s, f)
        self.uav_position_m = np.asarray(self.uav_position_m, f)
        self.uav_heading_rad = np.asarray(self.uav_heading_rad, f)
        self.uav_speed_mps = np.asarray(self.uav_speed_mps, f)
        self.target_true_m = np.asarray(self.target_true_m, f)
        self.target_estimate_m = np.asarray(self.target_estimate_m, f)
        self.target_predicted_m = np.asarray(self.target_predicted_m, f)
        self.assignment = np.asarray(self.assignment, np.int64)
        self.case = np.asarray(self.case, np.int64)
        self.n_sensors = np.asarray(self.n_sensors, np.int64)
        self.detected = np.asarray(self.detected, bool)
        self.soft_threat = np.asarray(self.soft_threat, f)
        self.hard_incursion = np.asarray(self.hard_incursion, bool)
        self.g_th = float(self.g_th)
        self.standoff_m = float(self.standoff_m)
        self.true_trajectories = bool(self.true_trajectories)
        k, s, n = self.n_steps, self.n_uavs, self.n_targets
        expected = {
            "time_s": (k,),
            "uav_position_m": (k, s, 3),
            "uav_heading_rad": (k, s),
            "uav_speed_mps": (k, s),
            "target_true_m": (k, n, 3),
            "target_estimate_m": (k, n, 3),
            "target_predicted_m": (k, n, 3),
            "assignment": (k, s),
            "case": (k, s),
            "n_sensors": (k, n),
            "detected": (k, s, n),
            "soft_threat": (k, s),
            "hard_incursion": (k, s),
            "hard_clearance_m": (k, s),
            "wind_error_mps": (k, s),
        }
        for name, shape in expected.items():
            got = getattr(self, name).shape
            if got != shape:
                raise ValueError(f"RunLog.{name} has shape {got}, expected {shape}")

    @property
    def n_steps(self) -> int:
        return int(self.time_s.shape[0])

    @property
    def n_uavs(self) -> int:
        return int(self.uav_position_m.shape[1])

    @property
    def n_targets(self) -> int:
        return int(self.target_true_m.shape[1])

    def save(self, path: str | os.PathLike[str]) -> None:
        """Write the log with ``np.savez_compressed`` (scalars as 0-d arrays, no pickle)."""
        arrays = {f.name: np.asarray(getattr(self, f.name)) for f in fields(self)}
        with open(path, "wb") as fh:  # a file object: numpy would otherwise append ".npz"
            np.savez_compressed(fh, **arrays)  # type: ignore[arg-type]

    @classmethod
    def load(cls, path: str | os.PathLike[str]) -> RunLog:
        """Read a log written by :meth:`save`."""
        with np.load(path, allow_pickle=False) as z:
            kw: dict[str, Any] = {}
            for f in fields(cls):
                if f.name not in z.files and f.name in ("hard_clearance_m", "wind_error_mps"):
                    continue  # a log from before the clearance / wind error was recorded
                a = z[f.name]
                kw[f.name] = _SCALARS[f.name](a.item()) if f.name in _SCALARS else a
        return cls(**kw)


# ---- estimation ---------------------------------------------------------------------------------
def estimation_errors_m(log: RunLog) -> FloatArray:
    """Per-step 3-D estimation error ||p_hat_n(k) - p_n(k)|| (m), (K, N); NaN: no estimate."""
    return np.linalg.norm(log.target_estimate_m - log.target_true_m, axis=-1)


def armse_m(log: RunLog) -> FloatArray:
    """Per-target RMSE of one run (m), shape (N,).

    RMSE_n = sqrt( mean_{k in E_n} ||p_hat_n(k) - p_n(k)||^2 ) with E_n the steps at which the
    pipeline produced an estimate of target n (non-NaN), and ||.|| the full 3-D Euclidean norm.
    The estimates are 3-D (ANLSE solves for x, y, z) and the targets are on the surface, so an
    error in altitude is a real estimation error and is counted. NaN where E_n is empty.
    The paper's "average RMSE" (ARMSE) is the mean of these per-run values over the Monte Carlo
    runs; that averaging is done by :func:`aggregate`.
    """
    e = estimation_errors_m(log)
    have = np.isfinite(e)
    cnt = have.sum(axis=0)
    sq = np.where(have, e, 0.0) ** 2
    with np.errstate(invalid="ignore", divide="ignore"):
        out = np.sqrt(sq.sum(axis=0) / cnt)
    return np.where(cnt > 0, out, np.nan)


def error_percentiles_m(log: RunLog) -> FloatArray:
    """Median and 95th percentile (m) of the per-step 3-D error of each target, shape (N, 2).

    Over the same steps as :func:`armse_m` (those with an estimate); linear interpolation
    (``np.percentile`` default). NaN rows where a target never had an estimate.
    """
    e = estimation_errors_m(log)
    out = np.full((log.n_targets, 2), np.nan)
    for n in range(log.n_targets):
        en = e[:, n][np.isfinite(e[:, n])]
        if en.size:
            out[n] = np.percentile(en, [50.0, 95.0])
    return out


def prediction_rmse_m(log: RunLog) -> FloatArray:
    """Per-target RMS 3-D error (m) of the one-step prediction p_hat_n(k|k-1), shape (N,).

    sqrt(mean over steps with a finite prediction of ||p_hat_n(k|k-1) - p_n(k)||^2); NaN if none.
    """
    e = np.linalg.norm(log.target_predicted_m - log.target_true_m, axis=-1)
    have = np.isfinite(e)
    cnt = have.sum(axis=0)
    with np.errstate(invalid="ignore", divide="ignore"):
        out = np.sqrt((np.where(have, e, 0.0) ** 2).sum(axis=0) / cnt)
    return np.where(cnt > 0, out, np.nan)


# ---- track continuity ---------------------------------------------------------------------------
LOST_ERROR_M = 1000.0  # an estimate farther than this from its target does not hold it
SWAP_M = 300.0  # an estimate this close to another target (and farther from its own) is swapped


def availability(log: RunLog) -> FloatArray:
    """(N,) fraction of the steps at which target n has an estimate (non-NaN)."""
    if log.n_steps == 0:
        return np.full(log.n_targets, np.nan)
    return np.all(np.isfinite(log.target_estimate_m), axis=-1).mean(axis=0)


def _held(log: RunLog) -> BoolArray:
    """(K, N) target n has an estimate within LOST_ERROR_M (3-D) of its true position."""
    e = estimation_errors_m(log)
    return np.isfinite(e) & (np.nan_to_num(e, nan=np.inf) <= LOST_ERROR_M)


def track_lost_s(log: RunLog) -> FloatArray:
    """(N,) seconds during which target n was not held: steps without an estimate within
    ``LOST_ERROR_M`` of the truth (none at all, or one that wandered off), times the step."""
    if log.n_steps < 2:
        return np.zeros(log.n_targets)
    dt = float(np.median(np.diff(log.time_s)))
    return (~_held(log)).sum(axis=0) * dt


def permanent_losses(log: RunLog) -> int:
    """Targets not held (see :func:`track_lost_s`) at any step of the last 25% of the mission."""
    k0 = int(np.floor(0.75 * log.n_steps))
    if log.n_steps == 0:
        return 0
    return int((~_held(log)[k0:].any(axis=0)).sum())


def identity_swaps(log: RunLog) -> int:
    """Times an estimate was taken over by another target: the number of onsets (False -> True
    per target) of "the estimate of n lies within ``SWAP_M`` of another target m's true position
    and farther from n's own than from m's"."""
    n = log.n_targets
    if n < 2 or log.n_steps == 0:
        return 0
    est = log.target_estimate_m  # (K, N, 3)
    d = np.linalg.norm(est[:, :, None, :] - log.target_true_m[:, None, :, :], axis=-1)  # (K,N,M)
    own = np.diagonal(d, axis1=1, axis2=2)  # (K, N)
    other = np.where(np.eye(n, dtype=bool)[None], np.inf, np.nan_to_num(d, nan=np.inf))
    near = other.min(axis=2)
    swapped = np.isfinite(own) & (near <= SWAP_M) & (near < own)
    prev = np.vstack([np.zeros((1, n), bool), swapped[:-1]])
    return int(np.count_nonzero(swapped & ~prev))


# ---- following ----------------------------------------------------------------------------------
def _allocated_horizontal_distance_m(log: RunLog) -> FloatArray:
    """(K, S) horizontal distance of each UAV to the TRUE position of its allocated target.

    NaN where the UAV has no allocation (assignment -1).
    """
    a = log.assignment
    valid = (a >= 0) & (a < log.n_targets)
    idx = np.where(valid, a, 0)
    tgt = np.take_along_axis(log.target_true_m, idx[..., None], axis=1)  # (K, S, 3)
    d = np.linalg.norm(log.uav_position_m[..., :2] - tgt[..., :2], axis=-1)
    return np.where(valid, d, np.nan)


def asd_m(log: RunLog) -> float:
    """Average standoff distance (m), eq. 51-52, restated.

    ASD_s = mean over the steps k at which UAV s has an allocated target n(s, k) of the
    HORIZONTAL distance || (p_s(k) - p_n(k))_xy || to that target's TRUE position; ASD = mean over
    the UAVs s that were allocated at least once of ASD_s. Ideal: R_sf.

    Horizontal, not 3-D: the UAVs fly 0.5-1.5 km above surface targets, so a 3-D distance could
    never reach R_sf = 0.5 km for the upper UAVs, whereas the paper reports ASD down to 0.68 km and
    calls R_sf its ideal; the standoff circle of eq. 32 is a horizontal circle. The paper's eq. 51
    divides by all K steps with delta_sn = 0 for an unallocated UAV; here unallocated steps are
    left out instead (identical when every UAV is always allocated, as in the paper).
    """
    d = _allocated_horizontal_distance_m(log)
    have = np.isfinite(d)
    cnt = have.sum(axis=0)
    per_uav = np.where(have, d, 0.0).sum(axis=0) / np.maximum(cnt, 1)
    if not np.any(cnt > 0):
        return math.nan
    return float(np.mean(per_uav[cnt > 0]))


def pttr(log: RunLog) -> float:
    """Persistent tracking time ratio (dimensionless, 0..1), Sec. IV-C.

    PTTR_s = (number of steps k with an allocated target and horizontal distance (as in
    :func:`asd_m`) to its true position <= 1.8 R_sf) / K; PTTR = mean over all S UAVs.
    An unallocated step counts as not tracking.
    """
    if log.n_steps == 0 or log.n_uavs == 0:
        return math.nan
    d = _allocated_horizontal_distance_m(log)
    ok = np.isfinite(d) & (np.nan_to_num(d, nan=np.inf) <= PTTR_FACTOR * log.standoff_m)
    return float(np.mean(ok.mean(axis=0)))


def _wrap_2pi(a: FloatArray) -> FloatArray:
    return np.mod(a, 2.0 * np.pi)


def aasd_deviation_rad(azimuths_rad: Sequence[float] | FloatArray) -> float:
    """Angular-spacing deviation (rad) of one target's followers at one step (eq. 53 restated).

    With S_n = number of azimuths, sorted ascending in [0, 2 pi): gaps g_i = phi_{i+1} - phi_i
    (i < S_n) and the wrap gap 2 pi - (phi_last - phi_first).
    S_n = 2: | min(g, 2 pi - g) - pi/2 | for the one gap g = phi_2 - phi_1.
    S_n > 2: mean over the S_n cyclic gaps of | g_i - 2 pi / S_n |.
    NaN for S_n < 2.
    """
    phi = np.sort(_wrap_2pi(np.asarray(azimuths_rad, float)))
    m = phi.size
    if m < 2:
        return math.nan
    if m == 2:
        g = float(phi[1] - phi[0])
        return abs(min(g, 2.0 * math.pi - g) - math.pi / 2.0)
    gaps = np.append(np.diff(phi), 2.0 * np.pi - (phi[-1] - phi[0]))
    return float(np.mean(np.abs(gaps - 2.0 * np.pi / m)))


def aasd_per_target_rad(log: RunLog) -> FloatArray:
    """AASD_n (rad) of each target, shape (N,); see :func:`aasd_rad`. NaN: never >= 2 followers."""
    steps = _aasd_steps(log)
    if steps is None:
        return aasd_per_target_rad_reference(log)
    dev = steps[0]
    out = np.full(log.n_targets, np.nan)
    for n in range(log.n_targets):
        devs = dev[:, n][np.isfinite(dev[:, n])]
        if devs.size:
            out[n] = float(np.mean(devs))
    return out


def _aasd_steps(log: RunLog) -> tuple[FloatArray, NDArray[np.bool_]] | None:
    """The AASD deviation of every step and target (K, N) and whether all the target's
    followers were on station, compiled (:func:`gcs.metrics_kernels.aasd_steps`, the same
    numbers bit for bit); None where the kernels are off or cannot match numpy exactly (the
    callers then run their numpy reference). The azimuths are numpy's, as the reference's."""
    if not kernel_config.enabled() or log.n_steps == 0 or log.n_targets == 0:
        return None
    assign = np.asarray(log.assignment, np.int64)  # (K, S)
    tgt = np.asarray(log.target_true_m, float)
    k_idx = np.arange(log.n_steps)[:, None]
    own = tgt[k_idx, np.clip(assign, 0, log.n_targets - 1), :2]  # (K, S, 2) each UAV's target
    d = np.asarray(log.uav_position_m, float)[:, :, :2] - own
    az = np.arctan2(d[..., 1], d[..., 0])
    far = np.hypot(d[..., 0], d[..., 1]) > PTTR_FACTOR * log.standoff_m
    dev, station, exact = metrics_kernels.aasd_steps(assign, az, far, log.n_targets)
    return (dev, station) if exact else None


def aasd_per_target_rad_reference(log: RunLog) -> FloatArray:
    """:func:`aasd_per_target_rad` in numpy, step by step (the reference of the kernel)."""
    out = np.full(log.n_targets, np.nan)
    for n in range(log.n_targets):
        devs = []
        for k in range(log.n_steps):
            foll = np.flatnonzero(log.assignment[k] == n)
            if foll.size < 2:
                continue
            d = log.uav_position_m[k, foll, :2] - log.target_true_m[k, n, :2]
            devs.append(aasd_deviation_rad(np.arctan2(d[:, 1], d[:, 0])))
        if devs:
            out[n] = float(np.mean(devs))
    return out


def aasd_rad(log: RunLog) -> float:
    """Average angular spacing deviation (rad), eq. 53 restated (the extracted eq. is garbled).

    At step k let the followers of target n be the UAVs with assignment == n, S_n(k) of them.
    For S_n(k) >= 2, take each follower's azimuth phi as seen from the TRUE target position,
    phi = atan2(y_s - y_n, x_s - x_n), wrapped into [0, 2 pi) and sorted ascending; the gaps are
    g_i = phi_{i+1} - phi_i for i = 1..S_n - 1 and the wrap gap 2 pi - (phi_last - phi_first).
    If S_n = 2, the deviation is | min(g, 2 pi - g) - pi/2 | for the one gap g = phi_2 - phi_1
    (ideal spacing pi/2, eq. 34). If S_n > 2, the deviation is the mean over the S_n cyclic gaps
    of | g_i - 2 pi / S_n |. AASD_n = mean of the deviation over the steps where it exists
    (S_n(k) >= 2); AASD = mean over the targets for which AASD_n exists. Ideal 0; NaN if no
    target ever had two followers.
    """
    return _aasd_of(aasd_per_target_rad(log))


def _aasd_of(per: FloatArray) -> float:
    """AASD (rad) from the per-target AASD_n: their mean where they exist."""
    return float(np.nanmean(per)) if np.any(np.isfinite(per)) else math.nan


def standoff_error_m(log: RunLog) -> float:
    """Mean standoff error (m): mean |d - R_sf| with d as in :func:`asd_m` (horizontal distance to
    the allocated target's TRUE position), per UAV over its allocated steps, then over the UAVs
    allocated at least once. Ideal 0; NaN if no UAV was ever allocated."""
    d = _allocated_horizontal_distance_m(log)
    have = np.isfinite(d)
    cnt = have.sum(axis=0)
    if not np.any(cnt > 0):
        return math.nan
    per_uav = np.where(have, np.abs(d - log.standoff_m), 0.0).sum(axis=0) / np.maximum(cnt, 1)
    return float(np.mean(per_uav[cnt > 0]))


def aasd_on_station_rad(log: RunLog) -> float:
    """AASD (rad) as :func:`aasd_rad` but only over the steps at which every follower of the
    target is on station (within 1.8 R_sf of it, the PTTR test): the formation's quality once it
    has formed, without the approach and the catching up. NaN where no such step exists."""
    steps = _aasd_steps(log)
    if steps is None:
        return aasd_on_station_rad_reference(log)
    dev, station = steps
    per = []
    for n in range(log.n_targets):
        devs = dev[:, n][np.isfinite(dev[:, n]) & station[:, n]]
        if devs.size:
            per.append(float(np.mean(devs)))
    return float(np.mean(per)) if per else math.nan


def aasd_on_station_rad_reference(log: RunLog) -> float:
    """:func:`aasd_on_station_rad` in numpy, step by step (the reference of the kernel)."""
    lim = PTTR_FACTOR * log.standoff_m
    per = []
    for n in range(log.n_targets):
        devs = []
        for k in range(log.n_steps):
            foll = np.flatnonzero(log.assignment[k] == n)
            if foll.size < 2:
                continue
            d = log.uav_position_m[k, foll, :2] - log.target_true_m[k, n, :2]
            if np.any(np.hypot(d[:, 0], d[:, 1]) > lim):
                continue
            devs.append(aasd_deviation_rad(np.arctan2(d[:, 1], d[:, 0])))
        if devs:
            per.append(float(np.mean(devs)))
    return float(np.mean(per)) if per else math.nan


def path_length_m(log: RunLog) -> float:
    """Total 3-D path length (m) of all UAVs: sum over s and k >= 1 of ||p_s(k) - p_s(k-1)||."""
    if log.n_steps < 2:
        return 0.0
    return float(np.linalg.norm(np.diff(log.uav_position_m, axis=0), axis=-1).sum())


def ttlr(
    est_logs: Sequence[RunLog] | RunLog,
    true_logs: Sequence[RunLog] | RunLog,
    paired: bool = False,
) -> float:
    """Total trajectory length ratio (dimensionless), Sec. IV-C.

    Paper: total path length of all UAVs with estimated trajectories divided by the same with
    true trajectories. Over Monte Carlo runs (default, ``paired=False``): the ratio of the mean
    totals, mean_r L(est_r) / mean_r L(true_r) (equal to the ratio of sums when the run counts
    match). This needs no pairing (the true-trajectory reference is noise-free, so one reference
    run can serve many estimated runs) and is not dominated by a single short reference run.
    ``paired=True``: mean over r of L(est_r) / L(true_r), the logs paired by position.
    """
    est = [est_logs] if isinstance(est_logs, RunLog) else list(est_logs)
    tru = [true_logs] if isinstance(true_logs, RunLog) else list(true_logs)
    return ttlr_from_lengths(
        [path_length_m(e) for e in est], [path_length_m(t) for t in tru], paired=paired
    )


def ttlr_from_lengths(
    est_lengths_m: Sequence[float], true_lengths_m: Sequence[float], paired: bool = False
) -> float:
    """:func:`ttlr` from precomputed total path lengths (m); same two conventions."""
    e = np.asarray(est_lengths_m, float)
    t = np.asarray(true_lengths_m, float)
    if e.size == 0 or t.size == 0:
        return math.nan
    if paired:
        if e.size != t.size:
            raise ValueError(f"paired TTLR needs equal run counts, got {e.size} and {t.size}")
        with np.errstate(divide="ignore", invalid="ignore"):
            return float(np.mean(e / t))
    tm = float(np.mean(t))
    return float(np.mean(e)) / tm if tm > 0 else math.nan


# ---- safety -------------------------------------------------------------------------------------
def hard_threat_incursions(log: RunLog) -> int:
    """Number of (step, UAV) samples inside a hard threat (``log.hard_incursion`` True)."""
    return int(np.count_nonzero(log.hard_incursion))


def incursion_events(log: RunLog) -> int:
    """Number of entries into hard threats: False -> True transitions per UAV, summed over UAVs.

    A UAV already inside at the first step counts as one entry.
    """
    h = log.hard_incursion
    if h.shape[0] == 0:
        return 0
    prev = np.vstack([np.zeros((1, h.shape[1]), bool), h[:-1]])
    return int(np.count_nonzero(h & ~prev))


def steps_above_gth(log: RunLog) -> int:
    """Number of (step, UAV) samples with total soft threat G at the UAV >= G_TH (log.g_th)."""
    return int(np.count_nonzero(log.soft_threat >= log.g_th))


def min_hard_clearance_m(log: RunLog) -> float:
    """Least hard-threat clearance (m) over all steps and UAVs (``log.hard_clearance_m``, the
    guidance's margin sense; negative: inside); NaN where it was not recorded."""
    c = np.asarray(log.hard_clearance_m, float)
    if c.size == 0 or not np.isfinite(c).any():
        return math.nan
    return float(np.nanmin(c))


def min_separation_m(log: RunLog) -> float:
    """Minimum over steps and UAV pairs of the 3-D distance between UAVs (m); inf if S < 2."""
    s = log.n_uavs
    if s < 2 or log.n_steps == 0:
        return math.inf
    i, j = np.triu_indices(s, k=1)
    d = np.linalg.norm(log.uav_position_m[:, i] - log.uav_position_m[:, j], axis=-1)
    return float(np.nanmin(d))


def min_horizontal_separation_m(log: RunLog) -> float:
    """Minimum over steps and UAV pairs of the HORIZONTAL distance between UAVs (m), whatever
    their altitudes (two UAVs passing over each other show here, not in the 3-D minimum);
    inf if S < 2."""
    s = log.n_uavs
    if s < 2 or log.n_steps == 0:
        return math.inf
    i, j = np.triu_indices(s, k=1)
    dxy = log.uav_position_m[:, i, :2] - log.uav_position_m[:, j, :2]
    return float(np.nanmin(np.hypot(dxy[..., 0], dxy[..., 1])))


# ---- one run, many runs -------------------------------------------------------------------------
def jsonable(x: Any) -> Any:
    """Nested dicts and lists with numpy values made plain and NaN/inf as None (strict JSON)."""
    if isinstance(x, dict):
        return {str(k): jsonable(v) for k, v in x.items()}
    if isinstance(x, np.ndarray):
        return jsonable(x.tolist())
    if isinstance(x, list | tuple):
        return [jsonable(v) for v in x]
    if isinstance(x, bool | np.bool_):
        return bool(x)
    if isinstance(x, int | np.integer):
        return int(x)
    if isinstance(x, float | np.floating):
        v = float(x)
        return v if math.isfinite(v) else None
    return x


def _num(x: Any) -> FloatArray:
    """Inverse of :func:`jsonable` for numbers: None -> NaN."""
    if isinstance(x, list | tuple):
        return np.array([_num(v) for v in x], dtype=float)
    return np.asarray(np.nan if x is None else x, dtype=float)


def wind_error_rms_mps(log: RunLog) -> float:
    """RMS over steps and UAVs of the wind estimate's error |w_hat - w| (m/s); NaN: none."""
    e = np.asarray(log.wind_error_mps, float)
    e = e[np.isfinite(e)]
    return float(np.sqrt(np.mean(e * e))) if e.size else math.nan


def run_metrics(
    log: RunLog,
    sigma_az_rad: float | FloatArray | None = None,
    sigma_el_rad: float | FloatArray | None = None,
) -> dict[str, Any]:
    """All metrics of one run as a JSON-friendly dict (NaN and inf written as ``None``).

    Keys: armse_m (per-target RMSE list, m), error_median_m, error_p95_m (per-target lists, m),
    prediction_rmse_m (per-target list, m), asd_m, aasd_rad, aasd_per_target_rad (list),
    aasd_on_station_rad, standoff_error_m, pttr, path_length_m, hard_threat_incursions,
    incursion_events, steps_above_gth, min_separation_m, min_horizontal_separation_m,
    min_hard_clearance_m (m, NaN when not recorded), wind_error_rms_mps (m/s, NaN when not
    recorded), n_steps, n_uavs, n_targets,
    true_trajectories, and, when both sigmas are given (rad, scalar or per UAV (S,)), crb_m
    (per-target list, :func:`gcs.crb.crb_for_log`); availability and track_lost_s (per
    target), permanent_losses, identity_swaps, and with the sigmas also crb_median_m, pcrb_m and
    pcrb_median_m (:func:`gcs.crb.pcrb_for_log`).
    """
    pct = error_percentiles_m(log)
    aasd_per = aasd_per_target_rad(log)  # (aasd_rad's too: computed once)
    row: dict[str, Any] = {
        "armse_m": armse_m(log),
        "error_median_m": pct[:, 0],
        "error_p95_m": pct[:, 1],
        "prediction_rmse_m": prediction_rmse_m(log),
        "asd_m": asd_m(log),
        "aasd_rad": _aasd_of(aasd_per),
        "aasd_per_target_rad": aasd_per,
        "aasd_on_station_rad": aasd_on_station_rad(log),
        "standoff_error_m": standoff_error_m(log),
        "pttr": pttr(log),
        "path_length_m": path_length_m(log),
        "hard_threat_incursions": hard_threat_incursions(log),
        "incursion_events": incursion_events(log),
        "steps_above_gth": steps_above_gth(log),
        "min_separation_m": min_separation_m(log),
        "min_horizontal_separation_m": min_horizontal_separation_m(log),
        "min_hard_clearance_m": min_hard_clearance_m(log),
        "wind_error_rms_mps": wind_error_rms_mps(log),
        "n_steps": log.n_steps,
        "n_uavs": log.n_uavs,
        "n_targets": log.n_targets,
        "true_trajectories": log.true_trajectories,
    }
    row["availability"] = availability(log)
    row["track_lost_s"] = track_lost_s(log)
    row["permanent_losses"] = permanent_losses(log)
    row["identity_swaps"] = identity_swaps(log)
    if sigma_az_rad is not None and sigma_el_rad is not None:
        # crb_m, crb_median_m, pcrb_m, pcrb_median_m: crb_for_log / pcrb_for_log, each
        # bound's recursion run once for both its RMS and its median
        row.update(bounds_for_log(log, sigma_az_rad, sigma_el_rad))
    return {k: jsonable(v) for k, v in row.items()}


def _mean_over_runs(rows: Sequence[Mapping[str, Any]], key: str) -> Any:
    """nanmean over runs of a scalar or per-target list; None where every run lacks it."""
    vals = [_num(r[key]) for r in rows if key in r]
    if not vals:
        return None
    a = np.stack(vals)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", RuntimeWarning)  # all-NaN columns: mean of empty slice
        m = np.nanmean(a, axis=0)
    return jsonable(m)


def aggregate(
    rows: Sequence[Mapping[str, Any]],
    true_rows: Sequence[Mapping[str, Any]] | None = None,
    *,
    noise_deg: float | None = None,
    alpha: float | None = None,
    crb_m: Sequence[float] | FloatArray | None = None,
    paired_ttlr: bool = False,
) -> dict[str, Any]:
    """One evaluate-table row from the per-run dicts of :func:`run_metrics` (one cell).

    Args:
        rows: :func:`run_metrics` of the R runs of this cell (noise level, alpha).
        true_rows: :func:`run_metrics` of the true-trajectory reference runs at the same alpha;
            needed for TTLR (None: ttlr is None). For the noise-0 cell pass the rows themselves.
        noise_deg, alpha: labels of the cell, copied into the row.
        crb_m: per-target bound to report; None takes the mean over runs of the rows' crb_m.
        paired_ttlr: TTLR convention, see :func:`ttlr` (default: ratio of mean totals).

    Returns keys: noise_deg, alpha, runs; armse_m (per target: mean over runs of the per-run RMSE,
    the paper's ARMSE, m); armse_median_m and armse_p95_m (per target: mean over runs of the
    per-run median / 95th percentile of the per-step error, m); ttlr; asd_m, aasd_rad,
    aasd_on_station_rad, standoff_error_m, pttr (means over runs); hard_threat_incursions,
    incursion_events, steps_above_gth (totals over runs); wind_error_rms_mps (mean over runs of
    the per-run RMS error of the wind estimate, m/s); min_separation_m,
    min_horizontal_separation_m and min_hard_clearance_m (minima over runs); crb_m (per target,
    m: mean over runs of the per-run RMS per-scan CRB, directly comparable with armse_m); pcrb_m
    (the same for the posterior CRB); availability, track_lost_s (per target, means over runs);
    permanent_losses (total lost target-runs), lost_runs (runs with at least one),
    identity_swaps (total). Means
    skip runs where a value is missing (None/NaN); a value missing in every run is None.
    """
    out: dict[str, Any] = {
        "noise_deg": None if noise_deg is None else float(noise_deg),
        "alpha": None if alpha is None else float(alpha),
        "runs": len(rows),
        "armse_m": _mean_over_runs(rows, "armse_m"),
        "armse_median_m": _mean_over_runs(rows, "error_median_m"),
        "armse_p95_m": _mean_over_runs(rows, "error_p95_m"),
        "ttlr": None,
        "asd_m": _mean_over_runs(rows, "asd_m"),
        "aasd_rad": _mean_over_runs(rows, "aasd_rad"),
        "aasd_on_station_rad": _mean_over_runs(rows, "aasd_on_station_rad"),
        "standoff_error_m": _mean_over_runs(rows, "standoff_error_m"),
        "pttr": _mean_over_runs(rows, "pttr"),
        "hard_threat_incursions": int(sum(int(r["hard_threat_incursions"]) for r in rows)),
        "incursion_events": int(sum(int(r.get("incursion_events", 0)) for r in rows)),
        "steps_above_gth": int(sum(int(r["steps_above_gth"]) for r in rows)),
        "wind_error_rms_mps": _mean_over_runs(rows, "wind_error_rms_mps"),
        "min_separation_m": None,
        "min_horizontal_separation_m": None,
        "crb_m": None,
        "crb_median_m": _mean_over_runs(rows, "crb_median_m"),
        "pcrb_m": _mean_over_runs(rows, "pcrb_m"),
        "pcrb_median_m": _mean_over_runs(rows, "pcrb_median_m"),
        "availability": _mean_over_runs(rows, "availability"),
        "track_lost_s": _mean_over_runs(rows, "track_lost_s"),
        "permanent_losses": int(sum(int(r.get("permanent_losses", 0)) for r in rows)),
        "lost_runs": int(sum(1 for r in rows if int(r.get("permanent_losses", 0)) > 0)),
        "identity_swaps": int(sum(int(r.get("identity_swaps", 0)) for r in rows)),
    }
    seps = [
        float(_num(r["min_separation_m"])) for r in rows if r.get("min_separation_m") is not None
    ]
    out["min_separation_m"] = jsonable(min(seps)) if seps else None
    hseps = [
        float(_num(r["min_horizontal_separation_m"]))
        for r in rows
        if r.get("min_horizontal_separation_m") is not None
    ]
    out["min_horizontal_separation_m"] = jsonable(min(hseps)) if hseps else None
    clears = [
        float(_num(r["min_hard_clearance_m"]))
        for r in rows
        if r.get("min_hard_clearance_m") is not None
    ]
    out["min_hard_clearance_m"] = jsonable(min(clears)) if clears else None
    if true_rows is not None:
        out["ttlr"] = jsonable(
            ttlr_from_lengths(
                [float(r["path_length_m"]) for r in rows],
                [float(r["path_length_m"]) for r in true_rows],
                paired=paired_ttlr,
            )
        )
    if crb_m is not None:
        out["crb_m"] = jsonable(np.asarray(crb_m, float))
    else:
        out["crb_m"] = _mean_over_runs(rows, "crb_m")
    return out
