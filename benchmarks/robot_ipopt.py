"""A hand-written CasADi/IPOPT controller of the robot OCP: the baseline the framework is held to.

The same OCPs as ``examples/robot.toml`` (multi-granularity: detailed double integrator for 5 steps,
projection, coarse single integrator for 15 steps, exact-shift rows) and
``examples/robot_full.toml`` (detailed model over 20 steps), written the way a competent CasADi
user writes an MPC without mgmpc:

- one SX decision vector, every box on a single variable (state, input, terminal and obstacle
  bounds) as ``lbx``/``ubx``, only dynamics, initial condition, links and the exact-shift rows as
  ``g``;
- one ``nlpsol`` built once; the obstacle windows change only ``lbx``/``ubx``/``lbg``/``ubg``;
- a cold first solve with IPOPT's defaults (a second solver, warm-start options, for every later
  step: the previous primal solution shifted by one step and the previous multipliers);
- the solver's own time from CasADi's ``stats()`` (``record_time``), beside the call's wall time.

The numbers are copied from the problem files (and the coarse stage's tightening from the scheme:
velocity bound ``dt F_max / (2 m) = 1.5`` m/s, obstacles enlarged by 0.1 m). The closed loop equals
the framework's to about 1e-6 (tests/benchmarks/test_robot_ipopt_baseline.py).

``mgmpc bench examples/robot.toml --baseline examples/robot_full.toml --reference
benchmarks/robot_ipopt.py`` runs it interleaved with the framework's controllers; this module's
:func:`reference` is the entry point it calls. Run alone::

    .venv/bin/python benchmarks/robot_ipopt.py --repeats 3
"""

from __future__ import annotations

import argparse
import time
from dataclasses import dataclass
from typing import Any

import casadi as ca
import numpy as np

M, DT, F_MAX = 0.5, 0.5, 3.0
A = np.array([[1, DT, 0, 0], [0, 1, 0, 0], [0, 0, 1, DT], [0, 0, 0, 1]], float)
B = np.array([[0, 0], [DT / M, 0], [0, 0], [0, DT / M]], float)
X_LB, X_UB = np.array([0.0, -3.0, -1.0, -3.0]), np.array([30.0, 3.0, 1.0, 3.0])
U_LB, U_UB = np.full(2, -F_MAX), np.full(2, F_MAX)
Q, R = np.diag([1.0, 0.0, 10.0, 0.0]), np.diag([0.1, 0.1])
X_REF = np.array([30.0, 0.0, 0.0, 0.0])
# coarse stage: z = (px, py), v = (vx, vy); v bounded by dt F_max / (2 m) (scheme tightening)
VB = DT * F_MAX / M / 2.0
Z_LB, Z_UB = np.array([0.0, -1.0]), np.array([30.0, 1.0])
QC, RC = np.eye(2), np.eye(2)
Z_REF = np.array([30.0, 0.0])
# obstacle windows: (t_start, t_end, py_lo, py_hi) while active; the coarse part enlarges them by
# 0.1 m on the side that cuts the state box (py <= 1 and py >= -1 coincide with the box)
WINDOWS = [(3.0, 3.5, 0.4, 1.0), (7.0, 7.5, -1.0, -0.3)]
WINDOWS_COARSE = [(3.0, 3.5, 0.5, 1.0), (7.0, 7.5, -1.0, -0.4)]
EPS_T = 1e-9  # window ends widened as in mgmpc (TimeVaryingSet.rhs)

IPOPT = {"ipopt.print_level": 0, "ipopt.sb": "yes", "print_time": False, "record_time": True,
         "ipopt.tol": 1e-9, "ipopt.acceptable_tol": 1e-7, "ipopt.max_iter": 500}
# warm-start options tuned on this OCP (the same as mgmpc's defaults, so that the comparison is
# of the formulation, not of the options)
WARM = {"ipopt.warm_start_init_point": "yes", "ipopt.warm_start_bound_push": 1e-6,
        "ipopt.warm_start_mult_bound_push": 1e-4, "ipopt.mu_init": 1e-8}


