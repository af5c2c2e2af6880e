"""The live map's static layer, computed once per mission from the feed's snapshot (pure).

:func:`map_layer` turns the snapshot's ``mission`` and ``threats`` (see
:func:`gcs.feed.schema.threats_payload`) into what the browser draws without computing anything:
the hard threats' ellipses as polylines (the ground footprint and the cross-section at the
fleet's flight altitude, eq. 2), the soft-threat field's contour lines (total G, eq. 3-4) with
the G_TH level marked, and the map's extent. Frame: the local ENU plane about the mission
origin; every coordinate sent to the page is in kilometres (x east, y north).

The threat field is rebuilt with :class:`gcs.threats.ThreatMap` (the same code the pipeline
uses), the contour lines traced by contourpy (matplotlib's contour generator).
"""

from __future__ import annotations

import math
from collections.abc import Mapping, Sequence
from typing import Any

import contourpy
import numpy as np
from numpy.typing import NDArray

from gcs.frames import compass_deg_to_paper
from gcs.mission import HardThreat, SoftThreat
from gcs.threats import ThreatMap

FloatArray = NDArray[np.float64]

KM = 1e-3
CONTOUR_GRID = 240  # grid points per axis of the soft-threat field
ELLIPSE_POINTS = 72  # vertices of a hard-threat polyline
SOFT_REACH_SIGMA = 4.0  # the field is sampled out to this many sigma of each soft threat
N_SOFT_LEVELS = 5  # contour levels of G below its maximum (0.1 .. 0.82 of it)


class MapError(ValueError):
    """The snapshot's mission or threats cannot be drawn (missing or malformed fields)."""


def _f(x: Any, what: str) -> float:
    try:
        v = float(x)
    except (TypeError, ValueError):
        raise MapError(f"threats: {what}: expected a number, got {x!r}") from None
    if not math.isfinite(v):
        raise MapError(f"threats: {what}: expected a finite number, got {x!r}")
    return v


def threat_map_from_payload(threats: Mapping[str, Any]) -> ThreatMap:
    """The :class:`ThreatMap` of a ``threats`` payload (hard: centre ``x_m``/``y_m``, base at
    z = 0, ``semi_axes_m``, compass ``yaw_deg`` of the a-axis; soft: centre, ``covariance_m2``
    (ENU, m^2), ``intensity``)."""
    hard = []
    for i, h in enumerate(threats.get("hard") or []):
        axes = h.get("semi_axes_m") or []
        if len(axes) != 3:
            raise MapError(f"threats: hard[{i}]: semi_axes_m: expected 3 numbers, got {axes!r}")
        yaw = h.get("yaw_deg")
        hard.append(
            HardThreat(
                str(h.get("name", f"hard{i}")),
                (_f(h.get("x_m"), f"hard[{i}].x_m"), _f(h.get("y_m"), f"hard[{i}].y_m"), 0.0),
                (
                    _f(axes[0], f"hard[{i}].semi_axes_m"),
                    _f(axes[1], f"hard[{i}].semi_axes_m"),
                    _f(axes[2], f"hard[{i}].semi_axes_m"),
                ),
                float(compass_deg_to_paper(_f(yaw, f"hard[{i}].yaw_deg")))
                if yaw is not None
                else 0.0,
            )
        )
    soft = []
    for i, s in enumerate(threats.get("soft") or []):
        cov = np.asarray(s.get("covariance_m2"), dtype=float)
        if cov.shape != (2, 2) or not np.all(np.isfinite(cov)):
            raise MapError(f"threats: soft[{i}]: covariance_m2: expected a 2x2 matrix")
        soft.append(
            SoftThreat(
                str(s.get("name", f"soft{i}")),
                (_f(s.get("x_m"), f"soft[{i}].x_m"), _f(s.get("y_m"), f"soft[{i}].y_m")),
                cov,
                _f(s.get("intensity", 1.0), f"soft[{i}].intensity"),
            )
        )
    return ThreatMap.build(tuple(hard), tuple(soft))


def _km_points(xy: Any) -> list[list[float]]:
    """(K, 2) metres -> [[x_km, y_km], ...] rounded to the metre."""
    return np.round(np.asarray(xy, dtype=float) * KM, 3).tolist()


def hard_polylines(tm: ThreatMap, z_m: float) -> list[list[list[float]] | None]:
    """Each hard threat's horizontal cross-section at height ``z_m`` (eq. 2) as a closed
    polyline in km (:data:`ELLIPSE_POINTS` vertices); None where z is above its top."""
    if tm.n_hard == 0:
        return []
    centres, shape, valid = tm.cross_section(np.asarray(float(z_m)))
    t = np.linspace(0.0, 2.0 * math.pi, ELLIPSE_POINTS, endpoint=False)
    circle = np.stack([np.cos(t), np.sin(t)], axis=-1)  # (P, 2)
    out: list[list[list[float]] | None] = []
    for m in range(tm.n_hard):
        if not valid[m]:
            out.append(None)
            continue
        w, v = np.linalg.eigh(shape[m])  # P(z) = V diag(w) V^T
        pts = centres[m] + (circle * np.sqrt(np.maximum(w, 0.0))) @ v.T
        out.append(_km_points(pts))
    return out


def soft_bounds_m(tm: ThreatMap) -> tuple[float, float, float, float] | None:
    """(x0, x1, y0, y1) metres holding every soft threat out to :data:`SOFT_REACH_SIGMA`."""
    if tm.soft_center_m.shape[0] == 0:
        return None
    r = SOFT_REACH_SIGMA * tm.soft_sigma_max_m[:, None]
    lo = np.min(tm.soft_center_m - r, axis=0)
    hi = np.max(tm.soft_center_m + r, axis=0)
    return float(lo[0]), float(hi[0]), float(lo[1]), float(hi[1])


