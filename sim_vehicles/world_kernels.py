"""Compiled kernels (numba) for the emulator's per-step world, numpy kept as the reference.

At a few UAVs the offline world is bound by numpy's per-call overhead: a closed-form step of
:class:`sim_vehicles.kinematics.FleetKinematics` is some 60 numpy calls on (substeps, S)
arrays, a target state (:class:`sim_vehicles.targets.TargetMotion`) some 40 on (N,) arrays.
The loops below do the same arithmetic, element by element and in numpy's order (the cumulative
sums run in the same sequence), so they agree with the numpy code to the last bits of the C
library's sin / cos / pow (tests/test_world_kernels.py compares them).

The numpy code stays where it was and runs instead with ``STANDOFF_KERNELS=numpy``
(:mod:`gcs.kernel_config`, the one switch of every kernel).

Frame and units: as the calling modules (ENU metres, seconds, paper radians).
"""

from __future__ import annotations

import math
from typing import Any

import numpy as np
from numpy.typing import NDArray

from gcs.kernel_config import enabled as kernels_enabled
from gcs.kernel_config import jit
from gcs.threat_kernels import segment_hits

FloatArray = NDArray[np.float64]
BoolArray = NDArray[np.bool_]

_TWO_PI = 2.0 * math.pi
_EPS = float(np.finfo(np.float64).eps)  # np.sinc's stand-in for a zero argument


def _f64(x: Any) -> FloatArray:
    """``x`` as a C-contiguous, writeable float64 array (a copy only where it is not one):
    numba compiles one specialisation per layout and per read-only flag, so a broadcast view
    would compile a second one in flight."""
    if isinstance(x, np.ndarray) and x.dtype == np.float64:
        f = x.flags
        if f.c_contiguous and f.writeable:
            return x
    return np.array(x, np.float64, order="C")


@jit
def _wrap_pi(a: float) -> float:
    """gcs.frames.wrap_pi of one angle: (-pi, pi]."""
    r = math.pi - ((math.pi - a) % _TWO_PI)
    if r <= -math.pi:
        r += _TWO_PI
    return r


@jit
def _lag_saturation(e0: float, k: float, lo: float, hi: float, n: int) -> tuple[float, float]:
    """The binding limit ``rate`` of a rate-limited lag and the number of substeps it binds
    (kinematics._lag_increments' rate and n_sat, same operations)."""
    ke = k * e0
    rate = hi if ke > hi else (lo if ke < lo else 0.0)
    n_sat = math.ceil((e0 - rate / k) / rate) if rate != 0.0 else 0.0
    if n_sat < 0.0:
        n_sat = 0.0
    elif n_sat > float(n):
        n_sat = float(n)
    return rate, n_sat


@jit
def _lag_step(e0: float, k: float, rate: float, n_sat: float, j: int) -> float:
    """Increment j of the lag (kinematics._lag_increments' last line, one element)."""
    if j < n_sat:
        return rate
    x = j - n_sat
    if x < 0.0:
        x = 0.0
    return k * (e0 - n_sat * rate) * (1.0 - k) ** x