@dataclass
class Step:
    """One step: the input and the figures ``mgmpc bench`` reads."""

    u: np.ndarray
    wall_time_s: float
    solve_time_s: float
    iterations: int
    success: bool


def _window_bounds(times: np.ndarray, windows: list[tuple[float, float, float, float]]
                   ) -> tuple[np.ndarray, np.ndarray]:
    """Per node time, the py interval that the active windows impose (inf where none)."""
    lo, hi = np.full(times.size, -np.inf), np.full(times.size, np.inf)
    for t0, t1, a, b in windows:
        on = (times >= t0 - EPS_T) & (times <= t1 + EPS_T)
        lo[on] = np.maximum(lo[on], a)
        hi[on] = np.minimum(hi[on], b)
    return lo, hi


class HandWrittenMPC:
    """The robot MPC in plain CasADi.

    Parameters
    ----------
    variant : str
        ``"mg"`` (examples/robot.toml) or ``"full"`` (examples/robot_full.toml).
    kf : int
        Total horizon in steps (the files: 20; the multi-granularity OCP keeps 5 detailed steps).
    options : dict, optional
        IPOPT options over :data:`IPOPT` (both solvers).
    """

    def __init__(self, variant: str, kf: int = 20, options: dict[str, Any] | None = None) -> None:
        if variant not in ("mg", "full"):
            raise ValueError(f"variant must be 'mg' or 'full', found {variant!r}")
        self.variant = variant
        x0 = ca.SX.sym("x0", 4)
        nd = kf if variant == "full" else 5
        X = ca.SX.sym("X", 4, nd + 1)
        # the multi-granularity OCP has the switch input u(ks) as well
        U = ca.SX.sym("U", 2, nd if variant == "full" else nd + 1)
        parts = [ca.vec(X), ca.vec(U)]
        g = [X[:, 0] - x0]
        for k in range(nd):
            g.append(X[:, k + 1] - (ca.mtimes(A, X[:, k]) + ca.mtimes(B, U[:, k])))
        J = ca.SX(0)
        for k in range(nd):
            dx = X[:, k] - X_REF
            J += ca.bilin(Q, dx, dx) + ca.bilin(R, U[:, k], U[:, k])
        dx = X[:, nd] - X_REF
        J += ca.bilin(Q, dx, dx)
        # bounds, in the order of the decision vector
        lbX, ubX = np.tile(X_LB[:, None], (1, nd + 1)), np.tile(X_UB[:, None], (1, nd + 1))
        lbX[:, 0], ubX[:, 0] = -np.inf, np.inf  # node 0 is the measurement (equality row)
        if variant == "full":  # terminal set: at rest anywhere in the box
            lbX[[1, 3], nd] = ubX[[1, 3], nd] = 0.0
        lbU, ubU = np.tile(U_LB[:, None], (1, U.shape[1])), np.tile(U_UB[:, None], (1, U.shape[1]))
        lb, ub = [lbX.T.ravel(), lbU.T.ravel()], [ubX.T.ravel(), ubU.T.ravel()]
        n = X.numel() + U.numel()
        py_idx = [4 * np.arange(1, nd + 1) + 2]  # py of the detailed nodes after the measurement
        py_times = [DT * np.arange(1, nd + 1)]
        py_windows = [WINDOWS]
        self._g_win: tuple[int, np.ndarray] | None = None
        if variant == "mg":
            nc = kf - nd
            Z = ca.SX.sym("Z", 2, nc + 1)
            V = ca.SX.sym("V", 2, nc)
            Wsh = ca.SX.sym("W", 2)  # exact shift: the detailed input after the switch
            parts += [ca.vec(Z), ca.vec(V), Wsh]
            xs = ca.mtimes(A, X[:, nd]) + ca.mtimes(B, U[:, nd])  # detailed successor of x(ks)
            g.append(ca.vertcat(Z[:, 0] - X[[0, 2], nd], V[:, 0] - X[[1, 3], nd]))  # projection
            g.append(ca.vertcat(Z[:, 1] - xs[[0, 2]], V[:, 1] - xs[[1, 3]]))  # exact shift
            # the successor xs (the detailed node ks + 1) must lie in the detailed state set
            self._g_win = (sum(int(e.shape[0]) for e in g) + 2, np.array([DT * (nd + 1)]))
            g.append(xs)
            for k in range(nc):
                g.append(Z[:, k + 1] - (Z[:, k] + DT * V[:, k]))
            for k in range(nc):
                dz = Z[:, k] - Z_REF
                J += ca.bilin(QC, dz, dz) + ca.bilin(RC, V[:, k], V[:, k])
            dz = Z[:, nc] - Z_REF
            J += ca.bilin(QC, dz, dz)
            lb += [np.tile(Z_LB, nc + 1), np.full(2 * nc, -VB), U_LB]
            ub += [np.tile(Z_UB, nc + 1), np.full(2 * nc, VB), U_UB]
            base = 4 * (nd + 1) + 2 * U.shape[1]
            py_idx.append(base + 2 * np.arange(nc + 1) + 1)
            py_times.append(DT * (nd + np.arange(nc + 1)))
            py_windows.append(WINDOWS_COARSE)
            n += Z.numel() + V.numel() + 2
        w = ca.vertcat(*parts)
        gg = ca.vertcat(*g)
        self.n, self.ng = n, int(gg.shape[0])
        self._lbx0, self._ubx0 = np.concatenate(lb), np.concatenate(ub)
        self._lbg0, self._ubg0 = np.zeros(self.ng), np.zeros(self.ng)
        if self._g_win is not None:
            r = self._g_win[0] - 2
            self._lbg0[r: r + 4], self._ubg0[r: r + 4] = X_LB, X_UB
        self._py = [(idx, tt, win) for idx, tt, win in zip(py_idx, py_times, py_windows, strict=True)]
        nlp = {"x": w, "p": x0, "f": J, "g": gg}
        opts = {**IPOPT, **(options or {})}
        self._cold = ca.nlpsol("hand_cold", "ipopt", nlp, opts)
        self._warm = ca.nlpsol("hand_warm", "ipopt", nlp, {**opts, **WARM, **(options or {})})
        self._neq = int(np.sum(self._lbg0 == self._ubg0))
        self._u_idx = np.array([4 * (nd + 1), 4 * (nd + 1) + 1])
        self._shift = self._shift_index(nd)
        self.reset()

    def _shift_index(self, nd: int) -> np.ndarray:
        """``w_next[i] = w[shift[i]]``: every trajectory moved one node, its last node repeated."""
        idx = np.arange(self.n)
        Xi = idx[: 4 * (nd + 1)].reshape(nd + 1, 4)
        nu = nd if self.variant == "full" else nd + 1
        Ui = idx[4 * (nd + 1): 4 * (nd + 1) + 2 * nu].reshape(nu, 2)
        out = [np.r_[Xi[1:], Xi[-1:]].ravel(), np.r_[Ui[1:], Ui[-1:]].ravel()]
        if self.variant == "mg":
            o = 4 * (nd + 1) + 2 * nu
            nc = (self.n - o - 2) // 4
            Zi = idx[o: o + 2 * (nc + 1)].reshape(nc + 1, 2)
            Vi = idx[o + 2 * (nc + 1): o + 4 * nc + 2].reshape(nc, 2)
            out += [np.r_[Zi[1:], Zi[-1:]].ravel(), np.r_[Vi[1:], Vi[-1:]].ravel(), idx[-2:]]
        return np.concatenate(out)

    def sizes(self) -> dict[str, int]:
        """Variables and constraint rows (``g``; the boxes are variable bounds)."""
        return {"variables": self.n, "constraints": self.ng, "equalities": self._neq,
                "inequalities": self.ng - self._neq}

    def reset(self) -> None:
        """Forget the warm start."""
        self._w: np.ndarray | None = None
        self._lam_x: np.ndarray | None = None
        self._lam_g: np.ndarray | None = None

    def bounds(self, t: float) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
        """``lbx, ubx, lbg, ubg`` at absolute time ``t`` (the obstacle windows)."""
        lbx, ubx = self._lbx0.copy(), self._ubx0.copy()
        for idx, tt, win in self._py:
            lo, hi = _window_bounds(t + tt, win)
            lbx[idx] = np.maximum(lbx[idx], lo)
            ubx[idx] = np.minimum(ubx[idx], hi)
        lbg, ubg = self._lbg0, self._ubg0
        if self._g_win is not None:
            row, tt = self._g_win
            lo, hi = _window_bounds(t + tt, WINDOWS)
            lbg, ubg = lbg.copy(), ubg.copy()
            lbg[row] = max(lbg[row], lo[0])
            ubg[row] = min(ubg[row], hi[0])
        return lbx, ubx, lbg, ubg

    def step(self, x: np.ndarray, t: float) -> Step:
        """Solve at state ``x`` and time ``t``; the first input and the figures."""
        t_wall = time.perf_counter()
        lbx, ubx, lbg, ubg = self.bounds(t)
        if self._w is None:
            solver = self._cold
            sol = solver(x0=np.zeros(self.n), p=x, lbx=lbx, ubx=ubx, lbg=lbg, ubg=ubg)
        else:
            solver = self._warm
            sol = solver(x0=self._w[self._shift], p=x, lbx=lbx, ubx=ubx, lbg=lbg, ubg=ubg,
                         lam_x0=self._lam_x, lam_g0=self._lam_g)
        st = solver.stats()
        w = np.asarray(sol["x"], float).reshape(-1)
        self._w = w
        self._lam_x = np.asarray(sol["lam_x"], float).reshape(-1)
        self._lam_g = np.asarray(sol["lam_g"], float).reshape(-1)
        return Step(u=w[self._u_idx], wall_time_s=time.perf_counter() - t_wall,
                    solve_time_s=float(st["t_wall_total"]), iterations=int(st["iter_count"]),
                    success=bool(st["success"]))


