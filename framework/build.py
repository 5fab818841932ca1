"""From a :class:`~mgmpc.config.ProblemSpec` to plugin objects and a :class:`~mgmpc.problem.Problem`."""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass, replace
from pathlib import Path
from typing import Any

import numpy as np
from pydantic import BaseModel, ValidationError

from mgmpc.backend import Backend, parse_backend
from mgmpc.backend_options import check_solver_name
from mgmpc.config import (
    LIMITS_DOC,
    MAX_DISTURBANCE,
    MAX_PREDICTION_NODES,
    MAX_SCENARIOS,
    ConstraintsSpec,
    CostSpec,
    NormCostSpec,
    NormSpec,
    PluginRef,
    ProblemSpec,
    RowSpec,
    TerminalSpec,
    load_problem_file,
    validation_error_to_config_error,
)
from mgmpc.controller import Controller
from mgmpc.cost import NormBound, NormCost, QuadraticCost, ReferenceTable, SoftPenalty
from mgmpc.errors import ConfigError, MgmpcError, PluginError, SchemeError, did_you_mean
from mgmpc.graph_build import attach_terminal
from mgmpc.model import Model
from mgmpc.multirate import phase_plan
from mgmpc.problem import Problem, Stage, Transition
from mgmpc.registry import Registry, registry
from mgmpc.scheme import ComposedScheme, Scheme
from mgmpc.sets import Box, Polytope, TimeVaryingSet, TimeWindow
from mgmpc.simulation import Result, Target, simulate

__all__ = ["BuiltProblem", "build_problem", "load", "resolve_problem_path", "run_file"]


@dataclass
class BuiltProblem:
    """Everything a problem file describes, as objects.

    ``allow_unsafe`` (from :func:`load`) is the default of :meth:`controller`: whether the back end
    may accept solver options outside its allow-list.
    """

    spec: ProblemSpec
    problem: Problem
    x0: np.ndarray
    backend: type[Backend]
    backend_name: str
    backend_options: dict[str, Any]
    target: Target | None
    source: str
    allow_unsafe: bool = False

    def controller(self, backend: str | None = None, registry_: Registry = registry,
                   allow_unsafe: bool | None = None, **options: Any) -> Controller:
        """A controller on the file's back end (or another one by name).

        Parameters
        ----------
        backend : str, optional
            Another back end by registry name, optionally with a solver: ``"qp:daqp"`` (then
            ``options`` replace the file's).
        registry_ : Registry
            Where to look ``backend`` up.
        allow_unsafe : bool, optional
            Accept solver options outside the back end's allow-list (files, code loading);
            default: what :func:`load` was given.
        **options
            Options of ``backend``.

        Returns
        -------
        Controller
        """
        if backend is None:
            cls, opts = self.backend, self.backend_options
        else:
            name, solver = parse_backend(backend)
            cls, opts = registry_.get("backend", name), {**solver, **options}
        unsafe = self.allow_unsafe if allow_unsafe is None else bool(allow_unsafe)
        try:
            return Controller(self.problem, cls, opts, allow_unsafe=unsafe)
        except ConfigError as exc:
            where = "backend.options" if backend is None else f"options of back end '{backend}'"
            raise ConfigError(f"{self.source}: {where}: {exc}") from None

    def with_backend(self, backend: str, registry_: Registry = registry,
                     **options: Any) -> BuiltProblem:
        """The same problem on another back end (``"qp"``, ``"qp:daqp"``), e.g. for the checker.

        Parameters
        ----------
        backend : str
            ``NAME`` or ``NAME:SOLVER``.
        registry_ : Registry
            Where to look the back end up.
        **options
            Options of that back end (replacing the file's).

        Returns
        -------
        BuiltProblem
            A copy whose ``backend``, ``backend_name`` and ``backend_options`` are replaced.

        Raises
        ------
        ConfigError
            For a solver the back end does not have, here rather than in the first controller
            built from the copy (``mgmpc check --backend qp:nosuch`` is exit 2 before any work,
            like ``mgmpc run``).
        """
        name, solver = parse_backend(backend)
        cls = registry_.get("backend", name)
        if "solver" in solver and cls.solvers:
            try:
                check_solver_name(solver["solver"], cls.solvers, who=f"back end '{name}'",
                                  allow_unsafe=self.allow_unsafe)
            except ConfigError as exc:
                raise ConfigError(f"{self.source}: options of back end '{backend}': {exc}") from None
        return replace(self, backend=cls, backend_name=name, backend_options={**solver, **options})

    def disturbance(self) -> Any:
        """The file's plant disturbance as ``d(k, x)``, or None."""
        d = self.spec.simulation.disturbance
        half = _disturbance_half_width(self.spec, self.problem.stages[0], self.source)
        if d is None or half is None:
            return None
        rng = np.random.default_rng(d.seed)
        return lambda k, x: rng.uniform(-half, half)

    def simulate(self, controller: Controller | None = None, **kw: Any) -> Result:
        """Closed loop with the file's settings."""
        c = controller or self.controller()
        sim = self.spec.simulation
        return simulate(c, self.x0, sim.steps, t0=sim.t0, target=self.target,
                        disturbance=self.disturbance(), **kw)


