"""Closed-loop simulation and its :class:`Result` (trajectories, solve times, violations)."""

from __future__ import annotations

import signal
import threading
from collections.abc import Callable, Iterator
from contextlib import contextmanager
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from mgmpc.config import LIMITS_DOC, MAX_SIMULATION_STEPS
from mgmpc.controller import OUTCOMES, Controller, StepResult
from mgmpc.errors import ConfigError, ControlStepError, DimensionError, ModelError
from mgmpc.model import Model
from mgmpc.sets import TimeVaryingSet
from mgmpc.transcription import row_name

__all__ = ["simulate", "Result", "Target", "Interrupted", "deferred_interrupt"]


@dataclass(frozen=True)
class Target:
    """A target region: ``|x[k] - value| <= tol`` for the named components."""

    values: dict[str, float]
    tol: float = 0.05

    def reached(self, names: tuple[str, ...], x: np.ndarray) -> bool:
        """Whether ``x`` (ordered as ``names``) lies in the target region."""
        return all(abs(x[names.index(k)] - v) <= self.tol for k, v in self.values.items())


def _row_violations(S: TimeVaryingSet, X: np.ndarray, times: np.ndarray) -> np.ndarray:
    """Violation of every stacked row of ``S`` by the columns of ``X`` at ``times``, ``(T, M)``.

    Rows inactive at a time have ``+inf`` bounds and so violation 0.
    """
    H_all, _, _ = S.stacked()
    with np.errstate(invalid="ignore"):
        return np.nan_to_num(np.maximum(X.T @ H_all.T - S.rhs(times), 0.0), nan=0.0)


