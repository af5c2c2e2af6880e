"""Whether the compiled kernels run, and the one way they are compiled.

``STANDOFF_KERNELS=numpy`` runs the numpy reference code instead of the numba kernels
(:mod:`gcs.pipeline.kernels`, :mod:`gcs.threat_kernels`; any other value, or none: the kernels).
The environment is read here once, at import, not in the pipeline, which touches no environment
or file (tests/test_architecture.py); a process started with the variable set (an evaluate or
Dask worker included) inherits the choice. :func:`use_kernels` switches at run time (tests).
"""

from __future__ import annotations

import logging
import os
import tempfile
from collections.abc import Callable
from typing import Any, TypeVar, cast

import numpy as np

log = logging.getLogger(__name__)

F = TypeVar("F", bound=Callable[..., Any])

_numba: Any
try:  # numba is a declared dependency; without it the numpy reference runs
    import numba as _numba
except ImportError:  # pragma: no cover - exercised only in a broken install
    _numba = None

KERNELS_WANTED: bool = os.environ.get("STANDOFF_KERNELS", "numba").strip().lower() != "numpy"
_ENABLED = _numba is not None and KERNELS_WANTED


def enabled() -> bool:
    """Whether the callers run the compiled kernels (else their numpy reference)."""
    return _ENABLED


def use_kernels(on: bool) -> bool:
    """Switch the kernels on or off (off: the numpy reference); returns the previous setting.
    On without numba installed stays off."""
    global _ENABLED
    before = _ENABLED
    _ENABLED = bool(on) and _numba is not None
    return before


def _fallback_cache_dir() -> str | None:
    """A writable directory for numba's disk cache when neither the installed package's
    ``__pycache__`` nor the user's cache directory is writable (a read-only install and home,
    e.g. ``docker run --read-only`` with a tmpfs /tmp): the system's temporary directory, per
    user; None if that is not writable either."""
    uid = os.getuid() if hasattr(os, "getuid") else 0
    path = os.path.join(tempfile.gettempdir(), f"standoff-numba-{uid}")
    try:
        os.makedirs(path, exist_ok=True)
        tempfile.TemporaryFile(dir=path).close()
    except OSError:
        return None
    return path


CACHE_FALLBACK: str | None = None  # where the cache went instead ("off": not cached), if moved


def _cached(make: Callable[[bool], Any], name: str) -> Any:
    """``make(cache=True)``; where numba finds no writable place for its disk cache (it raises
    "no locator available" when the function is decorated, which would make the import fail),
    the cache moves to :func:`_fallback_cache_dir` (NUMBA_CACHE_DIR's setting, for this and
    every later kernel), or, without one, the kernels compile in every process (once, at
    warm-up) uncached. Logged once."""
    global CACHE_FALLBACK
    try:
        return make(True)
    except RuntimeError as exc:
        if "no locator available" not in str(exc):
            raise
    if CACHE_FALLBACK is None:
        where = _fallback_cache_dir()
        CACHE_FALLBACK = where or "off"
        if where is not None:
            _numba.config.CACHE_DIR = where
        log.warning(
            "numba cannot write its disk cache next to the installed package nor in the user's "
            "cache directory (%s): kernels cached in %s",
            name,
            where or "no directory (compiled in every process, at warm-up)",
        )
    if CACHE_FALLBACK != "off":
        try:
            return make(True)
        except RuntimeError as exc:  # pragma: no cover - the directory was checked writable
            if "no locator available" not in str(exc):
                raise
    return make(False)


def jit(f: F) -> F:
    """numba.njit with numpy's floating-point error model (inf/NaN, no exceptions), its machine
    code cached on disk (a new process loads it in milliseconds; see :func:`_cached` where no
    cache directory is writable)."""
    if _numba is None:  # pragma: no cover
        return f
    return cast(
        F,
        _cached(
            lambda cache: _numba.njit(cache=cache, error_model="numpy", nogil=True)(f),
            f.__qualname__,
        ),
    )


def vectorize(signature: str) -> Callable[[Callable[..., Any]], Callable[..., Any]]:
    """numba.vectorize (a compiled ufunc: numpy's broadcasting, no Python loop) of a scalar
    function of the given signature, cached on disk; the function itself without numba."""

    def wrap(f: Callable[..., Any]) -> Callable[..., Any]:
        if _numba is None:  # pragma: no cover
            return np.vectorize(f, otypes=[np.float64])
        return cast(
            Callable[..., Any],
            _cached(lambda cache: _numba.vectorize([signature], cache=cache)(f), f.__qualname__),
        )

    return wrap
