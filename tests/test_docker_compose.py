"""docker/compose.yaml and docker/Dockerfile, checked without a Docker engine.

The structure is read with PyYAML; every command a service runs is parsed by the package's own
argparse parser, so a renamed subcommand or option breaks this test, not a user's ``compose up``.
"""

from __future__ import annotations

import argparse
import importlib
import re
import tomllib
from pathlib import Path
from typing import Any

import pytest
import yaml
import zenoh

ROOT = Path(__file__).resolve().parent.parent
DOCKER = ROOT / "docker"
COMPOSE = DOCKER / "compose.yaml"
DOCKERFILE = DOCKER / "Dockerfile"
SERVICES = ("zenoh-router", "gcs", "sim", "watch", "scheduler", "worker", "evaluate")
PACKAGE_SERVICES = ("gcs", "sim", "watch", "evaluate")  # running this project's commands
DASK_SERVICES = ("scheduler", "worker")  # this project's image, Dask's own commands


@pytest.fixture(scope="module")
def compose() -> dict[str, Any]:
    data = yaml.safe_load(COMPOSE.read_text(encoding="utf-8"))
    assert isinstance(data, dict) and isinstance(data.get("services"), dict)
    return data


def _scripts() -> dict[str, str]:
    with open(ROOT / "pyproject.toml", "rb") as f:
        return dict(tomllib.load(f)["project"]["scripts"])


def _command(service: dict[str, Any]) -> list[str]:
    cmd = service.get("command")
    if isinstance(cmd, str):
        cmd = cmd.split()
    assert isinstance(cmd, list) and cmd, f"no command: {service}"
    return [str(c) for c in cmd]


def _mounts(service: dict[str, Any]) -> dict[str, tuple[str, str]]:
    """Container path -> (host source, mode) of a service's short-syntax volumes."""
    out: dict[str, tuple[str, str]] = {}
    for v in service.get("volumes", []):
        assert isinstance(v, str), f"use the short volume syntax: {v!r}"
        parts = v.split(":")
        assert len(parts) in (2, 3), v
        out[parts[1]] = (parts[0], parts[2] if len(parts) == 3 else "rw")
    return out


def _host_path(source: str) -> Path | None:
    """A bind mount's source resolved like compose does (relative to the compose file)."""
    if source.startswith((".", "/")):
        return (DOCKER / source).resolve()
    return None  # a named volume


def _option(cmd: list[str], name: str) -> str:
    assert name in cmd, f"{name} missing from {cmd}"
    return cmd[cmd.index(name) + 1]


def test_the_four_services_exist(compose: dict[str, Any]) -> None:
    assert set(SERVICES) <= set(compose["services"]), sorted(compose["services"])


def test_package_services_build_this_repo(compose: dict[str, Any]) -> None:
    for name in PACKAGE_SERVICES + DASK_SERVICES:
        build = compose["services"][name]["build"]
        assert (DOCKER / build["context"]).resolve() == ROOT, name
        assert build["dockerfile"] == "docker/Dockerfile", name
        assert (ROOT / build["dockerfile"]).is_file()


def test_router_is_eclipse_zenoh_with_its_config_file(compose: dict[str, Any]) -> None:
    router = compose["services"]["zenoh-router"]
    assert str(router["image"]).startswith("eclipse/zenoh"), router["image"]
    cmd = _command(router)
    target = _option(cmd, "-c")
    mounts = _mounts(router)
    assert target in mounts, f"{target} is not mounted into the router: {mounts}"
    source, mode = mounts[target]
    host = _host_path(source)
    assert host is not None and host.is_file(), f"{source} is not a file in the repo"
    assert host == DOCKER / "zenoh" / "router.json5"
    assert mode == "ro"
    conf = zenoh.Config.from_file(str(host))
    assert conf.get_json("mode") == '"router"'
    assert "tcp/0.0.0.0:7447" in conf.get_json("listen/endpoints")


def test_gcs_zenoh_client_config_points_at_the_router(compose: dict[str, Any]) -> None:
    gcs = compose["services"]["gcs"]
    target = _option(_command(gcs), "--zenoh-config")
    mounts = _mounts(gcs)
    assert target in mounts, f"{target} is not mounted into gcs: {mounts}"
    host = _host_path(mounts[target][0])
    assert host is not None and host == DOCKER / "zenoh" / "gcs.json5" and host.is_file()
    conf = zenoh.Config.from_file(str(host))
    assert conf.get_json("mode") == '"client"'
    assert "tcp/zenoh-router:7447" in conf.get_json("connect/endpoints")
    assert "zenoh-router" in compose["services"]
    watch_endpoint = _option(_command(compose["services"]["watch"]), "--connect")
    assert watch_endpoint == "tcp/zenoh-router:7447"


def test_sim_talks_mavlink_to_the_gcs_service(compose: dict[str, Any]) -> None:
    services = compose["services"]
    assert _option(_command(services["gcs"]), "--mavlink") == "udpin:0.0.0.0:14550"
    gcs_url = _option(_command(services["sim"]), "--gcs")
    kind, host, port = gcs_url.split(":")
    assert (kind, port) == ("udpout", "14550") and host in services


