"""Numerical solvers for :class:`atlas_mpc.ocp.MpcProblem`: one typed result per solve."""

from __future__ import annotations

import math
import time
from dataclasses import dataclass

import casadi as ca
import numpy as np

from atlas_mpc.codegen import BufferedFunction, compiled
from atlas_mpc.config import SolverParams
from atlas_mpc.errors import ConfigError
from atlas_mpc.ocp import MpcProblem

#: IPOPT return statuses whose iterate is used as a solution.
_ACCEPTED = {"Solve_Succeeded", "Solved_To_Acceptable_Level"}


@dataclass(frozen=True)
class SolveResult:
    """Outcome of one NLP solve.

    Attributes
    ----------
    w, lam_g, lam_w : ndarray
        Primal solution and multipliers (the last iterate if not successful).
    cost : float
        Objective value.
    success : bool
        The solver reports a (possibly acceptable-level) optimum.
    status : str
        Solver return status.
    iterations : int
    solve_time_s : float
        Wall time of the solver call [s].
    """

    w: np.ndarray
    lam_g: np.ndarray
    lam_w: np.ndarray
    cost: float
    success: bool
    status: str
    iterations: int
    solve_time_s: float


def _casadi_message(exc: BaseException) -> str:
    """The last line of a CasADi error, without its source locations."""
    text = str(exc).strip().splitlines()[-1] if str(exc).strip() else type(exc).__name__
    return text.split(": ")[-1] if ".cpp:" in text else text


def _check_linear_solver(name: str) -> None:
    """Refuse an IPOPT linear solver that this CasADi build cannot load."""
    if name == "mumps":  # always built in
        return
    x = ca.SX.sym("x")
    opts = {
        "ipopt.linear_solver": name,
        "ipopt.print_level": 0,
        "ipopt.sb": "yes",
        "print_time": False,
        "error_on_fail": False,
    }
    try:
        probe = ca.nlpsol("atlas_mpc_probe", "ipopt", {"x": x, "f": x**2}, opts)
        probe(x0=1.0)
        ok = probe.stats().get("return_status") == "Solve_Succeeded"
    except RuntimeError:
        ok = False
    if not ok:
        raise ConfigError(
            "IPOPT cannot load this linear solver in this CasADi build (mumps and spral "
            "ship with it; the HSL and Pardiso solvers need their libraries installed)",
            field="solver.linear_solver",
            value=name,
        )


class NlpSolver:
    """A CasADi ``nlpsol`` built once for a problem; :meth:`solve` many times."""

    def __init__(self, problem: MpcProblem, params: SolverParams) -> None:
        self.problem = problem
        self.params = params
        opts = {
            "ipopt.print_level": params.print_level,
            "print_time": False,
            "ipopt.sb": "yes",
            "ipopt.max_iter": params.max_iter,
            "ipopt.tol": params.tol,
            "ipopt.acceptable_tol": 100 * params.tol,  # 1e-4 at the default tol
            "ipopt.acceptable_iter": 5,
            "ipopt.linear_solver": params.linear_solver,
            "ipopt.warm_start_init_point": "yes",
            "ipopt.warm_start_bound_push": 1e-6,
            "ipopt.warm_start_mult_bound_push": 1e-6,
            "ipopt.mu_strategy": "adaptive",
            "error_on_fail": False,
        }
        if math.isfinite(params.time_budget_ms):
            opts["ipopt.max_wall_time"] = params.time_budget_ms / 1e3
        nlp = {"x": problem.w, "p": problem.p, "f": problem.f, "g": problem.g}
        _check_linear_solver(params.linear_solver)
        try:
            self._solver = ca.nlpsol("atlas_mpc", "ipopt", nlp, opts)
        except RuntimeError as exc:
            raise ConfigError(
                f"IPOPT refused the solver settings: {_casadi_message(exc)}", field="solver"
            ) from None

    def solve(
        self,
        p: np.ndarray,
        w0: np.ndarray,
        lam_g0: np.ndarray | None = None,
        lam_w0: np.ndarray | None = None,
    ) -> SolveResult:
        """Solve for parameters ``p`` from the initial guess ``w0`` (and multipliers)."""
        pr = self.problem
        args = {"x0": w0, "p": p, "lbx": pr.lbw, "ubx": pr.ubw, "lbg": pr.lbg, "ubg": pr.ubg}
        if lam_g0 is not None:
            args["lam_g0"] = lam_g0
        if lam_w0 is not None:
            args["lam_x0"] = lam_w0
        t0 = time.perf_counter()
        try:
            sol = self._solver(**args)
            stats = self._solver.stats()
            status = str(stats.get("return_status", "unknown"))
            if status == "User_Requested_Stop":  # CasADi's way of passing on Ctrl-C
                raise KeyboardInterrupt(status)
            success = bool(stats.get("success", False)) or status in _ACCEPTED
            iters = int(stats.get("iter_count", 0))
        except RuntimeError as exc:  # evaluation errors inside the solver
            if "KeyboardInterrupt" in str(exc):  # Ctrl-C inside IPOPT ends the command
                raise KeyboardInterrupt(str(exc)) from None
            elapsed = time.perf_counter() - t0
            n = pr.w.numel()
            return SolveResult(
                w=np.asarray(w0, float),
                lam_g=np.zeros(pr.g.numel()),
                lam_w=np.zeros(n),
                cost=float("nan"),
                success=False,
                status=f"exception: {exc}",
                iterations=0,
                solve_time_s=elapsed,
            )
        elapsed = time.perf_counter() - t0
        w = np.asarray(sol["x"]).ravel()
        if not np.all(np.isfinite(w)):
            success, status = False, status + " (non-finite iterate)"
        return SolveResult(
            w=w,
            lam_g=np.asarray(sol["lam_g"]).ravel(),
            lam_w=np.asarray(sol["lam_x"]).ravel(),
            cost=float(sol["f"]),
            success=success,
            status=status,
            iterations=iters,
            solve_time_s=elapsed,
        )


