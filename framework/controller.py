"""The receding-horizon controller: build once, then ``step(x, t)`` many times.

A step never applies an input it cannot stand behind. Every answer a solver gives is *verified*
against the OCP's own rows before it is used (:func:`mgmpc.verification.check_solution`): a solver
that says "optimal" for a solution that breaks a row is treated as failed, and the step's
``rejected`` list says which check failed and by how much. The chain of answers tried, in order:

1. the back end's warm-started solve (the previous solution shifted by one step, an index
   permutation computed once, so the hot path does no Python loops);
2. one cold solve (a warm start can mislead an interior-point method);
3. the back end's other solver (:meth:`~mgmpc.backend.Backend.fallback_solve`), if it has one;
4. the shifted candidate constructed exactly as in the proof of Proposition 3.2
   (:func:`mgmpc.shift.shifted_candidate`), if it is feasible for the current OCP;
5. an error: :class:`~mgmpc.errors.InfeasibleError` naming the conflicting constraints when an
   elastic phase-1 solve confirms that the OCP is infeasible, :class:`~mgmpc.errors.SolverError`
   saying what the solvers hit (an iteration limit: raise it) when it is feasible.

The applied input is checked against the first stage's input set U as well (a tube's ancillary
law ``u = v + K (x - z)`` included): outside U the step raises
:class:`~mgmpc.errors.InputLimitError`. A non-finite or wrong-length measurement is refused
(:class:`~mgmpc.errors.MeasurementError`, :class:`~mgmpc.errors.DimensionError`).

An aligned multi-rate chain (:mod:`mgmpc.multirate`) has one OCP per phase of ``t``, each
transcribed once with its own back end; a step solves the OCP of its time's phase, warm-started
from the previous solution mapped node by node at equal absolute times, and its shifted candidate
goes from the previous phase's OCP to this one's.
"""

from __future__ import annotations

import math
import time
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from mgmpc.backend import Backend, SolveResult
from mgmpc.diagnose import diagnose, elastic_problem
from mgmpc.errors import (
    DimensionError,
    InfeasibleError,
    InputLimitError,
    MeasurementError,
    SolverError,
)
from mgmpc.graph import PredictionGraph
from mgmpc.multirate import phase_plan, phase_problem, warm_start_index
from mgmpc.problem import Problem
from mgmpc.shift import shifted_candidate
from mgmpc.tolerances import TOLERANCES
from mgmpc.transcription import Transcription
from mgmpc.verification import SolutionCheck, check_solution

__all__ = ["Controller", "StepResult", "OUTCOMES"]

#: What a step applied (:attr:`StepResult.outcome`).
OUTCOMES = ("solved", "solved after a cold retry", "fallback solver", "shifted candidate")


@dataclass
class StepResult:
    """One MPC step.

    Attributes
    ----------
    u : numpy.ndarray
        The input to apply (verified to lie in the first stage's input set).
    status : str
        Readable: the answer used, and what was rejected before it.
    success : bool
        A solver's answer was used (False: the shifted candidate).
    fallback : bool
        The shifted candidate of Prop. 3.2 was used.
    outcome : str
        One of :data:`OUTCOMES`.
    rejected : list of str
        Every answer tried and not used, each with why (solver status, or the verification that
        failed and by how much).
    max_violation : float
        Largest violation of the OCP's rows by the applied decision vector (unscaled).
    slack : numpy.ndarray
        The slacks of the soft rows in the applied decision vector (empty without soft
        constraints): by how much each soft row is exceeded.
    """

    u: np.ndarray
    status: str
    success: bool
    fallback: bool
    solve_time_s: float
    wall_time_s: float
    iterations: int
    objective: float
    w: np.ndarray
    outcome: str = "solved"
    rejected: list[str] = field(default_factory=list)
    max_violation: float = 0.0
    slack: np.ndarray = field(default_factory=lambda: np.zeros(0))


