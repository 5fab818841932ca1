"""The receding-horizon controller: build once, then ``step(x, t)`` many times.

Warm start: the previous solution shifted by one step (an index permutation computed once, so the
hot path does no Python loops); a failed warm-started solve is retried once cold. Fallback: when
the solve still fails, the shifted candidate constructed exactly as in the proof of Proposition
3.2 (:func:`mgmpc.shift.shifted_candidate`) is applied if it is feasible for the current OCP, and
the step says so. Otherwise the step raises :class:`~mgmpc.errors.InfeasibleError` naming the
conflicting constraints; it never returns garbage silently.
"""

from __future__ import annotations

import time
from dataclasses import dataclass
from typing import Any

import casadi as ca
import numpy as np

from mgmpc.backend import Backend, SolveResult
from mgmpc.errors import InfeasibleError
from mgmpc.problem import Problem
from mgmpc.shift import shifted_candidate
from mgmpc.transcription import Transcription

__all__ = ["Controller", "StepResult"]


@dataclass
class StepResult:
    """One MPC step."""

    u: np.ndarray
    status: str
    success: bool
    fallback: bool
    solve_time_s: float
    wall_time_s: float
    iterations: int
    objective: float
    w: np.ndarray


def _warm_shift_index(tr: Transcription) -> np.ndarray:
    """Permutation ``idx`` with ``w_warm = w[idx]``: every trajectory moved one step forward."""
    idx = np.arange(tr.nw)
    for L in tr.layouts:
        for M in (L.X, L.U):
            if M.shape[1] > 1:
                src = np.concatenate([np.arange(1, M.shape[1]), [M.shape[1] - 1]])
                idx[M] = M[:, src]
    return idx