def reference(built: Any) -> HandWrittenMPC:
    """The hand-written controller of a problem file (``mgmpc bench --reference``).

    Parameters
    ----------
    built : mgmpc.build.BuiltProblem
        The loaded problem: ``robot`` or ``robot_full``.

    Returns
    -------
    HandWrittenMPC
        Its hand-written counterpart.
    """
    variants = {"robot": "mg", "robot_full": "full"}
    name = built.spec.name
    if name not in variants:
        raise ValueError(f"benchmarks/robot_ipopt.py: no hand-written controller for problem "
                         f"{name!r}; expected one of {sorted(variants)}.")
    return HandWrittenMPC(variants[name], kf=sum(st.steps for st in built.spec.stages))


def closed_loop(ctrl: Any, steps: int = 40, x0: np.ndarray | None = None) -> list[Any]:
    """Run ``steps`` steps from ``x0`` (default rest at the origin) on the detailed model."""
    x = np.zeros(4) if x0 is None else np.asarray(x0, float)
    out = []
    for k in range(steps):
        r = ctrl.step(x, k * DT)
        out.append(r)
        x = A @ x + B @ r.u
    return out


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--repeats", type=int, default=3)
    a = ap.parse_args()
    for variant in ("mg", "full"):
        c = HandWrittenMPC(variant)
        walls, solver, iters = [], [], []
        for _ in range(a.repeats):
            c.reset()
            rs = closed_loop(c)
            walls += [r.wall_time_s for r in rs]
            solver += [r.solve_time_s for r in rs]
            iters += [r.iterations for r in rs]
        print(f"{variant:5s} wall median {np.median(walls) * 1e3:.3f} ms, solver median "
              f"{np.median(solver) * 1e3:.3f} ms, iterations median {np.median(iters):g}, "
              f"first step {walls[0] * 1e3:.1f} ms")


if __name__ == "__main__":
    main()
