"""mgmpc against do-mpc on the identical full-horizon scenario tree, in one process, interleaved.

The OCP (examples/robot_scenario_full.toml): the detailed robot model over the whole horizon
(20 steps of 0.5 s), a scenario tree of three realisations ``d`` in {0, 0.05, -0.05} added to
both velocities, robust horizon 2 (9 scenarios), uniform weights, the box and input bounds, the
terminal set (at rest in the box) and the two obstacle windows on ``py``. do-mpc states it the
way its documentation does:

- a discrete-time model with ``d`` an uncertain parameter (``set_uncertainty_values``),
  ``n_robust = 2``, stage cost ``lterm`` and terminal cost ``mterm`` as in the file;
- the boxes as ``bounds`` and ``terminal_bounds`` (variable bounds), the windows as
  time-varying parameters in two nonlinear constraints ``py_lo(t) - py <= 0``,
  ``py - py_hi(t) <= 0`` (``set_nl_cons``; ``py_lo = -1``, ``py_hi = 1`` when no window is on);
- the same IPOPT tolerances as mgmpc (``tol`` 1e-9, ``acceptable_tol`` 1e-7, ``max_iter`` 500)
  and ``record_time``; otherwise do-mpc's own settings (``--dompc-warm``: also mgmpc's
  warm-start options, on its single solver).

Both closed loops run on the nominal plant (``d = 0``) from rest, one step of each in turn.
Printed: the NLP each hands IPOPT (variables, equality and inequality rows, variables with a
finite bound), per-step medians (warm steps; the cold first step apart) of the wall time of a
step, IPOPT's own wall and process time (``t_wall_total``, ``t_proc_total`` of
``solver.stats()``), iterations, process time per iteration, and the largest input difference
between the closed loops. ``--before REV`` adds mgmpc with the CasADi back end of a git revision
(5690cb2: before the variable bounds); ``--write-reference JSON`` records do-mpc's closed loop
(tests/fixtures/dompc_tree_reference.json); :func:`reference` makes the file an
``mgmpc bench --reference``. Needs do-mpc (``pip install -e ".[compare]"``). Run from the
repository root::

    .venv/bin/python benchmarks/dompc_tree.py --repeats 3 --before 5690cb2
"""

from __future__ import annotations

import argparse
import json
import os
import sys
import time
import warnings
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
PROBLEM = ROOT / "examples" / "robot_scenario_full.toml"
sys.path.insert(0, str(ROOT / "benchmarks"))
import robot_ipopt as hand  # noqa: E402 - the robot's numbers, windows and IPOPT options

M, DT, F_MAX, N, N_ROBUST = hand.M, hand.DT, hand.F_MAX, 20, 2
D_VALUES = np.array([0.0, 0.05, -0.05])
X_LB, X_UB = hand.X_LB, hand.X_UB
XF_LB, XF_UB = np.array([0.0, 0.0, -1.0, 0.0]), np.array([30.0, 0.0, 1.0, 0.0])
TOLERANCES = {k: v for k, v in hand.IPOPT.items() if k.startswith("ipopt.")
              and k not in ("ipopt.print_level", "ipopt.sb")} | {"record_time": True}
WARM = hand.WARM


def _do_mpc() -> Any:
    """do-mpc, or exit with what to install."""
    try:
        with warnings.catch_warnings():  # optional do-mpc features (ONNX, OPC UA, torch)
            warnings.simplefilter("ignore")
            import do_mpc
    except ImportError:
        sys.exit("benchmarks/dompc_tree.py needs do-mpc, which is not installed; install the "
                 "optional extra with: .venv/bin/pip install -e \".[compare]\"")
    return do_mpc


@dataclass
class Step:
    """One controller step: the input and its figures."""

    u: np.ndarray
    wall_time_s: float
    solver_wall_s: float
    solver_proc_s: float
    iterations: int
    success: bool

    @property
    def solve_time_s(self) -> float:
        """The solver's own wall time (the name ``mgmpc bench --reference`` reads)."""
        return self.solver_wall_s