def _index(names: tuple[str, ...], key: str, where: str, source: str) -> int:
    if key not in names:
        raise ConfigError(
            f"{source}: {where}: unknown name '{key}'; {did_you_mean(key, names)}"
            f"expected one of {list(names)}."
        )
    return names.index(key)


def _vector(values: dict[str, float] | list[float] | None, names: tuple[str, ...], where: str,
            source: str, fill: float | None = None) -> np.ndarray:
    if values is None:
        return np.zeros(len(names))
    if isinstance(values, list):
        if len(values) != len(names):
            raise ConfigError(
                f"{source}: {where}: expected {len(names)} values {list(names)}, found {len(values)}."
            )
        return np.asarray(values, float)
    out = np.full(len(names), 0.0 if fill is None else fill)
    given = np.zeros(len(names), bool)
    for k, v in values.items():
        if not np.isfinite(v):
            raise ConfigError(f"{source}: {where}.{k}: expected a finite number, found {v}.")
        i = _index(names, k, where, source)
        out[i], given[i] = v, True
    if fill is None and not given.all():
        missing = [names[i] for i in np.flatnonzero(~given)]
        raise ConfigError(f"{source}: {where}: missing value(s) for {missing}; give every one of "
                          f"{list(names)}.")
    return out


def _box(bounds: dict[str, tuple[float, float]], names: tuple[str, ...], where: str,
         source: str) -> Box:
    lb, ub = np.full(len(names), -np.inf), np.full(len(names), np.inf)
    for k, (lo, hi) in bounds.items():
        i = _index(names, k, where, source)
        if np.isnan(lo) or np.isnan(hi):
            raise ConfigError(f"{source}: {where}.{k}: bounds must be numbers (inf for unbounded), "
                              f"found [{lo}, {hi}].")
        if lo > hi:
            raise ConfigError(f"{source}: {where}.{k}: lower bound {lo} exceeds upper bound {hi}; "
                              f"write [lower, upper].")
        lb[i], ub[i] = lo, hi
    return Box(lb, ub, name=where)


def _rows(rows: list[RowSpec], names: tuple[str, ...], where: str, source: str) -> Polytope | None:
    if not rows:
        return None
    H = np.zeros((len(rows), len(names)))
    h = np.zeros(len(rows))
    for r, row in enumerate(rows):
        for k, a in row.coeffs.items():
            H[r, _index(names, k, f"{where}[{r}].coeffs", source)] = a
        h[r] = row.le
    return Polytope(H, h, name=where)


def _set(bounds: dict[str, tuple[float, float]], rows: list[RowSpec], names: tuple[str, ...],
         where: str, source: str) -> Polytope:
    box = _box(bounds, names, where, source)
    extra = _rows(rows, names, where + "_rows", source)
    return box if extra is None else box.intersect(extra)


