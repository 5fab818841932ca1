"""Build times of the tube scheme and of the invariant sets it may need, one process.

Cases: the first stage of ``examples/robot_tube_first.toml`` (4 states, two decoupled planar
blocks), the 3-state room model and the 12-state mass chain of
:mod:`mgmpc.examples.linear_models`. For each case: the tube design plus the tightened sets
(``TubeScheme.expand`` on a later stage: the implicit tube, support functions only), the
explicit rows of ``Omega`` where they can be enumerated, the same scheme on a first stage with
the rows of its initial tube (``Omega``'s rows, or the maximal RPI set in 1.25 times its box
where they are too many), and the maximal positively invariant set of the tightened sets under
the tube's gain (a terminal set candidate). Minimum of ``--repeats`` runs. Run from the
repository root::

    .venv/bin/python benchmarks/tube_build.py --repeats 3
"""

from __future__ import annotations

import argparse
import time
from collections.abc import Callable
from pathlib import Path
from typing import Any

import numpy as np

from mgmpc import QuadraticCost, Stage
from mgmpc.build import load
from mgmpc.errors import SetError
from mgmpc.examples.linear_models import MASS_CHAIN_DISTURBANCE, THERMAL_DISTURBANCE, mass_chain_model, thermal_model
from mgmpc.invariant import ImplicitTube, mpi_set
from mgmpc.plugins.schemes.tube import TubeScheme
from mgmpc.scheme import SchemeContext
from mgmpc.sets import TimeVaryingSet

ROOT = Path(__file__).resolve().parents[1]
LATER = SchemeContext(index=1, n_stages=2, previous=None, transition=None, t_offset=0.0)
FIRST = SchemeContext(index=0, n_stages=2, previous=None, transition=None, t_offset=0.0)


def _robot() -> Stage:
    stage: Stage = load(ROOT / "examples" / "robot_tube_first.toml").problem.stages[0]
    return stage


def _linear(make: Callable[[], Any], dist: dict[str, float]) -> Stage:
    m = make()
    return Stage(m, 10, QuadraticCost.build(m.nx, m.nu, [1.0] * m.nx, [1.0] * m.nu),
                 state_set=TimeVaryingSet(m.state_set, name="X"), scheme=TubeScheme(dist))


def _best(fn: Callable[[], Any], repeats: int) -> tuple[float, Any]:
    best, out = np.inf, None
    for _ in range(repeats):
        t = time.perf_counter()
        out = fn()
        best = min(best, time.perf_counter() - t)
    return best, out


def _row(label: str, stage: Stage, repeats: int) -> str:
    p = stage.scheme
    assert isinstance(p, TubeScheme)

    def expand(ctx: SchemeContext = LATER) -> Any:
        fresh = TubeScheme(p.disturbance, p.K_spec, p.Q_K, p.R_K, p.alpha, p.max_s)
        seg = fresh.expand(stage, ctx)[0]
        if seg.initial_tube is not None:
            _ = seg.initial_tube.set.H  # the rows the initial-tube constraint reads
        return seg

    t_exp, seg = _best(expand, repeats)
    t_first, first = _best(lambda: expand(FIRST), repeats)
    first_txt = f"{t_first:7.3f} s ({first.tube.tube.n_constraints:4d})"
    cert = seg.tube
    assert cert is not None
    try:
        t_rows, rows = _best(lambda: ImplicitTube(cert.tube.AK, cert.D, cert.alpha,
                                                  cert.s).explicit().n_constraints, repeats)
        rows_txt = f"{t_rows:7.3f} s ({rows:4d})"
    except SetError:
        rows_txt = "too large (refused)"
    AK = stage.model.A + stage.model.B @ cert.K  # type: ignore[attr-defined]
    try:
        t_mpi, (_, k) = _best(lambda: mpi_set(AK, seg.state_set.base, seg.input_set, cert.K),
                              repeats)
        mpi_txt = f"{t_mpi:7.3f} s (k*={k:2d})"
    except SetError:
        mpi_txt = "n/a (0 not in X)"
    return (f"{label:28s} {cert.s:4d} {cert.alpha:7.4f} {t_exp:11.3f} s "
            f"{rows_txt:>18s} {first_txt:>18s} {mpi_txt:>18s}")


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--repeats", type=int, default=3)
    args = ap.parse_args()
    cases = [("robot_tube_first stage 1", _robot),
             ("room thermal (3 states)", lambda: _linear(thermal_model, THERMAL_DISTURBANCE)),
             ("mass chain (12 states)", lambda: _linear(mass_chain_model, MASS_CHAIN_DISTURBANCE))]
    print(f"{'case':28s} {'s':>4s} {'alpha':>7s} {'tube+tighten':>13s} {'Omega rows':>18s} "
          f"{'first stage':>18s} {'MPI set':>18s}")
    for label, make in cases:
        print(_row(label, make(), args.repeats))


if __name__ == "__main__":
    main()
