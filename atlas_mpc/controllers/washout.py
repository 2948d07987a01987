"""Classical washout: the motion-cueing filter structure simulator users know.

From the vehicle reference (FLU body axes) it computes a desired sphere attitude and
rate trajectory:

* rotational channel — ``ω_hp = HP(ω_ref)``, ``HP(s) = s/(s + ω_r)`` per axis;
* tilt coordination — ``f_lp = LP(f_ref,xy)``, ``LP(s) = ω_t²/(s² + 2ζ_t ω_t s + ω_t²)``;
  pitch ``θ = asin(−f_lp,x/g)`` and roll ``φ = asin(f_lp,y/g)`` (so that gravity renders
  the sustained force: upright ``f_B = Rᵀ[0, 0, g]``), each rate-limited to the
  tilt-rate perception threshold;
* translational channel (with the gantry) — the vehicle's acceleration seen from the
  desired attitude, ``R(q_d) f_ref + g_G``, high-passed per axis of G,
  ``a_G = k_t HP_t(·)``, ``HP_t(s) = s²/(s² + 2ζ_n ω_n s + ω_n²) · s/(s + ω_b)`` (third
  order, so a sustained step leaves the gantry at rest again; Reid & Nahon), and
  integrated twice (zero-order hold) to the gantry's velocity and position; without the
  gantry it is reported as unused.

The desired attitude is ``q_d = q_tilt(φ, θ) ⊗ q_rot`` with ``q_rot`` the integral of
``ω_hp``; body rates and accelerations follow by differencing ``q_d`` on the grid.
"""

from __future__ import annotations

from dataclasses import dataclass

import control as ct
import numpy as np

from atlas_mpc.config import GRAVITY, Config, WashoutParams
from atlas_mpc.platform.gantry import double_integrator_step
from atlas_mpc.profiles import Profile
from atlas_mpc.rotations import (
    quat_conjugate,
    quat_from_axis_angle,
    quat_multiply,
    quat_to_rotation,
    quat_to_rotation_vector,
)


def rotational_highpass(p: WashoutParams) -> ct.TransferFunction:
    """``s/(s + ω_r)``, per rotational axis."""
    return ct.tf([1.0, 0.0], [1.0, p.rotational_break_frequency])


def tilt_lowpass(p: WashoutParams) -> ct.TransferFunction:
    """``ω_t²/(s² + 2 ζ_t ω_t s + ω_t²)``, per horizontal specific-force axis."""
    w, z = p.tilt_frequency, p.tilt_damping
    return ct.tf([w * w], [1.0, 2 * z * w, w * w])


def translational_highpass(p: WashoutParams, axis: int) -> ct.TransferFunction:
    """``k_t s³ / ((s² + 2ζ_n ω_n s + ω_n²)(s + ω_b))`` for axis ``axis`` (0, 1, 2) of G."""
    w, z, wb = p.translational_frequency, p.translational_damping, p.translational_break_frequency
    return ct.tf(
        [p.translational_gain[axis], 0.0, 0.0, 0.0],
        np.polymul([1.0, 2 * z * w, w * w], [1.0, wb]),
    )


def _filter(tf: ct.TransferFunction, u: np.ndarray, dt: float) -> np.ndarray:
    """Discrete (ZOH) filter of ``u`` (n,), started at rest of its first value."""
    sysd = ct.sample_system(ct.tf2ss(tf), dt, method="zoh")
    A, B, C, D = (np.asarray(m) for m in (sysd.A, sysd.B, sysd.C, sysd.D))
    x = np.linalg.solve(np.eye(A.shape[0]) - A, B[:, 0] * u[0])
    y = np.empty_like(u)
    for k in range(u.size):
        y[k] = (C @ x)[0] + D[0, 0] * u[k]
        x = A @ x + B[:, 0] * u[k]
    return y


