"""Comparing a compiled kernel with its numpy reference (tests of the *_kernels modules)."""

from __future__ import annotations

from collections.abc import Callable
from typing import Any

import numpy as np

from gcs import kernel_config


def both(f: Callable[[], Any]) -> tuple[Any, Any]:
    """f() with the numpy reference, then with the kernels."""
    out = []
    for on in (False, True):
        before = kernel_config.use_kernels(on)
        try:
            out.append(f())
        finally:
            kernel_config.use_kernels(before)
    return out[0], out[1]


def same(ref: Any, got: Any, rtol: float = 0.0, atol: float = 1e-12) -> None:
    """Equal structure (tuples entry by entry, None where None); floats within rtol and atol
    (rtol 0: bit-identical), NaN where NaN; anything else equal."""
    if isinstance(ref, tuple):
        assert isinstance(got, tuple) and len(ref) == len(got)
        for a, b in zip(ref, got, strict=True):
            same(a, b, rtol, atol)
        return
    if ref is None:
        assert got is None
        return
    a, b = np.asarray(ref), np.asarray(got)
    assert a.shape == b.shape
    if a.dtype.kind in "fc":
        assert np.array_equal(np.isnan(a), np.isnan(b))
        if rtol == 0.0:
            assert np.array_equal(a, b, equal_nan=True)
        else:
            np.testing.assert_allclose(b, a, rtol=rtol, atol=atol)
    else:
        assert np.array_equal(a, b)
