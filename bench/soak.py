"""Soak: one hour of mission time over a hostile, lossy link, daemon and emulator as processes.

    .venv/bin/python bench/soak.py --out soak-run            # 3600 s, 20 % loss, uav2@600-900
    .venv/bin/python bench/soak.py --duration 300 --out s    # a short one
    # signed kill -9 of the daemon after 100 wall s of fleet uptime, restarted on the same port:
    .venv/bin/python bench/soak.py --duration 700 --speedup 5 --kill-at 100 --out r100

What it does:

* writes a copy of ``missions/paper-4uav.yaml`` with ``timing.duration_s`` = ``--duration`` and
  the targets' paths looping (so they keep moving for the hour);
* runs ``standoff-gcs run`` and ``standoff-sim`` (lockstep, ``--speedup``) with MAVLink 2 signing
  on both sides, ``--loss`` each way on the emulator and one vehicle failing and coming back
  (``--fail``);
* from a stranger socket injects hostile datagrams into the daemon's port, a known number of each
  kind: unsigned frames, frames signed with a wrong key, random bytes, forged future-timestamp
  frames for vehicle 1, and correctly signed frames (another link id) carrying an unknown system
  id, an out-of-range bearing or a far-future position;
* samples the resident memory (VmRSS from /proc/PID/status) of both processes;
* reports as JSON (stdout and ``OUT/soak.json``): steps flown, hard-threat incursions from the
  truth log, RSS first/last/max per process, each rejection reason counted by the daemon beside
  what was injected, the loss the emulator applied, lost/rejoined events; exit status 1 if a check
  fails (an incursion, a rejection count that does not match what was injected, memory growing by
  more than ``--max-rss-growth-mb`` over the second half of the run, or the mission not flown to
  the end).

Restart (``--kill-at S``, repeatable): S wall seconds after the emulator started the daemon is
killed with SIGKILL and started again with the same arguments on the same port (after
``--restart-gap`` s). Fleet uptime is wall time: MAVLink signing timestamps count wall time
whatever the emulator's ``--speedup``, so a kill at S = 600 means the emulator's signing clocks
have run for 600 s (the mission clock for about S x speedup). Each restart is reported: the
checkpoint's time, the vehicles' clock when the new daemon heard them again, its first step
(``steps_to_resume``: how many dt after being heard again), the wall seconds from the restart to
the first step, and the new daemon's signing counters. The injected-vs-counted check covers the
last daemon only, so it is reported but not required with ``--kill-at``;
``--inject-every 0`` injects nothing. A restart that never steps again fails the run.
"""

from __future__ import annotations

import argparse
import json
import math
import os
import signal
import socket
import struct
import sys
import threading
import time
from pathlib import Path
from typing import Any

import numpy as np
import yaml

ROOT = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(ROOT))

from gcs.daemon.runner import load_gcs_log  # noqa: E402
from gcs.dialect import MAVLink  # noqa: E402
from gcs.dialect import mavlink as mav  # noqa: E402
from gcs.tools.demo import Child  # noqa: E402
from sim_vehicles.fleet import load_truth  # noqa: E402

# reasons only the injector produces: the daemon must count exactly what was injected
EXACT = ("unsigned", "bad_signature", "malformed", "unknown_system", "invalid_value", "future")


def soak_mission(src: Path, dst: Path, duration_s: float) -> Path:
    doc = yaml.safe_load(src.read_text())
    doc.setdefault("timing", {})["duration_s"] = float(duration_s)
    doc["name"] = f"{doc['name']}-soak"
    for t in doc.get("truth") or []:
        t["loop"] = True
    dst.write_text(yaml.safe_dump(doc, sort_keys=False))
    return dst


def rss_kb(pid: int) -> int | None:
    try:
        for line in Path(f"/proc/{pid}/status").read_text().splitlines():
            if line.startswith("VmRSS:"):
                return int(line.split()[1])
    except OSError:
        return None
    return None


