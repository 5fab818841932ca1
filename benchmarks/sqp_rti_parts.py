"""Where an SQP-RTI step's time goes, part by part, before and after the fast path.

Two controllers of the same problem file run the same closed loop interleaved step by step in
one process: ``before`` is the back end as it was (QP uncondensed, CasADi called through its
Python conversions, every restoration projection with a fresh Jacobian, the rows of the
verification evaluated the same way) and ``after`` is the back end as it is (the condensed QP,
buffered evaluations, chord steps). Each part of every warm step (the first, cold step of each
loop is left out) is timed by wrapping the method that does it; the figures are per-step
medians in ms, in thread CPU time (``--clock cpu``, the default: immune to the other jobs of a
shared machine taking the core) or wall time (``--clock wall``). Run from the repository
root::

    OPENBLAS_NUM_THREADS=1 .venv/bin/python benchmarks/sqp_rti_parts.py examples/vehicle.toml

The parts: ``linearisation`` (f, grad f, r and the nonzeros of A in one CasADi call), ``QP
solve`` (the condensing or the dense assembly, DAQP, the expansion), ``QP solver's own`` (DAQP's
setup and solve; on the condensed QP the LAPACK factorisation and the triangular solves that
hand DAQP the identity Hessian count as its setup), ``restoration`` (its CasADi calls
included), ``back end solve`` (all of it), ``verification`` (every row of the OCP checked),
``controller step`` (the whole step).
"""

from __future__ import annotations

import argparse
import collections
import time
from collections.abc import Callable
from typing import Any

import casadi as ca
import numpy as np

from mgmpc.build import BuiltProblem, load
from mgmpc.controller import Controller
from mgmpc.plugins.backends.sqp import SQPBackend

PARTS = {"linearisation": "_qp_lin", "QP solve": "_daqp_solve", "restoration": "_restore_eq",
         "back end solve": "solve"}


class _Unbuffered:
    """A CasADi Function called through its Python conversions, flat arrays out (before)."""

    def __init__(self, fn: Any) -> None:
        self.fn = fn.fn

    def __call__(self, *args: np.ndarray) -> list[np.ndarray]:
        got = self.fn(*args)
        return [np.asarray(o, float).reshape(-1)
                for o in (got if isinstance(got, (list, tuple)) else [got])]


def _before(c: Controller) -> None:
    """Make ``c``'s back ends and row evaluations those of before the fast path."""
    for be in c.backends:
        be._elim = None  # uncondensed QP
        be._lin, be._merit_fn, be._jac_fn = (_Unbuffered(f) for f in (be._lin, be._merit_fn,
                                                                       be._jac_fn))
        be._chord = False  # every projection with a fresh Jacobian
    for tr in c.transcriptions:
        g = ca.Function("g", [tr.w, tr.p], [tr.g])
        tr.constraints = (  # type: ignore[method-assign]
            lambda fn: (lambda wv, x0: np.asarray(fn(wv, x0), float).reshape(-1)))(g)


def _timed(c: Controller, acc: dict[str, float], clock: Callable[[], float]) -> None:
    """Wrap the methods of ``c`` and its back ends so that their time adds up in ``acc``."""
    def wrap(obj: Any, attr: str, key: str) -> None:
        fn = getattr(obj, attr)

        def timed(*a: Any, **k: Any) -> Any:
            t = clock()
            try:
                return fn(*a, **k)
            finally:
                acc[key] += clock() - t
        setattr(obj, attr, timed)

    for be in c.backends:
        for key, attr in PARTS.items():
            wrap(be, attr if attr != "_qp_lin" else "_lin", key)
    wrap(c, "_verify", "verification")
    wrap(c, "step", "controller step")


def run(built: BuiltProblem, backend: str, repeats: int, clock: Callable[[], float]
        ) -> dict[str, dict[str, list[float]]]:
    """Per-step times of every part, before and after, from interleaved closed loops."""
    from mgmpc.backend import parse_backend

    name, opts = parse_backend(backend)
    ctrls = {"before": built.controller(name, **opts), "after": built.controller(name, **opts)}
    if not all(isinstance(be, SQPBackend) for c in ctrls.values() for be in c.backends):
        raise SystemExit(f"{backend}: not the sqp back end")
    _before(ctrls["before"])
    accs = {k: collections.defaultdict(float) for k in ctrls}
    for k, c in ctrls.items():
        _timed(c, accs[k], clock)
    rows: dict[str, dict[str, list[float]]] = {k: collections.defaultdict(list) for k in ctrls}
    m = built.problem.first_model
    for rep in range(repeats):
        xs = {}
        for k, c in ctrls.items():
            c.reset()
            xs[k] = np.array(built.x0, float)
        for s in range(built.spec.simulation.steps):
            t = built.spec.simulation.t0 + s * m.dt
            for k in (list(ctrls) if (s + rep) % 2 == 0 else list(ctrls)[::-1]):
                accs[k].clear()
                r = ctrls[k].step(xs[k], t)
                xs[k] = m.f(xs[k], r.u)
                if s > 0:
                    for part, v in accs[k].items():
                        rows[k][part].append(v)
                    rows[k]["QP solver's own"].append(r.solve_time_s)
    return rows


def main() -> None:
    """Print the parts of an RTI step of FILE, before and after."""
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("file")
    ap.add_argument("--backend", default="sqp:daqp:rti")
    ap.add_argument("--repeats", type=int, default=4)
    ap.add_argument("--clock", choices=("cpu", "wall"), default="cpu")
    args = ap.parse_args()
    built = load(args.file)
    clock = time.thread_time if args.clock == "cpu" else time.perf_counter
    rows = run(built, args.backend, args.repeats, clock)
    n = len(rows["after"]["controller step"])
    print(f"{args.file} ({args.backend}), medians of {n} warm steps per controller, interleaved, "
          f"ms ({'thread CPU' if args.clock == 'cpu' else 'wall'}):")
    print(f"  {'part':24s} {'before':>8s} {'after':>8s} {'after/before':>12s}")
    order = ["linearisation", "QP solve", "QP solver's own", "restoration", "back end solve",
             "verification", "controller step"]
    for part in order:
        b, a = (1e3 * float(np.median(rows[k][part])) if rows[k][part] else float("nan")
                for k in ("before", "after"))
        print(f"  {part:24s} {b:8.3f} {a:8.3f} {a / b if b else float('nan'):12.2f}")


if __name__ == "__main__":
    main()