#: Cold start of the real-time iteration: SQP iterations, QP iterations, and the
#: step size [scaled units] below which it counts as converged.
COLD_SQP_ITERATIONS = 10
COLD_QP_ITERATIONS = 1000
COLD_STEP_TOL = 1e-6
#: Largest violation of the linearised constraints [scaled units] with which an
#: hpipm iterate stopped at its iteration limit is still used.
QP_FEASIBILITY_TOL = 1e-6


class RtiSolver:
    """SQP real-time iteration: Gauss–Newton QPs, condensed and solved by DAQP
    (:mod:`atlas_mpc.condensing`, ``params.qp_solver = "daqp"``) or solved sparse by
    hpipm with the OCP structure (``"hpipm"``).

    Each call linearises the NLP at the (shifted) previous solution and solves

    ``min ½ Δwᵀ H Δw + qᵀ Δw  s.t.  lbg − g ≤ A Δw ≤ ubg − g,  lbw − w ≤ Δw ≤ ubw − w``

    with ``H = 2 Jᵣᵀ Jᵣ`` (Gauss–Newton: the cost is ``‖r‖²``), ``q = 2 Jᵣᵀ r``,
    ``A = ∂g/∂w``; ``w ← w + Δw``. ``params.sqp_iterations`` QPs per call (1 is the
    classical RTI); iterating stops early when ``params.time_budget_ms`` is spent,
    and the last full step is the result. hpipm receives the stage dimensions
    (``N``, ``nx``, ``nu``, ``ng``), which the problem's stage-wise layout allows.
    With ``params.compile`` the QP-data function is compiled to C
    (:mod:`atlas_mpc.codegen`, cached).
    """

    def __init__(self, problem: MpcProblem, params: SolverParams) -> None:
        self.problem = problem
        self.params = params
        w, p, r, g = problem.w, problem.p, problem.residual, problem.g
        Jr = ca.jacobian(r, w)
        Ag = ca.jacobian(g, w)
        self.dense = params.qp_solver == "daqp"
        if self.dense:
            # the condensed QP is built from the nonzeros of J_r and A (atlas_mpc.condensing)
            from atlas_mpc.condensing import CondensedQp

            qp_data = ca.Function(
                "atlas_mpc_qp_nz",
                [w, p],
                [Jr.nz[:], r, Ag.nz[:], g, ca.sumsqr(r)],
                ["w", "p"],
                ["Jr", "r", "A", "g", "f"],
            )
            self._condensed = CondensedQp(
                problem, Jr.sparsity(), Ag.sparsity(), params.regularisation, params.qp_max_iter
            )
        else:
            H = 2 * ca.mtimes(Jr.T, Jr) + params.regularisation * ca.SX.eye(w.numel())
            qp_data = ca.Function(
                "atlas_mpc_qp_data",
                [w, p],
                [H, 2 * ca.mtimes(Jr.T, r), Ag, g, ca.sumsqr(r)],
                ["w", "p"],
                ["H", "q", "A", "g", "f"],
            )
        self._qp_data = compiled(qp_data) if params.compile else qp_data
        self.compiled = self._qp_data is not qp_data
        if self.dense:
            # evaluated into preallocated arrays: no DM conversions per step
            self._qp_data_buffered = BufferedFunction(self._qp_data)
        #: Per-call profile (appended by :meth:`solve`): QP-data evaluation, condensing
        #: (daqp only) and QP solve wall times [s] and QP iterations, summed over the
        #: call's SQP steps.
        self.profile: dict[str, list[float]] = {
            "qp_data_s": [],
            "condense_s": [],
            "qp_s": [],
            "qp_iterations": [],
            # daqp only: rows in the last dense QP and dense QPs solved (screening)
            "qp_rows": [],
            "qp_rounds": [],
        }
        if self.dense:
            return
        N = problem.horizon_steps
        opts = {
            "N": N,
            "nx": [problem.layouts.nx] * (N + 1),
            "nu": [problem.layouts.nu] * N + [0],
            "ng": list(problem.path_constraints_per_stage),
            "error_on_fail": False,
            # absolute tolerances: the relative ones are never met on this scaling
            "hpipm": {
                "mode": "speed_abs",
                "iter_max": params.qp_max_iter,
                "warm_start": 1,
                **{f"res_{r}_max": params.qp_tol for r in "gbdm"},  # see SolverParams
            },
        }
        sp = {"h": qp_data.sparsity_out("H"), "a": qp_data.sparsity_out("A")}
        self._qp = ca.conic("atlas_mpc_qp", "hpipm", sp, opts)
        cold = {**opts, "hpipm": {**opts["hpipm"], "iter_max": COLD_QP_ITERATIONS, "warm_start": 0}}
        self._qp_cold = ca.conic("atlas_mpc_qp_cold", "hpipm", sp, cold)

    def solve(
        self,
        p: np.ndarray,
        w0: np.ndarray,
        lam_g0: np.ndarray | None = None,
        lam_w0: np.ndarray | None = None,
    ) -> SolveResult:
        """``params.sqp_iterations`` Gauss–Newton SQP steps from ``w0``.

        Without multipliers (a cold start: the first step, or after a failure) it
        iterates up to ``COLD_SQP_ITERATIONS`` times with a patient QP solver,
        regardless of the time budget: the real-time iteration needs a converged
        point to start from.
        """
        pr = self.problem
        cold = lam_g0 is None
        iterations = self.params.sqp_iterations
        if cold:
            iterations = max(COLD_SQP_ITERATIONS, iterations)
            if self.dense:
                self._condensed.reset()
        t0 = time.perf_counter()
        budget = self.params.time_budget_ms / 1e3
        w = np.asarray(w0, float).copy()
        lam_g = np.zeros(pr.g.numel()) if lam_g0 is None else lam_g0
        lam_w = np.zeros(w.size) if lam_w0 is None else lam_w0
        status, done, cost = "not started", 0, float("nan")
        t_data = t_cond = t_qp = 0.0
        qp_iters = qp_rows = qp_rounds = 0
        qp_step = self._daqp_step if self.dense else self._hpipm_step
        try:
            for _ in range(iterations):
                left = budget - (time.perf_counter() - t0)
                step = qp_step(w, p, lam_g, lam_w, cold, left)
                t_data += step.data_s
                t_cond += step.condense_s
                t_qp += step.qp_s
                qp_iters += step.iterations
                qp_rows, qp_rounds = step.rows, qp_rounds + step.rounds
                status = step.status
                if step.dw is None:
                    break
                w = w + step.dw
                lam_g, lam_w = step.lam_g, step.lam_w
                done += 1
                elapsed = time.perf_counter() - t0
                if cold and float(np.max(np.abs(step.dw))) < COLD_STEP_TOL:
                    break
                if not cold and done < iterations and elapsed * (done + 1) / done > budget:
                    status += " (stopped: another iteration would exceed the time budget)"
                    break
            if done and self.params.report_cost:
                cost = self._cost(w, p)
        except RuntimeError as exc:
            status = f"exception: {exc}"
        self.profile["qp_data_s"].append(t_data)
        self.profile["condense_s"].append(t_cond)
        self.profile["qp_s"].append(t_qp)
        self.profile["qp_iterations"].append(qp_iters)
        if self.dense:
            self.profile["qp_rows"].append(qp_rows)
            self.profile["qp_rounds"].append(qp_rounds)
        return SolveResult(
            w=w,
            lam_g=lam_g,
            lam_w=lam_w,
            cost=cost,
            success=done > 0,  # at least one full SQP step was taken
            status=status,
            iterations=done,
            solve_time_s=time.perf_counter() - t0,
        )

    def _hpipm_step(
        self,
        w: np.ndarray,
        p: np.ndarray,
        lam_g: np.ndarray,
        lam_w: np.ndarray,
        cold: bool,
        budget_left_s: float,
    ) -> _QpStep:
        """One sparse QP at ``w``, solved by hpipm with the OCP structure."""
        pr = self.problem
        qp = self._qp_cold if cold else self._qp
        ta = time.perf_counter()
        H, q, A, g, _f = self._qp_data(w, p)
        g = np.asarray(g).ravel()
        tb = time.perf_counter()
        sol = qp(
            h=H,
            g=q,
            a=A,
            lba=pr.lbg - g,
            uba=pr.ubg - g,
            lbx=pr.lbw - w,
            ubx=pr.ubw - w,
            x0=np.zeros(w.size),
            lam_a0=lam_g,
            lam_x0=lam_w,
        )
        times = {"data_s": tb - ta, "qp_s": time.perf_counter() - tb}
        stats = qp.stats()
        iters = int(stats.get("iter_count", 0) or 0)
        status = f"hpipm status {stats.get('return_status', 'unknown')}"
        dw = np.asarray(sol["x"]).ravel()
        if not np.all(np.isfinite(dw)):
            return _QpStep(None, lam_g, lam_w, "non-finite QP step", iters, **times)
        if not stats.get("success", False):
            # hpipm's iteration limit: its iterate is used if it satisfies the
            # linearised constraints (the best available iterate)
            Adw = A.sparse() @ dw
            viol = max(
                float(np.max(np.maximum(pr.lbw - w - dw, dw - pr.ubw + w))),
                float(np.max(np.maximum(pr.lbg - g - Adw, Adw - pr.ubg + g))),
            )
            if viol > QP_FEASIBILITY_TOL:
                status += " (QP failed; the last full SQP step is the result)"
                return _QpStep(None, lam_g, lam_w, status, iters, **times)
            status += f" (iteration limit, QP-feasible to {viol:.1e})"
        lam_g = np.asarray(sol["lam_a"]).ravel()
        lam_w = np.asarray(sol["lam_x"]).ravel()
        return _QpStep(dw, lam_g, lam_w, status, iters, **times)

    def _daqp_step(
        self,
        w: np.ndarray,
        p: np.ndarray,
        lam_g: np.ndarray,
        lam_w: np.ndarray,
        cold: bool,
        budget_left_s: float,
    ) -> _QpStep:
        """One condensed QP at ``w``, solved by DAQP (:mod:`atlas_mpc.condensing`).
        DAQP keeps its own multipliers as its warm start; the NLP-sized ones pass
        through unchanged."""
        ta = time.perf_counter()
        jr_nz, r, a_nz, g, _f = self._qp_data_buffered(w, p)
        data_s = time.perf_counter() - ta
        finite_budget = math.isfinite(budget_left_s) and budget_left_s > 0
        limit = budget_left_s if (not cold and finite_budget) else 0.0
        res = self._condensed.solve(jr_nz, r, a_nz, g, w, time_limit_s=limit)
        status = res.status
        if not res.success:
            self._condensed.reset()
            status += " (QP failed; the last full SQP step is the result)"
        return _QpStep(
            res.dw if res.success else None,
            lam_g,
            lam_w,
            status,
            res.iterations,
            data_s=data_s,
            condense_s=res.condense_s,
            qp_s=res.solve_s,
            rows=res.rows,
            rounds=res.rounds,
        )

    def _cost(self, w: np.ndarray, p: np.ndarray) -> float:
        """The NLP cost ``‖r‖²`` at ``w``."""
        if self.dense:
            return float(self._qp_data_buffered(w, p)[4][0])
        return float(self._qp_data(w, p)[4])


@dataclass(frozen=True)
class _QpStep:
    """One SQP iteration's QP: the step (None: no usable step), multipliers, status,
    QP iterations and wall times [s]."""

    dw: np.ndarray | None
    lam_g: np.ndarray
    lam_w: np.ndarray
    status: str
    iterations: int
    data_s: float
    qp_s: float
    condense_s: float = 0.0
    rows: int = 0  # rows of the last dense QP (daqp)
    rounds: int = 0  # dense QPs solved (daqp)


def make_solver(problem: MpcProblem, params: SolverParams) -> NlpSolver | RtiSolver:
    """The solver of preset ``params.name`` (``config.SOLVERS``) for ``problem``."""
    if params.name == "ipopt":
        return NlpSolver(problem, params)
    return RtiSolver(problem, params)
