"""The plant and the closed loop.

The plant integrates the exact dynamics (exact kinematics, docs/design.md §3) with
scipy's adaptive ``solve_ivp`` over each control period, independently of the
controller's discretisation, with the nominal parameters scaled by the configured
mismatch. Wheel torques are held over the period (zero-order hold).

Traction saturation: a wheel whose torque demand exceeds what friction can carry,
``|τ_k| > μ r_z N_k``, skids and transmits only ``μ r_z N_k`` (with the sign of the
demand); the normal forces depend on the transmitted torques, so the transmitted
set is found by an active-set solve of the affine force balance. A wheel that loses
contact (``N_k ≤ 0``) transmits nothing. Motors saturate at ``τ_max``.
"""

from __future__ import annotations

import dataclasses
from collections.abc import Callable
from dataclasses import dataclass, field

import numpy as np
from scipy.integrate import solve_ivp

from atlas_mpc.config import Config, PlatformParams
from atlas_mpc.controllers.base import Controller
from atlas_mpc.platform import AtlasPlatform
from atlas_mpc.platform.contact import normal_force_map
from atlas_mpc.profiles import Profile
from atlas_mpc.rotations import quat_to_rotation

#: Relative slack before a plant-side limit counts as violated.
VIOLATION_TOL = 1e-6


def plant_params(config: Config) -> PlatformParams:
    """The plant's true parameters: nominal scaled by the simulation mismatch."""
    p, s = config.platform, config.simulation
    return dataclasses.replace(
        p,
        mass=p.mass * s.mass_scale,
        inertia=tuple(tuple(x * s.inertia_scale for x in row) for row in p.inertia),
        friction_coefficient=p.friction_coefficient * s.friction_scale,
    )


@dataclass(frozen=True)
class Traction:
    """What the wheels actually transmit for a torque command."""

    tau: np.ndarray  # transmitted torques [N·m]
    normal: np.ndarray  # normal forces [N]
    skidding: np.ndarray  # bool per wheel: demand beyond μ r_z N
    saturated: np.ndarray  # bool per wheel: demand beyond τ_max


class Plant:
    """The simulated Atlas sphere (true parameters, exact kinematics)."""

    def __init__(self, config: Config) -> None:
        self.params = plant_params(config)
        self.model = AtlasPlatform(self.params, "exact")
        self.rtol, self.atol = config.simulation.rtol, config.simulation.atol
        self._N0, self._G, _ = normal_force_map(self.params, self.model.geometry)

    def traction(self, tau_cmd: np.ndarray) -> Traction:
        """Transmitted torques for a command (motor saturation, then skid)."""
        p = self.params
        tau_cmd = np.asarray(tau_cmd, dtype=float)
        saturated = np.abs(tau_cmd) > p.torque_max * (1 + VIOLATION_TOL)
        demand = np.clip(tau_cmd, -p.torque_max, p.torque_max)
        mu_r = p.friction_coefficient * p.wheel_radius
        active = np.zeros(3, dtype=bool)  # wheels transmitting their friction limit
        lost = np.zeros(3, dtype=bool)  # wheels without contact
        tau = demand.copy()
        for _ in range(10):
            # rows: free wheels τ_i = demand_i; skidding τ_i = σ_i μ r (N0_i + G_i τ);
            # lost τ_i = 0
            M = np.eye(3)
            b = demand.copy()
            sig = np.sign(demand)
            for i in range(3):
                if lost[i]:
                    b[i] = 0.0
                elif active[i]:
                    M[i] -= sig[i] * mu_r * self._G[i]
                    b[i] = sig[i] * mu_r * self._N0[i]
            tau = np.linalg.solve(M, b)
            N = self._N0 + self._G @ tau
            new_lost = lost | (N <= 0)
            limit = mu_r * np.maximum(N, 0.0)
            new_active = (active | (np.abs(tau) > limit * (1 + 1e-12))) & ~new_lost
            if np.array_equal(new_active, active) and np.array_equal(new_lost, lost):
                break
            active, lost = new_active, new_lost
        N = self._N0 + self._G @ tau
        return Traction(
            tau=tau, normal=N, skidding=active | (lost & (demand != 0)), saturated=saturated
        )

    def step(self, x: np.ndarray, tau: np.ndarray, dt: float) -> np.ndarray:
        """Integrate ``x = [q, Ω_B]`` over ``dt`` [s] with transmitted torque ``tau``."""
        sol = solve_ivp(
            lambda _t, s: self.model.state_derivative(s, tau),
            (0.0, dt),
            x,
            method="RK45",
            rtol=self.rtol,
            atol=self.atol,
        )
        if not sol.success:  # pragma: no cover - RK45 on a smooth ODE
            raise RuntimeError(f"plant integration failed: {sol.message}")
        xn = sol.y[:, -1].copy()
        xn[0:4] /= np.linalg.norm(xn[0:4])
        return xn