def soft_contours(
    tm: ThreatMap, g_th: float | None, grid: int = CONTOUR_GRID
) -> list[dict[str, Any]]:
    """Contour lines of the total soft threat G (eq. 4): :data:`N_SOFT_LEVELS` levels from
    0.1 of its maximum, plus G = G_TH (``g_th``; marked ``"g_th": true``) when the field
    reaches it. Each entry: ``{"level", "g_th", "lines": [polyline km, ...]}``."""
    b = soft_bounds_m(tm)
    if b is None:
        return []
    gx = np.linspace(b[0], b[1], grid)
    gy = np.linspace(b[2], b[3], grid)
    xx, yy = np.meshgrid(gx, gy)
    g = tm.soft_g(np.stack([xx, yy], axis=-1))
    gmax = float(np.max(g))
    if not gmax > 0.0:
        return []
    gen = contourpy.contour_generator(xx, yy, g, line_type=contourpy.LineType.Separate)
    levels = [(float(v), False) for v in np.linspace(0.1 * gmax, gmax, N_SOFT_LEVELS + 1)[:-1]]
    if g_th is not None and math.isfinite(g_th) and float(np.min(g)) < g_th < gmax:
        levels.append((float(g_th), True))
    out = []
    for level, is_th in levels:
        lines = [_km_points(seg) for seg in gen.lines(level) if len(seg) >= 2]
        out.append({"level": round(level, 4), "g_th": is_th, "lines": lines})
    return out


def _extent_km(
    tm: ThreatMap, points_m: Sequence[Sequence[float]]
) -> tuple[float, float, float, float]:
    """A padded bounding box (km) of the threats' footprints, the soft threats' 2-sigma
    discs and ``points_m`` (positions known when the map is made)."""
    pts: list[FloatArray] = []
    if tm.n_hard:
        r = tm.hard_reach_m[:, None]
        pts += [tm.hard_center_m[:, :2] - r, tm.hard_center_m[:, :2] + r]
    if tm.soft_center_m.shape[0]:
        r = 2.0 * tm.soft_sigma_max_m[:, None]
        pts += [tm.soft_center_m - r, tm.soft_center_m + r]
    p = np.asarray(points_m, dtype=float).reshape(-1, 2) if len(points_m) else np.zeros((0, 2))
    pts.append(p[np.all(np.isfinite(p), axis=1)])
    allp = np.concatenate(pts, axis=0)
    if allp.size == 0:
        return -1.0, 1.0, -1.0, 1.0
    lo, hi = allp.min(axis=0) * KM, allp.max(axis=0) * KM
    pad = max(0.05 * float(np.max(hi - lo)), 0.5)
    return (
        round(float(lo[0] - pad), 3),
        round(float(hi[0] + pad), 3),
        round(float(lo[1] - pad), 3),
        round(float(hi[1] + pad), 3),
    )


def map_layer(
    mission: Mapping[str, Any],
    threats: Mapping[str, Any],
    flight_z_m: float | None = None,
    points_m: Sequence[Sequence[float]] = (),
) -> dict[str, Any]:
    """The ``map`` message of the page: mission facts, extent (km), hard threats (``ground``:
    footprint at z = 0; ``section``: at ``flight_z_m``, the fleet's height above the origin,
    when known), soft-threat contours (:func:`soft_contours`) and the soft threats' centres.

    Raises :class:`MapError` when the threats payload is malformed.
    """
    tm = threat_map_from_payload(threats)
    g_th = mission.get("g_th")
    g_th_v = float(g_th) if isinstance(g_th, (int, float)) else None
    ground = hard_polylines(tm, 0.0)
    section = hard_polylines(tm, flight_z_m) if flight_z_m is not None else [None] * tm.n_hard
    hard = [
        {
            "name": str(h.get("name", "")),
            "ground": ground[i],
            "section": section[i],
            "height_km": round(float(tm.hard_semi_axes_m[i, 2]) * KM, 3),
        }
        for i, h in enumerate(threats.get("hard") or [])
    ]
    soft = [
        {
            "name": str(s.get("name", "")),
            "x": round(float(tm.soft_center_m[i, 0]) * KM, 3),
            "y": round(float(tm.soft_center_m[i, 1]) * KM, 3),
            "intensity": float(tm.soft_intensity[i]),
        }
        for i, s in enumerate(threats.get("soft") or [])
    ]
    x0, x1, y0, y1 = _extent_km(tm, points_m)
    return {
        "type": "map",
        "mission": {
            "name": mission.get("name"),
            "uavs": [u.get("name") for u in mission.get("uavs") or []],
            "targets": [t.get("name") for t in mission.get("targets") or []],
            "dt_s": mission.get("dt_s"),
            "duration_s": mission.get("duration_s"),
            "standoff_km": (
                round(float(mission["standoff_m"]) * KM, 3)
                if isinstance(mission.get("standoff_m"), (int, float))
                else None
            ),
            "coverage_k": mission.get("coverage_k"),
            "g_th": g_th_v,
        },
        "extent_km": {"x0": x0, "x1": x1, "y0": y0, "y1": y1},
        "flight_z_km": round(flight_z_m * KM, 3) if flight_z_m is not None else None,
        "hard": hard,
        "soft": soft,
        "contours": soft_contours(tm, g_th_v),
    }


__all__ = [
    "MapError",
    "hard_polylines",
    "map_layer",
    "soft_bounds_m",
    "soft_contours",
    "threat_map_from_payload",
]
