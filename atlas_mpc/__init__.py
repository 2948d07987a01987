"""atlas_mpc — model-predictive motion cueing for the Atlas spherical motion platform.

The package turns vehicle-simulation acceleration profiles (specific force and
angular velocity, vehicle FLU body axes) into wheel torque commands for the Atlas
sphere. See ``README.md`` and ``docs/design.md`` for frames and equations.
"""

import os
from importlib.metadata import PackageNotFoundError, version

# The controller's linear algebra is on matrices of a few hundred rows, where a second
# BLAS thread only adds jitter to the 10 ms loop (a step's worst case fell from 22 to
# 7.5 ms on the 2-core machine). Effective when atlas_mpc is imported before NumPy (the
# CLI, the benchmarks); an explicit OPENBLAS_NUM_THREADS wins.
os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")

try:
    __version__ = version("atlas_mpc")
except PackageNotFoundError:  # pragma: no cover - running from a source tree
    __version__ = "0.0.0+unknown"

__all__ = ["__version__"]