@dataclass
class SimulationResult:
    """A closed-loop run on the control grid: row k is time ``t_k``.

    Arrays are (n, ·). ``tau_cmd`` is the command held over ``[t_k, t_{k+1})`` and
    ``tau_applied`` what the wheels transmitted; ``normal`` the normal forces and
    ``f_B`` the platform specific force at the head (B) during that period's start.
    """

    t: np.ndarray
    q: np.ndarray
    omega_B: np.ndarray
    tau_cmd: np.ndarray
    tau_applied: np.ndarray
    normal: np.ndarray
    wheel_speeds: np.ndarray
    f_B: np.ndarray
    f_ref: np.ndarray
    omega_ref: np.ndarray
    step_time_ms: np.ndarray
    success: np.ndarray
    fallback: np.ndarray
    limited: np.ndarray
    iterations: np.ndarray
    over_budget: np.ndarray
    skidding: np.ndarray
    saturated: np.ndarray
    status: list[str]
    controller: str
    dt: float
    settings: dict = field(default_factory=dict)

    @property
    def n_steps(self) -> int:
        return self.t.size


def simulate(
    config: Config,
    profile: Profile,
    controller: Controller | None,
    *,
    progress: Callable[[int, int], None] | None = None,
    commands: np.ndarray | None = None,
    initial_state: np.ndarray | None = None,
) -> SimulationResult:
    """Run ``controller`` in closed loop with the plant over ``profile``.

    ``profile`` must be on the control grid (``profile.resample(config.mpc.dt)``).
    With ``commands`` (n, 3) given, the controller is bypassed and the commands are
    replayed open loop (used to check a run's ``commands.csv``). ``initial_state``
    ``[q, Ω_B]`` defaults to upright rest.
    """
    dt = config.mpc.dt
    plant = Plant(config)
    n = profile.t.size
    x = (
        np.array([1.0, 0, 0, 0, 0, 0, 0])
        if initial_state is None
        else np.array(initial_state, dtype=float)
    )
    if commands is None:
        if controller is None:
            raise ValueError("simulate needs a controller or commands to replay")
        controller.reset(x[0:4], x[4:7])
    out = {
        k: np.zeros((n, 3))
        for k in ("omega_B", "tau_cmd", "tau_applied", "normal", "wheel_speeds", "f_B")
    }
    q = np.zeros((n, 4))
    step_ms, iters = np.zeros(n), np.zeros(n, dtype=int)
    flags = {k: np.zeros(n, dtype=bool) for k in ("success", "fallback", "limited", "over_budget")}
    skid, sat = np.zeros((n, 3), dtype=bool), np.zeros((n, 3), dtype=bool)
    status: list[str] = []
    for k in range(n):
        q[k], out["omega_B"][k] = x[0:4], x[4:7]
        if commands is None:
            cs = controller.step(k, x[0:4], x[4:7])
            tau_cmd = cs.tau
            step_ms[k], iters[k] = cs.step_time_ms, cs.iterations
            flags["success"][k], flags["fallback"][k], flags["limited"][k] = (
                cs.success,
                cs.fallback,
                cs.limited,
            )
            flags["over_budget"][k] = cs.over_budget
            status.append(cs.status)
        else:
            tau_cmd = np.asarray(commands[k], dtype=float)
            flags["success"][k] = True
            status.append("replay")
        tr = plant.traction(tau_cmd)
        alpha_B = plant.model.forward_dynamics(x[0:4], x[4:7], tr.tau)
        out["tau_cmd"][k], out["tau_applied"][k], out["normal"][k] = tau_cmd, tr.tau, tr.normal
        out["wheel_speeds"][k] = plant.model.wheel_speeds_from_body_rate(x[0:4], x[4:7])
        out["f_B"][k] = plant.model.specific_force_head(x[0:4], x[4:7], alpha_B)
        skid[k], sat[k] = tr.skidding, tr.saturated
        x = plant.step(x, tr.tau, dt)
        if progress is not None:
            progress(k + 1, n)
    return SimulationResult(
        t=profile.t.copy(),
        q=q,
        f_ref=profile.f_ref.copy(),
        omega_ref=profile.omega_ref.copy(),
        step_time_ms=step_ms,
        iterations=iters,
        skidding=skid,
        saturated=sat,
        status=status,
        controller="replay" if controller is None or commands is not None else controller.name,
        dt=dt,
        settings={} if controller is None or commands is not None else controller.settings(),
        **out,
        **flags,
    )