def _params(plugin: Any, ref: PluginRef, where: str, source: str) -> BaseModel:
    try:
        return plugin.Params.model_validate(ref.params)
    except ValidationError as exc:
        raise validation_error_to_config_error(
            exc, source, plugin.Params, prefix=tuple(where.split(".")) + ("params",)
        ) from None


def _norm_names(spec: NormSpec | NormCostSpec, m: Model, at: str, source: str
                ) -> tuple[str, tuple[int, ...], tuple[str, ...]]:
    """``(on, index, names)`` of the states or inputs a norm is taken over."""
    on, given = ("states", spec.states) if spec.states is not None else ("inputs", spec.inputs)
    pool = m.states if on == "states" else m.inputs
    return on, tuple(_index(pool, k, f"{at}.{on}", source) for k in given or []), tuple(given or [])


def _norm_values(vals: dict[str, float] | None, chosen: tuple[str, ...], at: str, source: str
                 ) -> tuple[float, ...]:
    """A centre or reference by name over the norm's names (missing names: 0)."""
    if not vals:
        return ()
    for k in vals:
        if k not in chosen:
            raise ConfigError(f"{source}: {at}: '{k}' is not one of the names {list(chosen)} "
                              f"the norm is taken over; give values for those names.")
    return tuple(float(vals.get(k, 0.0)) for k in chosen)


def _norm_bound(nb: NormSpec, m: Model, at: str, source: str) -> NormBound:
    """The :class:`NormBound` of one ``norms`` entry (constraints or terminal set)."""
    on, idx, nm = _norm_names(nb, m, at, source)
    return NormBound(on, idx, float(nb.max), nm, _norm_values(nb.center, nm, f"{at}.center", source))


def _cost(c: CostSpec, m: Model, where: str, source: str,
          cons: ConstraintsSpec | None = None, soft_windows: tuple[SoftPenalty | None, ...] = ()
          ) -> QuadraticCost:
    try:
        cost = QuadraticCost.build(
            m.nx, m.nu, c.Q, c.R, c.P,
            _vector(c.x_ref, m.states, f"{where}.x_ref", source, fill=0.0),
            _vector(c.u_ref, m.inputs, f"{where}.u_ref", source, fill=0.0),
            where=f"{source}: {where}",
        )
    except MgmpcError as exc:
        raise ConfigError(str(exc)) from None
    cwhere = where.removesuffix(".cost") + ".constraints"

    bounds = [_norm_bound(nb, m, f"{cwhere}.norms[{j}]", source)
              for j, nb in enumerate(cons.norms if cons is not None else [])]
    norm_costs = []
    for j, nc in enumerate(c.norms):
        at = f"{where}.norms[{j}]"
        on, idx, nm = _norm_names(nc, m, at, source)
        norm_costs.append(NormCost(on, idx, np.inf if nc.p == "inf" else 1.0, float(nc.weight),
                                   _norm_values(nc.ref, nm, f"{at}.ref", source)))
    table = None
    if c.x_ref_table is not None:
        at = f"{where}.x_ref_table.states"
        idx = tuple(_index(m.states, k, at, source) for k in c.x_ref_table.states)
        table = ReferenceTable(np.asarray(c.x_ref_table.t, float),
                               np.asarray(list(c.x_ref_table.states.values()), float).T, idx,
                               np.asarray(cost.x_ref, float))
    soft = cons.soft if cons is not None else None
    soft_names: tuple[str, ...] = ()
    if soft is not None and soft.states is not None:
        soft_names = tuple(m.states[_index(m.states, k, f"{cwhere}.soft.states", source)]
                           for k in soft.states)
    return replace(
        cost,
        q=None if c.q is None else _vector(c.q, m.states, f"{where}.q", source, fill=0.0),
        r=None if c.r is None else _vector(c.r, m.inputs, f"{where}.r", source, fill=0.0),
        norm_costs=tuple(norm_costs), norm_bounds=tuple(bounds),
        soft_states=None if soft is None else SoftPenalty(float(soft.weight), soft.norm),
        soft_state_names=soft_names, soft_windows=soft_windows, x_ref_t=table)


