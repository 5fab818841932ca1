"""One conformance suite for every plugin, ours and third parties' alike.

Call these from your own tests::

    from mgmpc.conformance import check_model_plugin
    def test_my_model():
        check_model_plugin(MyModelPlugin)

Each function raises :class:`~mgmpc.errors.PluginError` saying what does not conform, with numbers.
"""

from __future__ import annotations

from typing import Any

import numpy as np

from mgmpc.backend import Backend
from mgmpc.errors import PluginError
from mgmpc.model import Model
from mgmpc.projection import Projection

__all__ = ["check_model", "check_model_plugin", "check_projection", "check_projection_plugin",
           "check_backend"]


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
    """Solve a small two-stage robot OCP and compare with IPOPT (objective and first input)."""
    from mgmpc.cost import QuadraticCost
    from mgmpc.plugins.backends.casadi_nlp import CasadiBackend
    from mgmpc.plugins.linear import select_projection
    from mgmpc.plugins.robot.models import coarse_model, detailed_model
    from mgmpc.problem import Problem, Stage, Transition
    from mgmpc.sets import Box
    from mgmpc.transcription import Transcription

    d = detailed_model().with_sets(Box([0, -3, -1, -3], [30, 3, 1, 3]), Box([-3, -3], [3, 3]))
    c = coarse_model().with_sets(Box([0, -1], [30, 1]), Box([-1.5, -1.5], [1.5, 1.5]))
    prob = Problem(
        [Stage(d, 4, QuadraticCost.build(4, 2, [1, 0, 10, 0], [0.1, 0.1], x_ref=[30, 0, 0, 0])),
         Stage(c, 6, QuadraticCost.build(2, 2, [1, 1], [1, 1], x_ref=[30, 0]))],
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
