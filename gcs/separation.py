"""Separation between UAVs as a mission allows it: what ``standoff-gcs check`` warns of or refuses.

Two UAVs are kept apart either vertically (their held altitudes differ by at least
``algorithm.vertical_separation_m``) or horizontally (the ring guidance keeps at least
``algorithm.horizontal_separation_m`` between them, :mod:`gcs.pipeline.ring_guidance`). The
paper's guidance keeps no horizontal separation at all.

* warning: a pair of UAVs is not vertically separated (they rely on horizontal separation);
* error: the altitudes allow neither: some altitude band holds more mutually unseparated UAVs
  than the standoff rings can hold at the horizontal separation (followers on a ring of radius
  R_sf are 2 R_sf sin(pi / K) apart, and N targets give N rings);
* a further warning where horizontal separation is off (0 m, or the paper's guidance) while
  some pair shares an altitude band: nothing then keeps that pair apart.

Units: metres.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

from gcs.mission import Mission


@dataclass(frozen=True)
class SeparationFindings:
    warnings: tuple[str, ...]
    errors: tuple[str, ...]


def ring_capacity(standoff_m: float, h_sep_m: float) -> int:
    """Most followers one ring of radius ``standoff_m`` holds at least ``h_sep_m`` apart."""
    if h_sep_m <= 0.0:
        return 10**9
    if h_sep_m >= 2.0 * standoff_m:
        return 1
    return max(int(math.floor(math.pi / math.asin(h_sep_m / (2.0 * standoff_m)) + 1e-9)), 1)


def separation_findings(mission: Mission) -> SeparationFindings:
    """Pairs without vertical separation (warnings) and altitude layouts that allow neither kind
    of separation (errors), in the ``key: message`` form of mission errors."""
    p = mission.params
    v_sep, h_sep = p.vertical_separation_m, p.horizontal_separation_m
    uavs = mission.uavs
    warn: list[str] = []
    err: list[str] = []
    close: list[tuple[int, int]] = []
    for i in range(len(uavs)):
        for j in range(i + 1, len(uavs)):
            dz = abs(uavs[i].position_m[2] - uavs[j].position_m[2])
            if dz < v_sep:
                close.append((i, j))
                warn.append(
                    f"fleet.uavs: {uavs[i].name} and {uavs[j].name} hold altitudes {dz:.0f} m "
                    f"apart (< algorithm.vertical_separation_m {v_sep:g}): they rely on "
                    f"horizontal separation ({h_sep:g} m)"
                )
    if not close:
        return SeparationFindings((), ())
    horizontal_off = h_sep <= 0.0 or p.guidance != "ring"
    if horizontal_off:
        why = "algorithm.guidance is paper" if p.guidance != "ring" else "it is 0"
        warn.append(
            f"fleet.uavs: {len(close)} pair(s) of UAVs share an altitude band (< "
            f"{v_sep:g} m apart) and nothing keeps them apart horizontally "
            f"(algorithm.horizontal_separation_m: {why}); expected distinct altitudes or "
            "algorithm.guidance: ring"
        )
        return SeparationFindings(tuple(warn), tuple(err))
    # the largest group of UAVs that are pairwise unseparated vertically (sorted altitudes:
    # a band of width < v_sep), against what the rings can hold
    z = sorted(u.position_m[2] for u in uavs)
    band = max(sum(1 for b in z if a <= b < a + v_sep) for a in z)
    cap = ring_capacity(p.standoff_m, h_sep) * max(mission.n_targets, 1)
    if band > cap:
        err.append(
            f"fleet.uavs: {band} UAVs hold altitudes within {v_sep:g} m of each other, but the "
            f"{mission.n_targets} standoff ring(s) hold at most {cap} UAVs "
            f"{h_sep:g} m apart; expected more distinct altitudes"
        )
    return SeparationFindings(tuple(warn), tuple(err))