@jit
def _fleet_step(
    pos: FloatArray,
    heading: FloatArray,
    speed: FloatArray,
    dist: FloatArray,
    cmd_h: FloatArray,
    cmd_v: FloatArray,
    cmd_z: FloatArray,
    loitering: BoolArray,
    loiter_rate: FloatArray,
    tau_h: FloatArray,
    tau_v: FloatArray,
    gain_z: FloatArray,
    w_min: FloatArray,
    w_max: FloatArray,
    a_min: FloatArray,
    a_max: FloatArray,
    v_min: FloatArray,
    v_max: FloatArray,
    climb_max: FloatArray,
    h: float,
    n_sub: int,
) -> tuple[FloatArray, FloatArray, FloatArray, FloatArray, FloatArray, FloatArray, FloatArray]:
    n_s = pos.shape[0]
    path = np.empty((n_sub, n_s, 3))
    out_h = np.empty(n_s)
    out_v = np.empty(n_s)
    out_d = np.empty(n_s)
    turn = np.empty(n_s)
    accel = np.empty(n_s)
    climb = np.empty(n_s)
    for s in range(n_s):
        k_psi = -math.expm1(-h / tau_h[s])
        k_v = -math.expm1(-h / tau_v[s])
        k_z = -math.expm1(-h * gain_z[s])
        e_psi = _wrap_pi(cmd_h[s] - heading[s])
        r_psi, n_psi = _lag_saturation(e_psi, k_psi, w_min[s] * h, w_max[s] * h, n_sub)
        v0 = speed[s]
        e_v = cmd_v[s] - v0
        r_v, n_v = _lag_saturation(e_v, k_v, a_min[s] * h, a_max[s] * h, n_sub)
        z0 = pos[s, 2]
        e_z = cmd_z[s] - z0
        c = climb_max[s] * h
        r_z, n_z = _lag_saturation(e_z, k_z, -c, c, n_sub)
        sum_dv = 0.0
        sum_dpsi = 0.0  # cumsum(dpsi) up to the previous substep
        cx, cy, cz = 0.0, 0.0, 0.0  # cumsum of the substeps' chords
        d_acc = 0.0
        v_start = v0
        v_end = v0
        dpsi = 0.0
        dz = 0.0
        psi_start = heading[s]
        for j in range(n_sub):
            dpsi = _lag_step(e_psi, k_psi, r_psi, n_psi, j)
            if loitering[s]:
                dpsi = loiter_rate[s] * h
            dv = _lag_step(e_v, k_v, r_v, n_v, j)
            dz = _lag_step(e_z, k_z, r_z, n_z, j)
            sum_dv += dv
            v_start = v_end if j > 0 else v0
            v_end = min(max(v0 + sum_dv, v_min[s]), v_max[s])
            psi_start = heading[s] + (sum_dpsi if j > 0 else 0.0)
            sum_dpsi += dpsi
            v_mean = 0.5 * (v_start + v_end)
            y = math.pi * (dpsi / _TWO_PI)
            if y == 0.0:
                y = _EPS
            chord = v_mean * h * (math.sin(y) / y)
            mid = psi_start + 0.5 * dpsi
            cx += chord * math.cos(mid)
            cy += chord * math.sin(mid)
            cz += dz
            path[j, s, 0] = pos[s, 0] + cx
            path[j, s, 1] = pos[s, 1] + cy
            path[j, s, 2] = pos[s, 2] + cz
            step_len = math.hypot(v_mean * h, dz)
            d_acc = step_len if j == 0 else d_acc + step_len
        out_h[s] = _wrap_pi(psi_start + dpsi)
        out_v[s] = v_end
        out_d[s] = dist[s] + d_acc
        turn[s] = dpsi / h
        accel[s] = (v_end - v_start) / h
        climb[s] = dz / h
    return path, out_h, out_v, out_d, turn, accel, climb


def fleet_step(
    pos: FloatArray,
    heading: FloatArray,
    speed: FloatArray,
    dist: FloatArray,
    cmd: tuple[FloatArray, FloatArray, FloatArray, BoolArray],
    limits: tuple[FloatArray, ...],
    h: float,
    n_sub: int,
) -> tuple[FloatArray, FloatArray, FloatArray, FloatArray, FloatArray, FloatArray, FloatArray]:
    """:meth:`sim_vehicles.kinematics.FleetKinematics.step` compiled: the path (n_sub, S, 3) and
    the new heading, speed, distance flown, turn rate, acceleration and climb rate (S,).

    ``cmd`` = (heading, speed, altitude commands, loitering), ``limits`` = (loiter rate,
    heading tau, speed tau, altitude gain, turn rate min, max, acceleration min, max, speed
    min, max, climb rate max), each (S,); ``h`` the substep (s)."""
    c = _f64
    loitering = np.array(cmd[3], np.bool_)  # (a fresh C-contiguous copy)
    kernel: Any = _fleet_step  # (called with the limits unpacked)
    return kernel(  # type: ignore[no-any-return]
        c(pos), c(heading), c(speed), c(dist), c(cmd[0]), c(cmd[1]), c(cmd[2]), loitering,
        *(c(x) for x in limits), float(h), int(n_sub),
    )  # fmt: skip