@dataclass
class Result:
    """A closed-loop run."""

    controller: Controller
    time: np.ndarray  # (T+1,)
    states: np.ndarray  # (nx, T+1)
    inputs: np.ndarray  # (nu, T)
    steps: list[dict[str, Any]]
    predictions: list[list[tuple[np.ndarray, np.ndarray]]] = field(default_factory=list)
    target: Target | None = None
    failure: dict[str, Any] | None = None  # set when the run stopped on an infeasible OCP
    interrupted: bool = False  # the run was stopped by KeyboardInterrupt (Ctrl-C)
    disturbances: np.ndarray | None = None  # (T, nx): the disturbance added at every step
    plant_name: str | None = None  # the plant model's name (the first stage's model by default)

    # ---------------------------------------------------------------- summary figures
    @property
    def state_names(self) -> tuple[str, ...]:
        """Names of the plant states (the first stage's model)."""
        return self.controller.problem.first_model.states

    @property
    def input_names(self) -> tuple[str, ...]:
        """Names of the plant inputs."""
        return self.controller.problem.first_model.inputs

    def steps_to_target(self) -> int | None:
        """First step index at which the state is in the target region (None if never)."""
        if self.target is None:
            return None
        for k in range(self.states.shape[1]):
            if self.target.reached(self.state_names, self.states[:, k]):
                return k
        return None

    def constraint_violations(self) -> dict[str, float]:
        """Largest violation per constraint of stage 1 (states incl. windows, inputs) on the loop."""
        stage = self.controller.problem.stages[0]
        out: dict[str, float] = {}
        S = stage.state_set
        H_all, h_all, owner = S.stacked()
        v = _row_violations(S, self.states, self.time)
        for r in range(H_all.shape[0]):
            nm = row_name(H_all[r], h_all[r], self.state_names)
            if owner[r] >= 0:
                win = S.windows[owner[r]]
                nm += f" for {win.t_start:g} s <= t <= {win.t_end:g} s"
            if np.isfinite(h_all[r]):
                out[nm] = max(out.get(nm, 0.0), float(v[:, r].max(initial=0.0)))
        U = stage.input_set
        gu = self.inputs.T @ U.H.T - U.h
        for r in range(U.H.shape[0]):
            if np.isfinite(U.h[r]):
                nm = row_name(U.H[r], U.h[r], self.input_names)
                out[nm] = max(out.get(nm, 0.0), float(np.maximum(gu[:, r], 0).max(initial=0.0)))
        return out

    def prediction_violations(self) -> dict[int, float]:
        """Per stage: the largest violation of its (possibly tightened) state and input sets, and
        of the terminal set on the last node of a leaf, over all recorded predictions."""
        worst: dict[int, float] = {}
        for k, pred in enumerate(self.predictions):
            t = float(self.time[k])
            graph = self.controller.graph_at(t)  # the OCP of t's phase (aligned multi-rate chains)
            for seg, (X, U) in zip(graph.segments, pred, strict=True):
                vx = _row_violations(seg.state_set, X, t + seg.node_times())
                vu = np.maximum(U.T @ seg.input_set.H.T - seg.input_set.h, 0.0) if U.size else 0.0
                vt = seg.terminal_set.violation(X[:, -1]) if seg.terminal_set is not None else 0.0
                for nb in seg.terminal_norms:  # terminal balls (second-order cones)
                    arg = X[list(nb.index), -1] - nb.centre
                    vt = max(vt, float(np.linalg.norm(arg)) - nb.radius)
                m = float(max(np.max(vx, initial=0.0), np.max(vu, initial=0.0), vt))
                worst[seg.stage] = max(worst.get(seg.stage, 0.0), m)
        return worst

    def closed_loop_cost(self) -> float:
        """Sum of the first stage's stage cost along the closed loop."""
        c = self.controller.problem.stages[0].cost
        return float(sum(c.stage(self.states[:, k], self.inputs[:, k])
                         for k in range(self.inputs.shape[1])))

    def realised_disturbances(self) -> np.ndarray:
        """The disturbance added to the plant successor at every step, ``(T, nx)`` (zeros if none)."""
        if self.disturbances is None:
            return np.zeros((self.inputs.shape[1], self.states.shape[0]))
        return self.disturbances

    def solve_times(self) -> np.ndarray:
        """Solver time of every step (s)."""
        return np.array([s["solve_time_s"] for s in self.steps])

    def summary(self) -> dict[str, Any]:
        """The figures of the summary table."""
        st = self.solve_times()
        statuses: dict[str, int] = {}
        for s in self.steps:
            statuses[s["status"]] = statuses.get(s["status"], 0) + 1
        viol = self.constraint_violations()
        return {
            "steps": len(self.steps),
            "steps_to_target": self.steps_to_target(),
            "target_reached": self.steps_to_target() is not None,
            "largest_violation": viol,
            "max_violation": max(viol.values(), default=0.0),
            "prediction_violation_per_stage": {
                str(k + 1): v for k, v in self.prediction_violations().items()},
            "closed_loop_cost": self.closed_loop_cost(),
            "solve_time_median_s": float(np.median(st)) if st.size else float("nan"),
            "solve_time_p95_s": float(np.percentile(st, 95)) if st.size else float("nan"),
            "statuses": statuses,
            "outcomes": {o: n for o in OUTCOMES
                         if (n := sum(1 for s in self.steps if s.get("outcome") == o))},
            "rejected_answers": sum(len(s.get("rejected", ())) for s in self.steps),
            "fallbacks": sum(1 for s in self.steps if s["fallback"]),
            "failure": self.failure,
            "interrupted": self.interrupted,
        }

    def to_json(self) -> dict[str, Any]:
        """JSON-ready dictionary (see docs/cli.md for the fields)."""
        preds = []
        for k, pred in enumerate(self.predictions):
            t = float(self.time[k])
            graph = self.controller.graph_at(t)  # the OCP of t's phase (aligned multi-rate chains)
            stages = []
            for seg, (X, U) in zip(graph.segments, pred, strict=True):
                stages.append({
                    "stage": seg.stage + 1, "label": seg.label, "model": seg.model.name,
                    "time": (t + seg.node_times()).tolist(),
                    "states": {n: X[i].tolist() for i, n in enumerate(seg.model.states)},
                    "inputs": {n: U[i].tolist() for i, n in enumerate(seg.model.inputs)},
                })
            preds.append({"t": t, "stages": stages})
        return {
            "problem": self.controller.problem.name,
            "interrupted": self.interrupted,
            "time": self.time.tolist(),
            "states": {n: self.states[i].tolist() for i, n in enumerate(self.state_names)},
            "inputs": {n: self.inputs[i].tolist() for i, n in enumerate(self.input_names)},
            "plant": self.plant_name,
            "disturbances": {n: self.realised_disturbances()[:, i].tolist()
                             for i, n in enumerate(self.state_names)},
            "steps": self.steps,
            "predictions": preds,
            "summary": self.summary(),
        }


