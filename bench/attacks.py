"""Attacks of issue 14 against a running daemon (a process), with the figures they leave.

    .venv/bin/python bench/attacks.py junk --senders 150000        # memory after distinct senders
    .venv/bin/python bench/attacks.py junk --senders 150000 --valid  # ... CRC-valid heartbeats
    .venv/bin/python bench/attacks.py unknown-ids --frames 50000    # tlog growth, signed link
    .venv/bin/python bench/attacks.py unknown-ids --frames 50000 --unsigned-frames
    .venv/bin/python bench/attacks.py amplifier --sockets 2000 --pairs 32   # heartbeat fan-out
    .venv/bin/python bench/attacks.py mode-toggles --heartbeats 20000       # commands out
    .venv/bin/python bench/attacks.py mission-files [--skip-heavy]         # standoff-gcs check

Each prints one JSON object. ``junk``: the daemon's resident memory (VmRSS) before, right after
and 10 s after the senders, and what the daemon counted. ``unknown-ids``: flight.tlog bytes
before and after (the daemon stopped with SIGTERM so that everything is flushed).
``amplifier``: datagrams the forging sockets received per second from the 1 Hz GCS heartbeat.
``mode-toggles``: a signed-off (unsigned) fleet flown by the emulator; forged heartbeats of
vehicle 1 alternate LOITER / GUIDED; the daemon's mode-change log lines and commands out.
Run it with another tree on PYTHONPATH (and from that tree's folder) to measure that tree.
"""

from __future__ import annotations

import argparse
import json
import os
import re
import signal
import socket
import subprocess
import sys
import tempfile
import time
from pathlib import Path
from typing import Any

ROOT = Path.cwd()
MISSION = ROOT / "missions" / "paper-4uav.yaml"


def _rss_kb(pid: int) -> int:
    for line in Path(f"/proc/{pid}/status").read_text().splitlines():
        if line.startswith("VmRSS:"):
            return int(line.split()[1])
    return -1


class Daemon:
    def __init__(self, out: Path, key_file: Path | None = None, extra: list[str] | None = None):
        argv = [sys.executable, "-m", "gcs.cli", "run", "--mission", str(MISSION)]
        argv += ["--mavlink", "udpin:127.0.0.1:0", "--no-feed", "--out", str(out)]
        if key_file is not None:
            argv += ["--signing-key", str(key_file)]
        argv += extra or []
        self.err_path = out / "daemon.err"
        out.mkdir(parents=True, exist_ok=True)
        self.err = open(self.err_path, "w")  # noqa: SIM115
        self.proc = subprocess.Popen(
            argv, stdout=subprocess.PIPE, stderr=self.err, text=True, cwd=ROOT
        )
        assert self.proc.stdout is not None
        line = self.proc.stdout.readline()
        assert line.startswith("listening"), line
        host, port = line.split()[1].rsplit(":", 1)
        self.addr = (host, int(port))

    def stop(self) -> str:
        self.proc.send_signal(signal.SIGTERM)
        self.proc.wait(30)
        self.err.close()
        return self.err_path.read_text()


def _rejected(err: str) -> dict[str, int]:
    m = re.search(r"rejected (\{.*\})", err)
    return {} if m is None else dict(eval(m.group(1)))  # noqa: S307 - our own log line


def _packer(sysid: int, compid: int, key: bytes | None = None) -> Any:
    from gcs.dialect import MAVLink

    m = MAVLink(None, srcSystem=sysid, srcComponent=compid)
    if key is not None:
        m.signing.secret_key = key
        m.signing.sign_outgoing = True
        m.signing.timestamp = int((time.time() - 1420070400) * 1e5)
    return m


def _hb(mode: int = 15) -> Any:
    from gcs.dialect import mavlink as mav

    return mav.MAVLink_heartbeat_message(
        mav.MAV_TYPE_FIXED_WING, mav.MAV_AUTOPILOT_ARDUPILOTMEGA, 1, mode, 4, 3
    )


