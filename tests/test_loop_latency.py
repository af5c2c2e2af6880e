"""The daemon's latency work (issue 16): the datagram fast path decodes exactly what parse_char
decodes, the fleet clock's median is numpy's, a step's latency phases add up to its latency,
and a step's setpoints leave before its listeners (the feed) are told."""

from __future__ import annotations

import random

import numpy as np
import pytest

from gcs.daemon.clock import median
from gcs.daemon.phases import PHASES, PhaseClock, phase_summary
from gcs.dialect import mavlink as mav
from gcs.link import Signing
from gcs.link.connection import open_link
from gcs.link.signing import wall_timestamp

KEY = bytes(range(32))


def _frames(rng: random.Random, signed: bool) -> list[bytes]:
    """Valid frames of several types and systems, some MAVLink 1, packed as vehicles would."""
    out = []
    packers = {}
    for sysid in (1, 2, 3):
        p = mav.MAVLink(None, srcSystem=sysid, srcComponent=1)
        if signed:
            p.signing.secret_key = KEY
            p.signing.sign_outgoing = True
            p.signing.timestamp = wall_timestamp() + 10**5  # after the links started
        packers[sysid] = p
    for k in range(300):
        p = packers[rng.choice((1, 2, 3))]
        kind = k % 5
        if kind == 0:
            m = mav.MAVLink_heartbeat_message(1, 3, 217, 15, 4, 3)
        elif kind == 1:
            m = mav.MAVLink_global_position_int_message(
                k * 250, 473977418 + k, 85455939, 600000, 100000, 3000, -200, 10, 9000
            )
        elif kind == 2:
            m = mav.MAVLink_bearing_report_message(k * 1000, k, 0, 2, 1.5, 0.1, 0.01, 0.02)
        elif kind == 3:
            m = mav.MAVLink_command_ack_message(43000, 0)
        else:
            m = mav.MAVLink_timesync_message(k, k * 7)
        if signed:
            p.signing.timestamp += 1
        out.append(bytes(m.pack(p, force_mavlink1=(not signed and kind == 0 and k % 3 == 0))))
        p.seq = (p.seq + 1) % 256
    return out


def _datagrams(rng: random.Random, frames: list[bytes]) -> list[bytes]:
    """Datagrams of 1-4 frames, some with junk, a truncated frame, a flipped byte or bad flags."""
    grams, i = [], 0
    while i < len(frames):
        n = rng.randint(1, 4)
        parts = [bytearray(f) for f in frames[i : i + n]]
        i += n
        trick = rng.random()
        if trick < 0.1:
            parts.insert(rng.randint(0, len(parts)), bytearray(b"\x01\x02junk"))
        elif trick < 0.2:
            parts[-1] = parts[-1][: rng.randint(1, len(parts[-1]) - 1)]
        elif trick < 0.3:
            f = parts[rng.randrange(len(parts))]
            f[rng.randrange(1, len(f))] ^= 0x5A
        elif trick < 0.35 and parts[0][0] == 0xFD:
            parts[0][2] |= 0x02  # an incompat flag nobody knows
        grams.append(b"".join(bytes(p) for p in parts))
    return grams


def _digest(msgs: list) -> list[tuple]:
    """Everything of a decoded message: fields, header, buffers, CRC, signature state."""
    out = []
    for m in msgs:
        h = m.get_header()
        out.append(
            (
                m.get_type(),
                m.to_dict(),
                bytes(m.get_msgbuf()),
                bytes(m.get_payload()),
                m.get_crc(),
                m._signed,
                m._link_id,
                (h.msgId, h.incompat_flags, h.compat_flags, h.mlen, h.seq, h.srcSystem),
                h.srcComponent,
                m.get_fieldnames(),
            )
        )
    return out


