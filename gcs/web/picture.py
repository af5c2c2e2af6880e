"""The live map's model: the latest feed payloads of one mission, shaped for the page (pure).

:class:`LivePicture` takes the status feed's payloads (:mod:`gcs.feed.schema`: the snapshot,
each UAV's state, each target's estimate, the allocation, the health) and keeps what the page
draws: positions in the local ENU plane in kilometres (x east, y north, about the mission
origin), each UAV's trail, each target's estimate history and predicted path, the allocation
lines, health and the problems list. :meth:`LivePicture.state_message` is the ``state`` message
pushed to the browser every step; :meth:`LivePicture.map_message` the ``map`` message (threats,
contours: :mod:`gcs.web.map_layer`), rebuilt only when the mission changes or the fleet's flight
altitude becomes known.

The health payload's ``problems`` (a list of ``{"code", "severity", "subject", "message",
"since_s"}``) is shown when present and tolerated when absent or malformed; the picture adds its
own ``gcs_lost`` problem while the daemon's liveliness token is gone.
"""

from __future__ import annotations

import json
import logging
import math
import time
from collections import deque
from collections.abc import Mapping
from typing import Any

import numpy as np

from gcs.feed.schema import SCHEMA_VERSION
from gcs.frames import LocalFrame
from gcs.mission import GeodeticOrigin
from gcs.web.map_layer import KM, MapError, map_layer

log = logging.getLogger(__name__)

TRAIL_POINTS = 400  # points kept per UAV trail (and per target's estimate history)
PREDICT_HORIZON_S = 60.0  # length of a target's drawn predicted path, seconds
FLIGHT_Z_REMAP_M = 50.0  # the map's hard-threat section follows the fleet's height by this much
SEVERITIES = ("error", "warning")


def _num(x: Any) -> float | None:
    if isinstance(x, bool) or x is None:
        return None
    try:
        v = float(x)
    except (TypeError, ValueError):
        return None
    return v if math.isfinite(v) else None


def _r(x: float | None, nd: int = 4) -> float | None:
    return None if x is None else round(x, nd)


def normalise_problems(health: Mapping[str, Any] | None) -> list[dict[str, Any]]:
    """The health payload's ``problems`` as a clean list, errors first then oldest first.

    Absent or not a list: ``[]``. An entry that is not an object is skipped; a missing
    ``code`` becomes ``"unknown"``, an unknown severity ``"warning"``, a missing message the
    code, a non-numeric ``since_s`` None.
    """
    raw = (health or {}).get("problems")
    if not isinstance(raw, list):
        return []
    out = []
    for p in raw:
        if not isinstance(p, Mapping):
            continue
        code = str(p.get("code") or "unknown")
        sev = str(p.get("severity") or "warning").lower()
        subject = p.get("subject")
        out.append(
            {
                "code": code,
                "severity": sev if sev in SEVERITIES else "warning",
                "subject": None if subject is None else str(subject),
                "message": str(p.get("message") or code),
                "since_s": _num(p.get("since_s")),
            }
        )
    out.sort(
        key=lambda p: (
            SEVERITIES.index(p["severity"]),
            p["since_s"] if p["since_s"] is not None else math.inf,
        )
    )
    return out


