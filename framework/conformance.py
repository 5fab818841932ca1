"""One conformance suite for every plugin, ours and third parties' alike.

Call these from your own tests::

    from mgmpc.conformance import check_model_plugin
    def test_my_model():
        check_model_plugin(MyModelPlugin)

Each function raises :class:`~mgmpc.errors.PluginError` saying what does not conform, with numbers.
"""

from __future__ import annotations

from typing import TYPE_CHECKING, Any

import numpy as np

from mgmpc.backend import Backend
from mgmpc.errors import PluginError
from mgmpc.graph import Segment
from mgmpc.model import Model
from mgmpc.projection import Projection
from mgmpc.scheme import Scheme, SchemeContext
from mgmpc.sets import Polytope, TimeVaryingSet
from mgmpc.tolerances import TOLERANCES

if TYPE_CHECKING:
    from mgmpc.problem import Stage

__all__ = ["check_model", "check_model_plugin", "check_projection", "check_projection_plugin",
           "check_backend", "check_scheme"]


def _samples(n: int, count: int, rng: np.random.Generator) -> np.ndarray:
    return rng.uniform(-2.0, 2.0, size=(count, n))


def check_model(model: Model, *, samples: int = 8, seed: int = 0, atol: float = 1e-8) -> None:
    """Numbers and symbols agree; a linear model's ``(A, B, c)`` is its dynamics; sets fit."""
    rng = np.random.default_rng(seed)
    F = model.casadi_function()
    for x, u in zip(_samples(model.nx, samples, rng), _samples(model.nu, samples, rng), strict=True):
        num = np.asarray(model.f(x, u), float)
        if num.shape != (model.nx,):
            raise PluginError(f"model '{model.name}': f(x, u) on numbers must return shape "
                              f"({model.nx},), found {num.shape}.")
        sym = np.asarray(F(x, u), float).reshape(-1)
        if not np.allclose(num, sym, atol=atol):
            raise PluginError(f"model '{model.name}': f on numbers {num.tolist()} differs from f on "
                              f"CasADi symbols {sym.tolist()} at x={x.tolist()}, u={u.tolist()}.")
        if model.is_linear:
            lin = model.A @ x + model.B @ u + model.c  # type: ignore[attr-defined]
            if not np.allclose(num, lin, atol=atol):
                raise PluginError(f"model '{model.name}' claims to be linear but A x + B u + c = "
                                  f"{lin.tolist()} differs from f(x, u) = {num.tolist()}.")
    if model.state_set.dim != model.nx or model.input_set.dim != model.nu:
        raise PluginError(f"model '{model.name}': set dimensions ({model.state_set.dim}, "
                          f"{model.input_set.dim}) do not match (nx, nu) = ({model.nx}, {model.nu}).")


def check_model_plugin(plugin: Any, params: dict[str, Any] | None = None, **kw: Any) -> Model:
    """Validate the plugin's ``Params`` (defaults or ``params``), build the model, check it."""
    try:
        p = plugin.Params.model_validate(params or {})
    except Exception as exc:
        raise PluginError(f"model plugin {plugin!r}: its Params do not validate {params or {}}: "
                          f"{exc}") from exc
    model = plugin.create(params=p)
    if not isinstance(model, Model):
        raise PluginError(f"model plugin {plugin!r}: create() must return a mgmpc.model.Model, "
                          f"found {type(model).__name__}.")
    check_model(model, **kw)
    return model


def check_projection(proj: Projection, *, samples: int = 8, seed: int = 0, atol: float = 1e-8) -> None:
    """Numbers and symbols agree; a supplied right inverse really inverts."""
    rng = np.random.default_rng(seed)
    F = proj.casadi_function()
    src, tgt = proj.source, proj.target
    for x, u in zip(_samples(src.nx, samples, rng), _samples(src.nu, samples, rng), strict=True):
        z, v = proj(x, u)
        zs, vs = (np.asarray(a, float).reshape(-1) for a in F(x, u))
        if not (np.allclose(z, zs, atol=atol) and np.allclose(v, vs, atol=atol)):
            raise PluginError(f"projection '{proj.name}': numbers {z.tolist(), v.tolist()} differ "
                              f"from symbols {zs.tolist(), vs.tolist()} at x={x.tolist()}, u={u.tolist()}.")
    if proj.has_lift:
        for z, v in zip(_samples(tgt.nx, samples, rng), _samples(tgt.nu, samples, rng), strict=True):
            x, u = proj.lift(z, v)
            z2, v2 = proj(x, u)
            if not (np.allclose(z, z2, atol=1e-6) and np.allclose(v, v2, atol=1e-6)):
                raise PluginError(
                    f"projection '{proj.name}': lift({z.tolist()}, {v.tolist()}) = "
                    f"({x.tolist()}, {u.tolist()}) projects to ({z2.tolist()}, {v2.tolist()}), not "
                    f"back: the right inverse is wrong (Assumption 2.1 needs surjectivity)."
                )


