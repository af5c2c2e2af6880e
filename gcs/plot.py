"""Figures of a run: the trajectory map (paper Fig. 7-8) and the estimation error (Fig. 11).

Rendering uses matplotlib's object API with the Agg canvas (no pyplot, no display, no global
backend switch), so it is safe in a daemon, in tests and in threads. Axes are in km (ENU: x east,
y north); the data stay in metres.
"""

from __future__ import annotations

import math
import os
from collections.abc import Mapping, Sequence
from typing import Any

import numpy as np
from matplotlib.backends.backend_agg import FigureCanvasAgg
from matplotlib.figure import Figure
from matplotlib.lines import Line2D
from matplotlib.patches import Ellipse, Patch
from numpy.typing import NDArray

from gcs.metrics import RunLog, estimation_errors_m
from gcs.threats import ThreatMap

FloatArray = NDArray[np.float64]

_KM = 1e-3
_GRID = 220  # soft-threat contour grid per axis
_LEGEND_EACH = 8  # up to this many targets (UAVs), each gets its own legend entry


def _save(fig: Figure, path: str | os.PathLike[str]) -> None:
    FigureCanvasAgg(fig)
    fig.savefig(os.fspath(path), dpi=110, bbox_inches="tight")


def _finite_xy(*arrays: FloatArray) -> FloatArray:
    pts = [np.asarray(a, float).reshape(-1, np.asarray(a).shape[-1])[:, :2] for a in arrays]
    allp = np.concatenate(pts, axis=0) if pts else np.zeros((0, 2))
    return allp[np.all(np.isfinite(allp), axis=1)]


def _extent(log: RunLog, tm: ThreatMap) -> tuple[float, float, float, float]:
    """Map bounds (m): trajectories and threat footprints, with a margin."""
    pts = [_finite_xy(log.uav_position_m, log.target_true_m)]
    if tm.n_hard:
        r = np.max(tm.hard_semi_axes_m[:, :2], axis=1)[:, None]
        pts.append(tm.hard_center_m[:, :2] - r)
        pts.append(tm.hard_center_m[:, :2] + r)
    if tm.soft_center_m.shape[0]:
        pts.append(tm.soft_center_m)
    p = np.concatenate(pts, axis=0)
    if p.size == 0:
        return -1000.0, 1000.0, -1000.0, 1000.0
    lo, hi = p.min(axis=0), p.max(axis=0)
    pad = max(0.06 * float(np.max(hi - lo)), 500.0)
    return float(lo[0] - pad), float(hi[0] + pad), float(lo[1] - pad), float(hi[1] + pad)


def _ellipse_patches(tm: ThreatMap, z: float, **kw: object) -> list[Ellipse]:
    """Cross-sections of the hard threats at altitude z as patches (km)."""
    centres, shape, valid = tm.cross_section(np.asarray(z, float))
    out = []
    for m in range(tm.n_hard):
        if not valid[m]:
            continue
        w, v = np.linalg.eigh(shape[m])
        w = np.maximum(w, 0.0)
        ang = math.degrees(math.atan2(v[1, 1], v[0, 1]))  # major axis = largest eigenvalue
        out.append(
            Ellipse(
                (centres[m, 0] * _KM, centres[m, 1] * _KM),
                width=2.0 * math.sqrt(w[1]) * _KM,
                height=2.0 * math.sqrt(w[0]) * _KM,
                angle=ang,
                **kw,
            )
        )
    return out