@jit
def _target_state(
    t: float,
    times: FloatArray,
    speeds: FloatArray,
    slope: FloatArray,
    s_knot: FloatArray,
    path_length: FloatArray,
    loop: BoolArray,
    seg_len: FloatArray,
    cum: FloatArray,
    verts: FloatArray,
    seg_dir: FloatArray,
    altitude: FloatArray,
) -> tuple[FloatArray, FloatArray]:
    n, n_t = times.shape
    n_seg = seg_len.shape[1]
    pos = np.empty((n, 3))
    vel = np.zeros((n, 3))
    tc = t if t > 0.0 else 0.0  # arc_length / profile_speed clamp t at 0
    for i in range(n):
        # _knot: the interval holding t (clamped to the last) and tau
        k = -1
        for q in range(n_t):
            if times[i, q] <= tc:
                k += 1
        if k < 0:
            k = 0
        elif k > n_t - 1:
            k = n_t - 1
        tau = tc - times[i, k]
        last = k >= n_t - 1
        sl = 0.0 if last else slope[i, min(k, slope.shape[1] - 1)]
        s = s_knot[i, k] + speeds[i, k] * tau + 0.5 * sl * tau**2
        # _on_path
        total = path_length[i]
        looped = (s % (total if total > 0.0 else 1.0)) if total > 0.0 else 0.0
        s_eff = looped if loop[i] else min(s, total)
        ended = (not loop[i]) and (s >= total)
        g = 0
        for q in range(1, n_seg + 1):
            if cum[i, q] < s_eff:
                g += 1
        if g > n_seg - 1:
            g = n_seg - 1
        length = seg_len[i, g]
        frac = (s_eff - cum[i, g]) / (length if length > 0.0 else 1.0) if length > 0.0 else 0.0
        frac = min(max(frac, 0.0), 1.0)
        for a in range(2):
            p0 = verts[i, g, a]
            pos[i, a] = p0 + frac * (verts[i, g + 1, a] - p0)
        pos[i, 2] = altitude[i]
        if t >= 0.0:
            sp = 0.0 if ended else speeds[i, k] + sl * tau
            vel[i, 0] = seg_dir[i, g, 0] * sp
            vel[i, 1] = seg_dir[i, g, 1] * sp
        else:
            vel[i, 0] = seg_dir[i, g, 0] * 0.0
            vel[i, 1] = seg_dir[i, g, 1] * 0.0
    return pos, vel


def target_state(t: float, tables: tuple[FloatArray, ...]) -> tuple[FloatArray, FloatArray]:
    """:meth:`sim_vehicles.targets.TargetMotion._state` compiled: (position, velocity) (N, 3)
    at ``t`` from the motion's tables (times, speeds, slopes, knot arc lengths, path lengths,
    loop flags, segment lengths, cumulative lengths, vertices, segment directions, heights)."""
    kernel: Any = _target_state
    return kernel(float(t), *tables)  # type: ignore[no-any-return]


@jit
def _scan_terms(
    u: FloatArray,
    p: FloatArray,
    sa: FloatArray,
    se: FloatArray,
    z_az: FloatArray,
    z_el: FloatArray,
    r0: FloatArray,
    p_detect: FloatArray,
    el_min: FloatArray,
    el_max: FloatArray,
    max_range: FloatArray,
) -> tuple[FloatArray, FloatArray, FloatArray]:
    n_s, n_n = u.shape[0], p.shape[0]
    az = np.empty((n_s, n_n))
    el = np.empty((n_s, n_n))
    pd = np.empty((n_s, n_n))
    for s in range(n_s):
        const = math.isfinite(p_detect[s])
        for n in range(n_n):
            dx = p[n, 0] - u[s, 0]
            dy = p[n, 1] - u[s, 1]
            dz = p[n, 2] - u[s, 2]
            el0 = math.atan2(dz, math.hypot(dx, dy))
            az[s, n] = _wrap_pi(math.atan2(dy, dx) + sa[s] * z_az[s, n])
            el[s, n] = el0 + se[s] * z_el[s, n]
            r = math.sqrt(dx * dx + dy * dy + dz * dz)
            inside = el0 >= el_min[s] and el0 <= el_max[s] and r <= max_range[s]
            if not inside:
                pd[s, n] = 0.0
            elif const:
                pd[s, n] = p_detect[s]
            else:
                pd[s, n] = math.exp(-r / r0[s])
    return az, el, pd


def scan_terms(
    u: FloatArray,
    p: FloatArray,
    sa: FloatArray,
    se: FloatArray,
    z_az: FloatArray,
    z_el: FloatArray,
    sensor: tuple[FloatArray, ...],
) -> tuple[FloatArray, FloatArray, FloatArray]:
    """The geometry of :meth:`sim_vehicles.sensor.BearingSensorModel.scan` compiled: noisy
    azimuths (wrapped) and elevations (S, N) of eq. 11 for the standard normal draws ``z_az``,
    ``z_el`` and sigmas ``sa``, ``se`` (S,), and the detection probability (S, N) of eq. 12
    inside the field of regard (0 outside; terrain masking not applied). ``sensor`` = (r0,
    constant p_detect (NaN: eq. 12), elevation band min, max, maximum range), each (S,)."""
    c = _f64
    kernel: Any = _scan_terms
    return kernel(  # type: ignore[no-any-return]
        c(u), c(p), c(sa), c(se), c(z_az), c(z_el), *(c(x) for x in sensor)
    )