def ideal_run(
    config: Config,
    profile: Profile,
    q: np.ndarray,
    omega_B: np.ndarray,
    alpha_B: np.ndarray,
    controller: str,
    settings: dict | None = None,
) -> SimulationResult:
    """An ideal platform that follows ``(q, Ω_B, Λ_B)`` exactly (no plant).

    The commands are the inverse-dynamics torques of that motion (paper §4); where
    they exceed the motor or friction limits the violation is recorded in
    ``saturated`` / ``skidding`` rather than hidden, as the real platform could not
    follow.
    """
    plant = Plant(config)
    m = plant.model
    p = plant.params
    n = profile.t.size
    tau = np.zeros((n, 3))
    normal, f_B, ws = np.zeros((n, 3)), np.zeros((n, 3)), np.zeros((n, 3))
    for k in range(n):
        R = quat_to_rotation(q[k])
        tau[k] = m.inverse_dynamics(q[k], R @ omega_B[k], R @ alpha_B[k])
        normal[k] = m.normal_forces(tau[k])
        f_B[k] = m.specific_force_head(q[k], omega_B[k], alpha_B[k])
        ws[k] = m.wheel_speeds_from_body_rate(q[k], omega_B[k])
    limit = p.friction_coefficient * p.wheel_radius * np.maximum(normal, 0.0)
    return SimulationResult(
        t=profile.t.copy(),
        q=q.copy(),
        omega_B=omega_B.copy(),
        tau_cmd=tau,
        tau_applied=tau,
        normal=normal,
        wheel_speeds=ws,
        f_B=f_B,
        f_ref=profile.f_ref.copy(),
        omega_ref=profile.omega_ref.copy(),
        step_time_ms=np.zeros(n),
        success=np.ones(n, dtype=bool),
        fallback=np.zeros(n, dtype=bool),
        limited=np.zeros(n, dtype=bool),
        iterations=np.zeros(n, dtype=int),
        over_budget=np.zeros(n, dtype=bool),
        skidding=np.abs(tau) > limit * (1 + VIOLATION_TOL),
        saturated=np.abs(tau) > p.torque_max * (1 + VIOLATION_TOL),
        status=["ideal"] * n,
        controller=controller,
        dt=config.mpc.dt,
        settings=settings or {},
    )