def plot_trajectories(
    log: RunLog,
    threat_map: ThreatMap,
    path: str | os.PathLike[str],
    title: str = "",
    uav_altitude_m: float | None = None,
) -> None:
    """Draw the run as a map (like the paper's Fig. 7-8) and write it to ``path`` (PNG etc.).

    Hard threats: filled ellipses, the cross-section at ground level (z = 0) when
    ``uav_altitude_m`` is None, else at that altitude (with the ground footprint dashed); the
    legend says which. Soft threats: contour lines of total G (eq. 4) with the G_TH level
    (``log.g_th``) bold. True target paths solid, estimates as dots, UAV paths one colour each;
    start marked with a circle, end with a square (UAVs) or triangle (targets). Axes in km,
    equal aspect.
    """
    fig = Figure(figsize=(10.5, 8.0))
    ax = fig.add_subplot(1, 1, 1)
    x0, x1, y0, y1 = _extent(log, threat_map)
    handles: list[Patch | Line2D] = []

    if threat_map.n_hard:
        z = 0.0 if uav_altitude_m is None else float(uav_altitude_m)
        for e in _ellipse_patches(threat_map, z, facecolor="0.55", edgecolor="0.25", alpha=0.7):
            ax.add_patch(e)
        label = (
            "hard threat (ground section)"
            if uav_altitude_m is None
            else f"hard threat (section at z = {z / 1000.0:.2f} km)"
        )
        handles.append(Patch(facecolor="0.55", edgecolor="0.25", alpha=0.7, label=label))
        if uav_altitude_m is not None:
            for e in _ellipse_patches(
                threat_map, 0.0, fill=False, edgecolor="0.35", linestyle="--", linewidth=0.8
            ):
                ax.add_patch(e)
            handles.append(
                Line2D([], [], color="0.35", linestyle="--", lw=0.8, label="hard threat footprint")
            )

    if threat_map.soft_center_m.shape[0]:
        gx = np.linspace(x0, x1, _GRID)
        gy = np.linspace(y0, y1, _GRID)
        xx, yy = np.meshgrid(gx, gy)
        g = threat_map.soft_g(np.stack([xx, yy], axis=-1))
        gmax = float(np.nanmax(g)) if g.size else 0.0
        if gmax > 0.0:
            levels = np.linspace(0.1 * gmax, gmax, 6)[:-1]
            ax.contour(
                xx * _KM, yy * _KM, g, levels=levels, colors="tab:red", linewidths=0.6, alpha=0.6
            )
            handles.append(
                Line2D([], [], color="tab:red", lw=0.6, alpha=0.6, label="soft threat G")
            )
            if np.isfinite(log.g_th) and float(np.nanmin(g)) < log.g_th < gmax:
                ax.contour(
                    xx * _KM, yy * _KM, g, levels=[log.g_th], colors="darkred", linewidths=2.2
                )
                handles.append(
                    Line2D([], [], color="darkred", lw=2.2, label=f"G = G_TH ({log.g_th:.2f})")
                )

    # a legend entry per target and UAV up to _LEGEND_EACH of them; a large fleet is labelled
    # once per kind, so that the legend still fits beside the map
    each_t = log.n_targets <= _LEGEND_EACH
    each_u = log.n_uavs <= _LEGEND_EACH
    tcolors = ["black", "tab:brown", "tab:olive", "tab:gray", "tab:pink"]
    for n in range(log.n_targets):
        c = tcolors[n % len(tcolors)]
        tr = log.target_true_m[:, n] * _KM
        true_label = f"target {n + 1} true" if each_t else ("targets, true" if n == 0 else None)
        ax.plot(tr[:, 0], tr[:, 1], "-", color=c, lw=1.8, label=true_label)
        est = log.target_estimate_m[:, n] * _KM
        ok = np.all(np.isfinite(est[:, :2]), axis=1)
        if np.any(ok):
            ax.plot(
                est[ok, 0],
                est[ok, 1],
                ".",
                color=c,
                ms=2.0,
                alpha=0.6,
                label=f"target {n + 1} estimate" if each_t else ("estimates" if n == 0 else None),
            )
        fin = np.flatnonzero(np.all(np.isfinite(tr[:, :2]), axis=1))
        if fin.size:
            ax.plot(*tr[fin[0], :2], "o", color=c, ms=7, mfc="none", mew=1.5)
            ax.plot(*tr[fin[-1], :2], "^", color=c, ms=8)

    cmap = ["tab:blue", "tab:orange", "tab:green", "tab:purple", "tab:cyan", "gold", "tab:red"]
    for s in range(log.n_uavs):
        c = cmap[s % len(cmap)]
        p = log.uav_position_m[:, s] * _KM
        uav_label = f"UAV {s + 1}" if each_u else (f"UAVs ({log.n_uavs})" if s == 0 else None)
        ax.plot(p[:, 0], p[:, 1], "-", color=c, lw=1.0, label=uav_label)
        fin = np.flatnonzero(np.all(np.isfinite(p[:, :2]), axis=1))
        if fin.size:
            ax.plot(*p[fin[0], :2], "o", color=c, ms=6)
            ax.plot(*p[fin[-1], :2], "s", color=c, ms=6)

    handles.append(Line2D([], [], marker="o", ls="", color="0.3", label="start"))
    handles.append(Line2D([], [], marker="s", ls="", color="0.3", label="end (UAV)"))
    handles.append(Line2D([], [], marker="^", ls="", color="0.3", label="end (target)"))
    line_handles, _ = ax.get_legend_handles_labels()
    # outside the map, so no path or threat is hidden behind it
    ax.legend(
        handles=line_handles + handles, loc="upper left", bbox_to_anchor=(1.02, 1.0), fontsize=8
    )
    ax.set_xlim(x0 * _KM, x1 * _KM)
    ax.set_ylim(y0 * _KM, y1 * _KM)
    ax.set_aspect("equal", adjustable="box")
    ax.set_xlabel("x east (km)")
    ax.set_ylabel("y north (km)")
    mode = "true trajectories" if log.true_trajectories else "estimated trajectories"
    ax.set_title(title or f"Standoff following ({mode})")
    ax.grid(True, lw=0.3, alpha=0.5)
    fig.tight_layout()
    _save(fig, path)


