"""The plant and the closed loop.

The plant integrates the exact dynamics (exact kinematics, docs/design.md §3) and the
gantry's axes (servo lag and saturation, docs/design.md §8) with scipy's adaptive
``solve_ivp`` over each control period, independently of the controller's
discretisation, with the nominal parameters scaled by the configured mismatch. Wheel
torques and gantry acceleration commands are held over the period (zero-order hold);
the traction and the specific force use the gantry's actual acceleration at the
period's start.

Traction saturation: a wheel whose torque demand exceeds what friction can carry,
``|τ_k| > μ r_z N_k``, skids and transmits only ``μ r_z N_k`` (with the sign of the
demand); the normal forces depend on the transmitted torques, so the transmitted
set is found by an active-set solve of the affine force balance. A wheel that loses
contact (``N_k ≤ 0``) transmits nothing. Motors saturate at ``τ_max``.
"""

from __future__ import annotations

import contextlib
import dataclasses
import gc
from collections.abc import Callable, Iterator
from dataclasses import dataclass, field

import numpy as np
from scipy.integrate import solve_ivp

from atlas_mpc.config import Config, PlatformParams
from atlas_mpc.controllers.base import Controller, PlatformState
from atlas_mpc.layout import PLANT_STATE
from atlas_mpc.platform import AtlasPlatform
from atlas_mpc.platform.contact import normal_force_map
from atlas_mpc.platform.gantry import lag_derivative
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
    """The simulated Atlas platform: the sphere (true parameters, exact kinematics) and,
    when enabled, the gantry (servo lag, acceleration saturation; docs/design.md §8).

    State :data:`atlas_mpc.layout.PLANT_STATE`: ``[q, Ω_B, p, v, a]``.
    """

    def __init__(self, config: Config) -> None:
        self.params = plant_params(config)
        self.model = AtlasPlatform(self.params, "exact")
        self.gantry = config.gantry if config.gantry.enabled else None
        self.rtol, self.atol = config.simulation.rtol, config.simulation.atol
        self._N0, self._G, self._G_acc = normal_force_map(self.params, self.model.geometry)

    def traction(self, tau_cmd: np.ndarray, accel_centre_G: np.ndarray | None = None) -> Traction:
        """Transmitted torques for a command (motor saturation, then skid), with the
        normal forces of the centre acceleration ``accel_centre_G`` [m/s², G]."""
        p = self.params
        tau_cmd = np.asarray(tau_cmd, dtype=float)
        N0 = self._N0 if accel_centre_G is None else self._N0 + self._G_acc @ accel_centre_G
        saturated = np.abs(tau_cmd) > p.torque_max * (1 + VIOLATION_TOL)
        demand = np.clip(tau_cmd, -p.torque_max, p.torque_max)
        mu_r = p.friction_coefficient * p.wheel_radius
        active = np.zeros(3, dtype=bool)  # wheels transmitting their friction limit
        lost = N0 <= 0  # wheels without contact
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
                    b[i] = sig[i] * mu_r * N0[i]
            tau = np.linalg.solve(M, b)
            N = N0 + self._G @ tau
            new_lost = lost | (N <= 0)
            limit = mu_r * np.maximum(N, 0.0)
            new_active = (active | (np.abs(tau) > limit * (1 + 1e-12))) & ~new_lost
            if np.array_equal(new_active, active) and np.array_equal(new_lost, lost):
                break
            active, lost = new_active, new_lost
        N = N0 + self._G @ tau
        return Traction(
            tau=tau, normal=N, skidding=active | (lost & (demand != 0)), saturated=saturated
        )

    def _rhs(self, x: np.ndarray, tau: np.ndarray, a_cmd: np.ndarray) -> np.ndarray:
        X = PLANT_STATE.unpack(x)
        dx = np.zeros_like(x)
        dx[0:7] = self.model.state_derivative(x[0:7], tau)
        if self.gantry is not None:
            dx[PLANT_STATE["p"]] = X["v"]
            dx[PLANT_STATE["v"]] = X["a"]
            if self.gantry.lag_time_constant > 0:
                dx[PLANT_STATE["a"]] = lag_derivative(X["a"], a_cmd, self.gantry)
        return dx

    def step(
        self, x: np.ndarray, tau: np.ndarray, dt: float, accel_cmd_G: np.ndarray | None = None
    ) -> np.ndarray:
        """Integrate the plant state over ``dt`` [s] with transmitted torque ``tau`` and
        the gantry's acceleration command held."""
        x = np.asarray(x, dtype=float)
        if x.size == 7:  # the sphere alone (q, Ω_B)
            x = np.concatenate([x, np.zeros(9)])
        a_cmd = np.zeros(3) if accel_cmd_G is None else np.asarray(accel_cmd_G, dtype=float)
        if self.gantry is not None and self.gantry.lag_time_constant == 0:
            x = x.copy()
            amax = self.gantry.acceleration_max_G
            x[PLANT_STATE["a"]] = np.clip(a_cmd, -amax, amax)
        sol = solve_ivp(
            lambda _t, s: self._rhs(s, tau, a_cmd),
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
    ``gantry_p``, ``gantry_v``, ``gantry_a`` are the gantry's position [m], velocity
    [m/s] and actual acceleration [m/s²] at ``t_k`` (G; the acceleration used in
    ``f_B`` and ``normal``), ``gantry_a_cmd`` its command held over the period.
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
    gantry_p: np.ndarray | None = None
    gantry_v: np.ndarray | None = None
    gantry_a: np.ndarray | None = None
    gantry_a_cmd: np.ndarray | None = None

    def __post_init__(self) -> None:
        for name in ("gantry_p", "gantry_v", "gantry_a", "gantry_a_cmd"):
            if getattr(self, name) is None:
                setattr(self, name, np.zeros((self.t.size, 3)))

    @property
    def n_steps(self) -> int:
        return self.t.size


@contextlib.contextmanager
def _collection_between_steps(every: int = 50) -> Iterator[Callable[[int], None]]:
    """Automatic garbage collection off for the loop; ``collect(k)`` collects the young
    generations every ``every`` steps at a point the caller chooses."""
    enabled = gc.isenabled()
    gc.disable()

    def collect(k: int) -> None:
        if k % every == every - 1:
            gc.collect(1)

    try:
        yield collect
    finally:
        if enabled:
            gc.enable()


def simulate(
    config: Config,
    profile: Profile,
    controller: Controller | None,
    *,
    progress: Callable[[int, int], None] | None = None,
    commands: np.ndarray | None = None,
    initial_state: PlatformState | np.ndarray | None = None,
) -> SimulationResult:
    """Run ``controller`` in closed loop with the plant over ``profile``.

    ``profile`` must be on the control grid (``profile.resample(config.mpc.control_period)``).
    With ``commands`` (n, 3) torques or (n, 6) torques and gantry accelerations given,
    the controller is bypassed and the commands are replayed open loop (used to check
    a run's ``commands.csv``). ``initial_state`` (a :class:`PlatformState`, or
    ``[q, Ω_B]``) defaults to upright rest with the gantry centred.
    """
    dt = config.mpc.control_period
    plant = Plant(config)
    n = profile.t.size
    if n > 1 and not np.allclose(np.diff(profile.t), dt, rtol=1e-6, atol=1e-9):
        raise ValueError(
            f"{profile.path or 'profile'}: not sampled at the control period {dt:g} s "
            "(resample it with profile.resample(config.mpc.control_period))"
        )
    if initial_state is None:
        state = PlatformState()
    elif isinstance(initial_state, PlatformState):
        state = initial_state
    else:
        v = np.asarray(initial_state, dtype=float)
        state = PlatformState(q=v[0:4], omega_B=v[4:7])
    x = state.to_vector()
    if commands is None:
        if controller is None:
            raise ValueError("simulate needs a controller or commands to replay")
        controller.reset(state)
    else:
        commands = np.asarray(commands, dtype=float)
        if commands.shape[1] == 3:
            commands = np.hstack([commands, np.zeros((commands.shape[0], 3))])
    out = {
        k: np.zeros((n, 3))
        for k in (
            "omega_B",
            "tau_cmd",
            "tau_applied",
            "normal",
            "wheel_speeds",
            "f_B",
            "gantry_p",
            "gantry_v",
            "gantry_a",
            "gantry_a_cmd",
        )
    }
    q = np.zeros((n, 4))
    step_ms, iters = np.zeros(n), np.zeros(n, dtype=int)
    flags = {k: np.zeros(n, dtype=bool) for k in ("success", "fallback", "limited", "over_budget")}
    skid, sat = np.zeros((n, 3), dtype=bool), np.zeros((n, 3), dtype=bool)
    status: list[str] = []
    # the collector runs between steps, in the plant's part of the loop, never inside a
    # controller step (a collection there is a few ms of jitter in a 10 ms loop)
    with _collection_between_steps() as collect:
        for k in range(n):
            st = PlatformState.from_vector(x)
            q[k], out["omega_B"][k] = st.q, st.omega_B
            out["gantry_p"][k], out["gantry_v"][k], out["gantry_a"][k] = st.p_G, st.v_G, st.a_G
            if commands is None:
                cs = controller.step(k, st)
                tau_cmd, a_cmd = cs.tau, cs.accel_G
                step_ms[k], iters[k] = cs.step_time_ms, cs.iterations
                flags["success"][k], flags["fallback"][k], flags["limited"][k] = (
                    cs.success,
                    cs.fallback,
                    cs.limited,
                )
                flags["over_budget"][k] = cs.over_budget
                status.append(cs.status)
            else:
                tau_cmd, a_cmd = commands[k, 0:3], commands[k, 3:6]
                flags["success"][k] = True
                status.append("replay")
            if plant.gantry is None:
                a_cmd = np.zeros(3)
            tr = plant.traction(tau_cmd, st.a_G)
            alpha_B = plant.model.forward_dynamics(st.q, st.omega_B, tr.tau)
            out["tau_cmd"][k], out["tau_applied"][k], out["normal"][k] = tau_cmd, tr.tau, tr.normal
            out["gantry_a_cmd"][k] = a_cmd
            out["wheel_speeds"][k] = plant.model.wheel_speeds_from_body_rate(st.q, st.omega_B)
            out["f_B"][k] = plant.model.specific_force_head(st.q, st.omega_B, alpha_B, st.a_G)
            skid[k], sat[k] = tr.skidding, tr.saturated
            x = plant.step(x, tr.tau, dt, a_cmd)
            if progress is not None:
                progress(k + 1, n)
            collect(k)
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
    gantry: tuple[np.ndarray, np.ndarray, np.ndarray] | None = None,
) -> SimulationResult:
    """An ideal platform that follows ``(q, Ω_B, Λ_B)`` and the gantry's ``(p, v, a)``
    exactly (no plant).

    The commands are the inverse-dynamics torques of that motion (paper §4) and the
    gantry's accelerations; where they exceed the motor or friction limits the
    violation is recorded in ``saturated`` / ``skidding`` rather than hidden, as the
    real platform could not follow (the gantry's stroke and speed likewise, by the
    metrics).
    """
    plant = Plant(config)
    m = plant.model
    p = plant.params
    n = profile.t.size
    if gantry is None or plant.gantry is None:  # copied below, so one zero array serves
        gp = gv = ga = np.zeros((n, 3))
    else:
        gp, gv, ga = gantry
    tau = np.zeros((n, 3))
    normal, f_B, ws = np.zeros((n, 3)), np.zeros((n, 3)), np.zeros((n, 3))
    for k in range(n):
        R = quat_to_rotation(q[k])
        tau[k] = m.inverse_dynamics(q[k], R @ omega_B[k], R @ alpha_B[k])
        normal[k] = m.normal_forces(tau[k], ga[k])
        f_B[k] = m.specific_force_head(q[k], omega_B[k], alpha_B[k], ga[k])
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
        dt=config.mpc.control_period,
        settings=settings or {},
        gantry_p=np.array(gp, dtype=float),
        gantry_v=np.array(gv, dtype=float),
        gantry_a=np.array(ga, dtype=float),
        gantry_a_cmd=np.array(ga, dtype=float),
    )
