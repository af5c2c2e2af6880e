"""Whether the compiled kernels run, and the one way they are compiled.

``STANDOFF_KERNELS=numpy`` runs the numpy reference code instead of the numba kernels
(:mod:`gcs.pipeline.kernels`, :mod:`gcs.threat_kernels`; any other value, or none: the kernels).
The environment is read here once, at import, not in the pipeline, which touches no environment
or file (tests/test_architecture.py); a process started with the variable set (an evaluate or
Dask worker included) inherits the choice. :func:`use_kernels` switches at run time (tests).
"""

from __future__ import annotations

import os
from collections.abc import Callable
from typing import Any, TypeVar, cast

import numpy as np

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


def jit(f: F) -> F:
    """numba.njit with numpy's floating-point error model (inf/NaN, no exceptions), its machine
    code cached on disk (a new process loads it in milliseconds)."""
    if _numba is None:  # pragma: no cover
        return f
    return cast(F, _numba.njit(cache=True, error_model="numpy", nogil=True)(f))


def vectorize(signature: str) -> Callable[[Callable[..., Any]], Callable[..., Any]]:
    """numba.vectorize (a compiled ufunc: numpy's broadcasting, no Python loop) of a scalar
    function of the given signature, cached on disk; the function itself without numba."""

    def wrap(f: Callable[..., Any]) -> Callable[..., Any]:
        if _numba is None:  # pragma: no cover
            return np.vectorize(f, otypes=[np.float64])
        return cast(Callable[..., Any], _numba.vectorize([signature], cache=True)(f))

    return wrap