@jit
def _hard_f(
    x: float, y: float, z: float, m: int, centre: FloatArray, shape_inv: FloatArray
) -> float:
    """F_m(p) = 1 - (p - A)^T P^-1 (p - A) of hill m at one point (eq. 1; ThreatMap.hard_f)."""
    d0 = x - centre[m, 0]
    d1 = y - centre[m, 1]
    d2 = z - centre[m, 2]
    q = 0.0
    for i in range(3):
        di = d0 if i == 0 else (d1 if i == 1 else d2)
        for j in range(3):
            dj = d0 if j == 0 else (d1 if j == 1 else d2)
            q += di * shape_inv[m, i, j] * dj
    return 1.0 - q


@jit
def _clearance(
    x: float,
    y: float,
    z: float,
    cos_yaw: FloatArray,
    sin_yaw: FloatArray,
    centre: FloatArray,
    axes: FloatArray,
    cap: float,
    iterations: int,
) -> float:
    """ThreatMap.hard_clearance_m of one point: the hills within ``cap`` (grown F >= 0), each
    bisected as threat_kernels' clearance bisection, the least of them (``cap`` if none)."""
    best = cap
    for m in range(centre.shape[0]):
        c, s = cos_yaw[m], sin_yaw[m]
        dx = x - centre[m, 0]
        dy = y - centre[m, 1]
        dz = z - centre[m, 2]
        u = c * dx + s * dy
        v = -s * dx + c * dy
        a0 = u / (axes[m, 0] + cap)
        a1 = v / (axes[m, 1] + cap)
        a2 = dz / (axes[m, 2] + cap)
        if not (1.0 - a0 * a0 - a1 * a1 - a2 * a2 >= 0.0):
            continue  # farther than cap from this hill
        lo = -min(axes[m, 0], min(axes[m, 1], axes[m, 2])) + 1e-6
        hi = cap
        for _ in range(iterations):
            mid = 0.5 * (lo + hi)
            b0 = u / (axes[m, 0] + mid)
            b1 = v / (axes[m, 1] + mid)
            b2 = dz / (axes[m, 2] + mid)
            if 1.0 - b0 * b0 - b1 * b1 - b2 * b2 >= 0.0:
                hi = mid
            else:
                lo = mid
        clear = 0.5 * (lo + hi)
        if clear < best:
            best = clear
    return best


@jit
def _path_checks(
    pts: FloatArray,
    centre: FloatArray,
    shape_inv: FloatArray,
    cos_yaw: FloatArray,
    sin_yaw: FloatArray,
    axes: FloatArray,
    cap: float,
    iterations: int,
) -> tuple[BoolArray, FloatArray]:
    n_c, n_s = pts.shape[0], pts.shape[1]
    inside = np.zeros(n_s, np.bool_)
    clear = np.empty(n_s)
    for s in range(n_s):
        best = cap
        for c in range(n_c):
            x, y, z = pts[c, s, 0], pts[c, s, 1], pts[c, s, 2]
            if not inside[s]:
                for m in range(centre.shape[0]):
                    if _hard_f(x, y, z, m, centre, shape_inv) >= 0.0:
                        inside[s] = True
                        break
            d = _clearance(x, y, z, cos_yaw, sin_yaw, centre, axes, cap, iterations)
            if d < best:
                best = d
        clear[s] = best
    return inside, clear


def path_checks(
    pts: FloatArray, hills: tuple[FloatArray, ...], cap_m: float = 1000.0
) -> tuple[BoolArray, FloatArray]:
    """The world's hard-threat checks along a step's path, compiled: for points (C, S, 3)
    (C checks of S UAVs) whether each UAV was inside a hill at some check (F >= 0, eq. 1;
    ThreatMap.inside_hard) and its least clearance over the checks (ThreatMap.hard_clearance_m
    with ``cap_m``, the same bisection, bit-identical), both (S,). ``hills`` = (centres (M1, 3),
    P^-1 (M1, 3, 3), cos yaw, sin yaw (M1,), semi-axes (M1, 3)). F's quadratic is summed in a
    fixed order, so a point at rounding level from a hill's surface may differ from einsum's."""
    kernel: Any = _path_checks
    return kernel(_f64(pts), *hills, float(cap_m), 40)  # type: ignore[no-any-return]