def _check_tree_size(stages: list[Stage], source: str) -> None:
    """Refuse, before the graph is built, a prediction tree beyond the documented limits."""
    paths, nodes = 1, 0
    for i, st in enumerate(stages):
        paths *= st.scheme.branches(st.steps)
        nodes += paths * (st.steps + 1)
        if paths > MAX_SCENARIOS:
            raise ConfigError(
                f"{source}: stages[{i}].scheme: the prediction tree would have {paths} scenarios "
                f"(leaves; realisations ** robust_horizon over the stages up to this one), more "
                f"than the limit of {MAX_SCENARIOS} (MAX_SCENARIOS, {LIMITS_DOC}); use fewer "
                f"realisations or a shorter robust_horizon."
            )
        if nodes > MAX_PREDICTION_NODES:
            raise ConfigError(
                f"{source}: stages[{i}]: the prediction graph would have {nodes} nodes (steps + 1 "
                f"per stage and scenario), more than the limit of {MAX_PREDICTION_NODES} "
                f"(MAX_PREDICTION_NODES, {LIMITS_DOC}); use fewer steps or scenarios."
            )


def _disturbance_half_width(spec: ProblemSpec, stage: Stage, source: str) -> np.ndarray | None:
    """The disturbance half-widths, finite and within the extent of the first stage's state set."""
    d = spec.simulation.disturbance
    if d is None:
        return None
    names = stage.model.states
    where = "simulation.disturbance.states"
    half = _vector(d.states, names, where, source, fill=0.0)
    X = stage.state_set.base
    n = len(names)
    s = X.support_many(np.vstack([np.eye(n), -np.eye(n)]))
    extent = s[:n] + s[n:]
    for i, name in enumerate(names):
        limit = extent[i] if np.isfinite(extent[i]) else MAX_DISTURBANCE
        if half[i] > limit:
            what = (f"the extent {extent[i]:g} of the state set along '{name}'"
                    if np.isfinite(extent[i]) else
                    f"the limit of {MAX_DISTURBANCE:g} (MAX_DISTURBANCE, {LIMITS_DOC})")
            raise ConfigError(
                f"{source}: {where}.{name}: the half-width {half[i]:g} exceeds {what}; a "
                f"disturbance that large moves the state across the whole set; give a smaller "
                f"one."
            )
    return half


def _translate(P: Polytope, a: np.ndarray, name: str | None = None) -> Polytope:
    """``P + a`` (:meth:`Polytope.linear_image` with the identity), named."""
    moved = P.linear_image(np.eye(P.dim), a)
    return Polytope(moved.H, moved.h, name=name or P.name)


