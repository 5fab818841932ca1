"""The IPOPT gap before / after, in one process, interleaved: framework vs hand-written MPC.

For the multi-granularity robot (examples/robot.toml) and the full MPC (examples/robot_full.toml)
three controllers run the same closed loop step by step: the CasADi back end as it was at a git
revision (``--before``, loaded from ``git show REV:plugins/backends/casadi_nlp.py``), the current
one, and the hand-written CasADi/IPOPT controller of benchmarks/robot_ipopt.py. Printed per problem:
median wall and solver time per step, median and total IPOPT iterations, first (cold) step, and
the ratio of each framework controller to the hand-written one. Run from the repository root::

    .venv/bin/python benchmarks/ipopt_gap.py --before 5690cb2 --repeats 5
"""

from __future__ import annotations

import argparse
import importlib.util
import subprocess
import sys
import tempfile
from pathlib import Path
from typing import Any

import numpy as np

from mgmpc.build import load
from mgmpc.controller import Controller

ROOT = Path(__file__).resolve().parents[1]


def _module(path: Path, name: str) -> Any:
    spec = importlib.util.spec_from_file_location(name, path)
    assert spec is not None and spec.loader is not None
    mod = importlib.util.module_from_spec(spec)
    sys.modules[name] = mod
    spec.loader.exec_module(mod)
    return mod


def _old_backend(rev: str) -> type:
    src = subprocess.run(["git", "show", f"{rev}:plugins/backends/casadi_nlp.py"], cwd=ROOT,
                         check=True, capture_output=True, text=True).stdout
    tmp = Path(tempfile.mkdtemp()) / "casadi_nlp_before.py"
    tmp.write_text(src)
    return _module(tmp, "casadi_nlp_before").CasadiBackend  # type: ignore[no-any-return]


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--before", default="5690cb2", help="git revision of the 'before' back end")
    ap.add_argument("--repeats", type=int, default=3)
    a = ap.parse_args()
    hand = _module(ROOT / "benchmarks" / "robot_ipopt.py", "robot_ipopt")
    from mgmpc.plugins.backends.casadi_nlp import CasadiBackend

    Before = _old_backend(a.before)
    for file in ("robot.toml", "robot_full.toml"):
        built = load(ROOT / "examples" / file)
        ctrls = {"before": Controller(built.problem, Before),
                 "after": Controller(built.problem, CasadiBackend),
                 "hand-written": hand.reference(built)}
        rec: dict[str, dict[str, list[float]]] = {k: {"wall": [], "solver": [], "it": [],
                                                      "first": []} for k in ctrls}
        f = built.problem.first_model.f
        for _ in range(a.repeats):
            xs = {k: np.array(built.x0, float) for k in ctrls}
            for c in ctrls.values():
                c.reset()
            for k in range(built.spec.simulation.steps):
                t = k * built.problem.first_model.dt
                for name, c in ctrls.items():
                    r = c.step(xs[name], t)
                    xs[name] = f(xs[name], r.u)
                    d = rec[name]
                    (d["first"] if k == 0 else d["wall"]).append(r.wall_time_s)
                    if k:
                        d["solver"].append(r.solve_time_s)
                    d["it"].append(r.iterations)
        ref = np.median(rec["hand-written"]["wall"])
        ref_s = np.median(rec["hand-written"]["solver"])
        print(f"{file}: {a.repeats} x {built.spec.simulation.steps} steps (warm steps; first step "
              f"apart)")
        print(f"  {'controller':13s} {'wall med ms':>11s} {'solver med ms':>13s} {'iter med':>8s} "
              f"{'iter/loop':>9s} {'first ms':>8s} {'wall/hand':>9s} {'solver/hand':>11s}")
        for name, d in rec.items():
            w, s = np.median(d["wall"]), np.median(d["solver"])
            print(f"  {name:13s} {w * 1e3:11.3f} {s * 1e3:13.3f} {np.median(d['it']):8g} "
                  f"{sum(d['it']) / a.repeats:9g} {np.median(d['first']) * 1e3:8.1f} "
                  f"{w / ref:9.2f} {s / ref_s:11.2f}")


if __name__ == "__main__":
    main()
