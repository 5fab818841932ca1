"""Closed-loop cost and per-step figures of the SQP back end against IPOPT, MG against full MPC.

For each pair of problem files (multi-granularity, full) and each back end, one closed loop of the
file's length (``BuiltProblem.simulate``: the file's settings); printed per row: steps to the
target, closed-loop cost (the first stage's stage cost summed along the loop), MG / full cost,
median wall and solver time per step, the outcomes (every applied input is a verified answer
unless it says "shifted candidate"). ``mgmpc bench`` gives the interleaved timings; this gives the
costs that bench does not. Run from the repository root::

    OPENBLAS_NUM_THREADS=1 .venv/bin/python benchmarks/sqp_closed_loop.py
"""

from __future__ import annotations

import argparse
from pathlib import Path

import numpy as np

from mgmpc.build import load

ROOT = Path(__file__).resolve().parents[1]
PAIRS = {"vehicle": ("vehicle", "vehicle_full"), "quadrotor": ("quadrotor", "quadrotor_full"),
         "robot_drag": ("robot_drag", None)}
BACKENDS = ("casadi", "sqp:daqp:rti", "sqp:daqp:sqp")


def run(name: str, backend: str) -> dict[str, object]:
    """One closed loop of ``examples/NAME.toml`` on ``backend``."""
    built = load(ROOT / "examples" / f"{name}.toml")
    res = built.simulate(built.controller(backend), record_predictions=False)
    s = res.summary()
    return {"cost": res.closed_loop_cost(), "to_target": res.steps_to_target(),
            "wall": float(np.median([st["wall_time_s"] for st in res.steps])),
            "solver": s["solve_time_median_s"], "outcomes": s["outcomes"]}


def main() -> None:
    """Print one row per (system, back end, problem)."""
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--systems", nargs="*", default=list(PAIRS))
    ap.add_argument("--backends", nargs="*", default=list(BACKENDS))
    args = ap.parse_args()
    print(f"{'system':11s} {'back end':14s} {'problem':5s} {'target':>6s} {'cost':>10s} "
          f"{'MG/full':>7s} {'wall ms':>8s} {'solver ms':>9s}  outcomes")
    for system in args.systems:
        mg, full = PAIRS[system]
        for backend in args.backends:
            a = run(mg, backend)
            b = run(full, backend) if full else None
            for label, r in (("MG", a), ("full", b)):
                if r is None:
                    continue
                ratio = f"{a['cost'] / b['cost']:.4f}" if b and label == "MG" else ""  # type: ignore[operator]
                print(f"{system:11s} {backend:14s} {label:5s} {str(r['to_target']):>6s} "
                      f"{r['cost']:10.3f} {ratio:>7s} {1e3 * r['wall']:8.3f} "  # type: ignore[operator]
                      f"{1e3 * r['solver']:9.3f}  {r['outcomes']}")  # type: ignore[operator]


if __name__ == "__main__":
    main()
