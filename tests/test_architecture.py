"""Import direction, enforced by parsing every module with ``ast``.

Rules (the layering of the product):

1. Nothing under ``gcs/`` except ``gcs/tools/`` imports ``sim_vehicles`` (the ground station
   never depends on the emulator; the offline tools are where the two meet).
2. ``gcs/pipeline/*`` is pure computation: it imports nothing from the edges (``gcs.link``,
   ``gcs.dialect``, ``gcs.daemon``, ``gcs.tools``, MAVLink/zenoh libraries) and no file or
   network I/O module, and it calls no ``open()``.
3. ``sim_vehicles/*`` imports from ``gcs`` only the shared model (mission, mission file,
   threats, frames, types), the MAVLink edge (dialect, link) and the logging setup (logs).
"""

from __future__ import annotations

import ast
import re
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parent.parent
GCS = ROOT / "gcs"
SIM = ROOT / "sim_vehicles"

PIPELINE_FORBIDDEN = (
    "gcs.link",
    "gcs.dialect",
    "gcs.daemon",
    "gcs.tools",
    "gcs.mission_file",  # YAML file I/O belongs to the edges; the pipeline takes a Mission
    "sim_vehicles",
    "zenoh",
    "pymavlink",
    "mavsdk",
    "socket",
    "socketserver",
    "subprocess",
    "select",
    "selectors",
    "asyncio",
    "ssl",
    "http",
    "urllib",
    "requests",
    "multiprocessing",
    "shutil",
    "pathlib",
    "io",
    "os",
    "pickle",
    "yaml",
)
SIM_ALLOWED_GCS = (
    "gcs.mission",
    "gcs.mission_file",
    "gcs.threats",
    "gcs.threat_kernels",  # gcs.threats' compiled tests (the world's scan kernel calls them)
    "gcs.kernel_config",  # the one STANDOFF_KERNELS switch (sim_vehicles.world_kernels)
    "gcs.frames",
    "gcs.types",
    "gcs.dialect",
    "gcs.link",
    "gcs.logs",  # the one logging configuration of every command
    "gcs.version",
)
_MODULE_STRING = re.compile(r"sim_vehicles(\.\w+)*(:\w+)?")


def _module_name(path: Path) -> str:
    rel = path.relative_to(ROOT).with_suffix("")
    parts = list(rel.parts)
    if parts[-1] == "__init__":
        parts.pop()
    return ".".join(parts)


def imports_of(source: str, module: str, is_package: bool = False) -> set[str]:
    """Absolute names of every module ``source`` imports (relative imports resolved), plus
    module-path strings handed to ``importlib.import_module``/``__import__``."""
    tree = ast.parse(source)
    pkg = module.split(".") if is_package else module.split(".")[:-1]
    out: set[str] = set()
    for node in ast.walk(tree):
        if isinstance(node, ast.Import):
            out.update(a.name for a in node.names)
        elif isinstance(node, ast.ImportFrom):
            if node.level:
                base = pkg[: len(pkg) - (node.level - 1)] if node.level > 1 else pkg
                prefix = ".".join(base)
                mod = f"{prefix}.{node.module}" if node.module else prefix
            else:
                mod = node.module or ""
            out.add(mod)
            # "from gcs import link" imports gcs.link
            out.update(f"{mod}.{a.name}" for a in node.names if a.name != "*")
        elif isinstance(node, ast.Call):
            f = node.func
            name = f.attr if isinstance(f, ast.Attribute) else getattr(f, "id", "")
            if name in ("import_module", "__import__") and node.args:
                arg = node.args[0]
                if isinstance(arg, ast.Constant) and isinstance(arg.value, str):
                    out.add(arg.value)
        elif isinstance(node, ast.Constant) and isinstance(node.value, str):
            # registry entries such as "sim_vehicles.cli:main" (gcs.cli imports them by string)
            if _MODULE_STRING.fullmatch(node.value):
                out.add(node.value.split(":")[0])
    return out


def calls_open(source: str) -> bool:
    """True when ``source`` calls the builtin ``open`` (or ``io.open``/``Path.open``-like)."""
    for node in ast.walk(ast.parse(source)):
        if isinstance(node, ast.Call):
            f = node.func
            if isinstance(f, ast.Name) and f.id == "open":
                return True
            if isinstance(f, ast.Attribute) and f.attr in ("open", "read_text", "write_text"):
                return True
    return False


def _matches(name: str, prefixes: tuple[str, ...]) -> str | None:
    for p in prefixes:
        if name == p or name.startswith(p + "."):
            return p
    return None


def _modules(root: Path) -> list[Path]:
    return sorted(p for p in root.rglob("*.py") if "__pycache__" not in p.parts)


def _imports(path: Path) -> set[str]:
    return imports_of(
        path.read_text(encoding="utf-8"), _module_name(path), path.name == "__init__.py"
    )


GCS_MODULES = _modules(GCS)
PIPELINE_MODULES = _modules(GCS / "pipeline")
SIM_MODULES = _modules(SIM)


def test_the_rules_see_the_code() -> None:
    """The globs find the modules the rules are about (guards against a vacuous pass)."""
    names = {_module_name(p) for p in GCS_MODULES}
    assert {"gcs.pipeline.pipeline", "gcs.tools.closed_loop", "gcs.threats"} <= names
    assert len(PIPELINE_MODULES) >= 8
    assert {"sim_vehicles.world"} <= {_module_name(p) for p in SIM_MODULES}
    # the one legitimate meeting point is seen as importing the emulator
    assert "sim_vehicles.world" in _imports(GCS / "tools" / "closed_loop.py")