class Injector:
    """Hostile datagrams into the daemon's port, counted by the reason they should get."""

    def __init__(self, port: int, key: bytes, period_s: float, seed: int = 7) -> None:
        self.addr = ("127.0.0.1", port)
        self.key = key
        self.period_s = period_s
        self.rng = np.random.default_rng(seed)
        self.sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        self.sent: dict[str, int] = {}
        self.stop = threading.Event()
        self.thread = threading.Thread(target=self.run, daemon=True)
        self.mission_time_s = 0.0  # updated by the caller from the daemon's progress
        # no injection from this mission time on: frames sent while the daemon shuts down would be
        # counted as sent but never read, and the exact comparison would fail on the race
        self.stop_after_s = math.inf

    def _packer(self, sysid: int, compid: int, key: bytes | None, link_id: int = 9) -> Any:
        m = MAVLink(None, srcSystem=sysid, srcComponent=compid)
        if key is not None:
            m.signing.secret_key = key
            m.signing.sign_outgoing = True
            m.signing.link_id = link_id
            m.signing.timestamp = int((time.time() - 1420070400) * 1e5)
        return m

    def frames(self) -> list[tuple[str, bytes]]:
        t = self.mission_time_s
        hb = mav.MAVLink_heartbeat_message(
            mav.MAV_TYPE_FIXED_WING, mav.MAV_AUTOPILOT_ARDUPILOTMEGA, 1, 12, 4, 3
        )
        bad_bearing = mav.MAVLink_bearing_report_message(
            int((t + 3.0) * 1e6), 999, 0, 1, 9.0, 0.0, 0.01, 0.01
        )
        far_future = mav.MAVLink_global_position_int_message(
            int((t + 7200.0) * 1e3), 473977420, 85455940, 988000, 500000, 0, 0, 0, 0
        )
        genuine_hb = bytes(hb.pack(self._packer(1, 1, self.key)))
        ts = 1 << 47
        forged = genuine_hb[:-12] + struct.pack("<IH", ts & 0xFFFFFFFF, ts >> 32) + b"\0" * 6
        raw = self.rng.integers(0, 256, int(self.rng.integers(1, 200)), dtype=np.uint8)
        junk = bytes(raw).replace(b"\xfd", b"\x00").replace(b"\xfe", b"\x00")
        return [
            ("unsigned", bytes(hb.pack(self._packer(1, 1, None)))),
            ("bad_signature", bytes(hb.pack(self._packer(2, 1, os.urandom(32))))),
            ("malformed", junk),
            ("bad_signature", forged),
            ("unknown_system", bytes(hb.pack(self._packer(77, 1, self.key)))),
            ("invalid_value", bytes(bad_bearing.pack(self._packer(3, 191, self.key, 10)))),
            ("future", bytes(far_future.pack(self._packer(4, 1, self.key, 11)))),
        ]

    def run(self) -> None:
        i = 0
        while not self.stop.wait(self.period_s):
            if self.mission_time_s < 30.0:  # let the fleet be discovered first
                continue
            if self.mission_time_s >= self.stop_after_s:
                continue
            kinds = self.frames()
            kind, data = kinds[i % len(kinds)]
            i += 1
            self.sock.sendto(data, self.addr)
            self.sent[kind] = self.sent.get(kind, 0) + 1

    def close(self) -> None:
        self.stop.set()
        self.thread.join(2.0)
        self.sock.close()


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawTextHelpFormatter)
    p.add_argument("--out", default="soak-run")
    p.add_argument("--mission", default=str(ROOT / "missions" / "paper-4uav.yaml"))
    p.add_argument("--duration", type=float, default=3600.0)
    p.add_argument("--speedup", type=float, default=100.0)
    p.add_argument("--loss", type=float, default=0.2)
    p.add_argument("--fail", action="append", default=None, help="default uav2@600-900")
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--inject-every", type=float, default=0.25, help="wall s between injections")
    p.add_argument("--rss-every", type=float, default=2.0, help="wall s between RSS samples")
    p.add_argument("--lost-after", type=float, default=2.0)
    p.add_argument("--max-rss-growth-mb", type=float, default=20.0)
    p.add_argument("--timeout", type=float, default=3000.0, help="wall s")
    p.add_argument(
        "--kill-at",
        type=float,
        action="append",
        default=[],
        metavar="S",
        help="kill -9 the daemon S wall s after the emulator started and start it again",
    )
    p.add_argument("--restart-gap", type=float, default=0.5, help="wall s between kill and start")
    args = p.parse_args(argv)
    fail = args.fail if args.fail is not None else ["uav2@600-900"]
    out = Path(args.out).resolve()
    out.mkdir(parents=True, exist_ok=True)
    for name in (
        "checkpoint.npz",
        "gcs_log.npz",
        "gcs_log.chunks",
        "flight.tlog",
        "truth.npz",
        "signing-timestamp.json",
    ):
        (out / name).unlink(missing_ok=True)
    mission = soak_mission(Path(args.mission), out / "mission.yaml", args.duration)
    key = os.urandom(32)
    key_file = out / "signing.key"
    key_file.write_text(key.hex() + "\n")
    py = sys.executable
    gcs_argv = [
        py, "-m", "gcs.cli", "run", "--mission", str(mission), "--mavlink", "udpin:127.0.0.1:0",
        "--out", str(out), "--duration", f"{args.duration}", "--progress",
        "--signing-key", str(key_file), "--scan-timeout", "0.2", "--resend", "0.1",
        "--lost-after", f"{args.lost_after}",
    ]  # fmt: skip
    t0 = time.monotonic()
    daemon = Child("daemon", gcs_argv, out / "daemon.log", read_stdout=True)
    children = [daemon]
    injector: Injector | None = None
    rss: dict[str, list[tuple[float, float, int]]] = {"daemon": [], "sim": []}
    restarts: list[dict[str, Any]] = []
    try:
        while daemon.listening is None:
            if not daemon.alive() or time.monotonic() - t0 > 30:
                raise RuntimeError(f"daemon did not start:\n{daemon.tail()}")
            time.sleep(0.02)
        port = int(daemon.listening.rsplit(":", 1)[1])
        sim_argv = [
            py, "-m", "sim_vehicles.cli", "--mission", str(mission),
            "--gcs", f"udpout:127.0.0.1:{port}", "--speedup", f"{args.speedup}",
            "--seed", str(args.seed), "--truth-log", str(out / "truth.npz"),
            "--duration", f"{args.duration}", "--lockstep", "--signing-key", str(key_file),
            "--loss", f"{args.loss}",
        ]  # fmt: skip
        for f in fail:
            sim_argv += ["--fail", f]
        sim = Child("sim", sim_argv, out / "sim.log", read_stdout=False)
        children.append(sim)
        injector = Injector(port, key, args.inject_every if args.inject_every > 0 else 1e9)
        injector.stop_after_s = args.duration - 60.0
        injector.thread.start()
        next_rss = 0.0
        sim_t0 = time.monotonic()
        kills = sorted(args.kill_at)
        while sim.proc.poll() is None:
            now = time.monotonic()
            if now - t0 > args.timeout:
                raise RuntimeError(f"soak did not finish within {args.timeout} s")
            if kills and now - sim_t0 >= kills[0]:
                kills.pop(0)
                rec = {"uptime_wall_s": round(now - sim_t0, 1), "killed_at_s": daemon.progress_t}
                daemon.proc.send_signal(signal.SIGKILL)
                daemon.proc.wait(10)
                daemon.close()
                time.sleep(args.restart_gap)
                same_port = f"udpin:127.0.0.1:{port}"
                argv2 = [same_port if a == "udpin:127.0.0.1:0" else a for a in gcs_argv]
                n = len(restarts) + 2
                daemon = Child(f"daemon{n}", argv2, out / f"daemon{n}.log", read_stdout=True)
                children.append(daemon)
                rec["restarted_wall"] = time.monotonic()
                restarts.append(rec)
            if restarts and "first_progress_wall_s" not in restarts[-1]:
                if daemon.progress_t > restarts[-1]["killed_at_s"]:
                    restarts[-1]["first_progress_wall_s"] = round(
                        time.monotonic() - restarts[-1]["restarted_wall"], 2
                    )
            if not daemon.alive():
                if daemon.proc.returncode == 0 and daemon.progress_t >= args.duration - 1e-6:
                    injector.mission_time_s = daemon.progress_t  # flown to the end first
                    time.sleep(0.05)
                    continue
                raise RuntimeError(f"daemon died:\n{daemon.tail()}")
            injector.mission_time_s = daemon.progress_t
            if now >= next_rss:
                next_rss = now + args.rss_every
                for name, c in (("daemon", daemon), ("sim", sim)):
                    kb = rss_kb(c.proc.pid)
                    if kb is not None:
                        rss[name].append((now - t0, daemon.progress_t, kb))
            time.sleep(0.05)
        injector.close()
        time.sleep(0.3)
        try:
            daemon.proc.wait(20)
        except Exception:  # a daemon that never resumed does not reach the end: stop it
            daemon.stop()
    finally:
        if injector is not None:
            injector.close()
        for c in children:
            c.close()
    wall = time.monotonic() - t0
    truth = load_truth(out / "truth.npz")
    arrays, meta = load_gcs_log(out / "gcs_log.npz")
    counters = meta.get("counters", {})
    dt = float(yaml.safe_load(mission.read_text()).get("timing", {}).get("dt_s", 3.0))
    logged = [r for r in counters.get("restarts", []) if isinstance(r, dict)]
    for rec, r in zip(restarts, logged[-len(restarts) :] if restarts else [], strict=False):
        rec.pop("restarted_wall", None)
        rec.update({k: r.get(k) for k in ("checkpoint_s", "first_heard_s", "first_step_s")})
        if r.get("first_step_s") is not None and r.get("first_heard_s") is not None:
            rec["steps_to_resume"] = round((r["first_step_s"] - r["first_heard_s"]) / dt, 2)
    for rec in restarts:
        rec.pop("restarted_wall", None)
        # every step the killed daemon reported (its last progress line) is in the log
        rec["reported_step_kept"] = bool(
            np.any(np.abs(np.asarray(arrays["time_s"]) - rec["killed_at_s"]) < 1e-6)
        )
    rejections = {k: int(v) for k, v in meta.get("rejections", {}).items() if v}
    sim_tail = (out / "sim.log").read_text().splitlines()[-1:]
    assert injector is not None
    injected = dict(injector.sent)
    rss_report = {}
    for name, rows in rss.items():
        # from when the mission runs (start-up imports are not a leak)
        ser = np.array([r[2] for r in rows if r[1] >= 30.0] or [r[2] for r in rows], float)
        half = ser[len(ser) // 2 :]
        rss_report[name] = {
            "samples": len(ser),
            "first_mb": round(ser[0] / 1024, 1),
            "last_mb": round(ser[-1] / 1024, 1),
            "max_mb": round(ser.max() / 1024, 1),
            "second_half_growth_mb": round((half[-1] - half[0]) / 1024, 1),
            "series_mb": [round(x / 1024, 1) for x in ser[:: max(1, len(ser) // 20)]],
        }
    t_log = np.asarray(arrays["time_s"])
    incursions = int(np.asarray(truth["hard_incursion"]).sum())
    mismatched = {
        k: (injected.get(k, 0), rejections.get(k, 0))
        for k in EXACT
        if injected.get(k, 0) != rejections.get(k, 0)
    }
    report = {
        "mission_s": args.duration,
        "wall_s": round(wall, 1),
        "steps_truth": int(np.asarray(truth["time_s"]).size),
        "steps_daemon": int(t_log.size),
        "last_step_s": float(t_log[-1]) if t_log.size else None,
        "hard_incursions": incursions,
        "silent_steps_per_uav": np.asarray(truth["silent"]).sum(axis=0).tolist(),
        "failsafe_steps_per_uav": np.asarray(truth["failsafe"]).sum(axis=0).tolist(),
        "injected": injected,
        "rejected": rejections,
        "rejections_not_matching_injection": mismatched,
        "events": counters.get("events", {}),
        "scans": counters.get("scans", {}),
        "setpoints": counters.get("setpoints", {}),
        "link": counters.get("link", {}),
        "sim": sim_tail,
        "rss": rss_report,
        "restarts": restarts,
    }
    growth = max(r["second_half_growth_mb"] for r in rss_report.values())
    resumed = all(r.get("steps_to_resume") is not None for r in restarts)
    ok = (
        incursions == 0
        and (not mismatched or bool(restarts))
        and resumed
        and growth <= args.max_rss_growth_mb
        and t_log.size > 0
        and abs(float(t_log[-1]) - args.duration) < 1e-6
    )
    report["ok"] = ok
    text = json.dumps(report, indent=2, default=str)
    (out / "soak.json").write_text(text + "\n")
    print(text)
    return 0 if ok else 1


if __name__ == "__main__":
    sys.exit(main())