@jit
def _inside_any(pts: FloatArray, centre: FloatArray, shape_inv: FloatArray) -> BoolArray:
    out = np.zeros(pts.shape[0], np.bool_)
    for k in range(pts.shape[0]):
        for m in range(centre.shape[0]):
            if _hard_f(pts[k, 0], pts[k, 1], pts[k, 2], m, centre, shape_inv) >= 0.0:
                out[k] = True
                break
    return out


def inside_hard(pts: FloatArray, hills: tuple[FloatArray, ...]) -> BoolArray:
    """ThreatMap.inside_hard of points (K, 3) compiled (``hills`` as :func:`path_checks`)."""
    kernel: Any = _inside_any
    return kernel(_f64(pts), hills[0], hills[1])  # type: ignore[no-any-return]


@jit
def _scan(
    u: FloatArray,
    p: FloatArray,
    sa: FloatArray,
    se: FloatArray,
    z_az: FloatArray,
    z_el: FloatArray,
    u_det: FloatArray,
    keys: FloatArray,
    r0: FloatArray,
    p_detect: FloatArray,
    el_min: FloatArray,
    el_max: FloatArray,
    max_range: FloatArray,
    centre: FloatArray,
    shape_inv: FloatArray,
    reach: FloatArray,
    box: FloatArray,
) -> tuple[FloatArray, FloatArray, NDArray[np.int64], BoolArray]:
    az, el, pd = _scan_terms(u, p, sa, se, z_az, z_el, r0, p_detect, el_min, el_max, max_range)
    n_s, n_n = u.shape[0], p.shape[0]
    detected = np.zeros((n_s, n_n), np.bool_)
    az_s = np.empty((n_s, n_n))
    el_s = np.empty((n_s, n_n))
    counts = np.zeros(n_s, np.int64)
    order = np.empty(n_n, np.int64)
    for s in range(n_s):
        c = 0
        for n in range(n_n):
            blocked = segment_hits(
                u[s, 0], u[s, 1], u[s, 2], p[n, 0], p[n, 1], p[n, 2], centre, shape_inv,
                reach, box,
            )  # fmt: skip
            if u_det[s, n] < (0.0 if blocked else pd[s, n]):  # eq. 12
                detected[s, n] = True
                # insertion by key: the detections in ascending key order (argsort's)
                q = c
                while q > 0 and keys[s, order[q - 1]] > keys[s, n]:
                    order[q] = order[q - 1]
                    q -= 1
                order[q] = n
                c += 1
        counts[s] = c
        q = c
        for n in range(n_n):  # the rest (never read past counts) in index order
            if not detected[s, n]:
                order[q] = n
                q += 1
        for q in range(n_n):
            az_s[s, q] = az[s, order[q]]
            el_s[s, q] = el[s, order[q]]
    return az_s, el_s, counts, detected


def scan(
    u: FloatArray,
    p: FloatArray,
    sa: FloatArray,
    se: FloatArray,
    draws: tuple[FloatArray, FloatArray, FloatArray, FloatArray],
    sensor: tuple[FloatArray, ...],
    hills: tuple[FloatArray, ...],
) -> tuple[FloatArray, FloatArray, NDArray[np.int64], BoolArray]:
    """:meth:`sim_vehicles.sensor.BearingSensorModel.scan`'s detection and ordering compiled:
    :func:`scan_terms`, the terrain masking (threat_kernels.segment_hits, the test
    ThreatMap.segment_blocked runs), the detection draw of eq. 12 and the order of each scan
    (detections first, by ascending shuffle key). ``draws`` = (z_az, z_el, detection uniforms,
    shuffle keys) (S, N); ``hills`` = (centres, P^-1, reach, box) of segment_blocked. Returns the
    ordered azimuths and elevations (S, N; the first ``counts[s]`` are sensor s's detections),
    the counts (S,) and which target each sensor detected (S, N)."""
    c = _f64
    kernel: Any = _scan
    return kernel(  # type: ignore[no-any-return]
        c(u), c(p), c(sa), c(se), *(c(x) for x in draws), *(c(x) for x in sensor), *hills
    )


