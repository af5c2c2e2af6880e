"""Health: what the daemon sees going wrong, said once when it starts and once when it ends.

:class:`Health` owns the daemon's :class:`~gcs.daemon.problems.Problems` inputs other than mode
changes (:mod:`gcs.daemon.modes`): unknown systems talking, vehicles lost and heard again
(:meth:`Health.check_links` returns the :class:`LinkChange` values for the daemon to act on),
clocks that cannot be synchronised and synchronise again (:meth:`Health.clock_sync`), and what
each step shows (incomplete, late, a target uncovered or covered by fewer than K UAVs, a step that
failed). :meth:`Health.coverage` is the lost vehicles and uncovered targets of the counters.
"""

from __future__ import annotations

import logging
from dataclasses import dataclass
from typing import Any

import numpy as np

from gcs.daemon.problems import STEP_LATE_S, UNKNOWN_QUIET_S, Problems
from gcs.daemon.vehicles import VehicleRegistry, VehicleState
from gcs.mission import Mission
from gcs.types import StepOutput

log = logging.getLogger(__name__)


@dataclass(frozen=True)
class LinkChange:
    """Vehicle ``sysid`` went silent for ``lost_after_s`` (``online=False``) or was heard again."""

    sysid: int
    name: str
    online: bool


class Health:
    """The problems of one daemon's fleet, links and steps (see module docs)."""

    def __init__(
        self,
        mission: Mission,
        registry: VehicleRegistry,
        problems: Problems,
        scan_timeout_s: float,
        late_s: float = STEP_LATE_S,
    ) -> None:
        self.mission = mission
        self.registry = registry
        self.problems = problems
        self.scan_timeout_s = float(scan_timeout_s)
        self.late_s = float(late_s)
        self._online: dict[int, bool] = {}
        self._unknown_heard: dict[int, float] = {}  # unknown system id -> wall time last heard

    # ---- links ---------------------------------------------------------------------------------
    def unknown_system(self, sysid: int, now: float, t_s: float) -> None:
        """A frame of a system the mission does not know arrived at wall time ``now``."""
        first = sysid not in self._unknown_heard
        self._unknown_heard[sysid] = now
        if first or not self.problems.is_open("unknown_system", f"system {sysid}"):
            self.problems.raise_(
                "unknown_system",
                f"system {sysid}",
                f"unknown system {sysid} is talking (not in the mission): its frames are refused",
                t_s,
                sysid=sysid,
            )

    def check_links(self, now: float, t_s: float, flying: bool) -> list[LinkChange]:
        """Unknown systems gone quiet; with ``flying`` (the mission is not over) the vehicles
        lost or heard again since the last call."""
        for sysid, heard in list(self._unknown_heard.items()):
            if now - heard > UNKNOWN_QUIET_S:
                del self._unknown_heard[sysid]
                self.problems.clear("unknown_system", f"system {sysid}", t_s, "silent since")
        if not flying:
            return []  # the mission is flown: vehicles going quiet now are not lost
        out: list[LinkChange] = []
        reg = self.registry
        for v in reg.by_sysid.values():
            online = v.online(now, reg.lost_after_s)
            was = self._online.get(v.sysid)
            self._online[v.sysid] = online
            if was is None or was == online:
                continue
            ids: dict[str, Any] = {"sysid": v.sysid, "uav": v.name}
            if online:
                log.info(
                    "%s (system %d) heard again: rejoins the allocation",
                    v.name,
                    v.sysid,
                    extra={"t_s": t_s, **ids},
                )
                self.problems.clear("vehicle_lost", v.name, t_s, "heard again", **ids)
            else:
                self.problems.raise_(
                    "vehicle_lost",
                    v.name,
                    f"{v.name} (system {v.sysid}) silent for {reg.lost_after_s:g} s: "
                    "lost, allocation re-runs without it",
                    t_s,
                    **ids,
                )
            out.append(LinkChange(v.sysid, v.name, online))
        return out

    # ---- clocks --------------------------------------------------------------------------------
    def clock_sync(self, v: VehicleState, synced: bool, why: str, t_s: float) -> None:
        """Vehicle ``v``'s clock mapping onto the mission clock was lost (``synced=False``,
        ``why`` says how) or found again: the ``clock_unsynced`` problem opens or closes."""
        ids: dict[str, Any] = {"sysid": v.sysid, "uav": v.name}
        if synced:
            self.problems.clear("clock_unsynced", v.name, t_s, why, **ids)
            return
        msg = f"{v.name} (system {v.sysid}): clock cannot be synchronised" + (
            f" ({why})" if why else ""
        )
        self.problems.raise_("clock_unsynced", v.name, msg, t_s, **ids)

    # ---- steps ---------------------------------------------------------------------------------
    def step_failed(self, t_s: float, exc: BaseException) -> None:
        self.problems.raise_("step_failed", None, f"step at t={t_s:.1f} s failed: {exc!r}", t_s)

    def step(self, t_s: float, complete: bool, latency_s: float, out: StepOutput) -> None:
        """The problems one step shows: incomplete, late, coverage (and the end of a failure)."""
        pr = self.problems
        pr.clear("step_failed", None, t_s, "the next step succeeded")
        pr.streak(
            "step_incomplete",
            not complete,
            f"step at t={t_s:.1f} s ran without every scan (scan timeout "
            f"{self.scan_timeout_s:g} s)",
            t_s,
        )
        pr.streak(
            "step_late",
            latency_s > self.late_s,
            f"step at t={t_s:.1f} s: setpoints left {latency_s:.2f} s after its last report "
            f"(over {self.late_s:g} s)",
            t_s,
        )
        m = self.mission
        counts = self._followers(out)
        k = int(m.params.coverage_k)
        uncovered: dict[str | None, str] = {}
        degraded: dict[str | None, str] = {}
        for i, tgt in enumerate(m.targets):
            c = int(counts[i])
            if c == 0:
                uncovered[tgt.name] = f"target {tgt.name} has no UAV following it (K={k})"
            elif c < k:
                degraded[tgt.name] = f"target {tgt.name} followed by {c} of K={k} UAVs"
        pr.sync("target_uncovered", uncovered, t_s)
        pr.sync("coverage_degraded", degraded, t_s)

    def _followers(self, out: StepOutput) -> np.ndarray:
        a = np.asarray(out.assignment)
        return np.bincount(a[a >= 0], minlength=self.mission.n_targets)

    def coverage(self, now: float, last: StepOutput | None) -> tuple[list[str], list[str]]:
        """(lost vehicle names, names of the targets ``last`` left without K followers)."""
        reg = self.registry
        lost = [v.name for v in reg.by_sysid.values() if not v.online(now, reg.lost_after_s)]
        if last is None:
            return lost, []
        counts = self._followers(last)
        k = self.mission.params.coverage_k
        n = self.mission.n_targets
        return lost, [self.mission.targets[i].name for i in range(n) if counts[i] < k]


__all__ = ["Health", "LinkChange"]
