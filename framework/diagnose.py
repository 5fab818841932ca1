"""Infeasibility diagnosis of a transcribed OCP: the elastic (phase-1) problem.

Dynamics, links and the initial condition are kept exact, every inequality gets a slack, and the
sum of slacks is minimised (IPOPT). The rows with positive slack are the ones that cannot all hold;
each is named by stage, step, time and constraint (:meth:`mgmpc.transcription.Transcription.label`).

Diagnosis is a property of the transcription, not of the receding-horizon loop: the NLP is built
once per transcription, on first use, and cached (:func:`elastic_problem`), so the controller and
the checker share it whatever the back end is.
"""

from __future__ import annotations

import casadi as ca
import numpy as np

from mgmpc.interrupts import interrupt_guard
from mgmpc.tolerances import TOLERANCES
from mgmpc.transcription import Transcription

__all__ = ["ElasticProblem", "elastic_problem", "diagnose", "NO_RELAXATION"]

#: The diagnosis text when no inequality needs relaxing.
NO_RELAXATION = ("  (no inequality needs relaxing: the solver failed numerically rather than on "
                 "infeasibility)")


class ElasticProblem:
    """The phase-1 NLP of one transcription: equalities hard, inequalities with slacks.

    Parameters
    ----------
    tr : Transcription
        The OCP.
    """

    def __init__(self, tr: Transcription) -> None:
        self.tr = tr
        self.eq = np.flatnonzero(tr.lbg == tr.ubg)
        self.ineq = np.flatnonzero(tr.lbg != tr.ubg)
        s = ca.SX.sym("s", self.ineq.size)
        g = ca.vertcat(tr.g[self.eq.tolist()], tr.g[self.ineq.tolist()] - s)
        nlp = {"x": ca.vertcat(tr.w, s), "p": tr.p, "f": ca.sum1(s), "g": g}
        self.solver = ca.nlpsol("mgmpc_elastic", "ipopt", nlp,
                                {"ipopt.print_level": 0, "ipopt.sb": "yes", "print_time": False})

    def solve(self, x: np.ndarray, t: float, feas_tol: float = TOLERANCES.feasibility,
              top: int = 8) -> tuple[list[str], bool]:
        """The elastic solve: ``(lines naming the rows that need relaxing, decided)``.

        ``decided`` is False when the phase-1 solve itself did not converge, so that neither
        feasibility nor infeasibility is confirmed.

        Parameters
        ----------
        x : numpy.ndarray
            The initial state (the OCP's parameter).
        t : float
            Absolute time (the time-varying bounds are evaluated at it).
        feas_tol : float
            Slack (relative to the row's bound, at least 1) above which a row needs relaxing.
        top : int
            At most this many rows are named, largest slack first.
        """
        tr, eq, ineq = self.tr, self.eq, self.ineq
        lbg, ubg = tr.bounds(t)
        w0 = tr.initial_guess(x)
        with interrupt_guard():
            sol = self.solver(x0=np.concatenate([w0, np.zeros(ineq.size)]), p=x,
                              lbx=np.concatenate([np.full(tr.nw, -np.inf), np.zeros(ineq.size)]),
                              lbg=np.concatenate([lbg[eq], np.full(ineq.size, -np.inf)]),
                              ubg=np.concatenate([ubg[eq], ubg[ineq]]))
        decided = bool(self.solver.stats().get("success", False))
        slack = np.asarray(sol["x"], float).reshape(-1)[tr.nw:]
        if not np.all(np.isfinite(slack)):
            return [], False
        order = np.argsort(-slack)[:top]
        scale = np.maximum(1.0, np.abs(np.where(np.isfinite(ubg[ineq]), ubg[ineq], 0.0)))
        lines = [f"  {tr.label(int(ineq[k]), t, ubg)}  (needs relaxing by {slack[k]:.3g})"
                 for k in order if slack[k] > feas_tol * scale[k]]
        return lines, decided


def elastic_problem(tr: Transcription) -> ElasticProblem:
    """The phase-1 NLP of ``tr``, built on first use and cached for as long as ``tr`` lives.

    Parameters
    ----------
    tr : Transcription
        The OCP.
    """
    cache = tr.derived()
    hit = cache.get("elastic_problem")
    if hit is None:
        hit = cache["elastic_problem"] = ElasticProblem(tr)
    return hit


def diagnose(tr: Transcription, x: np.ndarray, t: float, feas_tol: float = TOLERANCES.feasibility,
             top: int = 8) -> str:
    """The constraints of ``tr`` that conflict at state ``x`` and time ``t``, worst first: the
    lines of :meth:`ElasticProblem.solve` (same parameters, and the transcription ``tr``)."""
    lines, _ = elastic_problem(tr).solve(x, t, feas_tol, top)
    return "\n".join(lines) if lines else NO_RELAXATION
