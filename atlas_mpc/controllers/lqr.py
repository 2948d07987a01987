"""LQR baseline: track the classical washout's attitude and rate with wheel torques.

Linear model about upright rest, state ``x = [θ (3), Ω_B (3)]`` (attitude error as a
rotation vector in B, body rates), input ``τ`` (3 wheel torques):

    θ̇ = Ω_B,   Ω̇_B = I_B⁻¹ J⁻ᵀ τ     (eq 20–21 at R = I, gyroscopic term dropped),

discretised with zero-order hold at the control period; the gain comes from
python-control's ``dlqr`` with Bryson weights. Away from upright the feedback moment
is rotated with the current attitude (exact at rest). The inverse-dynamics torque of
the reference motion is fed forward, and the sum passes the shared safety layer
(:mod:`atlas_mpc.controllers.safety`: torque, skid, contact, wheel speed); every
changed step is counted (``limited``).
"""

from __future__ import annotations

import time

import control as ct
import numpy as np

from atlas_mpc.config import Config
from atlas_mpc.controllers.base import ControlStep, PlatformState
from atlas_mpc.controllers.safety import SafetyCheck
from atlas_mpc.controllers.washout import WashoutTrajectory, washout_trajectory
from atlas_mpc.platform import AtlasPlatform
from atlas_mpc.profiles import Profile
from atlas_mpc.rotations import (
    quat_conjugate,
    quat_multiply,
    quat_to_rotation,
    quat_to_rotation_vector,
)


def linear_model(config: Config) -> tuple[np.ndarray, np.ndarray]:
    """Continuous ``(A, B)`` of the model linearised about upright rest."""
    model = AtlasPlatform(config.platform, config.mpc.kinematics)
    Iinv = np.linalg.inv(config.platform.inertia_matrix)
    A = np.zeros((6, 6))
    A[0:3, 3:6] = np.eye(3)
    B = np.zeros((6, 3))
    B[3:6] = Iinv @ model.torque_map
    return A, B


def lqr_gain(config: Config) -> tuple[np.ndarray, ct.StateSpace]:
    """Discrete LQR gain ``K`` (3×6), ``τ = −K x``, and the discrete model."""
    A, B = linear_model(config)
    sysd = ct.sample_system(
        ct.ss(A, B, np.eye(6), np.zeros((6, 3))), config.mpc.control_period, "zoh"
    )
    lq = config.lqr
    Q = np.diag([1 / lq.attitude_error**2] * 3 + [1 / lq.rate_error**2] * 3)
    R = np.eye(3) / lq.torque**2
    K, _, _ = ct.dlqr(sysd, Q, R)
    return np.asarray(K), sysd


def gantry_gain(config: Config) -> np.ndarray:
    """Discrete LQR gain (1×2) of one gantry axis, ``a = a_ref − K [p − p_ref, v − v_ref]``
    (double integrator, zero-order hold at the control period, Bryson weights)."""
    A = np.array([[0.0, 1.0], [0.0, 0.0]])
    B = np.array([[0.0], [1.0]])
    sysd = ct.sample_system(
        ct.ss(A, B, np.eye(2), np.zeros((2, 1))), config.mpc.control_period, "zoh"
    )
    lq = config.lqr
    Q = np.diag([1 / lq.gantry_position_error**2, 1 / lq.gantry_velocity_error**2])
    K, _, _ = ct.dlqr(sysd, Q, np.array([[1 / lq.gantry_acceleration**2]]))
    return np.asarray(K)


class LqrController:
    """LQR tracking of the washout trajectory with inverse-dynamics feed-forward."""

    name = "lqr"

    def __init__(self, config: Config, profile: Profile) -> None:
        self.config = config
        self.model = AtlasPlatform(config.platform, config.mpc.kinematics)
        self.K, _ = lqr_gain(config)
        self.K_gantry = gantry_gain(config) if config.gantry.enabled else None
        self.safety = SafetyCheck(config)
        self.reference: WashoutTrajectory = washout_trajectory(config, profile)

    def reset(self, state: PlatformState) -> None:
        pass

    def settings(self) -> dict:
        d = self.config.to_dict()
        return {
            "controller": "lqr",
            "lqr": d["lqr"],
            "washout": d["washout"],
            "gain": self.K.tolist(),
            "gantry_gain": None if self.K_gantry is None else self.K_gantry.tolist(),
        }

    def step(self, k: int, state: PlatformState) -> ControlStep:
        t0 = time.perf_counter()
        q, omega_B = state.q, state.omega_B
        ref = self.reference
        k = min(k, ref.q.shape[0] - 1)
        q_d, w_d, a_d = ref.q[k], ref.omega_B[k], ref.alpha_B[k]
        R, R_d = quat_to_rotation(q), quat_to_rotation(q_d)
        e_att = quat_to_rotation_vector(quat_multiply(quat_conjugate(q_d), q))  # in B
        e_rate = omega_B - R.T @ R_d @ w_d
        tau_fb_rest = -self.K @ np.concatenate([e_att, e_rate])
        # rotate the feedback moment with the attitude: M_G = R (T τ_rest), τ = T⁻¹ M_G
        T = self.model.torque_map
        tau = np.linalg.solve(T, R @ (T @ tau_fb_rest))
        if self.config.lqr.feedforward:
            tau = tau + self.model.inverse_dynamics(q_d, R_d @ w_d, R_d @ a_d)
        accel = np.zeros(3)
        if self.K_gantry is not None:
            e = np.vstack([state.p_G - ref.p_G[k], state.v_G - ref.v_G[k]])  # (2, 3)
            accel = ref.a_G[k] - (self.K_gantry @ e).ravel()
        safe = self.safety.check(state, tau, accel)
        return ControlStep(
            tau=safe.tau,
            accel_G=safe.accel_G,
            step_time_ms=1e3 * (time.perf_counter() - t0),
            status=f"limited ({safe.reason})" if safe.limited else "ok",
            limited=safe.limited,
        )