@jit
def _guided_targets(
    mask: BoolArray,
    hdg: FloatArray,
    spd: FloatArray,
    alt: FloatArray,
    cmd_h: FloatArray,
    cmd_v: FloatArray,
    cmd_z: FloatArray,
    loitering: BoolArray,
    v_min: FloatArray,
    v_max: FloatArray,
) -> tuple[FloatArray, FloatArray, FloatArray, BoolArray, BoolArray]:
    n = hdg.shape[0]
    out_h = cmd_h.copy()
    out_v = cmd_v.copy()
    out_z = cmd_z.copy()
    out_l = loitering.copy()
    use_h = np.zeros(n, np.bool_)
    for s in range(n):
        if mask[s] and math.isfinite(hdg[s]):
            use_h[s] = True
            out_h[s] = _wrap_pi(hdg[s])
            out_l[s] = False
        if mask[s] and math.isfinite(spd[s]):
            out_v[s] = min(max(spd[s], v_min[s]), v_max[s])
        if mask[s] and math.isfinite(alt[s]):
            out_z[s] = alt[s]
    return out_h, out_v, out_z, out_l, use_h


def guided_targets(
    mask: BoolArray,
    cmd: tuple[FloatArray, FloatArray, FloatArray],
    old: tuple[FloatArray, FloatArray, FloatArray, BoolArray],
    v_min: FloatArray,
    v_max: FloatArray,
) -> tuple[FloatArray, FloatArray, FloatArray, BoolArray, BoolArray]:
    """:func:`sim_vehicles.kinematics.apply_guided_targets`' merge compiled: the new heading,
    speed and altitude targets, loiter flags and the mask of new headings, each (S,), from the
    mask and commands (S,) and the old targets ``old`` = (heading, speed, altitude, loitering)."""
    c = _f64
    kernel: Any = _guided_targets
    n = mask.shape[0]
    lo = v_min if np.shape(v_min) == (n,) else np.broadcast_to(v_min, (n,))
    hi = v_max if np.shape(v_max) == (n,) else np.broadcast_to(v_max, (n,))
    return kernel(  # type: ignore[no-any-return]
        _bools(mask), c(cmd[0]), c(cmd[1]), c(cmd[2]), c(old[0]), c(old[1]), c(old[2]),
        _bools(old[3]), c(lo), c(hi),
    )  # fmt: skip


def _bools(x: Any) -> BoolArray:
    """``x`` as a C-contiguous, writeable bool array (a copy only where it is not one)."""
    if isinstance(x, np.ndarray) and x.dtype == np.bool_:
        f = x.flags
        if f.c_contiguous and f.writeable:
            return x
    return np.array(x, np.bool_, order="C")


_WARM = False


def warm_up() -> None:
    """Compile (or load from the disk cache) the kernels now, once per process, on tiny inputs
    of the callers' types, so that no step of a run pays a compilation. A no-op with the
    kernels off."""
    global _WARM
    if _WARM or not kernels_enabled():
        return
    f1 = np.ones(1)
    fleet_step(np.zeros((1, 3)), f1, f1, f1, (f1, f1, f1, np.zeros(1, np.bool_)), (f1,) * 11,
               0.05, 2)  # fmt: skip
    f3, g2 = np.zeros((1, 3)), np.ones((1, 1))
    scan_terms(f3, f3 + 1.0, f1, f1, g2, g2, (f1, f1, f1, f1, f1))
    f2 = np.ones((1, 2))
    target_state(1.0, (np.array([[0.0, 1.0]]), f2, f1[:, None], f2, f1, np.zeros(1, np.bool_),
                       f1[:, None], f2, np.zeros((1, 2, 2)), np.zeros((1, 1, 2)), f1))  # fmt: skip
    hills = (np.zeros((1, 3)), np.zeros((1, 3, 3)), f1, f1, np.ones((1, 3)))
    path_checks(np.zeros((1, 1, 3)), hills)
    inside_hard(f3, hills)
    seg = (np.zeros((1, 3)), np.zeros((1, 3, 3)), f1, np.zeros((4, 1)))
    scan(f3, f3 + 1.0, f1, f1, (g2, g2, g2, g2), (f1, f1, f1, f1, f1), seg)
    b1 = np.ones(1, np.bool_)
    guided_targets(b1, (f1, f1, f1), (f1, f1, f1, b1), f1, f1)
    _WARM = True
