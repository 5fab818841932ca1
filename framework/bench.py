"""Benchmark the multi-granularity controller against a baseline, in one process, interleaved.

Both closed loops run side by side: step ``k`` of the multi-granularity controller, then step ``k``
of the baseline, for every step, repeat and back end, so that both see the same machine state
(caches, clock frequency, other load). Per controller the figures are taken from
:class:`~mgmpc.controller.StepResult`: the wall time of ``Controller.step`` (bound update, solve,
extraction of the first input), the solver's own time and its iterations. The JSON fields are
documented in docs/cli.md, section "mgmpc bench".

A *reference* (``--reference FILE.py``) adds controllers written outside mgmpc, e.g. a hand-written
CasADi/IPOPT MPC of the same OCP: the file defines ``reference(built) -> controller`` for each
problem file, the controller has ``step(x, t)`` (returning an object with ``u``, ``wall_time_s``,
``solve_time_s``, ``iterations``, ``success``), ``reset()`` and optionally ``sizes()``. Its steps
are interleaved with the others and every back end's figures get the ratio framework / reference.
"""

from __future__ import annotations

from collections.abc import Callable, Sequence
from pathlib import Path
from typing import Any

import numpy as np

from mgmpc.backend import parse_backend  # re-exported: one syntax for every command
from mgmpc.build import BuiltProblem, build_problem, load
from mgmpc.config import ProblemSpec
from mgmpc.controller import Controller
from mgmpc.errors import ConfigError

__all__ = ["bench", "bench_pair", "load_reference", "parse_backend", "with_horizon",
           "RATIO_FIELDS"]

#: Figures whose ratio multi-granularity / baseline is reported.
RATIO_FIELDS = ("wall_median_s", "wall_p95_s", "solver_median_s", "iterations_median",
                "variables", "constraints")

Progress = Callable[[int], None]
Reference = Callable[[BuiltProblem], Any]


def load_reference(path: str | Path) -> Reference:
    """The ``reference(built)`` function of a Python file (``mgmpc bench --reference``).

    Parameters
    ----------
    path : str or Path
        A Python file defining ``reference(built: BuiltProblem) -> controller``.

    Returns
    -------
    callable
        The file's ``reference``.

    Raises
    ------
    ConfigError
        When the file is missing, fails to import or defines no callable ``reference``.
    """
    import importlib.util
    import sys

    p = Path(path)
    if not p.is_file():
        raise ConfigError(f"bench --reference {str(p)!r}: no such file; expected a Python file "
                          f"defining reference(built) -> controller.")
    spec = importlib.util.spec_from_file_location(f"mgmpc_reference_{p.stem}", p)
    if spec is None or spec.loader is None:
        raise ConfigError(f"bench --reference {str(p)!r}: not importable as Python; expected a "
                          f".py file defining reference(built) -> controller.")
    module = importlib.util.module_from_spec(spec)
    sys.modules[spec.name] = module  # dataclasses and pickling look the module up by name
    try:
        spec.loader.exec_module(module)
    except Exception as exc:  # noqa: BLE001 - any import failure is the file's, reported as such
        sys.modules.pop(spec.name, None)
        raise ConfigError(f"bench --reference {str(p)!r}: importing it failed "
                          f"({type(exc).__name__}: {exc}); fix the file.") from exc
    fn = getattr(module, "reference", None)
    if not callable(fn):
        raise ConfigError(f"bench --reference {str(p)!r}: defines no function 'reference'; "
                          f"expected reference(built) -> controller with step(x, t) and reset().")
    return fn  # type: ignore[no-any-return]




def with_horizon(spec: ProblemSpec, kf: int, *, source: str = "<problem>") -> ProblemSpec:
    """A copy of ``spec`` whose total horizon is ``kf`` steps: only the LAST stage changes.

    Parameters
    ----------
    spec : ProblemSpec
        The problem.
    kf : int
        Total number of steps over all stages.
    source : str
        For messages.

    Raises
    ------
    ConfigError
        When ``kf`` does not exceed the steps of the stages before the last one.
    """
    fixed = sum(st.steps for st in spec.stages[:-1])
    last = kf - fixed
    if last < 1:
        raise ConfigError(
            f"{source}: sweep kf={kf}: the stages before the last one already take {fixed} steps; "
            f"expected kf > {fixed} so that the last stage keeps at least one step."
        )
    stages = list(spec.stages[:-1]) + [spec.stages[-1].model_copy(update={"steps": last})]
    return spec.model_copy(update={"stages": stages})


def _sizes(ctrl: Any) -> dict[str, int]:
    """Problem sizes of a framework controller, or of a reference's ``sizes()`` (0 if absent)."""
    if isinstance(ctrl, Controller):
        return ctrl.transcription.sizes()
    got = ctrl.sizes() if callable(getattr(ctrl, "sizes", None)) else {}
    return {k: int(got.get(k, 0)) for k in ("variables", "constraints", "equalities",
                                             "inequalities")}


def _stats(wall: list[float], solver: list[float], iters: list[int], ok: list[bool],
           ctrl: Any) -> dict[str, Any]:
    w, s = np.asarray(wall), np.asarray(solver)
    sizes = _sizes(ctrl)
    wm = float(np.median(w))
    sm = float(np.median(s))
    return {
        "steps": int(w.size),
        "wall_median_s": wm,
        "wall_p95_s": float(np.percentile(w, 95)),
        "solver_median_s": sm,
        "overhead_fraction": float(np.median((w - s) / w)),
        "iterations_median": float(np.median(iters)),
        "success_fraction": float(np.mean(ok)),
        "variables": sizes["variables"],
        "constraints": sizes["constraints"],
        "equalities": sizes["equalities"],
        "inequalities": sizes["inequalities"],
    }