class Interrupted(KeyboardInterrupt):
    """Ctrl-C during :func:`simulate` (with ``on_interrupt="raise"``): the partial run is kept.

    It is a :class:`KeyboardInterrupt`, so a script still stops; ``exc.result`` holds the steps
    done so far (``result.interrupted`` is True).

    Parameters
    ----------
    result : Result
        The partial run.
    """

    def __init__(self, result: Result) -> None:
        super().__init__(f"closed loop interrupted after {len(result.steps)} step(s)")
        self.result = result


@contextmanager
def deferred_interrupt() -> Iterator[Callable[[], bool]]:
    """Ctrl-C that a loop checks between its steps: the first SIGINT sets a flag, read by the
    yielded ``requested()`` (a solver that handles signals itself then cannot swallow it); a
    second SIGINT raises KeyboardInterrupt at once. Active only in the main thread while Python's
    default handler is installed (so nested uses and custom handlers are left alone); otherwise
    ``requested()`` is always False and Ctrl-C behaves as usual."""
    flag = {"n": 0}
    if (threading.current_thread() is not threading.main_thread()
            or signal.getsignal(signal.SIGINT) is not signal.default_int_handler):
        yield lambda: False
        return

    def handler(signum: int, frame: Any) -> None:
        flag["n"] += 1
        if flag["n"] > 1:
            raise KeyboardInterrupt

    signal.signal(signal.SIGINT, handler)
    try:
        yield lambda: flag["n"] > 0
    finally:
        signal.signal(signal.SIGINT, signal.default_int_handler)


def _finite_vector(value: Any, names: tuple[str, ...], what: str, fix: str) -> np.ndarray:
    """``value`` as a finite vector over ``names``; ``what`` names it in the messages."""
    try:
        x = np.asarray(value, dtype=float)
    except (TypeError, ValueError):
        raise DimensionError(f"simulate: {what} must be a vector of {len(names)} numbers "
                             f"{list(names)}, found {value!r}.") from None
    if x.shape != (len(names),):
        raise DimensionError(f"simulate: {what} must have shape ({len(names)},) (the states "
                             f"{list(names)}), but found shape {x.shape}.")
    if not np.all(np.isfinite(x)):
        bad = [names[i] for i in np.flatnonzero(~np.isfinite(x))]
        raise ConfigError(f"simulate: {what} must be finite, found {x.tolist()} (not finite: "
                          f"{bad}); {fix}.")
    return x


def _check_initial(controller: Controller, x0: Any, t0: Any) -> tuple[np.ndarray, float]:
    """``x0`` as a finite vector of the plant's dimension and ``t0`` as a finite time."""
    x = _finite_vector(x0, controller.problem.first_model.states, "x0",
                       "give the measured state as numbers")
    if isinstance(t0, bool) or not isinstance(t0, (int, float, np.integer, np.floating)) \
            or not np.isfinite(t0):
        raise ConfigError(f"simulate: t0 must be a finite number of seconds, found {t0!r}.")
    return x, float(t0)


def _check_plant(controller: Controller, plant: Any) -> Model:
    """The plant model: the first stage's model, or another one with the same names and ``dt``."""
    model = controller.problem.first_model
    if plant is None:
        return model
    if not isinstance(plant, Model):
        raise ModelError(f"simulate: plant must be a mgmpc Model, found {type(plant).__name__}; "
                         f"build one with mgmpc.model.Model or a model plugin.")
    for what in ("states", "inputs"):
        mine, theirs = getattr(model, what), getattr(plant, what)
        if tuple(mine) != tuple(theirs):
            raise ModelError(f"simulate: plant '{plant.name}' has the {what} {list(theirs)}, the "
                             f"controller's first stage model '{model.name}' has {list(mine)}; "
                             f"the plant must have the same {what} in the same order.")
    if not np.isclose(plant.dt, model.dt, rtol=1e-12, atol=0.0):
        raise ModelError(f"simulate: plant '{plant.name}' has dt = {plant.dt:g} s, the "
                         f"controller's first stage model '{model.name}' has dt = {model.dt:g} s; "
                         f"give the plant the controller's sampling time.")
    return plant


