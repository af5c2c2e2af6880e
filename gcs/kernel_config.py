"""Whether the pipeline runs its compiled kernels: the environment, read once at the edge.

``STANDOFF_KERNELS=numpy`` runs the pipeline's numpy reference code instead of the numba
kernels of :mod:`gcs.pipeline.kernels` (any other value, or none: the kernels). Read here, not in
the pipeline, which touches no environment or file (tests/test_architecture.py); a process
started with the variable set (an evaluate or Dask worker included) inherits the choice.
"""

from __future__ import annotations

import os

KERNELS_WANTED: bool = os.environ.get("STANDOFF_KERNELS", "numba").strip().lower() != "numpy"
