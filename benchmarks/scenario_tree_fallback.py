"""The shifted candidate for scenario trees along the closed loop of ``robot_scenario.toml``.

Run: ``.venv/bin/python benchmarks/scenario_tree_fallback.py`` (about a minute on two busy cores).
At every one of the 40 steps of the nominal closed loop, the candidate for the next OCP is built
for several realised disturbances and checked against that OCP (``Transcription.violation``, the
controller's acceptance test). Prints, per disturbance, how many candidates are feasible (1e-6) and
the worst violation; which repair tier the re-branched leaves needed; and the candidate's time
next to the solve time (timings are informative only; the machine is shared).
"""

from __future__ import annotations

import collections
import time
from pathlib import Path

import numpy as np

import mgmpc.shift as shift
from mgmpc.build import load

EXAMPLES = Path(__file__).resolve().parents[1] / "examples"


def main() -> None:
    """Print the table."""
    built = load(EXAMPLES / "robot_scenario.toml")
    ctrl = built.controller()
    tr, model = ctrl.transcription, ctrl.graph.root.model
    D = np.asarray(ctrl.graph.root.tree.realisations, float)
    cases = {"d_0": D[0], "d_1": D[1], "d_2": D[2], "d_1 / 2": 0.5 * D[1],
             "0.3 d_1 + 0.7 d_2": 0.3 * D[1] + 0.7 * D[2], "1.2 d_1": 1.2 * D[1]}
    repair, sizes = shift.repair, []

    def counted(*args):  # noqa: ANN002, ANN202
        sizes.append(args[-1].size)
        return repair(*args)

    shift.repair = counted  # type: ignore[assignment]
    feasible: collections.Counter[str] = collections.Counter()
    worst: dict[str, float] = collections.defaultdict(float)
    tiers: collections.Counter[str] = collections.Counter()
    t_cand, t_solve = [], []
    # columns of one tree leaf and the coarse copy below it: a larger repair also frees the input
    # of the node the leaves hang from, and all its subtrees
    copy = ctrl.graph.leaves()[0]
    chain = [ctrl.graph.segments[copy].parent, copy]
    leaf_columns = sum(tr.layouts[i].X.size + tr.layouts[i].U.size
                       + (0 if tr.layouts[i].W is None else tr.layouts[i].W.size) for i in chain)
    x, t = built.x0.copy(), 0.0
    for _ in range(40):
        t0 = time.perf_counter()
        r = ctrl.step(x, t)
        t_solve.append(time.perf_counter() - t0)
        x_nom = model.f(x, r.u)
        for name, d in cases.items():
            sizes.clear()
            t0 = time.perf_counter()
            cand = shift.shifted_candidate(tr, r.w, t, x_meas=x_nom + d)
            t_cand.append(time.perf_counter() - t0)
            v = float(tr.violation(cand.w, x_nom + d, t + 0.5).max())
            feasible[name] += v <= 1e-6
            worst[name] = max(worst[name], v)
            tiers["re-roll only" if not sizes else
                  "leaf LP" if max(sizes) <= leaf_columns else "node LP"] += 1
        x, t = x_nom, t + 0.5
    shift.repair = repair  # type: ignore[assignment]
    for name in cases:
        print(f"{name:18s} feasible {feasible[name]:2d}/40  worst violation {worst[name]:.3g}")
    print("re-branched leaves needed:", dict(tiers))
    print(f"candidate median {1e3 * np.median(t_cand):.0f} ms (max {1e3 * np.max(t_cand):.0f}), "
          f"solve median {1e3 * np.median(t_solve):.0f} ms")


if __name__ == "__main__":
    main()
