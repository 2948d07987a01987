"""Receding-horizon MPC: build the NLP once, then per step pack, warm-start, solve, check.

Per step ``k``:

1. Update the controller's vestibular-state estimate with the previous measured
   platform motion (the vestibular model is a model of the occupant, not measured).
2. Build the reference window: ``oracle`` takes the profile's perceived future;
   ``hold`` holds the current raw reference over the horizon and propagates the
   reference's vestibular state (what a real-time system can know).
3. Solve from the shifted previous solution (primal and dual warm start).
4. Use the first torque of the solution only if the solve succeeded, was on time and
   every number it returned is finite; otherwise (an exception, a failure status,
   non-finite values, over the time budget) fall back: follow the last accepted plan
   for a few steps, then brake the sphere to rest, and warm-start the next solve
   cleanly. Every fallback is counted.
5. Pass the command through the shared safety layer
   (:class:`~atlas_mpc.controllers.safety.SafetyCheck`: torque, skid, contact and
   wheel speed, for the worst friction and mass of their uncertainty ranges).
   Nothing unchecked is sent.
"""

from __future__ import annotations

import time
from dataclasses import dataclass

import numpy as np

from atlas_mpc.codegen import BufferedFunction
from atlas_mpc.config import Config, Preview
from atlas_mpc.controllers.base import ControlStep, PlatformState
from atlas_mpc.controllers.safety import SafeCommand, SafetyCheck
from atlas_mpc.ocp import MpcProblem, build_problem, rest_state
from atlas_mpc.platform.gantry import lag_augmented
from atlas_mpc.profiles import Profile
from atlas_mpc.solvers import NlpSolver, RtiSolver, SolveResult, make_solver

#: Unusable solves in a row after which the warm start is rebuilt from the measured state.
RESTART_AFTER_FAILURES = 3
#: A reference channel moving faster than this over STEADY_WINDOW is not steady:
#: [f (m/s³) × 3, ω (rad/s²) × 3].
STEADY_RATE = np.array([3.0, 3.0, 3.0, 0.3, 0.3, 0.3])
STEADY_WINDOW = 0.3  # [s]


@dataclass(frozen=True, eq=False)
class ReferencePreview:
    """Perceived reference signals over the horizon: ``oracle`` (the profile's future),
    ``hold`` (the current raw reference held) or ``decay`` (the current raw reference
    decaying toward the profile's initial one with time constant ``decay_time``).

    ``u_ref`` (n, 6) is the raw reference ``[f_ref, ω_ref]`` on the control grid.
    """

    problem: MpcProblem
    u_ref: np.ndarray
    preview: Preview
    decay_time: float = 0.3  # [s], for Preview.DECAY

    def __post_init__(self) -> None:
        vest = self.problem.stage.vestibular
        object.__setattr__(self, "_x_ref", vest.states(self.u_ref))
        object.__setattr__(self, "_y_ref", vest.simulate(self.u_ref))

    def window(self, k: int) -> tuple[np.ndarray, np.ndarray]:
        """``(ŷ_ref (N+1, 6), ω_ref (N+1, 3))`` for the horizon starting at step ``k``."""
        pr = self.problem
        N = pr.horizon_steps
        n = self.u_ref.shape[0]
        T = pr.node_periods  # node times [control periods]
        if self.preview is Preview.ORACLE:
            idx = np.minimum(k + T, n - 1)
            return self._y_ref[idx], self.u_ref[idx, 3:6]
        u_now = self.u_ref[min(k, n - 1)]
        if self.preview is Preview.DECAY:
            rest = self.u_ref[0]
            t_nodes = pr.stage.dt * T  # [s]
            fade = np.exp(-t_nodes / self.decay_time)[:, None]
            u_seq = rest + (u_now - rest) * fade
        else:
            u_seq = np.tile(u_now, (N + 1, 1))
        x = self._x_ref[min(k, n - 1)]
        y = np.empty((N + 1, 6))
        vest = pr.stage.vestibular  # C and D do not depend on the interval
        for j in range(N + 1):
            y[j] = vest.C @ x + vest.D @ u_seq[j]
            if j < N:  # the reference held over interval j (its own exact discretisation)
                vj = pr.stages[j].vestibular
                x = vj.A @ x + vj.B @ u_seq[j]
        return y, u_seq[:, 3:6].copy()


def _steady_age(u_ref: np.ndarray, dt: float) -> np.ndarray:
    """How long the reference has been steady at each step [s], from the past alone (a
    real-time loop knows as much): reset where a channel moved faster than
    :data:`STEADY_RATE` over the last :data:`STEADY_WINDOW`, one period longer at each
    steady step."""
    lag = max(1, round(STEADY_WINDOW / dt))
    moving = np.zeros(u_ref.shape[0], dtype=bool)
    rate = np.abs(u_ref[lag:] - u_ref[:-lag]) / (lag * dt)
    moving[lag:] = np.any(rate > STEADY_RATE, axis=1)
    age = np.empty(u_ref.shape[0])
    a = 0.0
    for k, m in enumerate(moving):
        a = 0.0 if m else a + dt
        age[k] = a
    return age


