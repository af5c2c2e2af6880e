"""``standoff-gcs``: the ground station's command line, one subcommand per tool.

Subcommands live in their own modules and are registered through :data:`SUBCOMMANDS`, an explicit
list (no discovery). To add one:

1. write a module (e.g. ``gcs/tools/evaluate.py``) exposing ``register(subparsers) -> None`` that
   calls ``p = subparsers.add_parser("evaluate", help=...)``, adds its arguments and sets
   ``p.set_defaults(func=run)`` where ``run(args: argparse.Namespace) -> int`` returns the exit
   code (0 ok, 2 bad input such as a :class:`~gcs.mission_file.MissionError`);
2. append ``"gcs.tools.evaluate"`` to :data:`SUBCOMMANDS` (or ``"module:function"`` to use a
   register function with another name).

Modules are imported only when :func:`main` builds the parser, so ``import gcs.cli`` stays cheap.
Every listed module must exist: a missing one is an installation error and is not hidden.
"""

from __future__ import annotations

import argparse
import importlib
import logging
import sys
from collections.abc import Sequence
from typing import Any

from gcs.version import package_version

log = logging.getLogger("gcs.cli")  # also when run as __main__

# Registry of subcommand providers, "module" (uses its ``register``) or "module:function".
SUBCOMMANDS: list[str] = [
    "gcs.cli:register_check",
    "gcs.tools.evaluate",
    "gcs.daemon.cli",
    "gcs.tools.demo",
    "gcs.feed.watch",
    "gcs.tools.bench",
    "gcs.tools.bound",
    "gcs.tools.report",
    "gcs.tools.replay",
    "gcs.web.cli",
]


# ---- check ---------------------------------------------------------------------------------------


def register_check(subparsers: Any) -> None:
    p = subparsers.add_parser(
        "check",
        help="validate mission files",
        description="Validate mission YAML files: print 'FILE: ok (...)' or the first mistake.",
    )
    p.add_argument("files", nargs="+", metavar="FILE", help="mission YAML file(s)")
    p.add_argument(
        "--truth",
        action="store_true",
        help="also require the emulator-only 'truth' section (it is validated when present)",
    )
    p.add_argument(
        "--airframe",
        default=None,
        choices=("kinematic", "arduplane", "jsbsim"),
        help="also check that the UAVs' speed limits fit this emulated airframe",
    )
    p.set_defaults(func=_run_check)


def _airframe_misfit(mission: Any, airframe: str | None) -> str | None:
    """``key: message`` when a UAV's speed limits lie outside ``airframe``'s envelope."""
    from gcs.mission import AIRFRAME_SPEED_ENVELOPES_MPS

    env = AIRFRAME_SPEED_ENVELOPES_MPS.get(airframe or "")
    if env is None:
        return None
    lo, hi = env
    kmh = 3.6
    for i, u in enumerate(mission.uavs):
        if u.speed_min_mps < lo - 1e-9 or u.speed_max_mps > hi + 1e-9:
            return (
                f"fleet.uavs[{i}].speed: {u.speed_min_mps * kmh:g}..{u.speed_max_mps * kmh:g} "
                f"km/h does not fit the {airframe} airframe, expected within "
                f"{lo * kmh:g}..{hi * kmh:g} km/h"
            )
    return None


def _run_check(args: argparse.Namespace) -> int:
    from gcs.mission_file import MissionError, load_mission
    from gcs.separation import separation_findings

    status = 0
    for f in args.files:
        try:
            m = load_mission(f, include_truth=args.truth)
        except MissionError as exc:
            print(str(exc), file=sys.stderr)
            status = 2
            continue
        misfit = _airframe_misfit(m, args.airframe)
        if misfit is not None:
            print(f"{f}: {misfit}", file=sys.stderr)
            status = 2
            continue
        sep = separation_findings(m)
        for w in sep.warnings:
            print(f"{f}: warning: {w}", file=sys.stderr)
        if sep.errors:
            for e in sep.errors:
                print(f"{f}: {e}", file=sys.stderr)
            status = 2
            continue
        print(
            f"{f}: ok ({m.n_uavs} uavs, {m.n_targets} targets, {len(m.hard_threats)} hard, "
            f"{len(m.soft_threats)} soft threats, {m.params.duration_s:g} s)"
        )
    return status


# ---- parser --------------------------------------------------------------------------------------


def _load_register(entry: str) -> Any:
    module_name, _, func_name = entry.partition(":")
    module = importlib.import_module(module_name)
    return getattr(module, func_name or "register")


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(
        prog="standoff-gcs",
        description="Ground station for bearing-only standoff multi-target following.",
    )
    from gcs.logs import add_logging_arguments

    parser.add_argument("--version", action="version", version=f"%(prog)s {package_version()}")
    add_logging_arguments(parser)
    subparsers = parser.add_subparsers(dest="command", metavar="COMMAND")
    subparsers.required = True
    for entry in SUBCOMMANDS:
        _load_register(entry)(subparsers)
    for sub in subparsers.choices.values():  # every command takes them (before or after it)
        add_logging_arguments(sub, suppress=True)
    return parser


def main(argv: Sequence[str] | None = None) -> int:
    from gcs.mission_file import MissionError

    parser = build_parser()
    args = parser.parse_args(list(argv) if argv is not None else None)
    from gcs.logs import configure_from_args

    configure_from_args(args)
    func = getattr(args, "func", None)
    if func is None:
        parser.print_help(sys.stderr)
        return 2
    try:
        return int(func(args))
    except MissionError as exc:  # every subcommand: FILE: key: message, exit 2
        log.error("%s", exc)
        return 2
    except Exception:  # a failure: said once, with its traceback, in the chosen log format
        log.critical("standoff-gcs %s failed", args.command, exc_info=True)
        return 1


if __name__ == "__main__":
    sys.exit(main())
