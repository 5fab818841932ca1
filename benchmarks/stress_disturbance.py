"""Stress measurement: a problem's closed loop under plant disturbances scaled past its assumptions.

For each run the plant successor gets ``scale * d`` with ``d`` uniform in the box spanned by the
scheme's realisations (scenario tree) or declared ``[simulation].disturbance``. Counts, over all runs:
steps whose applied input leaves the first stage's input set U, steps whose accepted solution breaks
the OCP's own rows by more than the tolerance, runs that stop (InfeasibleError / SolverError), and
the largest input and state excursions. Run from the repository root::

    .venv/bin/python benchmarks/stress_disturbance.py examples/robot_scenario.toml --backend qp \
        --scale 1.2 --runs 100
"""

from __future__ import annotations

import argparse
import time

import numpy as np

from mgmpc.build import load
from mgmpc.errors import MgmpcError
from mgmpc.verification import check_solution


def _half_width(built, scale: float) -> np.ndarray:  # noqa: ANN001
    """Half-widths of the disturbance box: the file's box, else the realisations' extent (tree)."""
    from mgmpc.campaign import realisation_box

    names = built.problem.first_model.states
    d = built.spec.simulation.disturbance
    half = None if d is None else np.array([d.states.get(n, 0.0) for n in names])
    if half is None:
        half = realisation_box(built)
    return scale * (np.zeros(len(names)) if half is None else half)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("file")
    ap.add_argument("--backend", default=None)
    ap.add_argument("--scale", type=float, default=1.2)
    ap.add_argument("--runs", type=int, default=50)
    ap.add_argument("--steps", type=int, default=None)
    ap.add_argument("--tol", type=float, default=1e-6)
    a = ap.parse_args()
    built = load(a.file)
    ctrl = built.controller(a.backend)
    tr = ctrl.transcription
    plant = built.problem.first_model
    U = built.problem.stages[0].input_set
    half = _half_width(built, a.scale)
    steps = a.steps or built.spec.simulation.steps
    n_steps = n_u_out = n_bad_accept = n_stopped = n_fallback = 0
    u_max = x_max = viol_max = 0.0
    errors: dict[str, int] = {}
    claims = {"optimal": 0, "rejected": 0}
    verify = getattr(ctrl, "_verify", None)
    if verify is not None:  # count the solver answers that claim success and fail verification

        def counting(res, x, t):  # noqa: ANN001, ANN202
            chk = verify(res, x, t)
            if res.success:
                claims["optimal"] += 1
                claims["rejected"] += int(not chk.ok)
            return chk

        ctrl._verify = counting
    t_start = time.perf_counter()
    for run in range(a.runs):
        rng = np.random.default_rng(run)
        ctrl.reset()
        x, t = built.x0.copy(), built.spec.simulation.t0
        for _ in range(steps):
            try:
                r = ctrl.step(x, t)
            except MgmpcError as exc:
                n_stopped += 1
                errors[type(exc).__name__] = errors.get(type(exc).__name__, 0) + 1
                break
            n_steps += 1
            n_fallback += int(r.fallback)
            chk = check_solution(tr, r.w, x, t, a.tol)
            n_bad_accept += int(not chk.ok)
            viol_max = max(viol_max, chk.max_scaled)
            if not np.all(np.isfinite(r.u)) or U.violation(r.u) > a.tol:
                n_u_out += 1
            u_max = max(u_max, float(np.max(np.abs(r.u))))
            x = plant.f(x, r.u) + rng.uniform(-half, half)
            x_max = max(x_max, float(np.max(np.abs(x))))
            t += plant.dt
    wall = time.perf_counter() - t_start
    print(f"{a.file} backend={ctrl.backend.name}:{getattr(ctrl.backend, 'solver_name', '')} "
          f"scale={a.scale} runs={a.runs} steps/run={steps}")
    print(f"  steps applied: {n_steps}, fallbacks: {n_fallback}, runs stopped: {n_stopped} {errors}")
    print(f"  applied inputs outside U: {n_u_out} (largest |u| {u_max:.3g})")
    print(f"  solver answers claiming success: {claims['optimal']}, rejected by verification: "
          f"{claims['rejected']}")
    print(f"  applied solutions breaking the OCP rows by > {a.tol:g} (scaled): {n_bad_accept} "
          f"(largest scaled violation {viol_max:.3g})")
    print(f"  largest |x_i| of the plant: {x_max:.3g}; wall {wall:.1f} s")


if __name__ == "__main__":
    main()