@pytest.mark.parametrize(
    "path",
    [p for p in GCS_MODULES if "tools" not in p.relative_to(GCS).parts[:1]],
    ids=lambda p: str(p.relative_to(ROOT)),
)
def test_gcs_does_not_import_the_emulator(path: Path) -> None:
    """Rule 1: only gcs/tools/ may import sim_vehicles."""
    bad = sorted(n for n in _imports(path) if _matches(n, ("sim_vehicles",)))
    assert not bad, f"{path.relative_to(ROOT)} imports {bad}; only gcs/tools/ may"


@pytest.mark.parametrize("path", PIPELINE_MODULES, ids=lambda p: str(p.relative_to(ROOT)))
def test_pipeline_is_pure(path: Path) -> None:
    """Rule 2: the pipeline imports no edge and no I/O module, and opens no file."""
    bad = sorted(n for n in _imports(path) if _matches(n, PIPELINE_FORBIDDEN))
    assert not bad, f"{path.relative_to(ROOT)} imports {bad}"
    assert not calls_open(path.read_text(encoding="utf-8")), f"{path} opens a file"


@pytest.mark.parametrize("path", SIM_MODULES, ids=lambda p: str(p.relative_to(ROOT)))
def test_emulator_uses_only_the_shared_model_and_mavlink_edge(path: Path) -> None:
    """Rule 3: sim_vehicles imports from gcs only the allowed modules."""
    used = {n for n in _imports(path) if n == "gcs" or n.startswith("gcs.")}
    bad = sorted(n for n in used if not _matches(n, SIM_ALLOWED_GCS))
    assert not bad, f"{path.relative_to(ROOT)} imports {bad}; allowed: {SIM_ALLOWED_GCS}"


# ---- the checker itself can fail -----------------------------------------------------------------


def test_checker_detects_violations() -> None:
    """Each rule's detector flags synthetic violations, relative imports included."""
    src = (
        "import socket\n"
        "from ..link import codec\n"
        "from gcs import tools\n"
        "from . import anlse\n"
        "import importlib\n"
        "importlib.import_module('sim_vehicles.world')\n"
        "ENTRY = 'sim_vehicles.cli:main'\n"
    )
    names = imports_of(src, "gcs.pipeline.fake")
    assert "socket" in names
    assert "gcs.link" in names and "gcs.link.codec" in names
    assert "gcs.tools" in names
    assert "gcs.pipeline.anlse" in names
    assert "sim_vehicles.world" in names and "sim_vehicles.cli" in names
    assert _matches("gcs.link.codec", PIPELINE_FORBIDDEN) == "gcs.link"
    assert _matches("gcs.linkage", PIPELINE_FORBIDDEN) is None  # prefix means a whole name
    assert _matches("gcs.metrics", SIM_ALLOWED_GCS) is None
    assert calls_open("with open('x') as f:\n    pass\n")
    assert not calls_open("x = 1\n")
    # a docstring mentioning the emulator is not an import
    assert not imports_of('"""Drives ``sim_vehicles`` offline."""\n', "gcs.x")


def _import_graph() -> dict[str, set[str]]:
    """Module -> the project modules it imports (any import, TYPE_CHECKING ones included)."""
    mods = {_module_name(p): p for p in (*GCS_MODULES, *SIM_MODULES)}
    graph: dict[str, set[str]] = {}
    for name, path in mods.items():
        targets = set()
        for imp in _imports(path):
            # "from gcs.x import y" names gcs.x.y, which is a module only sometimes
            while imp and imp not in mods:
                imp = imp.rpartition(".")[0]
            if imp and imp != name and not name.startswith(imp + "."):
                targets.add(imp)
        graph[name] = targets
    return graph


def import_cycles(graph: dict[str, set[str]]) -> list[list[str]]:
    """Every strongly connected group of more than one module (Tarjan), sorted."""
    index: dict[str, int] = {}
    low: dict[str, int] = {}
    stack: list[str] = []
    on: set[str] = set()
    out: list[list[str]] = []

    def visit(v: str) -> None:
        index[v] = low[v] = len(index)
        stack.append(v)
        on.add(v)
        for w in sorted(graph.get(v, ())):
            if w not in index:
                visit(w)
                low[v] = min(low[v], low[w])
            elif w in on:
                low[v] = min(low[v], index[w])
        if low[v] == index[v]:
            comp = []
            while True:
                w = stack.pop()
                on.discard(w)
                comp.append(w)
                if w == v:
                    break
            if len(comp) > 1:
                out.append(sorted(comp))

    for v in sorted(graph):
        if v not in index:
            visit(v)
    return sorted(out)


def test_no_import_circle_in_gcs_or_sim_vehicles() -> None:
    """Imports form no circle (a package importing its own submodules aside): a circle means two
    modules that are really one, or a layer that leaks (crb and metrics were one)."""
    assert import_cycles(_import_graph()) == []


def test_the_circle_finder_finds_circles() -> None:
    graph = {"a": {"b"}, "b": {"c"}, "c": {"a"}, "d": {"a"}, "e": {"e"}}
    assert import_cycles(graph) == [["a", "b", "c"]]
    src = (
        "from typing import TYPE_CHECKING\nif TYPE_CHECKING:\n    from gcs.metrics import RunLog\n"
    )
    assert "gcs.metrics" in imports_of(src, "gcs.crb")  # annotation-only imports count too
