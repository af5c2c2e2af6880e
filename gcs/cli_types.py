"""argparse ``type=`` validators shared by the commands, so a bad value is refused by the parser
itself (``error: argument --out: ...``, exit 2) instead of a check after parsing or a traceback
from deep inside a run."""

from __future__ import annotations

import argparse
import math
import os
from pathlib import Path


def positive_float(text: str) -> float:
    """A finite number > 0 (seconds, metres, ...)."""
    try:
        x = float(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"{text!r} is not a number") from None
    if not (math.isfinite(x) and x > 0.0):
        raise argparse.ArgumentTypeError(f"{text!r}: expected a finite number > 0")
    return x


def output_dir(text: str) -> str:
    """A folder the command writes its outputs to, created here (with its parents) so that a
    folder that cannot exist or be written (``/proc/x``, a file's name, a read-only mount) is
    refused before the run starts."""
    p = Path(text).expanduser()
    try:
        p.mkdir(parents=True, exist_ok=True)
    except FileExistsError:
        raise argparse.ArgumentTypeError(f"{text!r} exists and is not a folder") from None
    except OSError as exc:
        raise argparse.ArgumentTypeError(f"{text!r}: cannot create it: {exc.strerror}") from None
    if not os.access(p, os.W_OK | os.X_OK):
        raise argparse.ArgumentTypeError(f"{text!r}: the folder is not writable")
    return text