class LivePicture:
    """What the page shows of one mission; fed payload by payload, read as messages.

    Not thread-safe: one owner (the server's feed task) applies payloads and builds messages.
    """

    def __init__(
        self, trail_points: int = TRAIL_POINTS, predict_horizon_s: float = PREDICT_HORIZON_S
    ) -> None:
        self.trail_points = int(trail_points)
        self.predict_horizon_s = float(predict_horizon_s)
        self.mission: dict[str, Any] | None = None
        self.threats: dict[str, Any] | None = None
        self.frame: LocalFrame | None = None
        self.origin_alt_m = 0.0
        self.uavs: dict[str, dict[str, Any]] = {}
        self.targets: dict[str, dict[str, Any]] = {}
        self.allocation: dict[str, Any] | None = None
        self.health: dict[str, Any] | None = None
        self.gcs_alive: bool | None = None
        self.time_s: float | None = None
        self.steps = 0
        self.ignored = 0  # payloads of other missions, other schemas, unknown kinds
        self.last_update_wall: float | None = None
        # trails as JSON text per point ("[x,y]" km, "null": a break), encoded once when added,
        # so that a step's state message joins strings instead of re-encoding every point
        self.trails: dict[str, deque[str]] = {}
        self.target_trails: dict[str, deque[str]] = {}
        self.map_version = 0
        self._map: dict[str, Any] | None = None
        self._map_z_m: float | None = None
        self._last_t: dict[tuple[int, str], float] = {}
        self._last_xy: dict[tuple[int, str], tuple[float, float]] = {}  # last known position

    # ---- input ---------------------------------------------------------------------------------
    @property
    def mission_name(self) -> str | None:
        return None if self.mission is None else str(self.mission.get("name"))

    def reset(self) -> None:
        """Forget everything (another mission is being shown)."""
        self.__init__(self.trail_points, self.predict_horizon_s)  # type: ignore[misc]

    def apply_snapshot(self, snap: Mapping[str, Any]) -> bool:
        """A ``snapshot`` payload (first contact, or the daemon came back); True when valid.

        A snapshot of another mission than the one shown replaces it (trails cleared). The
        latest payloads inside are applied like samples; trails are continued, with a break
        when the snapshot's time is older than what is shown (the daemon restarted its clock).
        """
        if snap.get("schema") != SCHEMA_VERSION or snap.get("kind") != "snapshot":
            self.ignored += 1
            return False
        mission = snap.get("mission")
        if not isinstance(mission, Mapping) or "name" not in mission:
            self.ignored += 1
            return False
        if self.mission is not None and str(mission.get("name")) != self.mission_name:
            log.info("web: mission %s replaces %s", mission.get("name"), self.mission_name)
            self.reset()
        new_static = dict(mission) != self.mission or dict(snap.get("threats") or {}) != (
            self.threats or {}
        )
        self.mission = dict(mission)
        self.threats = dict(snap.get("threats") or {"hard": [], "soft": []})
        origin = mission.get("origin") or {}
        try:
            o = GeodeticOrigin(float(origin["lat"]), float(origin["lon"]), float(origin["alt_m"]))
            self.frame = LocalFrame(o)
            self.origin_alt_m = o.alt_m
        except (KeyError, TypeError, ValueError):
            self.frame = None
        if new_static:
            self._map = None
        for group in ("uavs", "targets"):
            for p in (snap.get(group) or {}).values():
                if isinstance(p, Mapping):
                    self._apply_sample(p)
        for key in ("allocation", "health"):
            p = snap.get(key)
            if isinstance(p, Mapping):
                self._apply_sample(p)
        self.last_update_wall = time.monotonic()
        return True

    def apply(self, payload: Mapping[str, Any]) -> bool:
        """One sample; True when it ends a step (the health, published last each step, or a
        snapshot)."""
        if payload.get("kind") == "snapshot":
            return self.apply_snapshot(payload)
        if payload.get("schema") != SCHEMA_VERSION:
            self.ignored += 1
            return False
        if self.mission is not None and payload.get("mission") != self.mission_name:
            self.ignored += 1
            return False
        ok = self._apply_sample(payload)
        if ok:
            self.last_update_wall = time.monotonic()
        return ok and payload.get("kind") == "health"

    def set_alive(self, alive: bool) -> None:
        self.gcs_alive = bool(alive)

    def _apply_sample(self, p: Mapping[str, Any]) -> bool:
        kind = p.get("kind")
        t = _num(p.get("time_s"))
        if kind == "uav_state":
            name = str(p.get("uav"))
            self.uavs[name] = dict(p)
            self._trail(self.trails, name, self._xy(p), t)
        elif kind == "target_estimate":
            name = str(p.get("target"))
            self.targets[name] = dict(p)
            self._trail(self.target_trails, name, self._xy(p), t)
        elif kind == "allocation":
            self.allocation = dict(p)
        elif kind == "health":
            if t is not None and self.time_s is not None and t < self.time_s:
                log.info("web: mission time went back from %s to %s s", self.time_s, t)
            self.health = dict(p)
            self.steps += 1
        else:
            self.ignored += 1
            return False
        if t is not None:
            self.time_s = t if kind == "health" or self.time_s is None else max(self.time_s, t)
        return True

    def _trail(
        self,
        trails: dict[str, deque[str]],
        name: str,
        xy: tuple[float, float] | None,
        t: float | None,
    ) -> None:
        tr = trails.setdefault(name, deque(maxlen=self.trail_points))
        key = (id(trails), name)
        last_t = self._last_t.get(key)
        if t is not None and last_t is not None and t < last_t and tr and tr[-1] != "null":
            tr.append("null")  # the mission clock went back (daemon restart): break the line
        if t is not None:
            self._last_t[key] = t
        if xy is None:
            return
        self._last_xy[key] = xy
        pt = f"[{round(xy[0], 4)!r},{round(xy[1], 4)!r}]"
        if not tr or tr[-1] != pt:
            tr.append(pt)

    @staticmethod
    def _trails_json(trails: Mapping[str, deque[str]], names: list[str]) -> str:
        """``{"name": [[x, y] | null, ...], ...}`` of ``names``, from the encoded points."""
        return (
            "{" + ",".join(f"{json.dumps(n)}:[{','.join(trails.get(n, ()))}]" for n in names) + "}"
        )

    def _xy(self, p: Mapping[str, Any]) -> tuple[float, float] | None:
        """(x, y) km of a payload: its ``x_m``/``y_m``, else its lat/lon in the mission frame."""
        x, y = _num(p.get("x_m")), _num(p.get("y_m"))
        if x is not None and y is not None:
            return x * KM, y * KM
        lat, lon = _num(p.get("lat")), _num(p.get("lon"))
        if lat is None or lon is None or self.frame is None:
            return None
        e, n, _ = self.frame.to_enu(lat, lon, self.origin_alt_m)
        return float(e) * KM, float(n) * KM

    # ---- output --------------------------------------------------------------------------------
    def flight_z_m(self) -> float | None:
        """The fleet's median height above the origin (m), from the UAVs' reported alt_m."""
        z = [a - self.origin_alt_m for p in self.uavs.values() if (a := _num(p.get("alt_m")))]
        return float(np.median(z)) if z else None

    def map_message(self) -> dict[str, Any] | None:
        """The ``map`` message (None before any snapshot); rebuilt when the mission changed or
        the fleet's height moved by :data:`FLIGHT_Z_REMAP_M` from the one drawn. Each rebuild
        bumps :attr:`map_version`."""
        if self.mission is None:
            return None
        z = self.flight_z_m()
        stale_z = z is not None and (
            self._map_z_m is None or abs(z - self._map_z_m) >= FLIGHT_Z_REMAP_M
        )
        if self._map is None or stale_z:
            pts = [
                (xy[0] / KM, xy[1] / KM)
                for p in list(self.uavs.values()) + list(self.targets.values())
                if (xy := self._xy(p)) is not None
            ]
            try:
                self._map = map_layer(self.mission, self.threats or {}, z, pts)
            except MapError as exc:
                log.warning("web: cannot draw the threats: %s", exc)
                self._map = map_layer(self.mission, {}, None, pts)
            self._map_z_m = z
            self.map_version += 1
            self._map["version"] = self.map_version
        return self._map

    def _uav_view(self, name: str) -> dict[str, Any]:
        p = self.uavs.get(name) or {}
        xy = self._xy(p) if p else None
        last_known = xy is None and (id(self.trails), name) in self._last_xy
        if last_known:  # no position this step (link lost): where it was last seen
            xy = self._last_xy[(id(self.trails), name)]
        alt = _num(p.get("alt_m"))
        return {
            "name": name,
            "sysid": p.get("sysid"),
            "x": _r(xy[0]) if xy else None,
            "y": _r(xy[1]) if xy else None,
            "last_known": last_known,
            "alt_m": _r(alt, 1),
            "z_m": _r(alt - self.origin_alt_m, 1) if alt is not None else None,
            "heading_deg": _num(p.get("heading_deg")),
            "speed_mps": _num(p.get("speed_mps")),
            "case": p.get("case"),
            "link": p.get("link") if p else "unseen",
            "mode": p.get("mode"),
            "active": bool(p.get("active", False)),
            "target": p.get("target"),
            "last_seen_s": _num(p.get("last_seen_s")),
            "cmd_heading_deg": _num(p.get("cmd_heading_deg")),
            "cmd_speed_mps": _num(p.get("cmd_speed_mps")),
            "cmd_alt_m": _num(p.get("cmd_alt_m")),
            "time_s": _num(p.get("time_s")),
        }

    def _target_view(self, name: str, covered: list[str]) -> dict[str, Any]:
        p = self.targets.get(name) or {}
        est = self._xy(p) if p else None
        pred_p = p.get("predicted") if isinstance(p.get("predicted"), Mapping) else None
        pred = self._xy(pred_p) if pred_p else None
        vn, ve = _num(p.get("vn_mps")), _num(p.get("ve_mps"))
        path: list[list[float]] = []
        start = est or pred
        if start is not None:
            path.append([_r(start[0]) or 0.0, _r(start[1]) or 0.0])
            if est is not None and pred is not None:
                path.append([_r(pred[0]) or 0.0, _r(pred[1]) or 0.0])
            if vn is not None and ve is not None:  # p(k+1|k) + v (t - t_k+1), straight
                base = pred or start
                h = self.predict_horizon_s * KM
                path.append([_r(base[0] + ve * h) or 0.0, _r(base[1] + vn * h) or 0.0])
        unc = _num(p.get("uncertainty_m"))
        return {
            "name": name,
            "x": _r(est[0]) if est else None,
            "y": _r(est[1]) if est else None,
            "pred_x": _r(pred[0]) if pred else None,
            "pred_y": _r(pred[1]) if pred else None,
            "uncertainty_km": _r(unc * KM) if unc is not None else None,
            "uncertainty_m": _r(unc, 1),
            "vn_mps": vn,
            "ve_mps": ve,
            "speed_mps": _num(p.get("ground_speed_mps")),
            "heading_deg": _num(p.get("heading_deg")),
            "n_sensors": p.get("n_sensors"),
            "path": path,
            "covered_by": covered,
            "time_s": _num(p.get("time_s")),
        }

    def state_message(self) -> dict[str, Any]:
        """The ``state`` message: every UAV and target (mission order, then any others), the
        allocation lines, health, problems, the daemon's liveliness, the map's version, and
        ``trails`` (UAV -> [[x, y] km | null (a break), ...]) and ``target_trails`` (target ->
        its estimates), oldest first. :meth:`state_json` is the same, serialised."""
        return dict(json.loads(self.state_json()))

    def state_json(self, **extra: Any) -> str:
        """:meth:`state_message` as strict JSON text (``extra`` keys added), built without
        re-encoding the trails."""
        msg = self._state()
        msg.update(extra)
        unames = [u["name"] for u in msg["uavs"]]
        tnames = [t["name"] for t in msg["targets"]]
        head = json.dumps(msg, separators=(",", ":"), allow_nan=False)
        return (
            f'{head[:-1]},"trails":{self._trails_json(self.trails, unames)},'
            f'"target_trails":{self._trails_json(self.target_trails, tnames)}}}'
        )

    def _state(self) -> dict[str, Any]:
        m = self.mission or {}
        unames = [str(u.get("name")) for u in m.get("uavs") or []]
        unames += sorted(n for n in self.uavs if n not in unames)
        tnames = [str(t.get("name")) for t in m.get("targets") or []]
        tnames += sorted(n for n in self.targets if n not in tnames)
        alloc = self.allocation or {}
        coverage = alloc.get("coverage") if isinstance(alloc.get("coverage"), Mapping) else {}
        assignments = alloc.get("assignments")
        if not isinstance(assignments, Mapping):  # before the first allocation: the UAVs' own
            assignments = {n: (self.uavs.get(n) or {}).get("target") for n in unames}
        dummies = (
            alloc.get("dummy_points") if isinstance(alloc.get("dummy_points"), Mapping) else {}
        )
        lines = []
        for u, tgt in assignments.items():
            if tgt is None:
                continue
            d = dummies.get(u) if isinstance(dummies, Mapping) else None
            dxy = self._xy(d) if isinstance(d, Mapping) else None
            lines.append(
                {
                    "uav": str(u),
                    "target": str(tgt),
                    "dummy_x": _r(dxy[0]) if dxy else None,
                    "dummy_y": _r(dxy[1]) if dxy else None,
                }
            )
        h = self.health or {}
        problems = normalise_problems(h)
        if self.gcs_alive is False:
            problems.insert(
                0,
                {
                    "code": "gcs_lost",
                    "severity": "error",
                    "subject": None,
                    "message": "the ground station's liveliness token is gone (daemon stopped "
                    "or unreachable); showing its last picture",
                    "since_s": None,
                },
            )
        keep = (
            "time_s",
            "step_ms",
            "vehicles_online",
            "vehicles_active",
            "vehicles_expected",
            "vehicles_lost",
            "vehicles_unseen",
            "targets_estimated",
            "targets_expected",
            "frames_in",
            "frames_out",
            "rejected",
            "dropped",
            "feed",
        )
        return {
            "type": "state",
            "mission": self.mission_name,
            "time_s": self.time_s,
            "steps": self.steps,
            "gcs_alive": self.gcs_alive,
            "map_version": self.map_version,
            "uavs": [self._uav_view(n) for n in unames],
            "targets": [
                self._target_view(n, [str(x) for x in (coverage or {}).get(n) or []])
                for n in tnames
            ],
            "allocation": lines,
            "coverage_k": alloc.get("coverage_k"),
            "health": {k: h[k] for k in keep if k in h} if h else None,
            "problems": problems,
        }


__all__ = [
    "PREDICT_HORIZON_S",
    "TRAIL_POINTS",
    "LivePicture",
    "normalise_problems",
]
