"""Controllers: each maps the platform's state at step k to a wheel-torque command.

Common interface (:class:`Controller`): ``reset(x_plant)`` before a run, then
``step(k, q, omega_B) -> ControlStep`` once per control period.
"""

from atlas_mpc.controllers.base import Controller, ControlStep

__all__ = ["ControlStep", "Controller"]
