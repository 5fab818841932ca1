"""The shifted candidate's small NLPs built once vs per call, in one process, interleaved.

The shift (framework/shift.py) solves small IPOPT NLPs for nonlinear models and projections
(``find_input``, ``lift_input``, the exact-shift lift, the multi-rate refinement). They are built
once per (model, projection, set shapes) and cached, the numbers of a call being NLP parameters.
This script compares the current module with the module as it was at a git revision
(``--before``, loaded from ``git show REV:framework/shift.py``): the shifted candidate of the
closed loop's first solution, ``--repeats`` times each, alternating. Printed: median and total
time per candidate of each, their ratio, and the largest difference between the two candidates.
Run from the repository root::

    .venv/bin/python benchmarks/shift_nlp_cache.py --before main --repeats 40
"""

from __future__ import annotations

import argparse
import importlib.util
import subprocess
import sys
import tempfile
import time
from pathlib import Path
from typing import Any

import numpy as np

from mgmpc import shift
from mgmpc.build import load
from mgmpc.controller import Controller

ROOT = Path(__file__).resolve().parents[1]


def _old_shift(rev: str) -> Any:
    """framework/shift.py as it was at ``rev``, as a separate module."""
    src = subprocess.run(["git", "show", f"{rev}:framework/shift.py"], cwd=ROOT, check=True,
                         capture_output=True, text=True).stdout
    path = Path(tempfile.mkdtemp()) / "shift_before.py"
    path.write_text(src)
    spec = importlib.util.spec_from_file_location("mgmpc_shift_before", path)
    assert spec is not None and spec.loader is not None
    mod = importlib.util.module_from_spec(spec)
    sys.modules["mgmpc_shift_before"] = mod
    spec.loader.exec_module(mod)
    return mod


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--before", default="main", help="git revision of the per-call shift")
    ap.add_argument("--repeats", type=int, default=40)
    ap.add_argument("--example", default="robot_drag.toml")
    args = ap.parse_args()
    built = load(ROOT / "examples" / args.example)
    ctrl: Controller = built.controller()
    x0 = np.asarray(built.x0, float)
    step = ctrl.step(x0, 0.0)
    tr = ctrl.transcription
    x1 = tr.graph.segments[0].model.f(x0, step.u)
    old = _old_shift(args.before)
    times: dict[str, list[float]] = {"before": [], "after": []}
    diff = 0.0
    for _ in range(args.repeats):
        t0 = time.perf_counter()
        a = old.shifted_candidate(tr, step.w, 0.0, x_meas=x1)
        t1 = time.perf_counter()
        b = shift.shifted_candidate(tr, step.w, 0.0, x_meas=x1)
        t2 = time.perf_counter()
        times["before"].append(t1 - t0)
        times["after"].append(t2 - t1)
        diff = max(diff, float(np.max(np.abs(a.w - b.w))))
        if a.failures != b.failures:
            raise SystemExit(f"the failures differ: {a.failures} vs {b.failures}")
    med = {k: float(np.median(v)) for k, v in times.items()}
    for k, v in times.items():
        print(f"{k:>6}: median {1e3 * med[k]:.2f} ms, total {sum(v):.3f} s over {len(v)} candidates")
    print(f"ratio before/after (median): {med['before'] / med['after']:.1f}x; "
          f"largest |w_before - w_after| = {diff:.3g}")


if __name__ == "__main__":
    main()