def window_bounds(times: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """The ``py`` interval per node time: a window's while it is on, the box's otherwise.

    Parameters
    ----------
    times : numpy.ndarray
        Absolute node times.

    Returns
    -------
    tuple of numpy.ndarray
        Lower and upper bounds on ``py``.
    """
    lo, hi = hand._window_bounds(times, hand.WINDOWS)
    return np.maximum(lo, X_LB[2]), np.minimum(hi, X_UB[2])


class DompcTree:
    """The scenario-tree MPC in do-mpc.

    Parameters
    ----------
    warm : bool
        Add mgmpc's warm-start options to do-mpc's (one solver: its first solve has them too).
    expand : bool
        Expand do-mpc's MX graph to SX before IPOPT (CasADi's ``expand``; do-mpc's default is not
        to).
    """

    def __init__(self, warm: bool = False, expand: bool = False) -> None:
        do_mpc = _do_mpc()
        model = do_mpc.model.Model("discrete")
        px, vx, py, vy = (model.set_variable("_x", n) for n in ("px", "vx", "py", "vy"))
        Fx, Fy = (model.set_variable("_u", n) for n in ("Fx", "Fy"))
        d = model.set_variable("_p", "d")
        lo, hi = model.set_variable("_tvp", "py_lo"), model.set_variable("_tvp", "py_hi")
        model.set_rhs("px", px + DT * vx)
        model.set_rhs("vx", vx + DT / M * Fx + d)
        model.set_rhs("py", py + DT * vy)
        model.set_rhs("vy", vy + DT / M * Fy + d)
        model.setup()
        mpc = do_mpc.controller.MPC(model)
        mpc.settings.n_horizon = N
        mpc.settings.n_robust = N_ROBUST
        mpc.settings.t_step = DT
        mpc.settings.store_full_solution = False
        mpc.settings.supress_ipopt_output()
        mpc.settings.nlpsol_opts.update({**TOLERANCES, **(WARM if warm else {}),
                                         **({"expand": True} if expand else {})})
        mterm = (px - 30.0) ** 2 + 10.0 * py ** 2
        mpc.set_objective(mterm=mterm, lterm=mterm + 0.1 * Fx ** 2 + 0.1 * Fy ** 2)
        mpc.set_rterm(Fx=0.0, Fy=0.0)
        for k, name in enumerate(("px", "vx", "py", "vy")):
            mpc.bounds["lower", "_x", name], mpc.bounds["upper", "_x", name] = X_LB[k], X_UB[k]
            mpc.terminal_bounds["lower", name] = XF_LB[k]
            mpc.terminal_bounds["upper", name] = XF_UB[k]
        for name in ("Fx", "Fy"):
            mpc.bounds["lower", "_u", name], mpc.bounds["upper", "_u", name] = -F_MAX, F_MAX
        mpc.set_nl_cons("py_lo", lo - py, ub=0.0)
        mpc.set_nl_cons("py_hi", py - hi, ub=0.0)
        mpc.set_uncertainty_values(d=D_VALUES)
        tvp = mpc.get_tvp_template()

        def tvp_fun(t_now: float) -> Any:
            lo_k, hi_k = window_bounds(t_now + DT * np.arange(N + 1))
            for k in range(N + 1):
                tvp["_tvp", k, "py_lo"], tvp["_tvp", k, "py_hi"] = lo_k[k], hi_k[k]
            return tvp

        mpc.set_tvp_fun(tvp_fun)
        with warnings.catch_warnings():  # do-mpc's checks call numpy on CasADi values
            warnings.filterwarnings("ignore", category=FutureWarning, module="casadi")
            mpc.setup()
        self.mpc = mpc

    def reset(self, x0: np.ndarray | None = None) -> None:
        """Start a closed loop at ``x0`` (default rest) and time 0 (initial guess ``x0``, no
        multipliers)."""
        mpc = self.mpc
        mpc.reset_history()
        mpc.t0 = 0.0
        mpc.x0 = np.zeros(4) if x0 is None else np.asarray(x0, float)
        mpc.u0 = np.zeros(2)
        mpc.opt_x_num.master[:] = 0.0
        mpc.set_initial_guess()
        mpc.flags["initial_run"] = False

    def step(self, x: np.ndarray, t: float | None = None) -> Step:
        """``make_step`` at state ``x`` and time ``t`` (default do-mpc's own clock, which advances
        by one step per call)."""
        if t is not None:
            self.mpc.t0 = float(t)
        t0 = time.perf_counter()
        u = self.mpc.make_step(np.asarray(x, float).reshape(-1, 1))
        wall = time.perf_counter() - t0
        st = self.mpc.solver_stats
        return Step(np.asarray(u, float).reshape(-1), wall, float(st["t_wall_total"]),
                    float(st["t_proc_total"]), int(st["iter_count"]), bool(st["success"]))

    def sizes(self) -> dict[str, int]:
        """What IPOPT gets: variables, equality and inequality rows, variables with a bound."""
        mpc = self.mpc
        lbg = np.asarray(mpc.nlp_cons_lb, float).reshape(-1)
        ubg = np.asarray(mpc.nlp_cons_ub, float).reshape(-1)
        lbx = np.asarray(mpc._lb_opt_x.cat, float).reshape(-1)
        ubx = np.asarray(mpc._ub_opt_x.cat, float).reshape(-1)
        neq = int(np.sum(lbg == ubg))
        return {"variables": lbx.size, "constraints": lbg.size, "equalities": neq,
                "inequalities": lbg.size - neq,
                "bounded variables": int(np.sum(np.isfinite(lbx) | np.isfinite(ubx)))}


class MgmpcTree:
    """The same OCP through mgmpc (the file, the CasADi back end), with the same figures.

    Parameters
    ----------
    backend : type, optional
        The back-end class (default today's CasADi back end; ``--before`` gives an older one).
    """

    def __init__(self, backend: type | None = None) -> None:
        from mgmpc.build import load
        from mgmpc.controller import Controller
        from mgmpc.plugins.backends.casadi_nlp import CasadiBackend

        self.built = load(PROBLEM)
        self.ctrl = Controller(self.built.problem, backend or CasadiBackend)

    def reset(self, x0: np.ndarray) -> None:
        """Forget the warm start (``x0`` is given at each step)."""
        self.ctrl.reset()

    def step(self, x: np.ndarray, t: float) -> Step:
        """One controller step at state ``x`` and time ``t``."""
        r = self.ctrl.step(x, t)
        be = self.ctrl.backend
        # an older back end keeps no last_stats: its one solver's stats()
        st = getattr(be, "last_stats", None) or be._solver.stats()  # type: ignore[attr-defined]
        return Step(np.asarray(r.u, float), r.wall_time_s, float(st["t_wall_total"]),
                    float(st["t_proc_total"]), int(st["iter_count"]), bool(st["success"]))

    def sizes(self) -> dict[str, int]:
        """What IPOPT gets (the back end's rows and variable bounds at t = 0)."""
        be = self.ctrl.backend
        tr = be.transcription
        if not hasattr(be, "_bounds"):  # an older back end: every row a constraint, no bounds
            lbg, ubg = tr.bounds(0.0)
            neq = int(np.sum(lbg == ubg))
            return {"variables": tr.nw, "constraints": tr.ng, "equalities": neq,
                    "inequalities": tr.ng - neq, "bounded variables": 0}
        lbx, ubx, lbr, ubr = tr.box_bounds(*tr.bounds(0.0))
        neq = int(np.sum(lbr == ubr))
        return {"variables": tr.nw, "constraints": lbr.size, "equalities": neq,
                "inequalities": lbr.size - neq,
                "bounded variables": int(np.sum(np.isfinite(lbx) | np.isfinite(ubx)))}


def reference(built: Any) -> DompcTree:
    """do-mpc's controller of the problem file (``mgmpc bench --reference``)::

        mgmpc bench examples/robot_scenario_full.toml --baseline \\
            examples/robot_scenario_full.toml --backend casadi --reference benchmarks/dompc_tree.py

    Parameters
    ----------
    built : mgmpc.build.BuiltProblem
        The loaded problem: ``robot-scenario-full`` only.

    Returns
    -------
    DompcTree
    """
    if built.spec.name != "robot-scenario-full":
        raise ValueError(f"benchmarks/dompc_tree.py: no do-mpc controller for problem "
                         f"{built.spec.name!r}; expected 'robot-scenario-full' "
                         f"(examples/robot_scenario_full.toml).")
    return DompcTree()


def plant(x: np.ndarray, u: np.ndarray) -> np.ndarray:
    """The nominal robot (``d = 0``).

    Parameters
    ----------
    x : numpy.ndarray
        State ``(px, vx, py, vy)``.
    u : numpy.ndarray
        Input ``(Fx, Fy)``.

    Returns
    -------
    numpy.ndarray
    """
    return np.asarray(hand.A @ x + hand.B @ u, float)


def _backend_at(rev: str) -> type:
    """The CasADi back end as it was at git revision ``rev`` (benchmarks/ipopt_gap.py's loader)."""
    import ipopt_gap

    old = ipopt_gap._old_backend(rev)

    class Before(old):  # type: ignore[misc, valid-type]
        """The old back end under today's controller (which passes ``allow_unsafe``)."""

        def __init__(self, transcription: Any, *, allow_unsafe: bool = False, **kw: Any) -> None:
            kw["options"] = {"record_time": True, **(kw.get("options") or {})}  # stats' times
            try:
                super().__init__(transcription, allow_unsafe=allow_unsafe, **kw)
            except Exception:  # older than the option allow-lists
                super().__init__(transcription, **kw)

    return Before


def run(repeats: int = 3, steps: int = 40, warm: bool = False, expand: bool = False,
        before: str | None = None) -> dict[str, Any]:
    """The closed loops interleaved, ``repeats`` times; the records and the sizes.

    Parameters
    ----------
    repeats : int
        Closed loops per controller.
    steps : int
        Steps per closed loop.
    warm : bool
        do-mpc with mgmpc's warm-start options as well.
    expand : bool
        do-mpc's NLP expanded to SX.
    before : str, optional
        A git revision: mgmpc with the CasADi back end of that revision as a third controller.

    Returns
    -------
    dict
        ``{"sizes": {...}, "steps": {"mgmpc": [[Step, ...], ...], "do-mpc": [...]}}``.
    """
    ctrls: dict[str, Any] = {"mgmpc": MgmpcTree(), "do-mpc": DompcTree(warm, expand)}
    if before:
        ctrls[f"mgmpc@{before}"] = MgmpcTree(_backend_at(before))
    rec: dict[str, list[list[Step]]] = {k: [] for k in ctrls}
    x0 = np.zeros(4)
    for _ in range(repeats):
        xs = {k: x0.copy() for k in ctrls}
        for name, c in ctrls.items():
            c.reset(x0)
            rec[name].append([])
        for k in range(steps):
            for name, c in ctrls.items():
                r = c.step(xs[name], k * DT)
                rec[name][-1].append(r)
                xs[name] = plant(xs[name], r.u)
    return {"sizes": {k: c.sizes() for k, c in ctrls.items()}, "steps": rec}


def max_du(a: list[list[Step]], b: list[list[Step]]) -> float:
    """The largest input difference between two records of closed loops.

    Parameters
    ----------
    a, b : list of list of Step
        Closed loops (same numbers of loops and steps).

    Returns
    -------
    float
    """
    return max(float(np.max(np.abs(ra.u - rb.u))) for la, lb in zip(a, b, strict=True)
               for ra, rb in zip(la, lb, strict=True))


def summary(loops: list[list[Step]]) -> dict[str, float]:
    """Medians over the warm steps (every step but each loop's first) and over the first steps.

    Parameters
    ----------
    loops : list of list of Step
        Closed loops of one controller.

    Returns
    -------
    dict of str to float
        ``wall``, ``ipopt_wall``, ``ipopt_proc`` (s), ``iter``, ``per_iter`` (IPOPT's process time
        per iteration, s), ``iter_loop``
        (iterations per closed loop), ``first_wall``, ``first_ipopt`` (s), ``first_iter``.
    """
    warm = [r for lp in loops for r in lp[1:]]
    first = [lp[0] for lp in loops]

    def med(rs: list[Step], key: str) -> float:
        return float(np.median([getattr(r, key) for r in rs]))

    return {"wall": med(warm, "wall_time_s"), "ipopt_wall": med(warm, "solver_wall_s"),
            "ipopt_proc": med(warm, "solver_proc_s"), "iter": med(warm, "iterations"),
            "per_iter": float(np.median([r.solver_proc_s / max(r.iterations, 1) for r in warm])),
            "iter_loop": sum(r.iterations for lp in loops for r in lp) / len(loops),
            "first_wall": med(first, "wall_time_s"), "first_ipopt": med(first, "solver_wall_s"),
            "first_iter": med(first, "iterations")}


def report(out: dict[str, Any]) -> str:
    """The table of :func:`run`'s result.

    Parameters
    ----------
    out : dict
        What :func:`run` returned.

    Returns
    -------
    str
    """
    rec, sizes = out["steps"], out["sizes"]
    lines = ["NLP given to IPOPT:"]
    for name, s in sizes.items():
        lines.append(f"  {name:14s} " + ", ".join(f"{k} {v}" for k, v in s.items()))
    ref = rec["do-mpc"]
    lines.append(f"closed loops: {len(ref)} x {len(ref[0])} steps each, interleaved; max |u - u_do-mpc|: "
                 + ", ".join(f"{k} {max_du(v, ref):.1e}" for k, v in rec.items() if k != "do-mpc")
                 + "; all solved: " + ", ".join(f"{k} {all(r.success for lp in v for r in lp)}"
                                                for k, v in rec.items()))
    lines.append("warm steps (medians, ms) | first (cold) step | ratio to do-mpc")
    lines.append(f"  {'':14s} {'wall':>7s} {'ipopt wall':>10s} {'ipopt proc':>10s} {'iter':>4s} "
                 f"{'proc/iter':>9s} {'iter/loop':>9s} | {'wall':>6s} {'ipopt':>6s} {'iter':>4s} | "
                 f"{'wall':>5s} {'ipopt':>5s}")
    sums = {k: summary(v) for k, v in rec.items()}
    d = sums["do-mpc"]
    for name, m in sums.items():
        lines.append(
            f"  {name:14s} {m['wall'] * 1e3:7.2f} {m['ipopt_wall'] * 1e3:10.2f} "
            f"{m['ipopt_proc'] * 1e3:10.2f} {m['iter']:4g} {m['per_iter'] * 1e3:9.3f} "
            f"{m['iter_loop']:9g} | {m['first_wall'] * 1e3:6.1f} {m['first_ipopt'] * 1e3:6.1f} "
            f"{m['first_iter']:4g} | {m['wall'] / d['wall']:5.2f} {m['ipopt_wall'] / d['ipopt_wall']:5.2f}")
    return "\n".join(lines)


def write_reference(path: Path, steps: int = 40) -> None:
    """do-mpc's closed loop from rest as JSON (``u`` per step, the states), the reference that
    tests/test_dompc_tree.py holds mgmpc's closed loop to without do-mpc installed.

    Parameters
    ----------
    path : pathlib.Path
        Where to write.
    steps : int
        Steps of the closed loop.
    """
    do_mpc = _do_mpc()
    c = DompcTree()
    x = np.zeros(4)
    c.reset(x)
    us, xs = [], [x.tolist()]
    for _ in range(steps):
        r = c.step(x)
        if not r.success:
            sys.exit(f"do-mpc's step {len(us)} did not solve; no reference written")
        x = plant(x, r.u)
        us.append(r.u.tolist())
        xs.append(x.tolist())
    path.write_text(json.dumps({
        "what": "do-mpc's closed loop of examples/robot_scenario_full.toml from rest, nominal plant",
        "made_by": f".venv/bin/python benchmarks/dompc_tree.py --write-reference {path}",
        "do_mpc": do_mpc.__version__, "ipopt": TOLERANCES, "dt": DT, "u": us, "x": xs},
        indent=1) + "\n")


def main() -> None:
    ap = argparse.ArgumentParser(description=(__doc__ or "").splitlines()[0])
    ap.add_argument("--repeats", type=int, default=3)
    ap.add_argument("--steps", type=int, default=40)
    ap.add_argument("--before", default=None, metavar="REV",
                    help="also mgmpc with the CasADi back end of this git revision (e.g. 5690cb2)")
    ap.add_argument("--dompc-warm", action="store_true",
                    help="give do-mpc mgmpc's warm-start IPOPT options as well")
    ap.add_argument("--dompc-expand", action="store_true",
                    help="expand do-mpc's MX NLP to SX (CasADi's 'expand' option)")
    ap.add_argument("--write-reference", type=Path, default=None, metavar="JSON",
                    help="write do-mpc's closed loop (inputs, states) to JSON and stop")
    a = ap.parse_args()
    _do_mpc()
    if a.write_reference is not None:
        write_reference(a.write_reference, a.steps)
        return
    print(f"load: {os.getloadavg()[0]:.2f} {os.getloadavg()[1]:.2f} {os.getloadavg()[2]:.2f} "
          f"(1, 5, 15 min)")
    print(report(run(a.repeats, a.steps, a.dompc_warm, a.dompc_expand, a.before)))


if __name__ == "__main__":
    main()