def _transcriptions(problem: Problem) -> tuple[Any, list[PredictionGraph], list[Transcription],
                                                  list[np.ndarray]]:
    """The phase plan, graphs, transcriptions and warm-start index maps of ``problem``, built once
    (kept in ``problem.derived()``): every controller of the problem, on any back end, shares
    them, as they are read only (a transcription is a pure function of its graph).

    An aligned multi-rate chain has one OCP per phase of t (:mod:`mgmpc.multirate`); every other
    problem has one phase. ``index[p]`` is the warm start of phase ``p + 1`` from a solution of
    phase ``p``.
    """
    cache = problem.derived()
    if "controller transcriptions" not in cache:
        plan = phase_plan(problem)
        graphs = ([problem.graph()] if plan is None else
                  [phase_problem(problem, plan, p).graph() for p in range(plan.period)])
        trs = [Transcription(g) for g in graphs]
        n = len(trs)
        index = [warm_start_index(trs[p], trs[(p + 1) % n], problem.dt) for p in range(n)]
        cache["controller transcriptions"] = (plan, graphs, trs, index)
    return cache["controller transcriptions"]  # type: ignore[no-any-return]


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
        Scaled violation (:mod:`mgmpc.verification`) up to which a solution or a candidate counts
        as feasible; also the tolerance of the input-set check.
    allow_unsafe : bool
        Let the back end accept solver options outside its allow-list (files, code loading);
        for trusted problems only (see :mod:`mgmpc.backend_options`).
    """

    def __init__(self, problem: Problem, backend: type[Backend],
                 backend_options: dict[str, Any] | None = None, feas_tol: float = TOLERANCES.feasibility,
                 allow_unsafe: bool = False) -> None:
        self.problem = problem
        self.plan, graphs, transcriptions, self._shift_idx = _transcriptions(problem)
        self.graphs, self.transcriptions = list(graphs), list(transcriptions)
        self.backends = [backend(tr, **(backend_options or {}), allow_unsafe=allow_unsafe)
                         for tr in self.transcriptions]
        self.feas_tol = feas_tol
        self._phase = self._w_phase = 0  # the last step's phase, and that of the solution kept
        self._w: np.ndarray | None = None
        self._lam: np.ndarray | None = None
        self._t_prev: float | None = None
        root = self.graphs[0].root
        self._u_idxs = [tr.layouts[0].U[:, 0] for tr in self.transcriptions]
        self._x_idxs = [tr.layouts[0].X[:, 0] for tr in self.transcriptions]
        self._K = None if root.initial_tube is None else np.asarray(root.initial_tube.K, float)
        Hu, hu = problem.stages[0].input_set.finite_rows()
        self._U_rows = (Hu, hu, feas_tol * max(1.0, float(np.max(np.abs(hu), initial=1.0))))

    # ------------------------------------------------------------------ phases
    def phase_at(self, t: float) -> int:
        """The phase of the OCP at absolute time ``t`` (0 unless the chain is aligned
        multi-rate, :mod:`mgmpc.multirate`).

        Parameters
        ----------
        t : float
            Absolute time.
        """
        return 0 if self.plan is None else self.plan.phase(t)

    def transcription_at(self, t: float) -> Transcription:
        """The OCP solved at absolute time ``t`` (its phase's).

        Parameters
        ----------
        t : float
            Absolute time.
        """
        return self.transcriptions[self.phase_at(t)]

    def backend_at(self, t: float) -> Backend:
        """The back end of the OCP at absolute time ``t`` (its phase's).

        Parameters
        ----------
        t : float
            Absolute time.
        """
        return self.backends[self.phase_at(t)]

    def graph_at(self, t: float) -> PredictionGraph:
        """The prediction graph of the OCP at absolute time ``t`` (its phase's).

        Parameters
        ----------
        t : float
            Absolute time.
        """
        return self.graphs[self.phase_at(t)]

    @property
    def transcription(self) -> Transcription:
        """The OCP of the last step's phase (the only one unless the chain is aligned multi-rate)."""
        return self.transcriptions[self._phase]

    @property
    def backend(self) -> Backend:
        """The back end of the last step's phase."""
        return self.backends[self._phase]

    @property
    def graph(self) -> PredictionGraph:
        """The prediction graph of the last step's phase."""
        return self.graphs[self._phase]

    def reset(self) -> None:
        """Forget every warm start, the back ends' own included: the next step behaves exactly as
        the first step of a freshly built controller."""
        self._w = self._lam = self._t_prev = None
        self._phase = self._w_phase = 0
        for be in self.backends:
            be.reset()

    def diagnose(self, x: np.ndarray, t: float, top: int = 8) -> str:
        """The constraints that conflict at state ``x`` and time ``t``, worst first.

        Solves the elastic (phase-1) problem of the OCP of ``t``'s phase
        (:func:`mgmpc.diagnose.diagnose`): dynamics, links and the initial condition are kept
        exact, every inequality gets a slack, the sum of slacks is minimised. The rows with
        positive slack are the ones that cannot all hold; each is named by stage, step, time and
        constraint.

        Parameters
        ----------
        x : numpy.ndarray
            The measured state.
        t : float
            Absolute time.
        top : int
            At most this many rows are named.
        """
        return diagnose(self.transcription_at(t), x, t, self.feas_tol, top)

    def _measurement(self, x: Any, t: Any) -> tuple[np.ndarray, float]:
        """``(x, t)`` as a finite vector of the first model's length and a finite float."""
        model = self.problem.first_model
        try:
            xv = np.asarray(x, dtype=float)
        except (TypeError, ValueError) as exc:
            raise MeasurementError(
                f"Controller.step: the measured state must be {model.nx} numbers "
                f"{list(model.states)}, found {x!r} ({exc})."
            ) from None
        if xv.shape != (model.nx,):
            raise DimensionError(
                f"Controller.step: the measured state must have shape ({model.nx},) for the states "
                f"{list(model.states)}, found shape {xv.shape}."
            )
        if not np.isfinite(xv).all():
            bad = [f"{n}={v}" for n, v in zip(model.states, xv.tolist(), strict=True)
                   if not math.isfinite(v)]
            raise MeasurementError(
                f"Controller.step: the measured state has non-finite components ({', '.join(bad)}); "
                f"no input is computed from it. Check the sensor or estimator that produced it."
            )
        try:
            tv = float(t)
        except (TypeError, ValueError):
            raise MeasurementError(f"Controller.step: the time must be a number of seconds, "
                                   f"found {t!r}.") from None
        if not math.isfinite(tv):
            raise MeasurementError(
                f"Controller.step: the time must be a finite number of seconds, found {tv}; the "
                f"time-varying constraints are evaluated at it."
            )
        return xv, tv

    def _verify(self, res: SolveResult, x: np.ndarray, t: float) -> SolutionCheck:
        """Check a solver's answer against the OCP's rows (a claimed failure is not checked)."""
        if not res.success:
            return SolutionCheck(False, math.inf, math.inf, -1, f"status '{res.status}'")
        return check_solution(self.transcription, res.w, x, t, self.feas_tol, g=res.g,
                              objective=res.objective)

    def step(self, x: np.ndarray, t: float) -> StepResult:
        """Solve the OCP at state ``x`` and time ``t``; return the input to apply.

        Parameters
        ----------
        x : numpy.ndarray
            Measured state of the first stage's model.
        t : float
            Absolute time.

        Returns
        -------
        StepResult
            The input, verified, and how it was obtained.

        Raises
        ------
        MeasurementError, DimensionError
            ``x`` or ``t`` is non-finite or ``x`` has the wrong length.
        InitialStateError
            On the first step, ``x`` lies outside the first stage's state set.
        InfeasibleError, SolverError, InputLimitError
            No answer in the chain is usable (see the module docstring); nothing is applied.
        """
        t_wall = time.perf_counter()
        x, t = self._measurement(x, t)
        w_prev = self._w
        first = w_prev is None
        prev_phase = self._w_phase
        self._phase = self.phase_at(t)
        n_ph = len(self.transcriptions)
        # the previous solution carries over as a warm start to the next phase only
        follows = n_ph == 1 or self._phase == (prev_phase + 1) % n_ph
        lam0 = self._lam if prev_phase == self._phase else None
        if first:
            self.problem.check_initial_state(x, t)
            w0 = None
        elif self.backend.self_warm_start or not follows:
            w0 = None  # the back end warm-starts from its own previous solve
        else:
            w0 = w_prev[self._shift_idx[prev_phase]]  # type: ignore[index]
        rejected: list[str] = []
        solve_time, iters = 0.0, 0
        outcome = ""
        # the previous multipliers are passed unshifted: measured on robot / robot_full /
        # robot_tube_first (40 steps, IPOPT), shifting them node by node like the primal gave
        # 555 / 953 / 461 iterations in all against 507 / 969 / 420 unshifted, and none 636 / 1152 / 661
        attempts = [("solved", lambda: self.backend.solve(x, t, w0, lam0))]
        if not first:
            attempts.append(("solved after a cold retry",
                             lambda: self.backend.solve(x, t, None, None)))
        attempts.append(("fallback solver", lambda: self.backend.fallback_solve(x, t)))
        res: SolveResult | None = None
        kinds: list[tuple[str, str]] = []
        for label, attempt in attempts:
            r = attempt()
            if r is None:
                continue
            solve_time += r.solve_time_s
            iters += max(r.iterations, 0)
            chk = self._verify(r, x, t)
            if chk.ok:
                res, outcome, check = r, label, chk
                break
            kinds.append((r.status, r.kind))
            rejected.append(f"{r.status}: {chk.reason}" if r.success else r.status)
        if res is not None:
            w, objective = res.w, res.objective
            status = res.status
        else:
            cand_reason = "no previous solution to shift (first step)"
            if not first and self._t_prev is not None:
                try:
                    cand = shifted_candidate(self.transcriptions[prev_phase],
                                             w_prev,  # type: ignore[arg-type]
                                             self._t_prev, x_meas=x, tr_next=self.transcription)
                    check = check_solution(self.transcription, cand.w, x, t, self.feas_tol)
                    if not check.ok and cand.failures:
                        check = SolutionCheck(False, check.max_violation, check.max_scaled,
                                              check.worst_row, check.reason + " (its construction: "
                                              + "; ".join(cand.failures) + ")")
                except (ValueError, ArithmeticError, RuntimeError) as exc:
                    check = SolutionCheck(False, math.inf, math.inf, -1,
                                          f"its construction failed ({type(exc).__name__}: {exc})")
                if check.ok:
                    w, outcome = cand.w, "shifted candidate"
                    objective = self.transcription.objective_at(w, x, t)
                    status = "fallback: shifted candidate (Prop. 3.2)"
                else:
                    cand_reason = f"the shifted candidate of Prop. 3.2 is not feasible: {check.reason}"
            if not outcome:
                raise self._failure(x, t, rejected, kinds, cand_reason)
        u = w[self._u_idxs[self._phase]]
        if self._K is not None:
            u = u + self._K @ (x - w[self._x_idxs[self._phase]])
        self._check_input(u, x, t)
        self._w, self._t_prev, self._w_phase = w, t, self._phase
        self._lam = res.lam_g if res is not None else None
        if outcome in ("solved after a cold retry", "fallback solver"):
            status += f" ({outcome.removeprefix('solved ')})"
        if rejected:
            status += " [rejected: " + "; ".join(rejected) + "]"
        return StepResult(
            u=u, status=status, success=res is not None, fallback=outcome == "shifted candidate",
            solve_time_s=solve_time, wall_time_s=time.perf_counter() - t_wall,
            iterations=iters, objective=objective, w=w, outcome=outcome, rejected=rejected,
            max_violation=check.max_violation, slack=self.transcription.slack(w),
        )

    def _check_input(self, u: np.ndarray, x: np.ndarray, t: float) -> None:
        """Raise :class:`InputLimitError` unless ``u`` is finite and inside the plant's U."""
        H, h, tol = self._U_rows
        viol = float(np.max(H @ u - h, initial=0.0))
        if viol <= tol:  # NaN compares False: refused below
            return
        stage = self.problem.stages[0]
        viol = viol if np.all(np.isfinite(u)) else math.inf
        names = stage.model.inputs
        why = ("the tube's ancillary law u = v + K (x - z) left U: the measured state is outside "
               "the tube around the nominal one, e.g. a disturbance larger than the scheme's D"
               if self._K is not None else "the verified solution's first input is outside U")
        raise InputLimitError(
            f"at t={t:g} s from x={np.round(x, 6).tolist()} the input "
            f"{dict(zip(names, np.round(u, 6).tolist(), strict=True))} lies outside the input set "
            f"of stage 1 ('{stage.name}') by {viol:.3g}: {why}. Nothing was applied."
        )

    def _failure(self, x: np.ndarray, t: float, rejected: list[str],
                 kinds: list[tuple[str, str]], cand_reason: str) -> Exception:
        """The error of a step with no usable answer: infeasibility only if phase 1 confirms it."""
        first = self._w is None
        where = f"{'the first ' if first else 'the '}OCP at t={t:g} s from x={np.round(x, 6).tolist()}"
        tried = "; ".join(rejected) if rejected else "no solver answered"
        try:
            lines, decided = elastic_problem(self.transcription_at(t)).solve(x, t, self.feas_tol)
        except RuntimeError as exc:  # CasADi failed to evaluate: non-finite data
            lines, decided = [], False
            tried += f"; the elastic phase-1 solve failed ({exc})"
        if lines and decided:
            return InfeasibleError(
                f"{where} is infeasible: every solver answer was rejected ({tried}) and {cand_reason}. "
                f"Constraints that cannot hold together (elastic phase-1 solve):\n"
                + "\n".join(lines)
                + "\nRelax these bounds, move the initial state, or lengthen the horizon."
            )
        hints = []
        for _, kind in kinds:
            if kind in ("iteration-limit", "time-limit"):
                h = self.backend.limit_hint(kind)
                hints.append(f"the solver stopped at its {kind.replace('-', ' ')}"
                             + (f": {h}" if h else "; raise it"))
        if not hints:
            hints.append("try another solver or back end (--backend), or tighten the scaling of "
                          "the problem")
        S = self.problem.stages[0].state_set.at(t)
        outside = S.violation(x)
        if outside > self.feas_tol:
            hints.insert(0, f"note that the measured state lies outside the state set of stage 1 "
                            f"by {outside:.3g}")
        feasible = ("an elastic phase-1 solve found a point that relaxes no constraint, so the OCP "
                    "is feasible" if decided else
                    "the elastic phase-1 solve did not converge either, so feasibility is undecided")
        return SolverError(
            f"{where} could not be solved: every solver answer was rejected ({tried}) and "
            f"{cand_reason}; {feasible}. " + "; ".join(dict.fromkeys(hints)) + "."
        )