def _ratios(a: dict[str, Any], b: dict[str, Any]) -> dict[str, float]:
    return {f: (a[f] / b[f] if b[f] else float("nan")) for f in RATIO_FIELDS}


def bench_pair(mg: BuiltProblem, base: BuiltProblem, backend: str, *, repeats: int = 3,
               steps: int | None = None, on_step: Progress | None = None,
               reference: Reference | None = None) -> dict[str, Any]:
    """Run both closed loops interleaved step by step on one back end.

    Parameters
    ----------
    mg, base : BuiltProblem
        Multi-granularity problem and baseline.
    backend : str
        ``NAME`` or ``NAME:SOLVER`` (see :func:`parse_backend`).
    repeats : int
        Closed loops per controller (the controllers are built once and reset).
    steps : int, optional
        Closed-loop length; default the multi-granularity file's ``simulation.steps``.
    on_step : callable, optional
        Called with 1 after every pair of steps (for a progress bar).
    reference : callable, optional
        ``reference(built) -> controller`` (:func:`load_reference`): its controllers of both
        problems run interleaved with the framework's.

    Returns
    -------
    dict
        ``{"backend", "multi_granularity", "baseline", "ratios"}`` (fields in docs/cli.md); with a
        reference also ``"reference"`` (its figures per problem) and ``"reference_ratios"``
        (framework / reference per problem).
    """
    name, opts = parse_backend(backend)
    n = steps or mg.spec.simulation.steps
    pair: list[tuple[BuiltProblem, Any]] = [(mg, mg.controller(name, **opts)),
                                            (base, base.controller(name, **opts))]
    if reference is not None:
        pair += [(mg, reference(mg)), (base, reference(base))]
    rec: list[dict[str, list[Any]]] = [{"wall": [], "solver": [], "iters": [], "ok": []}
                                       for _ in pair]
    for _ in range(max(1, repeats)):
        xs = []
        for built, ctrl in pair:
            ctrl.reset()
            xs.append(np.array(built.x0, float))
        t0 = mg.spec.simulation.t0
        for k in range(n):
            t = t0 + k * mg.problem.first_model.dt
            for j, (built, ctrl) in enumerate(pair):
                r = ctrl.step(xs[j], t)
                xs[j] = built.problem.first_model.f(xs[j], r.u)
                d = rec[j]
                d["wall"].append(r.wall_time_s)
                d["solver"].append(r.solve_time_s)
                d["iters"].append(r.iterations)
                d["ok"].append(r.success)
            if on_step is not None:
                on_step(1)
    st = [_stats(d["wall"], d["solver"], d["iters"], d["ok"], c)
          for d, (_, c) in zip(rec, pair, strict=True)]
    out = {"backend": backend, "multi_granularity": st[0], "baseline": st[1],
           "ratios": _ratios(st[0], st[1])}
    if reference is not None:
        out["reference"] = {"multi_granularity": st[2], "baseline": st[3]}
        out["reference_ratios"] = {"multi_granularity": _ratios(st[0], st[2]),
                                   "baseline": _ratios(st[1], st[3])}
    return out


def bench(mg_file: str | Path, baseline_file: str | Path, *,
          backends: Sequence[str] = ("casadi", "qp"), repeats: int = 3, steps: int | None = None,
          sweep: Sequence[int] | None = None, on_step: Progress | None = None,
          reference: str | Path | None = None) -> dict[str, Any]:
    """Benchmark a multi-granularity problem file against a baseline file.

    Parameters
    ----------
    mg_file, baseline_file : str or Path
        Problem files.
    backends : sequence of str
        Back ends, ``NAME`` or ``NAME:SOLVER`` (e.g. ``"qp:osqp"``).
    repeats : int
        Closed loops per controller and back end.
    steps : int, optional
        Closed-loop length (default: the multi-granularity file's).
    sweep : sequence of int, optional
        Total horizons ``kf``: the last stage of each file is lengthened (earlier stages fixed)
        so that both horizons equal ``kf``; one result set per value.
    on_step : callable, optional
        Progress callback, called with 1 after every pair of steps.
    reference : str or Path, optional
        A Python file with ``reference(built) -> controller`` (:func:`load_reference`).

    Returns
    -------
    dict
        JSON-ready; fields documented in docs/cli.md ("mgmpc bench").
    """
    mg, base = load(mg_file), load(baseline_file)
    ref = None if reference is None else load_reference(reference)
    out: dict[str, Any] = {
        "multi_granularity_file": str(mg_file), "baseline_file": str(baseline_file),
        "repeats": repeats, "steps": steps or mg.spec.simulation.steps,
        "results": [bench_pair(mg, base, b, repeats=repeats, steps=steps, on_step=on_step,
                               reference=ref) for b in backends],
    }
    if sweep:
        rows = []
        for kf in sweep:
            m2 = build_problem(with_horizon(mg.spec, kf, source=str(mg_file)), source=str(mg_file))
            b2 = build_problem(with_horizon(base.spec, kf, source=str(baseline_file)),
                               source=str(baseline_file))
            rows.append({"kf": kf, "results": [
                bench_pair(m2, b2, b, repeats=repeats, steps=steps, on_step=on_step,
                           reference=ref) for b in backends]})
        out["sweep"] = rows
    return out
