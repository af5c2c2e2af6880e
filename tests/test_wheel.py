"""The wheel: what it contains, and that it installs into an empty venv and its scripts run there.

The fast test builds the wheel from a copy of the source tree (so no ``build/`` or
``*.egg-info`` lands in the checkout), installs it ``--no-deps`` into a fresh venv and runs
both console scripts from that venv. The dependencies (numpy, pymavlink, ...) come from the
current environment through ``PYTHONPATH``, pointed at a folder that links every entry of the
current site-packages *except* this project's own (its editable hook and dist-info), so the
``gcs`` that runs can only be the installed wheel's; the test checks ``gcs.__file__`` to be sure.
No network is needed except for the isolated build backend (setuptools, from the pip index).

The slow test (``-m slow``) does a real install with dependencies from the package index into
an empty venv and runs ``standoff-gcs check`` on a shipped mission from it.
"""

from __future__ import annotations

import os
import shutil
import subprocess
import sys
import sysconfig
import zipfile
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parent.parent
SOURCES = ("pyproject.toml", "README.md", "gcs", "sim_vehicles")
SCRIPTS = ("standoff-gcs", "standoff-sim")


def _run(cmd: list[str], timeout: float = 300, **kw: object) -> subprocess.CompletedProcess[str]:
    proc = subprocess.run(cmd, capture_output=True, text=True, timeout=timeout, **kw)  # type: ignore[call-overload]
    assert proc.returncode == 0, (
        f"{' '.join(map(str, cmd))} exited {proc.returncode}\n"
        f"--- stdout\n{proc.stdout[-3000:]}\n--- stderr\n{proc.stderr[-3000:]}"
    )
    return proc


def _build_wheel(tmp: Path) -> Path:
    src = tmp / "src"
    src.mkdir()
    ignore = shutil.ignore_patterns("__pycache__", "*.pyc", "*.egg-info")
    for name in SOURCES:
        path = ROOT / name
        if path.is_dir():
            shutil.copytree(path, src / name, ignore=ignore)
        else:
            shutil.copy2(path, src / name)
    dist = tmp / "dist"
    _run([sys.executable, "-m", "pip", "wheel", "--no-deps", "-q", "-w", str(dist), str(src)])
    wheels = sorted(dist.glob("standoff-*.whl"))
    assert len(wheels) == 1, wheels
    return wheels[0]


@pytest.fixture(scope="module")
def wheel(tmp_path_factory: pytest.TempPathFactory) -> Path:
    return _build_wheel(tmp_path_factory.mktemp("wheel"))


def _venv(path: Path) -> Path:
    _run([sys.executable, "-m", "venv", "--without-pip", str(path)], timeout=120)
    return path / "bin"


def _clean_env(**extra: str) -> dict[str, str]:
    env = {k: v for k, v in os.environ.items() if k not in ("PYTHONPATH", "VIRTUAL_ENV")}
    env["PYTHONNOUSERSITE"] = "1"
    env["MPLBACKEND"] = "Agg"
    env.update(extra)
    return env


def _deps_only(tmp: Path) -> Path:
    """A folder linking every entry of this environment's site-packages but this project's."""
    site = Path(sysconfig.get_paths()["purelib"])
    deps = tmp / "deps"
    deps.mkdir()
    own = ("gcs", "sim_vehicles", "standoff-", "__editable__", "__editable___standoff")
    for entry in site.iterdir():
        if entry.name.startswith(own) or entry.suffix == ".pth":
            continue
        (deps / entry.name).symlink_to(entry)
    return deps


def test_wheel_contents(wheel: Path) -> None:
    with zipfile.ZipFile(wheel) as z:
        names = set(z.namelist())
        dist_info = next(n.split("/")[0] for n in names if n.endswith(".dist-info/METADATA"))
        entry_points = z.read(f"{dist_info}/entry_points.txt").decode()
    xml = {p.name for p in (ROOT / "gcs" / "dialect").glob("*.xml")}
    assert "standoff.xml" in xml
    for name in xml:
        assert f"gcs/dialect/{name}" in names, f"{name} missing from the wheel"
    for name in (
        "gcs/dialect/standoff_dialect.py",
        "gcs/dialect/__init__.py",
        "gcs/py.typed",
        "gcs/web/static/index.html",  # the live map page (package data)
        "sim_vehicles/py.typed",
        "gcs/cli.py",
        "sim_vehicles/cli.py",
    ):
        assert name in names, f"{name} missing from the wheel"
    assert not any(n.startswith(("tests/", "missions/", "docker/")) for n in names)
    lines = {ln.replace(" ", "") for ln in entry_points.splitlines()}
    assert "[console_scripts]" in lines
    assert "standoff-gcs=gcs.cli:main" in lines
    assert "standoff-sim=sim_vehicles.cli:main" in lines


def test_wheel_installs_into_an_empty_venv_and_scripts_run(wheel: Path, tmp_path: Path) -> None:
    bindir = _venv(tmp_path / "venv")
    # The fresh venv has no pip: install with this environment's pip, targeted at that venv.
    _run(
        [
            sys.executable,
            "-m",
            "pip",
            "--python",
            str(bindir / "python"),
            "install",
            "--no-deps",
            "--no-index",
            "-q",
            str(wheel),
        ]
    )
    env = _clean_env(PYTHONPATH=str(_deps_only(tmp_path)))
    work = tmp_path / "elsewhere"  # not the repo, so the checkout is not on sys.path
    work.mkdir()
    where = _run(
        [
            str(bindir / "python"),
            "-c",
            "import gcs, sim_vehicles, gcs.dialect as d; "
            "assert d.xml_path().is_file(); "
            "print(gcs.__file__); print(sim_vehicles.__file__); print(d.mavlink.__file__); "
            "print(d.xml_path())",
        ],
        cwd=work,
        env=env,
    ).stdout.split()
    venv = (tmp_path / "venv").resolve()
    for f in where:
        assert Path(f).resolve().is_relative_to(venv), f"{f} is not from the new venv"
        assert not Path(f).resolve().is_relative_to(ROOT), f"{f} comes from the checkout"
    for script in SCRIPTS:
        exe = bindir / script
        assert exe.is_file(), f"{script} was not installed"
        out = _run([str(exe), "--help"], cwd=work, env=env, timeout=120).stdout
        assert f"usage: {script}" in out
    # A real subcommand from the installed package, on a mission file outside the venv.
    _run(
        [str(bindir / "standoff-gcs"), "check", str(ROOT / "missions" / "paper-4uav.yaml")],
        cwd=work,
        env=env,
        timeout=120,
    )


@pytest.mark.slow
def test_full_install_with_dependencies_runs_check(wheel: Path, tmp_path: Path) -> None:
    venv = tmp_path / "venv"
    _run([sys.executable, "-m", "venv", str(venv)], timeout=180)
    bindir = venv / "bin"
    env = _clean_env()
    _run([str(bindir / "python"), "-m", "pip", "install", "-q", str(wheel)], timeout=1200, env=env)
    work = tmp_path / "elsewhere"
    work.mkdir()
    mission = ROOT / "missions" / "paper-4uav.yaml"
    out = _run(
        [str(bindir / "standoff-gcs"), "check", str(mission)], cwd=work, env=env, timeout=120
    ).stdout
    assert ": ok (" in out
    where = _run(
        [str(bindir / "python"), "-c", "import gcs; print(gcs.__file__)"], cwd=work, env=env
    ).stdout.strip()
    assert Path(where).resolve().is_relative_to(venv.resolve())
    _run([str(bindir / "standoff-sim"), "--help"], cwd=work, env=env, timeout=120)
