"""A hypothesis state machine for closed loops: one rule per MPC step, feasibility as invariants.

>>> from hypothesis import settings
>>> from hypothesis.stateful import run_state_machine_as_test
>>> from mgmpc.build import load
>>> Machine = closed_loop_machine(load("examples/robot.toml"))             # doctest: +SKIP
>>> run_state_machine_as_test(Machine, settings=settings(max_examples=5))  # doctest: +SKIP

Rules and invariants:

* ``step`` applies the controller at the plant's state and time, then moves the plant on with a
  disturbance drawn from ``D`` (zero when no ``D`` is given). An OCP that cannot be solved raises
  :class:`~mgmpc.errors.InfeasibleError`, which hypothesis shrinks to the shortest disturbance
  sequence that causes it.
* ``plant_in_state_set``: the plant state lies in stage 1's state set at its time (obstacles too).
* ``shifted_candidate_feasible`` (nominal plants only): the candidate of the proof of
  Proposition 3.2, built from the last solution, is feasible for the OCP the controller solves next;
  a violation raises :class:`~mgmpc.errors.CheckError` naming the failing step of the proof.
"""

from __future__ import annotations

from typing import Any

import numpy as np
from hypothesis import strategies as st
from hypothesis.stateful import RuleBasedStateMachine, initialize, invariant, precondition, rule

from mgmpc.errors import CheckError, ConfigError
from mgmpc.proofs.strategies import points_in
from mgmpc.sets import Polytope
from mgmpc.shift import shifted_candidate
from mgmpc.tolerances import TOLERANCES

__all__ = ["closed_loop_machine"]


def closed_loop_machine(built: Any, *, disturbance: Polytope | None = None, max_steps: int = 40,
                        check_candidate: bool | None = None,
                        tol: float = TOLERANCES.feasibility,
                        backend: str | None = None) -> type[RuleBasedStateMachine]:
    """A :class:`~hypothesis.stateful.RuleBasedStateMachine` class for ``built``'s closed loop.

    Parameters
    ----------
    built : BuiltProblem
        What :func:`mgmpc.build.load` returned (initial state, time and back end are taken from it).
    disturbance : Polytope, optional
        Set ``D`` of additive plant disturbances on stage 1's states; ``None``: a nominal plant.
    max_steps : int
        The machine stops stepping after this many MPC steps.
    check_candidate : bool, optional
        Check the shifted candidate of Prop. 3.2 after every step; default: only for a nominal
        plant (the proof assumes no model-plant mismatch).
    tol : float
        Feasibility tolerance.
    backend : str, optional
        Another back end than the file's.

    Returns
    -------
    type
        Use it with :func:`hypothesis.stateful.run_state_machine_as_test` or as ``Machine.TestCase``.
    """
    problem = built.problem
    model = problem.first_model
    if disturbance is not None and disturbance.dim != model.nx:
        raise ConfigError(f"closed_loop_machine: disturbance set has dimension {disturbance.dim}, "
                          f"expected {model.nx} (the states {list(model.states)}).")
    if max_steps < 1:
        raise ConfigError(f"closed_loop_machine: max_steps must be >= 1, found {max_steps}.")
    nominal = disturbance is None
    check = nominal if check_candidate is None else bool(check_candidate)
    dist = st.just(np.zeros(model.nx)) if nominal else points_in(disturbance)
    ctrl = built.controller(backend)
    t0 = float(built.spec.simulation.t0)
    S = problem.stages[0].state_set

    class ClosedLoop(RuleBasedStateMachine):
        """Closed loop of one problem file."""

        @initialize()
        def start(self) -> None:
            ctrl.reset()
            self.x = np.asarray(built.x0, float).copy()
            self.t, self.k = t0, 0
            self.last: tuple[np.ndarray, float] | None = None

        @precondition(lambda self: self.k < max_steps)
        @rule(d=dist)
        def step(self, d: np.ndarray) -> None:
            r = ctrl.step(self.x, self.t)
            self.last = (r.w, self.t)
            self.x = model.f(self.x, r.u) + d
            self.t += problem.dt
            self.k += 1

        @precondition(lambda self: self.k >= max_steps)
        @rule()
        def finished(self) -> None:
            """Nothing left to do once ``max_steps`` steps are done (keeps the machine live)."""

        @invariant()
        def plant_in_state_set(self) -> None:
            if not hasattr(self, "x"):
                return
            v = S.violation(self.x, self.t)
            if v > tol:
                raise CheckError(
                    f"after {self.k} steps the plant state {np.round(self.x, 6).tolist()} violates "
                    f"stage 1's state set at t={self.t:g} s by {v:.3g}",
                    {"x": self.x.tolist(), "t": self.t, "k": self.k},
                )

        @invariant()
        def shifted_candidate_feasible(self) -> None:
            if not check or getattr(self, "last", None) is None:
                return
            w, t = self.last  # type: ignore[misc]
            tr = ctrl.transcription_at(self.t)  # the phase of the next OCP (multi-rate chains)
            cand = shifted_candidate(ctrl.transcription_at(t), w, t, tol=tol, tr_next=tr)
            viol = tr.violation(cand.w, self.x, self.t)
            if viol.max(initial=0.0) > tol:
                r = int(viol.argmax())
                raise CheckError(
                    f"Proposition 3.2: the shifted candidate from t={t:g} s is not feasible at "
                    f"t={self.t:g} s: {tr.label(r, self.t)} violated by {viol[r]:.3g}"
                    + (f"; failing step: {cand.failures[0]}" if cand.failures else ""),
                    {"x": self.x.tolist(), "t": self.t, "k": self.k, "violation": float(viol[r]),
                     "failures": list(cand.failures)},
                )

    ClosedLoop.__name__ = ClosedLoop.__qualname__ = f"ClosedLoop_{problem.name}"
    return ClosedLoop
