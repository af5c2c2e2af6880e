"""``standoff-gcs demo`` stopped by SIGTERM stops its children (the daemon and the emulator) as
Ctrl-C does; it used to die at once and leave both running."""

from __future__ import annotations

import os
import signal
import subprocess
import sys
from pathlib import Path
from typing import Any

from support import wait_for

ROOT = Path(__file__).resolve().parent.parent
MISSION = ROOT / "missions" / "paper-4uav.yaml"


def _children(pid: int) -> list[int]:
    """Live (not zombie) processes whose parent is ``pid``."""
    out = []
    for entry in os.listdir("/proc"):
        if not entry.isdigit():
            continue
        try:
            stat = Path(f"/proc/{entry}/stat").read_text()
        except OSError:
            continue
        fields = stat.rsplit(")", 1)[1].split()  # after "pid (comm)": state, ppid, ...
        if int(fields[1]) == pid and fields[0] != "Z":
            out.append(int(entry))
    return out


def _alive(pid: int) -> bool:
    try:
        state = Path(f"/proc/{pid}/stat").read_text().rsplit(")", 1)[1].split()[0]
    except OSError:
        return False
    return state != "Z"


def test_sigterm_stops_the_demo_and_its_children(tmp_path: Path) -> None:
    demo = subprocess.Popen(
        [sys.executable, "-m", "gcs.cli", "demo", "--mission", str(MISSION)]
        + ["--duration", "1300", "--speedup", "1", "--no-progress", "--no-feed"]
        + ["--out", str(tmp_path / "demo")],
        cwd=ROOT,
        stdout=subprocess.PIPE,
        stderr=subprocess.STDOUT,
        text=True,
    )
    kids: list[int] = []
    try:
        # both children started (the emulator starts once the daemon listens)
        kids = wait_for(lambda: (k := _children(demo.pid)) and len(k) == 2 and k, 60.0, "2 kids")
        demo.send_signal(signal.SIGTERM)
        out, _ = demo.communicate(timeout=30)
        assert demo.returncode == 143, out[-2000:]
        assert "terminated (SIGTERM); children stopped" in out, out[-2000:]
        assert "Traceback" not in out, out[-2000:]
        wait_for(lambda: not any(_alive(p) for p in kids), 10.0, "the children gone")
    finally:
        if demo.poll() is None:
            demo.kill()
            demo.wait()
        for p in kids:  # never leave them behind, even when the test fails
            if _alive(p):
                os.kill(p, signal.SIGKILL)


def test_sigterm_while_a_child_starts_is_raised_once_it_is_listed(monkeypatch: Any) -> None:
    """The window the end-to-end test above once hit: SIGTERM between a child's fork and its
    entry in the list of children to stop left it running. The gate defers the signal to just
    after the child is listed."""
    import pytest

    from gcs.tools import demo as demo_mod

    gate = demo_mod._TermGate()

    class FakeChild:
        def __init__(self, *args: Any, **kwargs: Any) -> None:
            gate.handler(signal.SIGTERM, None)  # SIGTERM arrives while it starts

    children: list[Any] = []
    prev = signal.getsignal(signal.SIGTERM)
    monkeypatch.setattr(demo_mod, "Child", FakeChild)
    try:
        with pytest.raises(demo_mod.DemoTerminated, match="SIGTERM"):
            gate.start(children, "x")
    finally:
        signal.signal(signal.SIGTERM, prev)
    assert len(children) == 1 and isinstance(children[0], FakeChild)
    assert not gate.holding and not gate.pending