def check_projection_plugin(plugin: Any, source: Model, target: Model,
                            params: dict[str, Any] | None = None, **kw: Any) -> Projection:
    """Build the projection between ``source`` and ``target`` and check it."""
    proj = plugin.create(params=plugin.Params.model_validate(params or {}), source=source,
                         target=target)
    if not isinstance(proj, Projection):
        raise PluginError(f"projection plugin {plugin!r}: create() must return a "
                          f"mgmpc.projection.Projection, found {type(proj).__name__}.")
    check_projection(proj, **kw)
    return proj


def check_backend(backend: type[Backend], options: dict[str, Any] | None = None, *,
                  rtol: float = 1e-4) -> None:
    """Solve a small two-stage robot OCP and compare with IPOPT (objective and first input); a
    back end with ``single_stage = True`` (full problems only) gets its first stage alone."""
    from mgmpc.cost import QuadraticCost
    from mgmpc.plugins.backends.casadi_nlp import CasadiBackend
    from mgmpc.plugins.linear import select_projection
    from mgmpc.plugins.robot.models import coarse_model, detailed_model
    from mgmpc.problem import Problem, Stage, Transition
    from mgmpc.sets import Box
    from mgmpc.transcription import Transcription

    d = detailed_model().with_sets(Box([0, -3, -1, -3], [30, 3, 1, 3]), Box([-3, -3], [3, 3]))
    c = coarse_model().with_sets(Box([0, -1], [30, 1]), Box([-1.5, -1.5], [1.5, 1.5]))
    first = Stage(d, 4, QuadraticCost.build(4, 2, [1, 0, 10, 0], [0.1, 0.1], x_ref=[30, 0, 0, 0]))
    if getattr(backend, "single_stage", False):  # a back end for full problems: the first stage
        prob = Problem([Stage(d, 10, first.cost)], terminal_set=d.state_set)
    else:
        prob = Problem(
            [first, Stage(c, 6, QuadraticCost.build(2, 2, [1, 1], [1, 1], x_ref=[30, 0]))],
            [Transition(select_projection("p", d, c, ["px", "py"], ["vx", "vy"]))],
            terminal_set=Box([0, -1], [30, 1]),
        )
    tr = Transcription(prob.graph())
    x0 = np.array([1.0, 0.5, 0.3, -0.2])
    ref = CasadiBackend(tr).solve(x0, 0.0)
    got = backend(tr, **(options or {}), allow_unsafe=False).solve(x0, 0.0)  # as Controller does
    if not got.success:
        raise PluginError(f"back end '{backend.name}' failed on the conformance OCP: {got.status}.")
    if not np.isclose(got.objective, ref.objective, rtol=rtol, atol=1e-6):
        raise PluginError(f"back end '{backend.name}': objective {got.objective:.8g} differs from "
                          f"IPOPT's {ref.objective:.8g} on the conformance OCP.")
    viol = tr.violation(got.w, x0, 0.0).max(initial=0.0)
    if viol > 1e-5:
        raise PluginError(f"back end '{backend.name}': its solution violates a constraint by "
                          f"{viol:.3g}: {tr.label(int(tr.violation(got.w, x0, 0.0).argmax()), 0.0)}.")


def _window_times(S: TimeVaryingSet) -> list[float]:
    """Every finite window start of ``S`` and one time before them all (the base alone)."""
    starts = {float(w.t_start) for w in S.windows if np.isfinite(w.t_start)}
    return sorted(starts | {min(starts, default=0.0) - 1.0})


def _check_inside(who: str, what: str, tight: Polytope, declared: Polytope, tol: float) -> None:
    if tight.is_empty():
        raise PluginError(f"{who}: the tightened {what} is empty.")
    if not declared.contains_set(tight, tol=tol):
        raise PluginError(f"{who}: the tightened {what} is not inside the declared one (a "
                          f"scheme may only tighten); expected tightened ⊆ declared.")


def _check_tube(who: str, seg: Segment, tol: float) -> None:
    cert = seg.tube
    assert cert is not None
    m = seg.model
    K = np.asarray(cert.K, float)
    if K.shape != (m.nu, m.nx):
        raise PluginError(f"{who}: segment.tube.K has shape {K.shape}, expected ({m.nu}, {m.nx}) "
                          f"(inputs x states of '{m.name}').")
    for nm, S in (("D", cert.D), ("tube", cert.tube)):
        if not isinstance(S, Polytope) or S.dim != m.nx:
            raise PluginError(f"{who}: segment.tube.{nm} must be a Polytope of dimension {m.nx}, "
                              f"found {type(S).__name__} of dimension {getattr(S, 'dim', '?')}.")
    if not cert.D.is_bounded() or not cert.D.contains(np.zeros(m.nx), tol=tol):
        raise PluginError(f"{who}: segment.tube.D must be bounded and contain the origin.")
    if seg.tightening is None:
        raise PluginError(f"{who}: a segment with a tube must record the declared sets in "
                          f"segment.tightening (use Scheme.tightened_segment).")
    if m.is_linear:
        A, B = np.asarray(m.A, float), np.asarray(m.B, float)  # type: ignore[attr-defined]
        F, f = cert.tube.finite_rows()
        lhs = cert.tube.support_many(F @ (A + B @ K)) + cert.D.support_many(F)
        worst = float(np.max(lhs - f, initial=-np.inf))
        if worst > tol:
            raise PluginError(f"{who}: segment.tube.tube is not robust positively invariant for "
                              f"x+ = (A + B K) x + d, d in D: a row is exceeded by {worst:.3g}.")


