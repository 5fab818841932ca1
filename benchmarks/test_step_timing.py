"""pytest-benchmark timings of one MPC step (not part of `make test`: run `make bench-pytest`).

Each benchmark times ``Controller.step`` at a fixed state and time after one warm-up step, for the
multi-granularity robot and the full detailed MPC, on every back end. Timings go to
pytest-benchmark's table and JSON (``--benchmark-json``), never into asserts.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from mgmpc.build import load

EXAMPLES = Path(__file__).resolve().parents[1] / "examples"
CASES = [("robot.toml", "casadi", {}), ("robot_full.toml", "casadi", {}),
         ("robot.toml", "qp", {"solver": "daqp"}), ("robot_full.toml", "qp", {"solver": "daqp"}),
         ("robot.toml", "qp", {"solver": "osqp"}), ("robot_full.toml", "qp", {"solver": "osqp"})]


@pytest.mark.parametrize(("file", "backend", "options"), CASES,
                         ids=[f"{f.removesuffix('.toml')}-{b}-{o.get('solver', 'ipopt')}"
                              for f, b, o in CASES])
def test_controller_step(benchmark, file: str, backend: str, options: dict) -> None:
    built = load(EXAMPLES / file)
    ctrl = built.controller(backend, **options)
    x0 = np.asarray(built.x0, float)
    ctrl.step(x0, 0.0)  # build caches, warm start
    x1 = built.problem.first_model.f(x0, ctrl.step(x0, 0.0).u)
    benchmark(ctrl.step, x1, 0.5)