def computed_terminal_set(spec: TerminalSpec, stage: Stage, region: Polytope,
                          source: str = "<problem>") -> Polytope:
    """Z_f computed for the last stage as ``spec.compute`` says (see :class:`TerminalSpec`).

    Parameters
    ----------
    spec : TerminalSpec
        What to compute.
    stage : Stage
        The last stage (its model must be linear).
    region : Polytope
        Bounds and rows given beside ``compute``: Z_f lies inside them and the stage's state set.
    source : str
        The problem file, for messages.

    Returns
    -------
    Polytope
        The terminal set.

    Raises
    ------
    ConfigError
        Nonlinear model, ``about`` not an equilibrium, a wrong gain shape, or a set that cannot be
        computed (empty, or not finitely determined within ``max_iter``).
    """
    from mgmpc.errors import SetError
    from mgmpc.gains import lqr_gain
    from mgmpc.invariant import max_control_invariant, mpi_set

    m = stage.model
    where = f"{source}: terminal.compute = '{spec.compute}'"
    if not m.is_linear:
        raise ConfigError(f"{where}: the last stage's model '{m.name}' is nonlinear; a computed "
                          f"terminal set needs a linear model (type the set instead).")
    A, B, c = (np.asarray(v, float) for v in (m.A, m.B, m.c))  # type: ignore[attr-defined]
    X = stage.state_set.base.intersect(region)
    U = stage.input_set
    for S, what in ((X, "state set"), (U, "input set")):
        if not S.is_bounded():
            raise ConfigError(f"{where}: the last stage's {what} is unbounded; a computed "
                              f"terminal set needs bounded state and input sets (bound them, or "
                              f"type the terminal set with terminal.states).")
    x_e = (_vector(spec.about, m.states, "terminal.about", source) if spec.about is not None
           else np.asarray(stage.cost.x_ref, float))
    named = dict(zip(m.states, np.round(x_e, 9).tolist(), strict=True))
    if not X.contains(x_e, 1e-9):
        raise ConfigError(f"{where}: the equilibrium {named} (terminal.about, default: the last "
                          f"stage's x_ref) lies outside the stage's state set; an invariant set "
                          f"about it would be empty. Give terminal.about a point inside.")
    # an input that keeps x_e: A x_e + B u_e + c = x_e (least squares, then checked)
    u_e, *_ = np.linalg.lstsq(B, x_e - A @ x_e - c, rcond=None)
    resid = float(np.max(np.abs(A @ x_e + B @ u_e + c - x_e), initial=0.0))
    if resid > 1e-9 * max(1.0, float(np.max(np.abs(x_e), initial=0.0))):
        raise ConfigError(f"{where}: {named} is no equilibrium of '{m.name}' (no input keeps "
                          f"it: residual {resid:.3g}); give terminal.about an equilibrium.")
    try:
        if spec.compute == "equilibrium":
            if not (X.contains(x_e, 1e-9) and U.contains(u_e, 1e-9)):
                raise ConfigError(f"{where}: the equilibrium {x_e.tolist()} (input "
                                  f"{u_e.tolist()}) lies outside the stage's sets.")
            return Box(x_e, x_e, name="terminal (equilibrium)")
        Xs, Us = _translate(X, -x_e), _translate(U, -u_e)
        if spec.compute == "control-invariant":
            C, _ = max_control_invariant(A, B, Xs, Us, max_iter=spec.max_iter,
                                         where="maximal control invariant set")
            return _translate(C, x_e, "terminal (maximal control invariant)")
        if spec.gain == "lqr":
            Q, R = stage.cost.Q, stage.cost.R
            K = lqr_gain(A, B, Q + 1e-9 * np.eye(m.nx), R)
        elif spec.gain == "zero":
            K = np.zeros((m.nu, m.nx))
        else:
            K = np.asarray(spec.gain, float)
            if K.shape != (m.nu, m.nx):
                raise ConfigError(f"{where}: terminal.gain must be {m.nu} x {m.nx} for "
                                  f"'{m.name}', found shape {K.shape}.")
        O, _ = mpi_set(A + B @ K, Xs, Us, K, max_iter=spec.max_iter,
                       where="maximal positively invariant set")
        return _translate(O, x_e, "terminal (maximal positively invariant)")
    except SetError as exc:
        raise ConfigError(f"{where}: {exc}") from None


def _create(registry_: Registry, kind: str, name: str, where: str, file: str, /,
            **kwargs: Any) -> Any:
    """``registry_.create(kind, name, **kwargs)`` with the file and key path in a plugin's error."""
    try:
        return registry_.create(kind, name, **kwargs)
    except PluginError as exc:
        raise PluginError(f"{file}: {where}.plugin: {exc}") from exc.__cause__