def _check_tree(who: str, segs: list[Segment]) -> None:
    for seg in segs:
        tn = seg.tree
        if tn is None:
            continue
        R = np.asarray(tn.realisations, float)
        if R.ndim != 2 or R.shape[1] != seg.model.nx:
            raise PluginError(f"{who}: segment.tree.realisations has shape {R.shape}, expected "
                              f"(r, {seg.model.nx}).")
        if len(tn.branch) != tn.level or not abs(float(np.sum(tn.weights)) - 1.0) < 1e-9:
            raise PluginError(f"{who}: segment '{seg.label}': tree level {tn.level} with branch "
                              f"{tn.branch} and weights summing to {float(np.sum(tn.weights)):g}; "
                              f"expected len(branch) == level and weights summing to 1.")


def check_scheme(scheme: Scheme, stage: Stage, ctx: SchemeContext | None = None, *,
                 tol: float = TOLERANCES.lp) -> list[Segment]:
    """Expand ``stage`` with ``scheme`` and check the scheme -> checker contract.

    The checker reads what a scheme did only from typed fields of :class:`~mgmpc.graph.Segment`;
    this checks that they are filled, consistent and true where that can be computed:

    * the segments are :class:`~mgmpc.graph.Segment` s of the stage, with ``segment.scheme`` set;
    * a segment whose sets differ from the stage's declared ones records them in
      ``segment.tightening``, and its sets lie inside them (LPs; at every window start);
    * ``segment.tube`` has ``K`` of shape ``(nu, nx)``, a bounded ``D`` containing the origin, and
      for linear models an ``Omega`` that is robust positively invariant (support functions);
    * ``segment.initial_tube`` appears only on the first stage;
    * ``segment.tree`` has realisations of shape ``(r, nx)``, branches as long as their level and
      weights summing to 1;
    * ``describe()`` is a dict.

    Parameters
    ----------
    scheme : Scheme
        The scheme under test.
    stage : Stage
        A stage to expand (its ``scheme`` field is ignored).
    ctx : SchemeContext, optional
        Where the stage sits; default: the only stage of a one-stage chain.
    tol : float
        Tolerance of the set inclusions and the invariance check.

    Returns
    -------
    list of Segment
        The expanded segments, for further checks of your own.

    Raises
    ------
    PluginError
        What does not conform, with numbers.
    """
    ctx = ctx or SchemeContext(index=0, n_stages=1, previous=None, transition=None, t_offset=0.0)
    who = f"scheme '{getattr(scheme, 'name', type(scheme).__name__)}'"
    segs = scheme.expand(stage, ctx)
    if not isinstance(segs, list) or not segs or not all(isinstance(s, Segment) for s in segs):
        raise PluginError(f"{who}: expand() must return a non-empty list of mgmpc.graph.Segment, "
                          f"found {type(segs).__name__}.")
    for seg in segs:
        where = f"{who}, segment '{seg.label}'"
        if seg.stage != ctx.index or not seg.scheme:
            raise PluginError(f"{where}: stage index {seg.stage} and scheme {seg.scheme!r}; "
                              f"expected stage {ctx.index} and the scheme's name (use "
                              f"Scheme.segment, which fills both).")
        if seg.model.nx != stage.model.nx or seg.model.nu != stage.model.nu:
            raise PluginError(f"{where}: its model has {seg.model.nx} states and {seg.model.nu} "
                              f"inputs, the stage's {stage.model.nx} and {stage.model.nu}.")
        changed = seg.state_set is not stage.state_set or seg.input_set is not stage.input_set
        if changed and seg.tightening is None:
            raise PluginError(f"{where}: the segment's sets are not the stage's declared ones, "
                              f"but segment.tightening is None, so the checker cannot verify "
                              f"them; use Scheme.tightened_segment(stage, ctx, X_n, U_n).")
        if seg.tightening is not None:
            X, Xn = seg.tightening.state_set, seg.state_set
            for t in _window_times(X) + _window_times(Xn):
                _check_inside(where, f"state set at t={t:g}", Xn.at(t), X.at(t), tol)
            _check_inside(where, "input set", seg.input_set, seg.tightening.input_set, tol)
        if seg.tube is not None:
            _check_tube(where, seg, tol)
        if seg.initial_tube is not None and not ctx.is_first:
            raise PluginError(f"{where}: initial_tube is set on a later stage; it only applies to "
                              f"the first stage (the measured state).")
    _check_tree(who, segs)
    if not isinstance(scheme.describe(), dict):
        raise PluginError(f"{who}: describe() must return a dict, found "
                          f"{type(scheme.describe()).__name__}.")
    return segs
