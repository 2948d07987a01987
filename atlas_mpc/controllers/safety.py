"""The last check of every command, shared by every controller, and the brake to rest.

No torque reaches the wheels without :meth:`SafetyCheck.check`:

1. a non-finite command is replaced by the brake (:meth:`SafetyCheck.brake`);
2. the command is scaled by the largest ``s ∈ [0, 1]`` that meets the motor limit
   ``|τ_k| ≤ (1 − m) τ_max``, the skid limit ``|τ_k| ≤ (1 − m) μ r_z N_k(τ)`` and the
   contact limit ``N_k(τ) ≥ N_min`` (:func:`~atlas_mpc.platform.contact.feasible_torque_scale`),
   with ``μ`` and the mass at the low ends of their uncertainty ranges
   (:func:`~atlas_mpc.platform.contact.worst_case_params`), so the limits hold for every
   platform in those ranges;
3. the wheel speeds one control period ahead, ``ω(t + dt) ≈ ω + dt K R Λ_B(sτ)``
   (``ω = K R Ω_B`` of the exact kinematics, whose rate is ``K R Λ_B`` because
   ``Ṙ Ω_B = R (Ω_B × Ω_B) = 0``), must stay within ``(1 − m) ω_max``; ``Λ_B`` is affine
   in ``s``, so this bounds ``s`` too. Where even ``s = 0`` would leave a wheel beyond its
   limit (the gyroscopic drift or a speed already too high), the brake replaces the
   command.

The brake asks for the body-frame deceleration ``Λ_B = −Ω_B / T_brake`` (the gyroscopic
moment included, so that every body rate decays together) and is scaled into the same
limits. Its moment does negative work for any scale ``s > 0``,
``Ω_Bᵀ M_B = −s Ω_Bᵀ I_B Ω_B / T_brake < 0`` (``Ω_B ⊥ Ω_B × I_B Ω_B``), so the kinetic
energy falls at every step and the sphere comes to rest within its limits.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from atlas_mpc.config import Config
from atlas_mpc.platform import AtlasPlatform
from atlas_mpc.platform.contact import feasible_torque_scale, worst_case_params
from atlas_mpc.rotations import quat_to_rotation

#: Time constant of the brake to rest [s].
BRAKE_TIME_CONSTANT = 0.3
#: Relative tolerance below which a scale counts as 1 (the command was not limited).
LIMIT_CHECK_TOL = 1e-6


@dataclass(frozen=True)
class SafeCommand:
    """A command after the last check.

    Attributes
    ----------
    tau : (3,) ndarray
        Wheel torques to send [N·m]; within every limit.
    limited : bool
        The request was scaled down or replaced.
    braked : bool
        The request was replaced by the brake to rest.
    reason : str
        Why it was changed ("" when it was not).
    """

    tau: np.ndarray
    limited: bool
    braked: bool = False
    reason: str = ""


class SafetyCheck:
    """Torque, skid, contact and wheel-speed check of every command (module docstring).

    Parameters
    ----------
    config
        The whole configuration: the platform, the controller's margin
        (``mpc.constraint_margin``), the uncertainty ranges (``mpc.friction_uncertainty``,
        ``mpc.mass_uncertainty``), the control period (``mpc.dt``) and the kinematics.
    """

    def __init__(self, config: Config) -> None:
        mpc = config.mpc
        self.params = worst_case_params(
            config.platform, mpc.friction_uncertainty, mpc.mass_uncertainty
        )
        self.model = AtlasPlatform(self.params, mpc.kinematics)
        self.margin = mpc.constraint_margin
        self.dt = mpc.dt
        self._K_exact = np.linalg.inv(self.model.geometry.jacobian("exact"))  # ω = K Ω_G
        self.wheel_speed_limit = (1.0 - self.margin) * self.params.wheel_speed_max

    def wheel_speeds(self, q: np.ndarray, omega_B: np.ndarray) -> np.ndarray:
        """``ω = K R(q) Ω_B`` [rad/s] (exact kinematics)."""
        return self._K_exact @ (quat_to_rotation(q) @ omega_B)

    def _wheel_speed_scale(self, q: np.ndarray, omega_B: np.ndarray, tau: np.ndarray) -> float:
        """Largest ``s ∈ [0, 1]`` keeping ``|ω(t + dt)| ≤ limit`` (``-1``: not even s = 0)."""
        R = quat_to_rotation(q)
        KR = self._K_exact @ R
        lam0 = np.asarray(self.model.forward_dynamics(q, omega_B, np.zeros(3)), float).ravel()
        lam1 = np.asarray(self.model.forward_dynamics(q, omega_B, tau), float).ravel()
        a = KR @ omega_B + self.dt * KR @ lam0
        b = self.dt * KR @ (lam1 - lam0)
        W = self.wheel_speed_limit
        s = 1.0
        for ai, bi in zip(a, b, strict=True):
            if abs(ai) > W * (1 + LIMIT_CHECK_TOL):
                # beyond the limit even without torque: acceptable only if the command
                # brings this wheel back toward the limit at full scale
                if ai * bi >= 0:
                    return -1.0
                continue
            if bi > 0:
                s = min(s, (W - ai) / bi)
            elif bi < 0:
                s = min(s, (-W - ai) / bi)
        return max(0.0, s)

    def check(self, q: np.ndarray, omega_B: np.ndarray, tau: np.ndarray) -> SafeCommand:
        """The command to send for the request ``tau`` at the measured state."""
        tau = np.asarray(tau, dtype=float).ravel()
        if tau.shape != (3,) or not np.all(np.isfinite(tau)):
            return self._brake(q, omega_B, "non-finite command")
        s = feasible_torque_scale(self.params, self.model.geometry, tau, margin=self.margin)
        sw = self._wheel_speed_scale(q, omega_B, s * tau)
        if sw < 0:
            return self._brake(q, omega_B, "wheel speed")
        s_total = s * sw
        if s_total >= 1.0 - LIMIT_CHECK_TOL:
            return SafeCommand(tau=tau, limited=False)
        reason = "wheel speed" if sw < 1.0 - LIMIT_CHECK_TOL else "torque/skid/contact"
        return SafeCommand(tau=s_total * tau, limited=True, reason=reason)

    def brake(self, q: np.ndarray, omega_B: np.ndarray) -> SafeCommand:
        """The brake to rest (module docstring), within every limit."""
        return self._brake(q, omega_B, "brake to rest")

    def _brake(self, q: np.ndarray, omega_B: np.ndarray, reason: str) -> SafeCommand:
        q = np.asarray(q, float)
        omega_B = np.asarray(omega_B, float)
        R = quat_to_rotation(q)
        I_B = self.params.inertia_matrix
        M_B = I_B @ (-omega_B / BRAKE_TIME_CONSTANT) + np.cross(omega_B, I_B @ omega_B)
        tau = self.model.J.T @ (R @ M_B)  # eq 21: τ = Jᵀ M_G
        if not np.all(np.isfinite(tau)):
            tau = np.zeros(3)
        s = feasible_torque_scale(self.params, self.model.geometry, tau, margin=self.margin)
        return SafeCommand(tau=s * tau, limited=True, braked=True, reason=reason)