def _source(i: int) -> str:
    """A distinct loopback address for sender i (127.0.0.0/8 is all loopback on Linux)."""
    return f"127.{1 + i // 64516}.{(i // 254) % 254 + 1}.{i % 254 + 1}"


def cmd_junk(args: argparse.Namespace) -> dict[str, Any]:
    out = Path(tempfile.mkdtemp(prefix="junk-"))
    d = Daemon(out)
    time.sleep(2.0)
    rss0 = _rss_kb(d.proc.pid)
    t0 = time.monotonic()
    for i in range(args.senders):
        s = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        try:
            s.bind((_source(i), 0))
            if args.valid:
                data = bytes(_hb().pack(_packer(5 + i % 250, i // 250 % 256)))
            else:
                data = b"\x00junk-" + i.to_bytes(4, "little") * 4
            s.sendto(data, d.addr)
        finally:
            s.close()
        if i % 2000 == 1999:
            time.sleep(0.02)  # let the daemon read (its buffer is 8 MB, not unbounded)
    sent_s = time.monotonic() - t0
    time.sleep(2.0)
    rss1 = _rss_kb(d.proc.pid)
    time.sleep(10.0)
    rss2 = _rss_kb(d.proc.pid)
    err = d.stop()
    return {
        "attack": "junk" + ("-valid" if args.valid else ""),
        "senders": args.senders,
        "send_wall_s": round(sent_s, 1),
        "rss_before_mb": round(rss0 / 1024, 1),
        "rss_after_mb": round(rss1 / 1024, 1),
        "rss_10s_later_mb": round(rss2 / 1024, 1),
        "growth_mb": round((rss2 - rss0) / 1024, 1),
        "daemon_rejected": _rejected(err),
    }


def cmd_unknown_ids(args: argparse.Namespace) -> dict[str, Any]:
    out = Path(tempfile.mkdtemp(prefix="unknown-"))
    key = os.urandom(32)
    key_file = out / "key.hex"
    key_file.write_text(key.hex() + "\n")
    d = Daemon(out / "gcs", key_file)
    tlog = out / "gcs" / "flight.tlog"
    time.sleep(1.0)
    size0 = tlog.stat().st_size
    sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    base = bytearray(_hb().pack(_packer(1, 1, None if args.unsigned_frames else key)))
    base[7:10] = (0x123456).to_bytes(3, "little")
    for i in range(args.frames):
        frame = bytearray(base)
        frame[-2:] = os.urandom(2)  # garbage CRC (or signature)
        sock.sendto(bytes(frame), d.addr)
        if i % 200 == 199:
            time.sleep(0.01)  # about 20k/s: what the daemon reads without kernel drops
    sock.close()
    time.sleep(2.0)
    err = d.stop()
    return {
        "attack": "unknown-ids",
        "frames": args.frames,
        "signed_flag": not args.unsigned_frames,
        "tlog_bytes_before": size0,
        "tlog_bytes_after": tlog.stat().st_size,
        "daemon_rejected": _rejected(err),
    }


def cmd_amplifier(args: argparse.Namespace) -> dict[str, Any]:
    out = Path(tempfile.mkdtemp(prefix="amp-"))
    d = Daemon(out)
    socks = []
    pair = 0
    for i in range(args.sockets):
        s = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        s.bind(("127.0.0.1", 0))
        s.setblocking(False)
        socks.append(s)
        for _ in range(args.pairs):
            sysid, compid = 5 + pair // 256 % 250, pair % 256
            pair += 1
            s.sendto(bytes(_hb().pack(_packer(sysid, compid))), d.addr)
        if i % 100 == 99:
            time.sleep(0.02)
    time.sleep(2.0)
    for s in socks:  # drain what came before the window
        while True:
            try:
                s.recv(65535)
            except BlockingIOError:
                break
    t0 = time.monotonic()
    got = 0
    window = 5.0
    sources: dict[str, int] = {}
    while time.monotonic() - t0 < window:
        for s in socks:
            while True:
                try:
                    data, src = s.recvfrom(65535)
                    got += 1
                    key = f"{src[0]}:{src[1]}" + ("" if src == d.addr else " (not the daemon)")
                    sources[key] = sources.get(key, 0) + 1
                except BlockingIOError:
                    break
        time.sleep(0.05)
    for s in socks:
        s.close()
    d.stop()
    return {
        "attack": "amplifier",
        "forged_pairs": pair,
        "sockets": args.sockets,
        "datagrams_per_s_to_forgers": round(got / window, 1),
        "from": dict(sorted(sources.items(), key=lambda kv: -kv[1])[:5]),
    }


def cmd_mode_toggles(args: argparse.Namespace) -> dict[str, Any]:
    out = Path(tempfile.mkdtemp(prefix="mode-"))
    d = Daemon(out / "gcs", extra=["--duration", "120", "--progress"])
    sim = subprocess.Popen(
        [sys.executable, "-m", "sim_vehicles.cli", "--mission", str(MISSION), "--gcs",
         f"udpout:{d.addr[0]}:{d.addr[1]}", "--speedup", "10", "--duration", "120", "--quiet",
         "--lockstep"],
        stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL, cwd=ROOT,
    )  # fmt: skip
    assert d.proc.stdout is not None
    for line in d.proc.stdout:
        if line.startswith("progress ") and float(line.split()[1]) >= 20.0:
            break
    sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    pk = _packer(1, 1)
    t0 = time.monotonic()
    for i in range(args.heartbeats):
        sock.sendto(bytes(_hb(mode=12 if i % 2 == 0 else 15).pack(pk)), d.addr)
        if i % 200 == 199:
            time.sleep(0.01)
    attack_s = time.monotonic() - t0
    sock.close()
    for _line in d.proc.stdout:
        pass  # until the daemon finishes its mission
    sim.wait(60)
    err = d.stop()
    from gcs.daemon.runner import load_gcs_log

    _, meta = load_gcs_log(out / "gcs" / "gcs_log.npz")
    c = meta.get("counters", {})
    return {
        "attack": "mode-toggles",
        "heartbeats": args.heartbeats,
        "attack_wall_s": round(attack_s, 1),
        "mode_log_lines": sum(1 for ln in err.splitlines() if "GUIDED" in ln and "uav1" in ln),
        "setpoints": c.get("setpoints", {}),
        "tx_frames": c.get("link", {}).get("tx_frames"),
        "events": c.get("events", {}),
        "steps": c.get("steps"),
    }


def _check(path: Path, timeout_s: float) -> dict[str, Any]:
    """``standoff-gcs check PATH``: exit status, wall s, peak RSS, the last stderr line."""
    err = tempfile.TemporaryFile()
    t0 = time.monotonic()
    proc = subprocess.Popen(
        [sys.executable, "-m", "gcs.cli", "check", str(path)],
        stdout=subprocess.DEVNULL,
        stderr=err,
        cwd=ROOT,
    )
    rc: int | None = None
    ru: Any = None
    while time.monotonic() - t0 < timeout_s:
        pid, status, ru = os.wait4(proc.pid, os.WNOHANG)
        if pid:
            rc = os.waitstatus_to_exitcode(status)
            break
        time.sleep(0.05)
    if rc is None:
        proc.kill()
        _, status, ru = os.wait4(proc.pid, 0)
    err.seek(0)
    lines = err.read().decode(errors="replace").strip().splitlines()
    return {
        "rc": "timeout" if rc is None else rc,
        "wall_s": round(time.monotonic() - t0, 2),
        "peak_rss_mb": round(ru.ru_maxrss / 1024, 1) if ru is not None else None,
        "last_line": (lines[-1][:160] if lines else ""),
    }


def cmd_mission_files(args: argparse.Namespace) -> dict[str, Any]:
    import yaml

    tmp = Path(tempfile.mkdtemp(prefix="missions-"))
    text = MISSION.read_text()
    raw = yaml.safe_load(text)

    def variant(name: str, edit: Any) -> Path:
        d = json.loads(json.dumps(raw))
        edit(d)
        p = tmp / f"{name}.yaml"
        p.write_text(yaml.safe_dump(d, sort_keys=False))
        return p

    def uav0(key: str, value: Any) -> Any:
        return lambda d: d["fleet"]["uavs"][0].__setitem__(key, value)

    cases: dict[str, Path] = {}
    fifo = tmp / "fifo.yaml"
    os.mkfifo(fifo)
    cases["fifo"] = fifo
    if not args.skip_heavy:
        cases["dev_zero"] = Path("/dev/zero")
        cases["dev_urandom"] = Path("/dev/urandom")
    big = tmp / "name_50mb.yaml"
    big.write_text(text.replace("name: paper-4uav", "name: " + "m" * 50_000_000, 1))
    cases["name_50mb"] = big
    junk = tmp / "unknown_list_50mb.yaml"
    junk.write_text(text + "zz_junk:\n" + "  - 123456\n" * 4_600_000)
    cases["unknown_list_50mb"] = junk
    junk9 = tmp / "unknown_list_9mb.yaml"
    junk9.write_text(text + "zz_junk:\n" + "  - 123456\n" * 900_000)
    cases["unknown_list_9.9mb"] = junk9
    cases["window_1e8"] = variant("window", lambda d: d["algorithm"].__setitem__("window", 10**8))
    cases["speed_1e308"] = variant("speed", uav0("speed", {"min_kmh": 72.0, "max_kmh": 1e308}))
    cases["accel_1e308"] = variant("accel", uav0("accel", {"min_mps2": -3.0, "max_mps2": 1e308}))
    cases["turn_1e308"] = variant(
        "turn", uav0("turn_rate", {"min_degps": -20.0, "max_degps": 1e308})
    )
    cases["dt_1e-308"] = variant("dt", lambda d: d.setdefault("timing", {}).update(dt_s=1e-308))
    cases["lost_after_1e308"] = variant(
        "lost", lambda d: d["algorithm"].__setitem__("lost_after_s", 1e308)
    )
    cases["sysid_255"] = variant("sysid", uav0("sysid", 255))
    cases["name_nul"] = variant("nul", uav0("name", "uav\x001"))
    cases["name_rlo"] = variant("rlo", uav0("name", "uav\u202e1"))
    cases["name_slash"] = variant("slash", uav0("name", "uav/1"))
    cases["name_star"] = variant("star", uav0("name", "uav*1"))

    def collide(d: dict[str, Any]) -> None:
        d["fleet"]["uavs"][0]["name"] = "uav 1"
        d["fleet"]["uavs"][1]["name"] = "uav_1"

    cases["names_same_feed_key"] = variant("collide", collide)
    out: dict[str, Any] = {"attack": "mission-files"}
    for name, path in cases.items():
        out[name] = _check(path, args.timeout)
    return out


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawTextHelpFormatter)
    sub = p.add_subparsers(dest="cmd", required=True)
    j = sub.add_parser("junk")
    j.add_argument("--senders", type=int, default=150_000)
    j.add_argument("--valid", action="store_true", help="CRC-valid heartbeats, random ids")
    u = sub.add_parser("unknown-ids")
    u.add_argument("--frames", type=int, default=50_000)
    u.add_argument("--unsigned-frames", action="store_true")
    a = sub.add_parser("amplifier")
    a.add_argument("--sockets", type=int, default=2000)
    a.add_argument("--pairs", type=int, default=32)
    m = sub.add_parser("mode-toggles")
    m.add_argument("--heartbeats", type=int, default=20_000)
    f = sub.add_parser("mission-files")
    f.add_argument("--timeout", type=float, default=60.0, help="wall s per check")
    f.add_argument("--skip-heavy", action="store_true", help="not /dev/zero, /dev/urandom")
    args = p.parse_args(argv)
    fn = {
        "junk": cmd_junk,
        "unknown-ids": cmd_unknown_ids,
        "amplifier": cmd_amplifier,
        "mode-toggles": cmd_mode_toggles,
        "mission-files": cmd_mission_files,
    }[args.cmd]
    print(json.dumps(fn(args)))
    return 0


if __name__ == "__main__":
    sys.exit(main())