class Controller:
    """Receding-horizon controller for a :class:`~mgmpc.problem.Problem`.

    Parameters
    ----------
    problem : Problem
        The OCP.
    backend : type[Backend]
        Back-end class (from the registry).
    backend_options : dict, optional
        Passed to the back end; unknown options are an error.
    feas_tol : float
        Constraint violation up to which a solution or a candidate counts as feasible.
    allow_unsafe : bool
        Let the back end accept solver options outside its allow-list (files, code loading);
        for trusted problems only (see :mod:`mgmpc.backend_options`).
    """

    def __init__(self, problem: Problem, backend: type[Backend],
                 backend_options: dict[str, Any] | None = None, feas_tol: float = 1e-6,
                 allow_unsafe: bool = False) -> None:
        self.problem = problem
        self.graph = problem.graph()
        self.transcription = Transcription(self.graph)
        self.backend = backend(self.transcription, **(backend_options or {}),
                               allow_unsafe=allow_unsafe)
        self.feas_tol = feas_tol
        self._shift_idx = _warm_shift_index(self.transcription)
        self._w: np.ndarray | None = None
        self._lam: np.ndarray | None = None
        self._t_prev: float | None = None
        self._elastic: tuple[ca.Function, np.ndarray, np.ndarray] | None = None
        root = self.graph.root
        self._u_idx = self.transcription.layouts[0].U[:, 0]
        self._x_idx = self.transcription.layouts[0].X[:, 0]
        self._K = None if root.initial_tube is None else np.asarray(root.initial_tube.K, float)

    def reset(self) -> None:
        """Forget the warm start."""
        self._w = self._lam = self._t_prev = None

    def _elastic_solver(self) -> tuple[ca.Function, np.ndarray, np.ndarray]:
        """Phase-1 problem, built on first use: equalities hard, inequalities with slacks."""
        if self._elastic is None:
            tr = self.transcription
            eq = np.flatnonzero(tr.lbg == tr.ubg)
            ineq = np.flatnonzero(tr.lbg != tr.ubg)
            s = ca.SX.sym("s", ineq.size)
            g = ca.vertcat(tr.g[eq.tolist()], tr.g[ineq.tolist()] - s)
            nlp = {"x": ca.vertcat(tr.w, s), "p": tr.p, "f": ca.sum1(s), "g": g}
            solver = ca.nlpsol("mgmpc_elastic", "ipopt", nlp,
                               {"ipopt.print_level": 0, "ipopt.sb": "yes", "print_time": False})
            self._elastic = (solver, eq, ineq)
        return self._elastic

    def diagnose(self, x: np.ndarray, t: float, top: int = 8) -> str:
        """The constraints that conflict at state ``x`` and time ``t``, worst first.

        Solves the elastic (phase-1) problem: dynamics, links and the initial condition are kept
        exact, every inequality gets a slack, the sum of slacks is minimised. The rows with
        positive slack are the ones that cannot all hold; each is named by stage, step, time and
        constraint.
        """
        tr = self.transcription
        solver, eq, ineq = self._elastic_solver()
        lbg, ubg = tr.bounds(t)
        w0 = tr.initial_guess(x)
        sol = solver(x0=np.concatenate([w0, np.zeros(ineq.size)]), p=x,
                     lbx=np.concatenate([np.full(tr.nw, -np.inf), np.zeros(ineq.size)]),
                     lbg=np.concatenate([lbg[eq], np.full(ineq.size, -np.inf)]),
                     ubg=np.concatenate([ubg[eq], ubg[ineq]]))
        slack = np.asarray(sol["x"], float).reshape(-1)[tr.nw:]
        order = np.argsort(-slack)[:top]
        lines = [f"  {tr.label(int(ineq[k]), t, ubg)}  (needs relaxing by {slack[k]:.3g})"
                 for k in order if slack[k] > self.feas_tol]
        return "\n".join(lines) if lines else "  (no inequality needs relaxing: the solver failed " \
            "numerically rather than on infeasibility)"

    def step(self, x: np.ndarray, t: float) -> StepResult:
        """Solve the OCP at state ``x`` and time ``t``; return the input to apply."""
        t_wall = time.perf_counter()
        x = np.asarray(x, float)
        w_prev = self._w
        if w_prev is None:
            self.problem.check_initial_state(x, t)
            w0 = None
        elif self.backend.self_warm_start:
            w0 = None  # the back end warm-starts from its own previous solve
        else:
            w0 = w_prev[self._shift_idx]
        # the previous multipliers are passed unshifted: measured on robot / robot_full /
        # robot_tube_first (40 steps, IPOPT), shifting them node by node like the primal gave
        # 555 / 953 / 461 iterations in all against 507 / 969 / 420 unshifted, and none 636 / 1152 / 661
        res: SolveResult = self.backend.solve(x, t, w0, self._lam)
        retried = False
        if not res.success and w_prev is not None:
            # a warm start can mislead an interior-point method (IPOPT: Error_In_Step_Computation);
            # one cold solve from the zero-input roll-out before declaring failure
            cold = self.backend.solve(x, t, None, None)
            cold.solve_time_s += res.solve_time_s
            cold.iterations += res.iterations
            res, retried = cold, True
        fallback = False
        w = res.w
        objective = res.objective
        if not res.success:
            cand_ok = False
            if self._w is not None and self._t_prev is not None:
                cand = shifted_candidate(self.transcription, self._w, self._t_prev)
                viol = float(self.transcription.violation(cand.w, x, t).max(initial=0.0))
                cand_ok = viol <= self.feas_tol
            if cand_ok:
                w, fallback = cand.w, True
                objective = self.transcription.objective(w, x)
            else:
                first = self._w is None
                raise InfeasibleError(
                    f"{'the first ' if first else ''}OCP at t={t:g} s from x={np.round(x, 6).tolist()} "
                    f"could not be solved (solver status '{res.status}')"
                    + ("" if first else " and the shifted candidate of Prop. 3.2 is not feasible")
                    + ". Constraints that cannot hold together (elastic phase-1 solve):\n"
                    + self.diagnose(x, t)
                    + "\nRelax these bounds, move the initial state, or lengthen the horizon."
                )
        self._w, self._t_prev = w, t
        self._lam = res.lam_g if res.success else None
        u = w[self._u_idx]
        if self._K is not None:
            u = u + self._K @ (x - w[self._x_idx])
        status = "fallback: shifted candidate (Prop. 3.2)" if fallback else res.status
        if retried and not fallback:
            status += " (after a cold retry)"
        return StepResult(
            u=u, status=status, success=res.success, fallback=fallback,
            solve_time_s=res.solve_time_s, wall_time_s=time.perf_counter() - t_wall,
            iterations=res.iterations, objective=objective, w=w,
        )