@pytest.mark.parametrize("signed", [False, True])
def test_whole_datagrams_decode_as_parse_char_does(signed: bool) -> None:
    rng = random.Random(16 if signed else 61)
    grams = _datagrams(rng, _frames(rng, signed))
    links = []
    for fast in (True, False):
        sig = Signing(KEY) if signed else None
        link = open_link("udpin:127.0.0.1:0", 255, 190, signing=sig)
        link.fast_datagrams = fast
        links.append(link)
    try:
        got = [[], []]
        for g in grams:
            for j, link in enumerate(links):
                got[j].append(_digest(link.feed(g, ("127.0.0.1", 40000))))
        fast, slow = links
        assert got[0] == got[1]
        assert sum(len(x) for x in got[0]) > 150  # most frames decoded
        assert fast.counters == slow.counters
        assert fast.counters["bad_crc"] > 0 and fast.counters["malformed"] > 0
        for attr in ("total_packets_received", "total_bytes_received", "total_receive_errors"):
            assert getattr(fast.mav, attr) == getattr(slow.mav, attr), attr
        assert fast.peers == slow.peers
        if signed:
            assert fast.mav.signing.stream_timestamps == slow.mav.signing.stream_timestamps
            assert fast.mav.signing.goodsig_count == slow.mav.signing.goodsig_count > 0
    finally:
        for link in links:
            link.close()


def test_fleet_clock_median_is_numpys() -> None:
    rng = np.random.default_rng(3)
    for n in range(1, 10):
        for _ in range(500):
            vals = list(rng.normal(5e4, 3e3, n) * rng.choice([1e-6, 1.0, 1e6]))
            assert median(vals) == float(np.median(vals))
    assert np.isnan(median([1.0, float("nan"), 2.0]))


def test_phases_add_up_to_the_latency() -> None:
    ph = PhaseClock()
    ph.turn_start()
    ph.read_done(10.000, 10.001)
    ph.dispatch_done(10.0015)
    ph.step_begin(10.0017)
    for g in (10.0019, 10.0031, 10.0036):
        ph.step_mark(g)
    wall, cpu = ph.row(last_rx=9.999)  # the last report came a turn earlier
    assert wall.shape == cpu.shape == (len(PHASES),)
    assert wall[0] == pytest.approx(1.0)
    assert wall.sum() == pytest.approx((10.0036 - 9.999) * 1e3)
    assert wall[PHASES.index("pipeline")] == pytest.approx(1.2)
    assert np.isnan(cpu[0]) and np.all(np.isfinite(cpu[1:])) and np.all(cpu[1:] >= 0.0)
    # a step run outside a turn (a test calling step): the turn's phases unknown
    ph.reset_turn()
    ph.step_begin(1.0)
    for g in (1.001, 1.002, 1.003):
        ph.step_mark(g)
    wall, _ = ph.row(last_rx=0.5)
    assert np.isnan(wall[:4]).all() and wall[4:] == pytest.approx([1.0, 1.0, 1.0])
    s = phase_summary({"phase_ms": np.array([wall, wall]), "phase_cpu_ms": np.array([wall, wall])})
    assert s["pipeline"]["wall_p50"] == pytest.approx(1.0) and s["read"]["steps"] == 0


def test_live_steps_send_before_listeners_and_log_their_phases() -> None:
    """Daemon and emulator in threads over loopback UDP: every step's setpoints have left (one
    datagram per vehicle) before its listeners run, and its phases add up to its latency."""
    import threading
    from pathlib import Path

    from support import gcs_link, udp_port

    from gcs.daemon.runner import Daemon, DaemonConfig
    from gcs.mission_file import load_mission
    from sim_vehicles.fleet import EmulatedFleet, FleetConfig

    mission_path = Path(__file__).resolve().parent.parent / "missions" / "paper-4uav.yaml"
    link = gcs_link()
    port = udp_port(link)
    daemon = Daemon(
        load_mission(mission_path, include_truth=False),
        DaemonConfig(mavlink_url="udpin", duration_s=30.0),
        link,
    )
    fleet = EmulatedFleet(
        load_mission(mission_path, include_truth=True),
        FleetConfig(
            gcs_url=f"udpout:127.0.0.1:{port}", duration_s=30.0, speedup=30.0, lockstep=True
        ),
    )
    events: list[tuple[str, int]] = []
    real_batch = link.send_batch

    def send_batch(msgs: list) -> list[bool]:
        events.append(("datagram", len(msgs)))
        return real_batch(msgs)

    link.send_batch = send_batch  # type: ignore[method-assign]
    daemon.step_listeners.append(lambda inp, out: events.append(("listener", int(inp.time_s))))
    td = threading.Thread(target=daemon.run, daemon=True)
    tf = threading.Thread(target=fleet.run, daemon=True)
    td.start()
    tf.start()
    try:
        tf.join(60.0)
        td.join(10.0)
        assert not tf.is_alive() and not td.is_alive()
    finally:
        fleet.stop()
        daemon.stop()
        tf.join(5)
        td.join(5)
        fleet.close()
    rows = daemon.log.rows
    n = len(rows["time_s"])
    assert n >= 9
    # per step: 4 datagrams of 3 commands, then the listener
    steps, batch = [], []
    for kind, k in events:
        if kind == "datagram":
            batch.append(k)
        else:
            steps.append(batch)
            batch = []
    assert len(steps) == n
    assert all(b == [3, 3, 3, 3] for b in steps[1:]), steps
    assert fleet.counters.get("lockstep_timeouts", 0) == 0  # every command arrived and was read
    wall = np.asarray(rows["phase_ms"], float)
    lat = np.asarray(rows["latency_s"], float) * 1e3
    assert np.isfinite(wall).all()
    np.testing.assert_allclose(wall.sum(axis=1), lat, atol=1e-3)
    assert (np.asarray(rows["turn_msgs"], float) >= 1).all()  # the turn read the last report
    cpu = np.asarray(rows["phase_cpu_ms"], float)
    assert (cpu[:, 1:] >= 0.0).all() and (cpu[:, PHASES.index("pipeline")] > 0.0).all()