def _scheme(registry_: Registry, ref: PluginRef | list[PluginRef], where: str, source: str) -> Scheme:
    """The stage's scheme: one table, or a list applied in order (a :class:`ComposedScheme`)."""
    refs = ref if isinstance(ref, list) else [ref]
    parts = []
    for k, r in enumerate(refs):
        loc = f"{where}[{k}]" if isinstance(ref, list) else where
        plug = registry_.get("scheme", r.plugin)
        parts.append(_create(registry_, "scheme", r.plugin, loc, source,
                             params=_params(plug, r, loc, source)))
    if not isinstance(ref, list) or len(parts) == 1:
        return parts[0]  # type: ignore[no-any-return]
    try:
        return ComposedScheme(parts)
    except SchemeError as exc:
        raise ConfigError(f"{source}: {where}: {exc}") from None


def build_problem(spec: ProblemSpec, *, source: str = "<problem>",
                  registry_: Registry = registry, allow_unsafe: bool = False) -> BuiltProblem:
    """Instantiate every plugin named in ``spec`` and chain the stages.

    Parameters
    ----------
    spec : ProblemSpec
        A validated problem file.
    source : str
        Its path, for messages.
    registry_ : Registry
        Where plugins are looked up.
    allow_unsafe : bool
        Stored on the result as the default of :meth:`BuiltProblem.controller`.

    Returns
    -------
    BuiltProblem

    Raises
    ------
    ConfigError
        Unknown names, bad values, or sizes beyond the limits (checked before the graph is built).
    """
    stages: list[Stage] = []
    used_windows: set[int] = set()
    wkey = spec.window_key
    for i, st in enumerate(spec.stages):
        where = f"stages[{i}]"
        plugin = registry_.get("model", st.model.plugin)
        model: Model = _create(registry_, "model", st.model.plugin, f"{where}.model", source,
                               params=_params(plugin, st.model, f"{where}.model", source))
        cons: ConstraintsSpec = st.constraints
        X = model.state_set.intersect(
            _set(cons.states, cons.state_rows, model.states, f"{where}.constraints.states", source))
        U = model.input_set.intersect(
            _set(cons.inputs, cons.input_rows, model.inputs, f"{where}.constraints.inputs", source))
        # every time window applies to the stages whose models have its states
        windows = []
        soft_windows: list[SoftPenalty | None] = []
        for j, ob in enumerate(spec.windows):
            if all(k in model.states for k in ob.states):
                Wset = _box(ob.states, model.states, f"{wkey}[{j}].states", source)
                if X.intersect(Wset).is_empty():
                    raise ConfigError(
                        f"{source}: {wkey}[{j}].states: {dict(ob.states)} does not intersect the "
                        f"state set of stages[{i}] ('{st.name or model.name}'): no state would be "
                        f"admissible during t in {list(ob.t)}; give the region the state must stay in "
                        f"during the window."
                    )
                windows.append(TimeWindow(ob.t[0], ob.t[1], Wset))
                soft_windows.append(None if ob.soft is None else
                                    SoftPenalty(float(ob.soft.weight), ob.soft.norm))
                used_windows.add(j)
        model = model.with_sets(X, U)
        scheme = _scheme(registry_, st.scheme, f"{where}.scheme", source)
        stages.append(Stage(
            model=model, steps=st.steps,
            cost=_cost(st.cost, model, f"{where}.cost", source, cons, tuple(soft_windows)),
            state_set=TimeVaryingSet(X, windows, name=f"{where} state set"), input_set=U,
            scheme=scheme, name=st.name or model.name,
        ))
    all_states = tuple(dict.fromkeys(n for s in stages for n in s.model.states))
    for j, ob in enumerate(spec.windows):
        if j not in used_windows:
            unknown = [k for k in ob.states if k not in all_states]
            raise ConfigError(
                f"{source}: {wkey}[{j}].states: "
                + (f"{unknown} {'is not a state' if len(unknown) == 1 else 'are not states'} of any "
                   f"stage; {did_you_mean(unknown[0], all_states)}" if unknown else
                   f"no single stage has all of {list(ob.states)}; ")
                + f"the states are {list(all_states)}."
            )
    _check_tree_size(stages, source)
    transitions = []
    for i, tr in enumerate(spec.transitions):
        pplug = registry_.get("projection", tr.projection.plugin)
        params = _params(pplug, tr.projection, f"transitions[{i}].projection", source)
        proj = _create(registry_, "projection", tr.projection.plugin,
                       f"transitions[{i}].projection", source, params=params,
                       source=stages[i].model, target=stages[i + 1].model)
        transitions.append(Transition(proj, tr.exact_shift, tr.aligned))
    last = stages[-1].model
    terminal = None
    terminal_norms: tuple[NormBound, ...] = ()
    if spec.terminal is not None:
        terminal = _set(spec.terminal.states, spec.terminal.state_rows, last.states,
                        "terminal.states", source)
        terminal_norms = tuple(_norm_bound(nb, last, f"terminal.norms[{j}]", source)
                               for j, nb in enumerate(spec.terminal.norms))
        if terminal_norms and spec.terminal.compute is None:
            # the balls' polytopic part: inside the last stage's state set (Z_f ⊆ Z_n)
            terminal = terminal.intersect(stages[-1].state_set.base)
    problem = Problem(stages, transitions, None if spec.terminal is not None
                      and spec.terminal.compute is not None else terminal,
                      name=spec.name, terminal_norms=terminal_norms)
    if spec.terminal is not None and spec.terminal.compute is not None:
        # from the last stage as the optimiser sees it: its sets after its scheme and the chain's
        # tightening (a first-stage tube reaches it), not as declared; the graph built for that
        # then receives the computed set (built once, not again with it)
        seen = problem.graph().segments[-1]
        last_seen = dataclasses.replace(stages[-1], state_set=seen.state_set,
                                        input_set=seen.input_set)
        problem.terminal_set = computed_terminal_set(spec.terminal, last_seen, terminal, source)
        attach_terminal(problem, problem.graph())
    try:
        phase_plan(problem)  # refuse a bad aligned multi-rate chain now, not in the controller
    except ConfigError as exc:
        raise ConfigError(f"{source}: {exc}") from None
    x0 = _vector(spec.initial, stages[0].model.states, "initial", source)
    target = None
    if spec.simulation.target is not None:
        for k in spec.simulation.target.states:
            _index(stages[0].model.states, k, "simulation.target.states", source)
        target = Target(dict(spec.simulation.target.states), spec.simulation.target.tol)
    _disturbance_half_width(spec, stages[0], source)  # refuse a bad one now, not in the loop
    backend = registry_.get("backend", spec.backend.plugin)
    return BuiltProblem(spec, problem, x0, backend, spec.backend.plugin,
                        dict(spec.backend.options), target, source, allow_unsafe)


