"""Cost of verifying every solver answer, measured in one process, interleaved.

For each problem and back end the same closed loop runs alternately with the controller's real
verification (:func:`mgmpc.verification.check_solution` on the OCP's rows, and the input-set check)
and with both replaced by no-ops; the medians of the per-step wall time and their ratio are
printed. Run from the repository root::

    .venv/bin/python benchmarks/verification_overhead.py --repeats 5
"""

from __future__ import annotations

import argparse
from pathlib import Path

import numpy as np

from mgmpc.build import load
from mgmpc.simulation import simulate
from mgmpc.verification import SolutionCheck

ROOT = Path(__file__).resolve().parents[1]
CASES = [("robot.toml", "qp", {}), ("robot.toml", "qp", {"solver": "daqp"}),
         ("robot_full.toml", "qp", {}), ("robot.toml", "casadi", {}),
         ("robot_scenario.toml", "qp", {})]


def _walls(ctrl, built, verify: bool) -> np.ndarray:  # noqa: ANN001
    if not verify:
        ctrl._verify = lambda res, x, t: SolutionCheck(bool(res.success), 0.0, 0.0, -1)
        ctrl._check_input = lambda u, x, t: None
    else:
        for name in ("_verify", "_check_input"):
            ctrl.__dict__.pop(name, None)
    r = simulate(ctrl, built.x0, built.spec.simulation.steps, t0=built.spec.simulation.t0,
                 record_predictions=False)
    return np.array([s["wall_time_s"] for s in r.steps])


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--repeats", type=int, default=5)
    a = ap.parse_args()
    print(f"{'problem':22s} {'back end':12s} {'verified ms':>12s} {'unverified ms':>14s} "
          f"{'ratio':>6s}")
    for file, backend, opts in CASES:
        built = load(ROOT / "examples" / file)
        ctrl = built.controller(backend, **opts)
        on, off = [], []
        for _ in range(a.repeats):
            on.append(_walls(ctrl, built, True))
            off.append(_walls(ctrl, built, False))
        m_on, m_off = np.median(np.concatenate(on)), np.median(np.concatenate(off))
        name = backend + (f":{opts['solver']}" if opts else "")
        print(f"{file:22s} {name:12s} {m_on * 1e3:12.3f} {m_off * 1e3:14.3f} {m_on / m_off:6.2f}")


if __name__ == "__main__":
    main()