def _disturbance_function(disturbance: Any, nx: int, steps: int) -> Callable[[int, np.ndarray], Any] | None:
    """``disturbance`` as ``d(k, x)``: an array ``(>= steps, nx)``, a sampler (reset here), a callable."""
    from mgmpc.disturbances import SequenceDisturbance

    if disturbance is None:
        return None
    if isinstance(disturbance, (np.ndarray, list, tuple)):
        disturbance = SequenceDisturbance(disturbance)
    if isinstance(disturbance, SequenceDisturbance) and (
            disturbance.values.shape[0] < steps or disturbance.nx != nx):
        raise DimensionError(f"simulate: the disturbance sequence must have shape (>= {steps}, {nx}) "
                             f"(one row per step, one column per state), found shape "
                             f"{disturbance.values.shape}.")
    if not callable(disturbance):
        raise ConfigError(f"simulate: disturbance must be an array (steps, nx), a sampler from "
                          f"mgmpc.disturbances or a function d(k, x), found "
                          f"{type(disturbance).__name__}.")
    reset = getattr(disturbance, "reset", None)
    if callable(reset):
        reset()  # the same sampler gives the same sequence on every run
    return disturbance


def simulate(
    controller: Controller,
    x0: np.ndarray,
    steps: int,
    *,
    t0: float = 0.0,
    target: Target | None = None,
    disturbance: Any = None,
    plant: Model | None = None,
    record_predictions: bool = True,
    on_step: Callable[[int, StepResult], None] | None = None,
    on_infeasible: str = "raise",
    on_interrupt: str = "raise",
) -> Result:
    """Run the closed loop on a plant: the first stage's model unless ``plant`` is given, with a
    ``disturbance`` added to its successor at every step.

    Parameters
    ----------
    controller : Controller
        Built once; reset here.
    x0 : numpy.ndarray
        Initial plant state.
    steps : int
        Number of MPC steps (>= 1).
    t0 : float
        Absolute time of the first step.
    target : Target, optional
        For :meth:`Result.steps_to_target`.
    disturbance : array_like, sampler or callable, optional
        Added to the plant successor at step ``k``: an array of shape ``(>= steps, nx)`` (row
        ``k``), a seeded sampler of :mod:`mgmpc.disturbances` (restarted from its seed here), or a
        function ``d(k, x)``. Every value must be a finite vector of length ``nx``; the realised
        values are in :attr:`Result.disturbances`.
    plant : Model, optional
        The plant model when it differs from the controller's first stage model (other
        parameters, a nonlinear plant under a linear controller); same states, inputs and ``dt``.
    record_predictions : bool
        Keep every open-loop prediction (needed for JSON and figures).
    on_step : callable, optional
        Called after every step (progress bars).
    on_infeasible : {"raise", "stop"}
        What to do when a step after the first yields no input the controller stands behind (a
        :class:`~mgmpc.errors.ControlStepError`: infeasible OCP, failed solvers, an input outside
        U): raise it, or stop and return the steps done so far with :attr:`Result.failure` set
        (its ``error`` names the kind). A failed *first* step always raises.
    on_interrupt : {"raise", "stop"}
        What Ctrl-C (KeyboardInterrupt) does: raise :class:`Interrupted` (a KeyboardInterrupt
        carrying the partial :class:`Result`), or stop and return the partial result. Either way
        the result has :attr:`Result.interrupted` set and holds every completed step.

    Returns
    -------
    Result

    Raises
    ------
    ConfigError
        Bad ``steps`` (beyond :data:`~mgmpc.config.MAX_SIMULATION_STEPS` too), ``t0``, mode
        names, a non-finite ``x0`` or disturbance value, an unusable ``disturbance``.
    DimensionError
        ``x0``, a disturbance value or the disturbance sequence of the wrong shape.
    ModelError
        A ``plant`` whose states, inputs or ``dt`` differ from the controller's model, or whose
        successor is not finite.
    """
    if isinstance(steps, bool) or not isinstance(steps, (int, np.integer)) or steps < 1:
        raise ConfigError(f"simulate: steps must be an integer >= 1, found {steps!r}.")
    if steps > MAX_SIMULATION_STEPS:
        raise ConfigError(f"simulate: {steps} steps exceed the limit of {MAX_SIMULATION_STEPS} "
                          f"closed-loop steps (MAX_SIMULATION_STEPS, {LIMITS_DOC}); run fewer.")
    for name, value in (("on_infeasible", on_infeasible), ("on_interrupt", on_interrupt)):
        if value not in ("raise", "stop"):
            raise ConfigError(f"simulate: {name} must be 'raise' or 'stop', found {value!r}.")
    x0, t0 = _check_initial(controller, x0, t0)
    plant = _check_plant(controller, plant)
    d_of = _disturbance_function(disturbance, plant.nx, steps)
    dt = plant.dt
    X = np.zeros((plant.nx, steps + 1))
    U = np.zeros((plant.nu, steps))
    D = np.zeros((steps, plant.nx))
    X[:, 0] = x0
    records: list[dict[str, Any]] = []
    preds: list[list[tuple[np.ndarray, np.ndarray]]] = []
    controller.reset()
    failure: dict[str, Any] | None = None
    interrupted = False
    done = 0  # completed steps: X[:, :done + 1], U[:, :done], records, preds
    try:
        with deferred_interrupt() as requested:
            for k in range(steps):
                t = t0 + k * dt
                try:
                    r = controller.step(X[:, k], t)
                except ControlStepError as exc:
                    if k == 0 or on_infeasible == "raise":
                        raise
                    failure = {"k": k, "t": t, "x": X[:, k].tolist(), "message": str(exc),
                               "error": type(exc).__name__}
                    break
                xn = np.asarray(plant.f(X[:, k], r.u), dtype=float)
                d = (np.zeros(plant.nx) if d_of is None
                     else _finite_vector(d_of(k, X[:, k].copy()), plant.states, f"the disturbance at step {k}",
                                       "check the sampler or sequence"))
                xn = xn + d
                if not np.all(np.isfinite(xn)):
                    raise ModelError(f"simulate: the plant '{plant.name}' successor at step {k} "
                                     f"(t = {t:g} s) is not finite: {xn.tolist()}; check the "
                                     f"plant model and the disturbance.")
                pred = controller.transcription.unpack(r.w) if record_predictions else None
                # the step is committed only once everything about it is known
                U[:, k] = r.u
                X[:, k + 1] = xn
                D[k] = d
                records.append({
                    "k": k, "t": t, "status": r.status, "success": r.success, "fallback": r.fallback,
                    "outcome": r.outcome, "rejected": r.rejected, "max_violation": r.max_violation,
                    "solve_time_s": r.solve_time_s, "wall_time_s": r.wall_time_s,
                    "iterations": r.iterations, "objective": r.objective,
                    **({"slack_max": float(r.slack.max()), "slack_sum": float(r.slack.sum())}
                       if r.slack.size else {}),
                })
                if pred is not None:
                    preds.append(pred)
                done = k + 1
                if on_step is not None:
                    on_step(k, r)
                if requested():  # Ctrl-C arrived during this step
                    raise KeyboardInterrupt
    except KeyboardInterrupt:
        interrupted = True
    # a KeyboardInterrupt between the appends above leaves at most one extra entry
    del records[done:], preds[done:]
    X, U = X[:, : done + 1], U[:, :done]
    result = Result(controller, t0 + dt * np.arange(X.shape[1]), X, U, records, preds, target,
                    failure, interrupted, D[:done], plant.name)
    if interrupted and on_interrupt == "raise":
        raise Interrupted(result)
    return result
