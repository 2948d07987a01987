"""The motion-cueing optimal control problem, built once as inspectable data.

Model (one stage of length ``dt``)
----------------------------------
State ``x = [q (4), Ω_B (3), x_v (12), τ_prev (3)]`` (22): sphere attitude quaternion
(B → G), body rates [rad/s], vestibular-model states (:mod:`atlas_mpc.perception`),
and the torque applied in the previous stage (so that the torque-rate penalty couples
only one stage's state and input). Input ``u = [τ (3), s (2)]``: wheel torques and
the slacks of the soft tilt-rate constraint. Inside the NLP torques are scaled by
``τ_max`` (``τ = τ_max ũ``).

* Sphere: RK4 (``rk4_substeps`` per stage) on ``[q, Ω_B]`` with ``τ`` held, then
  ``q ← q/‖q‖`` (keeps the quaternion on the unit sphere; no drift).
* Vestibular: exact zero-order-hold discretisation, ``x_v⁺ = A x_v + B [f_B, Ω_B]``.
* Output: perceived ``ŷ = C x_v + D [f_B, Ω_B]`` (f̂ (3), ω̂ (3)).

NLP (multiple shooting, ``N`` stages)
-------------------------------------
Variables ordered stage by stage ``x_0, u_0, x_1, u_1, …, x_N``; constraints
``x_0 = x̂_0``, then per stage the gap-closing ``x_{k+1} = F(x_k, u_k)`` followed by
that stage's path constraints:

* skid ``|τ_i| ≤ (1 − m) μ r_z N_i(τ)`` and contact ``N_i(τ) ≥ N_min`` (normal forces
  of the force balance, affine in ``τ``; :mod:`atlas_mpc.platform.contact`), with ``μ``
  and the mass at the low ends of their uncertainty ranges
  (:func:`~atlas_mpc.platform.contact.worst_case_params`);
* wheel speed ``|ω_i| ≤ ω_max`` with ``ω = J⁻¹ R(q) Ω_B`` (stages 1 … N);
* soft tilt rate ``|Ω_B,xy − ω_ref,xy| ≤ θ̇_max + s``, ``s ≥ 0``;
* torque bounds ``|τ_i| ≤ (1 − m) τ_max`` as variable bounds.

Cost: ``Σ_k w_f‖f̂_k − f̂ref_k‖² + w_ω‖ω̂_k − ω̂ref_k‖² + w_τ‖τ_k‖² +
w_τ̇‖(τ_k − τ_prev,k)/dt‖² + w_s‖s_k‖² + w_r‖Ω_B,k − ω_ref,k‖²`` over k = 0 … N (input
terms to N − 1); the last term is a washout on the raw rate error.

Parameters ``p = [x̂_0 (22), ŷref (6 × (N+1)), ω_ref (3 × (N+1))]``.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any

import casadi as ca
import numpy as np

from atlas_mpc import _backend as Bk
from atlas_mpc.config import Config
from atlas_mpc.perception import VestibularModel
from atlas_mpc.platform import AtlasPlatform
from atlas_mpc.platform.contact import normal_force_map, worst_case_params
from atlas_mpc.rotations import quat_normalize, quat_to_rotation

NQ, NW, NV, NT = 4, 3, 12, 3
NX = NQ + NW + NV + NT  # 22
NTAU, NSLACK = 3, 2
NU = NTAU + NSLACK  # 5
NY = 6

SL_Q = slice(0, 4)
SL_W = slice(4, 7)
SL_V = slice(7, 19)
SL_TPREV = slice(19, 22)


@dataclass(frozen=True, eq=False)
class StageModel:
    """CasADi functions of one stage, in physical units (torques in N·m).

    Attributes
    ----------
    F : ca.Function
        ``(x, τ) → x⁺`` discrete dynamics over ``dt`` (τ_prev⁺ = τ).
    Y : ca.Function
        ``(x, τ) → ŷ`` perceived specific force and angular velocity.
    vestibular_input : ca.Function
        ``(x, τ) → [f_B, Ω_B]`` input of the vestibular model.
    """

    F: ca.Function
    Y: ca.Function
    vestibular_input: ca.Function
    vestibular: VestibularModel
    platform: AtlasPlatform
    dt: float


def build_stage_model(config: Config, *, linearised_about_rest: bool = False) -> StageModel:
    """Build the stage functions from the platform model of :mod:`atlas_mpc.platform`."""
    mpc = config.mpc
    platform = AtlasPlatform(config.platform, mpc.kinematics)
    vest = VestibularModel.build(config.perception, mpc.dt)
    x = ca.SX.sym("x", NX)
    tau = ca.SX.sym("tau", NTAU)
    q, w = x[SL_Q], x[SL_W]

    def f_sphere(s: Any) -> Any:
        return platform.state_derivative(s, tau)

    h = mpc.dt / mpc.rk4_substeps
    s = x[0:7]
    for _ in range(mpc.rk4_substeps):
        k1 = f_sphere(s)
        k2 = f_sphere(s + h / 2 * k1)
        k3 = f_sphere(s + h / 2 * k2)
        k4 = f_sphere(s + h * k3)
        s = s + h / 6 * (k1 + 2 * k2 + 2 * k3 + k4)
    alpha_B = platform.forward_dynamics(q, w, tau)
    u_v = ca.vertcat(platform.specific_force_head(q, w, alpha_B), w)
    xv_next = Bk.mtimes(vest.A, x[SL_V]) + Bk.mtimes(vest.B, u_v)
    x_next = ca.vertcat(quat_normalize(s[0:4]), s[4:7], xv_next, tau)
    y = Bk.mtimes(vest.C, x[SL_V]) + Bk.mtimes(vest.D, u_v)
    F = ca.Function("F", [x, tau], [x_next], ["x", "tau"], ["x_next"])
    Y = ca.Function("Y", [x, tau], [y], ["x", "tau"], ["y"])
    U = ca.Function("u_v", [x, tau], [u_v], ["x", "tau"], ["u_v"])
    if linearised_about_rest:
        F, Y, U = (_linearise(fn) for fn in (F, Y, U))
    return StageModel(F=F, Y=Y, vestibular_input=U, vestibular=vest, platform=platform, dt=mpc.dt)


def rest_state(stage: StageModel) -> np.ndarray:
    """Upright rest: identity attitude, zero rates, vestibular steady state, zero torque."""
    x = np.zeros(NX)
    x[0] = 1.0
    u_v = np.asarray(stage.vestibular_input(x, np.zeros(3))).ravel()
    x[SL_V] = stage.vestibular.steady_state(u_v)
    return x


def _linearise(fn: ca.Function) -> ca.Function:
    """First-order Taylor expansion of ``fn(x, τ)`` about upright rest."""
    x = ca.SX.sym("x", NX)
    tau = ca.SX.sym("tau", NTAU)
    x0 = np.zeros(NX)
    x0[0] = 1.0
    out = fn(x, tau)
    A = ca.Function("A", [x, tau], [ca.jacobian(out, x)])(x0, np.zeros(3))
    Bm = ca.Function("B", [x, tau], [ca.jacobian(out, tau)])(x0, np.zeros(3))
    c = fn(x0, np.zeros(3))
    # the vestibular part of x0 does not matter: outputs are affine in x_v already
    lin = c + ca.mtimes(A, x - x0) + ca.mtimes(Bm, tau)
    return ca.Function(fn.name(), [x, tau], [lin], fn.name_in(), fn.name_out())


#: Cost weights (``MpcParams`` fields), passed to the NLP as parameters (their roots).
WEIGHT_NAMES = (
    "weight_specific_force",
    "weight_angular_velocity",
    "weight_rate_tracking",
    "weight_torque",
    "weight_torque_rate",
    "weight_tilt_rate",
)


@dataclass(frozen=True, eq=False)
class MpcProblem:
    """The NLP as data: ``min f(w, p) s.t. lbg ≤ g(w, p) ≤ ubg, lbw ≤ w ≤ ubw``.

    Attributes
    ----------
    w, p, f, g : ca.SX
        Decision vector, parameters, cost, constraints.
    residual : ca.SX
        Least-squares residual, ``f = ‖residual‖²`` (for Gauss–Newton Hessians).
    lbw, ubw, lbg, ubg : ndarray
        Bounds.
    x_index : (N+1, NX) int ndarray
        Positions of each stage's state in ``w``.
    u_index : (N, NU) int ndarray
        Positions of each stage's input in ``w``.
    g_groups : dict[str, ndarray]
        Positions in ``g`` of each constraint family (``initial``, ``dynamics``,
        ``skid``, ``contact``, ``wheel_speed``, ``tilt``).
    torque_scale : float
        ``τ = torque_scale · w[u_index[:, :3]]`` [N·m].
    path_constraints_per_stage : tuple of int
        Rows of ``g`` other than the gap constraints, per stage ``0 … N`` (the
        OCP dimensions ``ng`` that hpipm and fatrop take).
    sqrt_weights : ndarray
        ``√weight`` of each of :data:`WEIGHT_NAMES`, appended to the parameters by
        :meth:`pack_parameters`.
    g_stage, residual_stage : int ndarray
        Stage ``k`` of every row of ``g`` (a gap constraint ``x_{k+1} = F(x_k, u_k)``
        counts to stage ``k``) and of every residual entry: the per-stage view that
        other OCP tools (:mod:`atlas_mpc.dompc`) are built from.
    """

    w: ca.SX
    p: ca.SX
    f: ca.SX
    g: ca.SX
    residual: ca.SX
    lbw: np.ndarray
    ubw: np.ndarray
    lbg: np.ndarray
    ubg: np.ndarray
    x_index: np.ndarray
    u_index: np.ndarray
    g_groups: dict[str, np.ndarray]
    torque_scale: float
    horizon_steps: int
    stage: StageModel
    path_constraints_per_stage: tuple[int, ...] = ()
    sqrt_weights: np.ndarray = field(default_factory=lambda: np.zeros(len(WEIGHT_NAMES)))
    g_stage: np.ndarray = field(default_factory=lambda: np.zeros(0, dtype=int))
    residual_stage: np.ndarray = field(default_factory=lambda: np.zeros(0, dtype=int))

    @property
    def n_parameters(self) -> int:
        return int(self.p.numel())

    def pack_parameters(
        self, x0: np.ndarray, y_ref: np.ndarray, omega_ref: np.ndarray
    ) -> np.ndarray:
        """Parameter vector from the current state (physical units) and the reference
        window: ``y_ref`` (N+1, 6) perceived, ``omega_ref`` (N+1, 3) raw [rad/s]."""
        x0s = np.array(x0, dtype=float)
        x0s[SL_TPREV] /= self.torque_scale
        return np.concatenate(
            [
                x0s,
                np.asarray(y_ref, float).ravel(),
                np.asarray(omega_ref, float).ravel(),
                self.sqrt_weights,
            ]
        )

    def unpack(self, wopt: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """States (N+1, NX) and torques (N, 3) [N·m] of a solution vector."""
        wopt = np.asarray(wopt, dtype=float).ravel()
        xs = wopt[self.x_index].copy()
        xs[:, SL_TPREV] *= self.torque_scale
        taus = wopt[self.u_index[:, :NTAU]] * self.torque_scale
        return xs, taus

    def initial_guess(self, x0: np.ndarray) -> np.ndarray:
        """Decision vector holding ``x0`` at every stage with zero torque and slack."""
        w = np.zeros(self.w.numel())
        x0s = np.array(x0, dtype=float)
        x0s[SL_TPREV] /= self.torque_scale
        w[self.x_index] = x0s
        return w

    def shift(self, wopt: np.ndarray) -> np.ndarray:
        """Warm start for the next step: every stage moved one forward, the last repeated."""
        wopt = np.asarray(wopt, dtype=float).ravel()
        w = wopt.copy()
        w[self.x_index[:-1]] = wopt[self.x_index[1:]]
        w[self.u_index[:-1]] = wopt[self.u_index[1:]]
        return w


def build_problem(
    config: Config, *, constrained: bool = True, linearised_about_rest: bool = False
) -> MpcProblem:
    """Build the NLP of the module docstring from ``config``.

    Parameters
    ----------
    constrained
        ``False`` drops every inequality (skid, contact, wheel speed, tilt rate,
        torque bounds): the unconstrained problem used to cross-check against LQ.
    linearised_about_rest
        Replace the stage model by its linearisation about upright rest.
    """
    mpc, plat = config.mpc, config.platform
    stage = build_stage_model(config, linearised_about_rest=linearised_about_rest)
    N = mpc.horizon_steps
    ts = plat.torque_max
    margin = 1.0 - mpc.constraint_margin
    # skid and contact limits for the worst friction and mass of their uncertainty ranges
    design = worst_case_params(plat, mpc.friction_uncertainty, mpc.mass_uncertainty)
    N0, G_tau, _ = normal_force_map(design, stage.platform.geometry)
    Jinv = np.linalg.inv(stage.platform.J)
    mu_r = design.friction_coefficient * design.wheel_radius
    thr = config.perception.tilt_rate_threshold

    p_x0 = ca.SX.sym("x0", NX)
    p_y = ca.SX.sym("y_ref", NY, N + 1)  # column k = stage k (ravel of (N+1, 6) row-major)
    p_w = ca.SX.sym("w_ref", 3, N + 1)
    # √weights are parameters, not constants: the compiled code does not depend on them,
    # so a weight sweep reuses one compiled library
    p_sw = ca.SX.sym("sqrt_weights", len(WEIGHT_NAMES))
    p = ca.vertcat(p_x0, ca.vec(p_y), ca.vec(p_w), p_sw)
    sw = {name: p_sw[i] for i, name in enumerate(WEIGHT_NAMES)}

    w_parts, lbw, ubw = [], [], []
    g_parts, lbg, ubg = [], [], []
    groups: dict[str, list[int]] = {
        k: [] for k in ("initial", "dynamics", "skid", "contact", "wheel_speed", "tilt")
    }
    x_index = np.zeros((N + 1, NX), dtype=int)
    u_index = np.zeros((N, NU), dtype=int)
    n_w = 0
    n_g = 0

    def add_var(sym: ca.SX, lo: np.ndarray, hi: np.ndarray) -> np.ndarray:
        nonlocal n_w
        w_parts.append(sym)
        lbw.append(lo)
        ubw.append(hi)
        idx = np.arange(n_w, n_w + sym.numel())
        n_w += sym.numel()
        return idx

    ng_stage = [0] * (N + 1)  # path constraints per stage (structure-exploiting QP solvers)
    g_stage: list[int] = []  # stage of every row of g
    r_stage: list[int] = []  # stage of every residual entry
    stage_k = 0

    def add_con(expr: ca.SX, lo: np.ndarray, hi: np.ndarray, group: str) -> None:
        nonlocal n_g
        if group != "dynamics":
            ng_stage[stage_k] += expr.numel()
        g_stage.extend([stage_k] * expr.numel())
        g_parts.append(expr)
        lbg.append(np.broadcast_to(lo, (expr.numel(),)).astype(float))
        ubg.append(np.broadcast_to(hi, (expr.numel(),)).astype(float))
        groups[group].extend(range(n_g, n_g + expr.numel()))
        n_g += expr.numel()

    def phys(xs: ca.SX) -> ca.SX:
        """State with τ_prev in N·m."""
        return ca.vertcat(xs[0:19], ts * xs[SL_TPREV])

    inf = np.full(NX, np.inf)
    X = [ca.SX.sym(f"x_{k}", NX) for k in range(N + 1)]
    U = [ca.SX.sym(f"u_{k}", NU) for k in range(N)]
    tau_hi = margin if constrained else np.inf
    s_hi = np.inf if constrained else 0.0
    res_parts: list[ca.SX] = []

    def add_res(expr: ca.SX) -> None:
        res_parts.append(expr)
        r_stage.extend([stage_k] * expr.numel())

    x_index[0] = add_var(X[0], -inf, inf)
    for k in range(N + 1):
        stage_k = k
        xk = phys(X[k])
        if k < N:
            # slacks: s ≥ 0 when constrained, fixed at 0 otherwise
            u_index[k] = add_var(
                U[k],
                np.r_[np.full(3, -tau_hi), np.zeros(2)],
                np.r_[np.full(3, tau_hi), np.full(2, s_hi)],
            )
            tau = ts * U[k][0:3]
            slack = U[k][3:5]
            x_index[k + 1] = add_var(X[k + 1], -inf, inf)
            x_next = stage.F(xk, tau)
            add_con(
                ca.vertcat(x_next[0:19], x_next[SL_TPREV] / ts) - X[k + 1], 0.0, 0.0, "dynamics"
            )
        else:
            tau = ca.DM.zeros(3)
            slack = None
        # stage cost: weighted least squares, cost = Σ r² (r kept for Gauss–Newton)
        e = stage.Y(xk, tau) - p_y[:, k]
        add_res(sw["weight_specific_force"] * e[0:3])
        add_res(sw["weight_angular_velocity"] * e[3:6])
        add_res(sw["weight_rate_tracking"] * (xk[SL_W] - p_w[:, k]))
        if k < N:
            add_res(sw["weight_torque"] * tau)
            add_res(sw["weight_torque_rate"] * (tau - xk[SL_TPREV]) / mpc.dt)
            if constrained:
                add_res(sw["weight_tilt_rate"] * slack)
        if k == 0:  # a path constraint of stage 0, after its gap constraint (fatrop layout)
            add_con(X[0] - p_x0, 0.0, 0.0, "initial")
        if not constrained:
            continue
        # path constraints of stage k
        if k < N:
            normal = ca.mtimes(ca.DM(G_tau), tau) + ca.DM(N0)
            lim = margin * mu_r * normal
            add_con(ca.vertcat(tau - lim, -tau - lim), -np.inf, 0.0, "skid")
            add_con(normal, plat.normal_force_min, np.inf, "contact")
            tilt_err = xk[4:6] - p_w[0:2, k]
            add_con(ca.vertcat(tilt_err - slack, -tilt_err - slack), -np.inf, thr, "tilt")
        if k >= 1:
            R = quat_to_rotation(xk[SL_Q])
            omega_wheels = ca.mtimes(ca.DM(Jinv), ca.mtimes(R, xk[SL_W]))
            add_con(omega_wheels, -plat.wheel_speed_max, plat.wheel_speed_max, "wheel_speed")

    residual = ca.vertcat(*res_parts)
    return MpcProblem(
        w=ca.vertcat(*w_parts),
        p=p,
        f=ca.sumsqr(residual),
        residual=residual,
        g=ca.vertcat(*g_parts),
        lbw=np.concatenate(lbw),
        ubw=np.concatenate(ubw),
        lbg=np.concatenate(lbg),
        ubg=np.concatenate(ubg),
        x_index=x_index,
        u_index=u_index,
        g_groups={k: np.asarray(v, dtype=int) for k, v in groups.items()},
        torque_scale=ts,
        horizon_steps=N,
        path_constraints_per_stage=tuple(ng_stage),
        g_stage=np.asarray(g_stage, dtype=int),
        residual_stage=np.asarray(r_stage, dtype=int),
        sqrt_weights=np.sqrt([getattr(mpc, name) for name in WEIGHT_NAMES]),
        stage=stage,
    )
