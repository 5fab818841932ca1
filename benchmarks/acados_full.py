"""IPOPT, SQP-RTI and acados' SQP-RTI side by side on the full problems, interleaved in one process.

Per problem file every back end's controller is built once; each repeat resets them all and runs
their closed loops side by side: step ``k`` of every controller, then step ``k + 1``, so that all
see the same machine state. Per controller: the median and 95th percentile of the wall time of
``Controller.step`` (bound update, solve, verification, extraction of the input) and the median of
the solver's own time (acados: ``time_tot``, the RTI iteration(s) in C), the iterations, the
outcomes, and the closed loop's agreement with IPOPT's (the first back end): the largest
``|du|`` over the loop and the relative difference of the closed-loop cost (the stage cost summed
along the loop). Needs the optional extra (``pip install 'mgmpc[acados]'``). From the repository
root::

    OPENBLAS_NUM_THREADS=1 .venv/bin/python benchmarks/acados_full.py --repeats 5 --json out/acados.json
"""

from __future__ import annotations

import argparse
import json
from collections import Counter
from pathlib import Path
from typing import Any

import numpy as np

from mgmpc.build import load

ROOT = Path(__file__).resolve().parents[1]
PROBLEMS = ("robot_full", "vehicle_full")
#: label -> (back end, options); the first is the reference of the agreement columns
BACKENDS: dict[str, tuple[str, dict[str, Any]]] = {
    "ipopt": ("casadi", {}),
    "sqp:daqp:rti": ("sqp", {"solver": "daqp", "mode": "rti"}),
    "acados:hpipm": ("acados", {}),
    "acados:hpipm qp_tol=1e-10": ("acados", {"options": {"qp_tol": 1e-10}}),
    "acados:hpipm SPEED_ABS": ("acados", {"options": {"hpipm_mode": "SPEED_ABS"}}),
    "acados:qpoases": ("acados", {"solver": "qpoases"}),
}


def bench_problem(name: str, labels: list[str], repeats: int) -> list[dict[str, Any]]:
    """Interleaved closed loops of ``examples/NAME.toml``, one row per back end."""
    built = load(ROOT / "examples" / f"{name}.toml")
    m, sim = built.problem.first_model, built.spec.simulation
    ctrls = [built.controller(BACKENDS[lb][0], **BACKENDS[lb][1]) for lb in labels]
    stage = ctrls[0].transcription.graph.segments[0].cost.stage
    rec = [{"wall": [], "solver": [], "iters": [], "outcomes": Counter[str]()} for _ in ctrls]
    loops: list[list[tuple[np.ndarray, float]]] = [[] for _ in ctrls]
    for rep in range(repeats):
        xs = [np.array(built.x0, float) for _ in ctrls]
        costs = [0.0 for _ in ctrls]
        us: list[list[np.ndarray]] = [[] for _ in ctrls]
        for c in ctrls:
            c.reset()
        for k in range(sim.steps):
            t = sim.t0 + k * m.dt
            for j, c in enumerate(ctrls):
                r = c.step(xs[j], t)
                d = rec[j]
                d["wall"].append(r.wall_time_s)
                d["solver"].append(r.solve_time_s)
                d["iters"].append(r.iterations)
                d["outcomes"][r.outcome] += 1
                costs[j] += float(stage(xs[j], r.u))
                us[j].append(r.u)
                xs[j] = m.f(xs[j], r.u)
        if rep == 0:
            loops = [[(np.array(u), cst)] for u, cst in zip(us, costs, strict=True)]
    u_ref, cost_ref = loops[0][0]
    rows = []
    for lb, d, lp in zip(labels, rec, loops, strict=True):
        u, cost = lp[0]
        w, s = np.asarray(d["wall"]), np.asarray(d["solver"])
        rows.append({
            "problem": name, "backend": lb, "steps": int(w.size),
            "wall_median_s": float(np.median(w)), "wall_p95_s": float(np.percentile(w, 95)),
            "solver_median_s": float(np.median(s)), "iterations_median": float(np.median(d["iters"])),
            "outcomes": dict(d["outcomes"]), "cost": cost,
            "cost_rel_diff": abs(cost - cost_ref) / abs(cost_ref),
            "max_du": float(np.max(np.abs(u - u_ref))),
        })
    return rows


def main() -> None:
    """Print one row per (problem, back end); optionally write the rows as JSON."""
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--problems", nargs="+", default=list(PROBLEMS))
    ap.add_argument("--backends", nargs="+", default=list(BACKENDS), choices=list(BACKENDS))
    ap.add_argument("--repeats", type=int, default=3)
    ap.add_argument("--json", type=Path)
    a = ap.parse_args()
    rows = [r for p in a.problems for r in bench_problem(p, a.backends, a.repeats)]
    head = (f"{'problem':<13} {'back end':<27} {'wall med':>8} {'wall p95':>8} {'solver':>7} "
            f"{'iter':>4} {'max|du|':>8} {'cost diff':>9}  outcomes")
    print(head + "\n" + "-" * len(head))
    for r in rows:
        print(f"{r['problem']:<13} {r['backend']:<27} {r['wall_median_s'] * 1e3:8.3f} "
              f"{r['wall_p95_s'] * 1e3:8.3f} {r['solver_median_s'] * 1e3:7.3f} "
              f"{r['iterations_median']:4.0f} {r['max_du']:8.1e} {r['cost_rel_diff']:9.1e}  "
              f"{r['outcomes']}")
    print("times in ms; max|du| and cost diff against the first back end's closed loop")
    if a.json:
        a.json.parent.mkdir(parents=True, exist_ok=True)
        a.json.write_text(json.dumps(rows, indent=2))


if __name__ == "__main__":
    main()