def resolve_problem_path(path: str | Path, *, registry_: Registry = registry) -> Path:
    """A problem file's path: ``path`` itself, or the file of the example plugin of that name.

    ``"robot"`` (no such file, no suffix) is the registered example ``robot``; an unknown name is
    an :class:`~mgmpc.errors.UnknownPluginError` listing the installed examples.
    """
    p = Path(path)
    if p.exists() or p.suffix or len(p.parts) > 1:
        return p
    return Path(registry_.get("example", str(path)).path)


def load(path: str | Path, *, registry_: Registry = registry,
         allow_unsafe: bool = False) -> BuiltProblem:
    """Read and build a problem file (a path, or the name of an installed example).

    Parameters
    ----------
    path : str or pathlib.Path
        A problem file, or the name of an installed example.
    registry_ : Registry
        Where plugins are looked up.
    allow_unsafe : bool
        Let the back end accept solver options outside its allow-list (options that write
        files, compile or load code); only for files you trust.

    Returns
    -------
    BuiltProblem
    """
    p = resolve_problem_path(path, registry_=registry_)
    spec = load_problem_file(p)
    return build_problem(spec, source=str(p), registry_=registry_, allow_unsafe=allow_unsafe)


def run_file(path: str | Path, **kw: Any) -> Result:
    """Load a problem file and run its closed loop."""
    return load(path).simulate(**kw)