class MpcController:
    """Model-predictive motion-cueing controller (see :mod:`atlas_mpc.ocp`).

    Parameters
    ----------
    config
        Whole configuration (platform, perception, mpc, solver).
    profile
        Reference, resampled to the control period ``config.mpc.control_period``.
    problem
        A problem built for ``config`` to reuse (built here when omitted).
    """

    name = "mpc"

    def __init__(
        self,
        config: Config,
        profile: Profile,
        problem: MpcProblem | None = None,
        solver: NlpSolver | RtiSolver | None = None,
    ) -> None:
        self.config = config
        self.problem = problem or build_problem(config)
        self.solver = solver or make_solver(self.problem, config.solver)
        u_ref = np.hstack([profile.f_ref, profile.omega_ref])
        self.preview = ReferencePreview(
            self.problem, u_ref, config.mpc.preview, config.mpc.preview_decay_time
        )
        self.safety = SafetyCheck(config)
        # a predicted window (hold, decay) is trusted less the further ahead it reaches:
        # its tracking terms fade with exp(−t/τ) over the horizon (weights, so √ here)
        self._t_nodes = self.problem.stage.dt * self.problem.node_periods  # [s]
        self._steady_age = _steady_age(u_ref, self.problem.stage.dt)
        # the estimator's vestibular input, evaluated in place every step
        self._vestibular_input = BufferedFunction(self.problem.stage.vestibular_input)
        self.reset(PlatformState())

    def _trust(self, k: int) -> np.ndarray:
        """√ of the tracking-weight factor of each node for the window at step ``k``.

        1 with the oracle. A predicted window (hold, decay) fades as ``exp(−t/τ)``
        with ``τ = preview_confidence_time + age``, ``age`` the time the reference has
        been steady (no channel moving faster than :data:`STEADY_RATE`): a reference
        that has held for a while is expected to hold on (braking, a turn); one that
        keeps changing is trusted only near term (a lane change).
        """
        tau0 = self.config.mpc.preview_confidence_time
        if self.config.mpc.preview is Preview.ORACLE or not np.isfinite(tau0):
            return np.ones(self._t_nodes.size)
        age = self._steady_age[min(k, self._steady_age.size - 1)]
        return np.exp(-self._t_nodes / (2.0 * (tau0 + age)))

    def reset(self, state: PlatformState) -> None:
        stage = self.problem.stage
        L = stage.layouts
        x = rest_state(stage)
        x[L.x["q"]], x[L.x["omega"]] = state.q, state.omega_B
        if L.gantry:
            x[L.x["p"]], x[L.x["v"]] = lag_augmented(
                state.p_G, state.v_G, state.a_G, self.config.gantry.lag_time_constant
            )
        c0 = L.c.pack(a=state.a_G) if L.gantry else np.zeros(L.c.size)
        u_v = np.asarray(stage.vestibular_input(x, c0)).ravel()
        self._x_v = stage.vestibular.steady_state(u_v)
        self._last: tuple[np.ndarray, np.ndarray] | None = None  # (x, c) of previous step
        self._tau_prev = np.zeros(3)
        self._a_cmd_prev = np.asarray(state.a_G, float).copy()
        self._w: np.ndarray | None = None
        self._lam_g: np.ndarray | None = None
        self._lam_w: np.ndarray | None = None
        # the last accepted plan: torques (N, 3) [N·m] and gantry accelerations (N, 3)
        self._plan: tuple[np.ndarray, np.ndarray] | None = None
        self._plan_age = 0  # steps since that plan was computed
        self._failures = 0  # unusable solves in a row
        self._started = False  # a solve has been accepted (the start-up is over)
        self.last_solution: SolveResult | None = None

    def settings(self) -> dict:
        d = self.config.to_dict()
        return {
            "controller": "mpc",
            "mpc": d["mpc"],
            "solver": d["solver"],
            "gantry": d["gantry"],
            "n_states": self.problem.layouts.nx,
            "n_variables": int(self.problem.w.numel()),
            "n_constraints": int(self.problem.g.numel()),
        }

    def state_vector(self, state: PlatformState) -> np.ndarray:
        """The NLP's initial state from the measurement and the controller's memory."""
        stage = self.problem.stage
        L = stage.layouts
        if self._last is not None:
            x_prev, c_prev = self._last
            (u_v,) = self._vestibular_input(x_prev, c_prev)
            self._x_v = stage.vestibular.A @ self._x_v + stage.vestibular.B @ u_v
        parts = {
            "q": state.q / np.linalg.norm(state.q),
            "omega": state.omega_B,
            "x_v": self._x_v,
            "tau_prev": self._tau_prev,
        }
        if L.gantry:
            # the planned gantry states are the lag-augmented ones (platform.gantry)
            z, w = lag_augmented(
                state.p_G, state.v_G, state.a_G, self.config.gantry.lag_time_constant
            )
            # the jerk is the change of command (a_prev is the last one sent); the skid
            # limits at the period's start take the measured acceleration (the servo
            # lags the command), as the last check does: a parameter (step())
            parts.update(p=z, v=w, a_prev=self._a_cmd_prev)
        return L.x.pack(parts)

    def step(self, k: int, state: PlatformState) -> ControlStep:
        t0 = time.perf_counter()
        pr = self.problem
        L = pr.layouts
        x0 = self.state_vector(state)
        y_ref, w_ref = self.preview.window(k)
        p = pr.pack_parameters(x0, y_ref, w_ref, a_start=state.a_G, confidence=self._trust(k))
        start_up = self._w is None and not self._started
        if self._w is None:
            w0 = pr.initial_guess(x0)
        else:
            w0 = self._w.copy()
            w0[pr.x_index[0]] = p[: L.nx]  # the packed (scaled) initial state
        res = self._solve(p, w0)
        self.last_solution = res
        # the budget is the wall clock of the step so far, not the solver's own report;
        # the first step is the start-up solve (not under the real-time budget)
        elapsed_ms = 1e3 * (time.perf_counter() - t0)
        over_budget = not start_up and elapsed_ms > self.config.solver.time_budget_ms
        finite = _finite(res)
        usable = res.success and not over_budget and finite
        if usable:
            plan = self._plan_of(res)
            usable = plan is not None
            if usable:
                taus, accels = plan
        status = res.status
        if usable:
            self._plan, self._plan_age = (taus, accels), 0
            self._failures = 0
            self._w, self._lam_g, self._lam_w = pr.shift(res.w), res.lam_g, res.lam_w
            self._started = True
            safe = self.safety.check(state, taus[0], accels[0])
        else:
            safe = self._fallback(x0, state)
            if over_budget:
                status += " (over budget)"
            elif res.success:
                status += " (non-finite solution)"
        self._tau_prev = safe.tau
        self._a_cmd_prev = safe.accel_G
        c = L.c.pack(tau=safe.tau, **({"a": safe.accel_G} if L.gantry else {}))
        self._last = (x0, c)
        return ControlStep(
            tau=safe.tau,
            accel_G=safe.accel_G,
            step_time_ms=1e3 * (time.perf_counter() - t0),
            success=res.success and finite,
            status=status if not safe.reason else f"{status}; {safe.reason}",
            iterations=res.iterations,
            fallback=not usable,
            limited=safe.limited,
            over_budget=over_budget,
        )

    def _plan_of(self, res: SolveResult) -> tuple[np.ndarray, np.ndarray] | None:
        """The planned torques and gantry accelerations of a solution, or None where they
        cannot be read (a solution of the wrong shape) or are not finite: any exception
        between the solver and the command becomes a counted fallback."""
        if np.size(res.w) != self.problem.w.numel():
            return None
        try:
            taus, accels = self.problem.torques(res.w), self.problem.accelerations(res.w)
        except (IndexError, ValueError, TypeError):
            return None
        if not (np.all(np.isfinite(taus)) and np.all(np.isfinite(accels))):
            return None
        return taus, accels

    def _solve(self, p: np.ndarray, w0: np.ndarray) -> SolveResult:
        """The solver's result; any exception it raises becomes a failed result."""
        t0 = time.perf_counter()
        try:
            return self.solver.solve(p, w0, self._lam_g, self._lam_w)
        except Exception as exc:
            return SolveResult(
                w=np.asarray(w0, float),
                lam_g=np.zeros(self.problem.g.numel()),
                lam_w=np.zeros(self.problem.w.numel()),
                cost=float("nan"),
                success=False,
                status=f"exception: {type(exc).__name__}: {exc}"[:300],
                iterations=0,
                solve_time_s=time.perf_counter() - t0,
            )

    def _fallback(self, x0: np.ndarray, state: PlatformState) -> SafeCommand:
        """The command when the solve is not used (failed, late, non-finite).

        The last accepted plan is followed for at most ``mpc.fallback_plan_steps``
        steps, then the brake to rest (sphere and gantry); either is checked by the
        safety layer. The warm start is the shifted last accepted solution; after
        :data:`RESTART_AFTER_FAILURES` failures in a row it is rebuilt from the measured
        state (zero multipliers), so a poisoned iterate can never persist.
        """
        pr = self.problem
        self._failures += 1
        self._plan_age += 1
        if self._failures >= RESTART_AFTER_FAILURES or self._w is None:
            self._w = pr.initial_guess(x0)
            self._lam_g = np.zeros(pr.g.numel())
            self._lam_w = np.zeros(pr.w.numel())
        else:
            self._w = pr.shift(self._w)
        plan_ok = (
            self._plan is not None
            and self._plan_age < pr.node_periods[-1]
            and self._plan_age <= self.config.mpc.fallback_plan_steps
        )
        if plan_ok:
            taus, accels = self._plan
            j = pr.interval_at(self._plan_age)  # the plan's interval at this time
            return self.safety.check(state, taus[j], accels[j])
        return self.safety.brake(state)


def _finite(res: SolveResult) -> bool:
    """Every number of a solver result is finite."""
    return bool(
        np.all(np.isfinite(res.w))
        and np.all(np.isfinite(res.lam_g))
        and np.all(np.isfinite(res.lam_w))
    )
