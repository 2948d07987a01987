"""atlas_mpc — model-predictive motion cueing for the Atlas spherical motion platform.

The package turns vehicle-simulation acceleration profiles (specific force and
angular velocity, vehicle FLU body axes) into wheel torque commands for the Atlas
sphere. See ``README.md`` and ``docs/design.md`` for frames and equations.
"""

from importlib.metadata import PackageNotFoundError, version

try:
    __version__ = version("atlas_mpc")
except PackageNotFoundError:  # pragma: no cover - running from a source tree
    __version__ = "0.0.0+unknown"

__all__ = ["__version__"]
