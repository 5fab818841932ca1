"""Where an SQP-RTI step's time goes: the parts of one step, each timed over many repeats.

At the first closed-loop state of a problem file, after a cold full-SQP solve: the linearisation
(one CasADi call: f, grad f, r, the nonzeros of A), the QP (linearisation plus the QP solver),
the restoration, the back end's whole RTI solve, and the controller's step (the back end plus the
verification and the bookkeeping). Medians over ``--repeats`` in ms. Run from the repository
root::

    OPENBLAS_NUM_THREADS=1 .venv/bin/python benchmarks/sqp_rti_parts.py examples/vehicle.toml
"""

from __future__ import annotations

import argparse
import time
from collections.abc import Callable

import numpy as np

from mgmpc.build import load


def median_ms(fn: Callable[[], object], repeats: int) -> float:
    """Median wall time of ``fn()`` in ms."""
    ts = []
    for _ in range(repeats):
        t = time.perf_counter()
        fn()
        ts.append(time.perf_counter() - t)
    return 1e3 * float(np.median(ts))


def main() -> None:
    """Print the parts of one RTI step of FILE."""
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("file")
    ap.add_argument("--backend", default="sqp:daqp:rti")
    ap.add_argument("--repeats", type=int, default=200)
    args = ap.parse_args()
    built = load(args.file)
    c = built.controller(args.backend)
    be = c.backend
    x0 = np.array(built.x0, float)
    w0 = be.solve(x0, 0.0).w
    bnd = be._bounds(0.0)
    step = be._qp(w0, x0, bnd, None)[0]
    n = args.repeats
    c.step(x0, 0.0)
    rows = {
        "linearisation (CasADi)": median_ms(lambda: be._lin(w0, x0), n),
        "QP (linearisation + solver)": median_ms(lambda: be._qp(w0, x0, bnd, None), n),
        "QP solver's own time": 1e3 * step.time_s,
        "restoration": median_ms(lambda: be._restore_eq(w0 + step.dw, x0, bnd), n),
        "back end RTI solve": median_ms(lambda: be.solve(x0, 0.0, w0), n),
        "controller step": median_ms(lambda: c.step(x0, 0.0), n),
    }
    print(f"{args.file} ({args.backend}): {be.transcription.nw} variables, {be.nr} rows")
    for k, v in rows.items():
        print(f"  {k:30s} {v:8.3f} ms")


if __name__ == "__main__":
    main()