@dataclass(frozen=True, eq=False)
class WashoutTrajectory:
    """Desired sphere motion from the washout, on the profile's grid.

    Attributes
    ----------
    q : (n, 4)  attitude B → G.
    omega_B : (n, 3)  body rates [rad/s].
    alpha_B : (n, 3)  body angular accelerations [rad/s²].
    tilt : (n, 2)  roll and pitch of tilt coordination [rad].
    translational_unused : (n, 3)  high-passed specific force left unrendered [m/s²]
        (without the gantry).
    p_G, v_G, a_G : (n, 3)  gantry position [m], velocity [m/s] and acceleration
        [m/s²], G (zeros without the gantry).
    """

    q: np.ndarray
    omega_B: np.ndarray
    alpha_B: np.ndarray
    tilt: np.ndarray
    translational_unused: np.ndarray
    p_G: np.ndarray
    v_G: np.ndarray
    a_G: np.ndarray


def washout_trajectory(config: Config, profile: Profile) -> WashoutTrajectory:
    """Run the classical washout over a profile on the control grid."""
    p, dt = config.washout, config.mpc.control_period
    thr = config.perception.tilt_rate_threshold
    n = profile.t.size
    w_hp = np.column_stack(
        [_filter(rotational_highpass(p), profile.omega_ref[:, i], dt) for i in range(3)]
    )
    f_lp = np.column_stack([_filter(tilt_lowpass(p), profile.f_ref[:, i], dt) for i in (0, 1)])
    target = np.column_stack(
        [
            np.arcsin(np.clip(f_lp[:, 1] / GRAVITY, -1, 1)),
            np.arcsin(np.clip(-f_lp[:, 0] / GRAVITY, -1, 1)),
        ]
    )
    target = np.clip(target, -p.tilt_max, p.tilt_max)
    tilt = np.empty_like(target)
    tilt[0] = target[0]
    for k in range(1, n):  # rate limit
        tilt[k] = tilt[k - 1] + np.clip(target[k] - tilt[k - 1], -thr * dt, thr * dt)
    q_rot = np.empty((n, 4))
    q_rot[0] = [1.0, 0, 0, 0]
    for k in range(1, n):
        w = w_hp[k - 1]
        ang = np.linalg.norm(w) * dt
        dq = quat_from_axis_angle(w, ang) if ang > 0 else np.array([1.0, 0, 0, 0])
        q_rot[k] = quat_multiply(q_rot[k - 1], dq)
    q = np.empty((n, 4))
    for k in range(n):
        qt = quat_multiply(
            quat_from_axis_angle([0, 0, 1], 0.0),
            quat_multiply(
                quat_from_axis_angle([0, 1, 0], tilt[k, 1]),
                quat_from_axis_angle([1, 0, 0], tilt[k, 0]),
            ),
        )
        q[k] = quat_multiply(qt, q_rot[k])
        q[k] /= np.linalg.norm(q[k])
    omega = np.zeros((n, 3))
    for k in range(n - 1):  # rate that carries q_k to q_{k+1} over dt
        omega[k] = quat_to_rotation_vector(quat_multiply(quat_conjugate(q[k]), q[k + 1])) / dt
    omega[-1] = omega[-2] if n > 1 else 0.0
    alpha = np.zeros((n, 3))
    alpha[:-1] = np.diff(omega, axis=0) / dt
    trans = np.column_stack(
        [
            profile.f_ref[:, i] - _filter(tilt_lowpass(p), profile.f_ref[:, i], dt)
            if i < 2
            else profile.f_ref[:, i] - profile.f_ref[0, i]
            for i in range(3)
        ]
    )
    p_G, v_G, a_G = np.zeros((n, 3)), np.zeros((n, 3)), np.zeros((n, 3))
    if config.gantry.enabled:
        # the vehicle's translational acceleration seen from the platform's attitude,
        # a = R(q_d) f_ref + g_G (Reid & Nahon), high-passed per axis of G
        a_raw = np.array([quat_to_rotation(q[k]) @ profile.f_ref[k] for k in range(n)])
        a_raw[:, 2] -= GRAVITY
        a_G = np.column_stack(
            [_filter(translational_highpass(p, i), a_raw[:, i], dt) for i in range(3)]
        )
        for k in range(n):
            if k + 1 < n:
                p_G[k + 1], v_G[k + 1] = double_integrator_step(p_G[k], v_G[k], a_G[k], dt)
        trans = np.zeros((n, 3))
    return WashoutTrajectory(
        q=q,
        omega_B=omega,
        alpha_B=alpha,
        tilt=tilt,
        translational_unused=trans,
        p_G=p_G,
        v_G=v_G,
        a_G=a_G,
    )