def test_missions_are_mounted_read_only_not_baked(compose: dict[str, Any]) -> None:
    for name in PACKAGE_SERVICES:
        service = compose["services"][name]
        mounts = _mounts(service)
        assert "/missions" in mounts, f"{name} does not mount /missions"
        source, mode = mounts["/missions"]
        assert _host_path(source) == ROOT / "missions" and mode == "ro", (name, source, mode)
        for word in _command(service):
            if word.startswith("/missions/"):
                assert (ROOT / "missions" / word.removeprefix("/missions/")).is_file(), word
    assert _mounts(compose["services"]["gcs"]).get("/data", ("", ""))[0] in compose["volumes"]
    for line in _instructions(DOCKERFILE):
        if line.upper().startswith(("COPY", "ADD")):
            assert "missions" not in line, f"mission files baked into the image: {line}"
            assert not re.match(r"(?i)(COPY|ADD)\s+(--\S+\s+)*\.\s", line), f"copies all: {line}"
    ignore = DOCKER / "Dockerfile.dockerignore"
    if ignore.exists():
        assert "!missions" not in ignore.read_text(encoding="utf-8")


def _parser_for(script: str) -> argparse.ArgumentParser:
    """The argparse parser behind a console script: ``build_parser()`` of its module."""
    scripts = _scripts()
    assert script in scripts, f"{script} is not a console script of pyproject.toml: {scripts}"
    module_name = scripts[script].partition(":")[0]
    module = importlib.import_module(module_name)
    build = getattr(module, "build_parser", None)
    assert callable(build), f"{module_name} has no build_parser(), cannot check {script}'s options"
    parser = build()
    assert isinstance(parser, argparse.ArgumentParser)
    return parser


def _subcommands(parser: argparse.ArgumentParser) -> dict[str, argparse.ArgumentParser]:
    for action in parser._actions:
        if isinstance(action, argparse._SubParsersAction):
            return dict(action.choices)
    return {}


@pytest.mark.parametrize("service", PACKAGE_SERVICES)
def test_every_command_and_option_exists_in_the_package(
    compose: dict[str, Any], service: str
) -> None:
    cmd = _command(compose["services"][service])
    parser = _parser_for(cmd[0])
    subs = _subcommands(parser)
    if subs:
        assert len(cmd) > 1 and cmd[1] in subs, (
            f"{service}: {cmd[0]} has no subcommand {cmd[1:2]}; it has {sorted(subs)}"
        )
    try:
        _, unknown = parser.parse_known_args(cmd[1:])
    except SystemExit as exc:
        pytest.fail(f"{service}: {' '.join(cmd)} is refused by its parser (exit {exc.code})")
    assert unknown == [], f"{service}: options not accepted by {' '.join(cmd[:2])}: {unknown}"


def _instructions(path: Path) -> list[str]:
    """Dockerfile instructions, continuation lines joined, comments dropped."""
    text = re.sub(r"\\\n", " ", path.read_text(encoding="utf-8"))
    return [
        ln.strip() for ln in text.splitlines() if ln.strip() and not ln.lstrip().startswith("#")
    ]


def test_dockerfile_slim_multistage_non_root_from_wheel() -> None:
    lines = _instructions(DOCKERFILE)
    froms = [ln.split()[1] for ln in lines if ln.upper().startswith("FROM ")]
    assert len(froms) >= 2, f"expected a builder and a runtime stage: {froms}"
    assert all(re.fullmatch(r"python:3\.\d+(\.\d+)?-slim(-\w+)?", f) for f in froms), froms
    runtime = lines[max(i for i, ln in enumerate(lines) if ln.upper().startswith("FROM ")) :]
    users = [ln.split()[1] for ln in runtime if ln.upper().startswith("USER ")]
    assert users, "the runtime stage never switches USER"
    assert users[-1].split(":")[0] not in ("root", "0"), users
    assert any(re.search(r"\b(useradd|adduser)\b.*\b" + users[-1] + r"\b", ln) for ln in runtime)
    installs = [ln for ln in runtime if re.search(r"pip install", ln)]
    assert any(".whl" in ln and "--no-index" in ln for ln in installs), installs
    assert any(ln.upper().startswith("WORKDIR ") for ln in runtime)
    assert not any(ln.upper().startswith("ENTRYPOINT") for ln in runtime)
    builder = lines[: lines.index(runtime[0])]
    assert any("build --wheel" in ln or "pip wheel" in ln for ln in builder)
    exposed = " ".join(ln for ln in runtime if ln.upper().startswith("EXPOSE"))
    assert "14550/udp" in exposed


def test_the_grid_runs_on_a_dask_cluster_of_this_image(compose: dict[str, Any]) -> None:
    """scheduler + N workers (dask's CLI, installed with the package) + the evaluate grid,
    which points at the scheduler, resumes from its journal and writes to a volume; none of
    it starts with a plain `up` (profile grid)."""
    svc = compose["services"]
    for name in (*DASK_SERVICES, "evaluate"):
        assert svc[name].get("profiles") == ["grid"], name
    sched = _command(svc["scheduler"])
    assert sched[:2] == ["dask", "scheduler"] and _option(sched, "--port") == "8786"
    worker = _command(svc["worker"])
    assert worker[:2] == ["dask", "worker"] and worker[2] == "tcp://scheduler:8786"
    assert _option(worker, "--nthreads") == "1"
    ev = _command(svc["evaluate"])
    assert _option(ev, "--scheduler") == "tcp://scheduler:8786"
    assert "--resume" in ev and _option(ev, "--json").startswith("/data/")
    assert _mounts(svc["evaluate"])["/data"] == ("grid-data", "rw")
    # the dask CLI the image runs is the one the package's dependencies install
    import shutil

    assert shutil.which("dask") is not None
