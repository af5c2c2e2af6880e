"""``python -m gcs.dialect install``: make the standoff dialect loadable by a stock pymavlink.

A stock pymavlink (and so MAVProxy) loads a dialect by name from its own package folder,
``pymavlink/dialects/v20/<name>.py`` (``MAVLINK_DIALECT=<name>``, ``mavutil.set_dialect(name)``,
``mavproxy.py --dialect=<name>``). This writes the checked-in generated module there as
``standoff.py`` and its definition as ``standoff.xml`` (whose includes pymavlink ships there
already), so that::

    MAVLINK20=1 MAVLINK_DIALECT=standoff python -c "from pymavlink import mavutil; ..."
    mavproxy.py --dialect=standoff --master=udpin:127.0.0.1:14550

decode BEARING_REPORT instead of showing ``UNKNOWN_1001000``. ``--pymavlink DIR`` names another
pymavlink package folder (default: the one ``import pymavlink`` finds).
"""

from __future__ import annotations

import argparse
import shutil
import sys
from collections.abc import Sequence
from pathlib import Path

NAME = "standoff"


def install(pymavlink_dir: Path | None = None) -> list[Path]:
    """Copy the dialect into ``pymavlink_dir/dialects/v20``; returns the files written."""
    if pymavlink_dir is None:
        import pymavlink

        pymavlink_dir = Path(pymavlink.__file__).resolve().parent
    target = Path(pymavlink_dir) / "dialects" / "v20"
    if not target.is_dir():
        raise FileNotFoundError(f"{target}: not a pymavlink dialects folder")
    here = Path(__file__).resolve().parent
    written = []
    for src, dst in (("standoff_dialect.py", f"{NAME}.py"), ("standoff.xml", f"{NAME}.xml")):
        shutil.copyfile(here / src, target / dst)
        written.append(target / dst)
    return written


def main(argv: Sequence[str] | None = None) -> int:
    p = argparse.ArgumentParser(prog="python -m gcs.dialect", description=__doc__.split("\n")[0])
    sub = p.add_subparsers(dest="cmd", required=True)
    i = sub.add_parser("install", help="copy the dialect into pymavlink's dialects folder")
    i.add_argument("--pymavlink", type=Path, default=None, help="pymavlink package folder")
    args = p.parse_args(argv)
    try:
        files = install(args.pymavlink)
    except OSError as exc:
        print(f"python -m gcs.dialect: {exc}", file=sys.stderr)
        return 2
    for f in files:
        print(f"wrote {f}")
    print(f"load it with MAVLINK20=1 MAVLINK_DIALECT={NAME} (mavproxy.py --dialect={NAME})")
    return 0


if __name__ == "__main__":
    sys.exit(main())
