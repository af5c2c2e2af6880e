"""MAVProxy (a test dependency) against the emulated mixed ArduPilot/PX4 fleet: ``param
fetch`` completes without FTP timeouts, ``wp list`` answers, no "fence breach", and with the
dialect installed as the README says BEARING_REPORT decodes."""

from __future__ import annotations

import os
import queue
import shutil
import subprocess
import sys
import threading
import time
from pathlib import Path

from test_ground_stations import _free_udp_port, _stock_pymavlink_copy

ROOT = Path(__file__).resolve().parent.parent
MISSION = ROOT / "missions" / "paper-4uav.yaml"

MAVPROXY = shutil.which("mavproxy.py")  # installed with the test extra


class Console:
    """MAVProxy's console over pipes: send a command, wait for a line with a deadline."""

    def __init__(self, argv: list[str], cwd: Path, env: dict[str, str]) -> None:
        self.proc = subprocess.Popen(
            argv,
            cwd=cwd,
            env=env,
            stdin=subprocess.PIPE,
            stdout=subprocess.PIPE,
            stderr=subprocess.STDOUT,
            text=True,
            bufsize=1,
        )
        self.lines: list[str] = []
        self.pos = 0  # lines before this one were matched already
        self._q: queue.Queue[str] = queue.Queue()
        threading.Thread(target=self._read, daemon=True).start()

    def _read(self) -> None:
        assert self.proc.stdout is not None
        for line in self.proc.stdout:
            self._q.put(line.rstrip("\n"))

    def send(self, cmd: str) -> None:
        assert self.proc.stdin is not None
        self.proc.stdin.write(cmd + "\n")
        self.proc.stdin.flush()

    def expect(self, text: str, timeout_s: float = 20.0) -> str:
        """The next line (after the last one matched) that contains ``text``."""
        end = time.monotonic() + timeout_s
        while True:
            for i in range(self.pos, len(self.lines)):
                if text in self.lines[i]:
                    self.pos = i + 1
                    return self.lines[i]
            left = end - time.monotonic()
            if left <= 0:
                break
            try:
                self.lines.append(self._q.get(timeout=left))
            except queue.Empty:
                break
        raise AssertionError(f"MAVProxy never said {text!r}:\n" + "\n".join(self.lines[-40:]))

    def close(self) -> None:
        if self.proc.poll() is None:
            self.proc.kill()
        self.proc.wait(10)


def test_mavproxy_opens_the_mixed_fleet(tmp_path: Path) -> None:
    assert MAVPROXY is not None, "mavproxy.py is not installed (pip install -e '.[test]')"
    import yaml

    doc = yaml.safe_load(MISSION.read_text())
    for i, u in enumerate(doc["fleet"]["uavs"]):
        u["autopilot"] = "px4" if i % 2 else "ardupilot"
    mission = tmp_path / "mixed.yaml"
    mission.write_text(yaml.safe_dump(doc))
    _stock_pymavlink_copy(tmp_path / "site", keep=("all", "ardupilotmega", "common"))
    env = dict(os.environ, PYTHONPATH=f"{tmp_path / 'site'}{os.pathsep}{ROOT}")
    env.pop("MAVLINK_DIALECT", None)
    r = subprocess.run(
        [sys.executable, "-m", "gcs.dialect", "install"], env=env, capture_output=True, timeout=120
    )
    assert r.returncode == 0, r.stderr
    port = _free_udp_port()
    env["PYTHONUNBUFFERED"] = "1"
    assert MAVPROXY is not None
    mp = Console(
        [sys.executable, MAVPROXY, f"--master=udpin:127.0.0.1:{port}", "--dialect=standoff"],
        tmp_path,
        env,
    )
    sim = subprocess.Popen(
        [
            sys.executable,
            "-m",
            "sim_vehicles.cli",
            "--mission",
            str(mission),
            "--gcs",
            f"udpout:127.0.0.1:{port}",
            "--speedup",
            "1",
            "--quiet",
        ],
        env=env,
        stdout=subprocess.DEVNULL,
        stderr=subprocess.DEVNULL,
    )
    try:
        mp.expect("Detected vehicle 4:1", 60.0)
        mp.expect("Received 19 parameters", 30.0)  # vehicle 1, ArduPlane: fetched at start
        mp.send("param show AIRSPEED_MAX")
        mp.expect("AIRSPEED_MAX     50.0")
        mp.send("wp list")
        mp.expect("Requesting 0 waypoints")
        mp.send("fence list")
        mp.expect("Requesting 0 fence items")
        mp.send("vehicle 2")  # PX4
        mp.expect("Received 17 parameters", 30.0)
        mp.send("param show FW_R_LIM")
        mp.expect("FW_R_LIM")
        mp.send("wp list")
        mp.expect("Requesting 0 waypoints t=", 20.0)
        mp.send("status BEARING_REPORT")
        mp.expect("BEARING_REPORT {", 20.0)  # decoded, not UNKNOWN_1001000
    finally:
        sim.kill()
        sim.wait(10)
        mp.close()
    text = "\n".join(mp.lines)
    assert "fence breach" not in text.lower(), text
    assert "FTP: request timed out" not in text, text
    assert "UNKNOWN_1001000" not in text
