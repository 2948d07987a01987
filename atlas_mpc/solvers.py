"""Numerical solvers for :class:`atlas_mpc.ocp.MpcProblem`: one typed result per solve."""

from __future__ import annotations

import time
from dataclasses import dataclass

import casadi as ca
import numpy as np

from atlas_mpc.config import SolverParams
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
            "ipopt.acceptable_tol": max(1e-4, 100 * params.tol),
            "ipopt.acceptable_iter": 5,
            "ipopt.linear_solver": params.linear_solver,
            "ipopt.warm_start_init_point": "yes",
            "ipopt.warm_start_bound_push": 1e-6,
            "ipopt.warm_start_mult_bound_push": 1e-6,
            "ipopt.mu_strategy": "adaptive",
            "error_on_fail": False,
        }
        nlp = {"x": problem.w, "p": problem.p, "f": problem.f, "g": problem.g}
        self._solver = ca.nlpsol("atlas_mpc", "ipopt", nlp, opts)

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
            success = bool(stats.get("success", False)) or status in _ACCEPTED
            iters = int(stats.get("iter_count", 0))
        except RuntimeError as exc:  # evaluation errors inside the solver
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