def test_timesync_estimate_is_the_reference_one() -> None:
    """VehicleClock._relative (the median round trip taken once per call, not per row) gives
    what the estimate is defined as: late replies dropped, the densest cluster, a line once it
    spans DRIFT_SPAN_S, the spread about it."""
    from gcs.daemon.clock import CLUSTER_S, DRIFT_SPAN_S, WINDOW, VehicleClock

    def reference(rel: list) -> tuple[float, float, float]:
        rtt = np.array([r[2] for r in rel])
        rows = [r for r in rel if r[2] <= 2.0 * float(np.median(rtt)) + 1e-9]
        x, y = np.array([r[0] for r in rows]), np.array([r[1] for r in rows])
        x_now = float(max(r[0] for r in rel))
        best = int(np.argmax(np.sum(np.abs(y[:, None] - y[None, :]) <= CLUSTER_S, axis=1)))
        keep = np.abs(y - y[best]) <= CLUSTER_S
        est, slope = float(np.mean(y[keep])), 0.0
        if keep.sum() >= 6 and float(np.ptp(x[keep])) >= DRIFT_SPAN_S:
            sl, icpt = np.polyfit(x[keep] - x_now, y[keep], 1)
            if abs(sl) <= 0.02:
                est, slope = float(icpt), float(sl)
        return est, slope, float(np.median(np.abs(y - (est + slope * (x - x_now)))))

    rng = np.random.default_rng(12)
    for n in (1, 2, 5, 20, WINDOW):
        c = VehicleClock(2)
        for k in range(n):
            late = rng.random() < 0.1
            c.rel.append((k * 0.25, 0.01 + 2e-5 * k + rng.normal(0, 2e-3), 0.002 + late * 0.05))
        got, want = c._relative(), reference(list(c.rel))
        # the line in closed form (clock.line_fit), not polyfit's SVD: to the rounding of y
        assert got[0] == pytest.approx(want[0], rel=1e-14, abs=1e-16)
        assert got[1] == pytest.approx(want[1], rel=0, abs=1e-15)
        assert got[2] == pytest.approx(want[2], rel=1e-9, abs=1e-15)


def test_line_fit_is_polyfits_line() -> None:
    from gcs.daemon.clock import line_fit

    rng = np.random.default_rng(3)
    for _ in range(500):
        n = int(rng.integers(6, 65))  # the daemon fits a line through 6 or more
        x = np.sort(rng.uniform(-16.0, 0.0, n))
        x[0], x[-1] = -16.0, 0.0
        y = rng.normal(0.0, 1e4) + rng.normal(0.0, 1e-4) * x + rng.normal(0.0, 2e-3, n)
        sl, icpt = line_fit(x, y)
        ref_sl, ref_icpt = np.polyfit(x, y, 1)
        # both to the rounding of y: the slope within 1e-15 |y| (measured 1.2e-16 |y|), the
        # intercept within 1e-14 relative (measured 1.2e-15)
        assert sl == pytest.approx(ref_sl, rel=0, abs=1e-15 * float(np.abs(y).max()))
        assert icpt == pytest.approx(ref_icpt, rel=1e-14)