def plot_errors(log: RunLog, path: str | os.PathLike[str], title: str = "") -> None:
    """Per-target 3-D estimation error ||p_hat - p|| (m) against time (like the paper's Fig. 11).

    One panel per target; steps without an estimate are left as gaps and marked along the
    bottom; the run's RMSE, median and 95th percentile are in each panel's title.
    """
    n = max(log.n_targets, 1)
    fig = Figure(figsize=(8.0, 2.6 * n))
    e = estimation_errors_m(log)
    t = log.time_s
    for i in range(log.n_targets):
        ax = fig.add_subplot(n, 1, i + 1)
        ei = e[:, i]
        ok = np.isfinite(ei)
        ax.plot(t, ei, "-", color="tab:blue", lw=0.9)
        if np.any(ok):
            ax.plot(t[ok], ei[ok], ".", color="tab:blue", ms=2.0)
            rmse = math.sqrt(float(np.mean(ei[ok] ** 2)))
            med, p95 = np.percentile(ei[ok], [50.0, 95.0])
            ax.set_title(
                f"target {i + 1}: RMSE {rmse:.0f} m, median {med:.0f} m, p95 {p95:.0f} m",
                fontsize=9,
            )
            top = float(np.max(ei[ok]))
        else:
            ax.set_title(f"target {i + 1}: no estimate", fontsize=9)
            top = 1.0
        miss = ~ok
        if np.any(miss):
            ax.plot(
                t[miss], np.zeros(int(miss.sum())), "|", color="tab:red", ms=6, label="no estimate"
            )
            ax.legend(loc="upper right", fontsize=7)
        ax.set_ylim(0.0, 1.05 * max(top, 1.0))
        ax.set_ylabel("error (m)")
        ax.grid(True, lw=0.3, alpha=0.5)
        if i == log.n_targets - 1:
            ax.set_xlabel("time (s)")
    if title:
        fig.suptitle(title)
    fig.tight_layout()
    _save(fig, path)


def plot_bench(
    cases: Sequence[Mapping[str, Any]],
    path: str | os.PathLike[str],
    targets_ms: dict[int, float] | None = None,
    title: str = "",
) -> None:
    """The pipeline cases of ``standoff-gcs bench``: where a step's time goes, and how it grows.

    Left: each case's mean step split into its stages, as shares of the step (stacked bars).
    Right: step p50 and p99 (ms, log scale) against the number of UAVs (log scale), with the
    per-case targets ``targets_ms`` (UAVs -> ms) as markers. ``cases`` are the ``cases`` rows of
    the bench JSON (``uavs``, ``targets``, ``step_ms_p50``, ``step_ms_p99``, ``stages``).
    """
    fig = Figure(figsize=(10.0, 3.8))
    ax, ax2 = fig.add_subplot(1, 2, 1), fig.add_subplot(1, 2, 2)
    labels = [f"{c['uavs']}x{c['targets']}" for c in cases]
    stages = list(cases[0]["stages"]) if cases else []
    shares = np.array([[float(c["stages"][s]) for s in stages] for c in cases])
    shares = 100.0 * shares / np.maximum(shares.sum(axis=1, keepdims=True), 1e-12)
    bottom = np.zeros(len(cases))
    colors = ["tab:blue", "tab:orange", "tab:green", "tab:red", "tab:purple", "tab:brown"]
    for i, s in enumerate(stages):
        ax.bar(labels, shares[:, i], bottom=bottom, label=s, color=colors[i % len(colors)])
        bottom += shares[:, i]
    ax.set_ylabel("share of the mean step (%)")
    ax.set_xlabel("UAVs x targets")
    ax.set_ylim(0.0, 100.0)
    ax.legend(loc="upper left", bbox_to_anchor=(1.0, 1.0), fontsize=8)
    uavs = np.array([float(c["uavs"]) for c in cases])
    p50 = np.array([float(c["step_ms_p50"]) for c in cases])
    p99 = np.array([float(c["step_ms_p99"]) for c in cases])
    ax2.loglog(uavs, p50, "o-", color="tab:blue", label="step p50")
    ax2.loglog(uavs, p99, "s--", color="tab:red", label="step p99")
    filt = [(float(c["uavs"]), c.get("step_ms_p99_replay_min")) for c in cases]
    filt = [(u, float(v)) for u, v in filt if v is not None]
    if filt:
        fx, fy = zip(*filt, strict=True)
        ax2.loglog(fx, fy, "s", mfc="none", color="tab:red", label="p99, noise filtered")
    if targets_ms:
        tx = np.array(sorted(targets_ms), float)
        ax2.loglog(tx, [targets_ms[int(x)] for x in tx], "v", color="k", label="p99 target")
    ax2.set_xticks(uavs, labels)
    ax2.minorticks_off()
    ax2.set_xlabel("UAVs x targets")
    ax2.set_ylabel("pipeline step (ms)")
    ax2.grid(True, which="both", lw=0.3, alpha=0.5)
    ax2.legend(fontsize=8)
    if title:
        fig.suptitle(title)
    fig.tight_layout()
    _save(fig, path)
