"""Conic back end: the transcription as one DPP-parametrised cvxpy problem, built once.

The transcription is ``min f(w, p) s.t. lbg(t) <= g(w, p) <= ubg(t)`` with ``p`` the measured
state. For linear stages ``f`` is quadratic and ``g`` affine in ``(w, p)``; this back end checks
both symbolically (as the QP back end does), evaluates the constant matrices once and writes, with
``v = [w; x]`` (``x`` a copy of the measured state):

    min 1/2 v'Hv + c'v + f0 + (norm costs)
    s.t. x == x0                                    (x0: a cvxpy Parameter)
         A_eq v == b_eq,  A_lo v >= b_lo,  A_hi v <= b_hi        (constant rows)
         active * (A_win v - b_win) <= 1 - active   (window rows; active: a 0/1 Parameter)
         ||v[idx]||_2 <= r                          (second-order-cone rows, docs/backends.md)

An inactive window row reads ``0 <= 1``: exact (no big-M), and strictly feasible, so an interior
point method sees no degenerate row. The problem is DPP (``problem.is_dpp()`` is asserted), so
cvxpy canonicalises it once, at build; a step sets the two Parameters, and cvxpy only evaluates
the (affine) map from parameters to the solver's data before the conic solver runs. Where the
time goes is recorded per step in :attr:`SolveResult.extra <mgmpc.backend.SolveResult>`
(``data_s``: cvxpy's per-step data assembly; ``solver_s``: the solver's own time).

The conic solver is chosen from those installed (:data:`SOLVERS`), Clarabel by default.
"""

from __future__ import annotations

import functools
import time
import warnings
from typing import Any, ClassVar

import casadi as ca
import numpy as np

from mgmpc.backend import Backend, SolveResult
from mgmpc.backend_options import Opt, check_options, check_solver_name
from mgmpc.errors import BackendError, ConfigError
from mgmpc.qp_form import refuse_nonaffine, refuse_nonquadratic
from mgmpc.sets.timevarying import within
from mgmpc.transcription import Transcription

__all__ = ["CvxpyBackend", "SOLVERS", "DEFAULT_SOLVER", "STATUSES"]

#: Conic solvers this back end drives (mgmpc name -> cvxpy name); those installed are offered.
SOLVERS: dict[str, str] = {"clarabel": "CLARABEL", "scs": "SCS", "ecos": "ECOS"}
#: Clarabel: interior point, second-order cones, exact quadratic objectives, no tuning needed.
DEFAULT_SOLVER = "clarabel"

#: cvxpy's statuses -> (claimed success, the words :func:`mgmpc.backend.classify_status` reads).
STATUSES: dict[str, tuple[bool, str]] = {
    "optimal": (True, "optimal"),
    "optimal_inaccurate": (True, "optimal (inaccurate)"),
    "infeasible": (False, "infeasible"),
    "infeasible_inaccurate": (False, "infeasible (inaccurate)"),
    "unbounded": (False, "unbounded"),
    "unbounded_inaccurate": (False, "unbounded (inaccurate)"),
    "infeasible_or_unbounded": (False, "infeasible or unbounded"),
    "user_limit": (False, "iteration or time limit (user_limit)"),
    "solver_error": (False, "solver error"),
}

_TOL, _FLAG, _COUNT = Opt("number", lo=0.0), Opt("bool"), Opt("int", lo=1)
#: Per solver, the settings a problem file may give (tolerances, limits, verbosity).
_OPTIONS: dict[str, dict[str, Opt]] = {
    "clarabel": {
        **dict.fromkeys(("tol_gap_abs", "tol_gap_rel", "tol_feas", "tol_infeas_abs",
                         "tol_infeas_rel", "tol_ktratio", "time_limit", "static_regularization_constant"),
                        _TOL),
        "max_iter": _COUNT,
        **dict.fromkeys(("verbose", "presolve_enable", "equilibrate_enable"), _FLAG),
    },
    "scs": {
        **dict.fromkeys(("eps_abs", "eps_rel", "eps_infeas", "time_limit_secs", "alpha",
                         "scale"), _TOL),
        "max_iters": _COUNT,
        **dict.fromkeys(("verbose", "normalize", "adaptive_scale"), _FLAG),
    },
    "ecos": {
        **dict.fromkeys(("abstol", "reltol", "feastol"), _TOL),
        "max_iters": _COUNT,
        "verbose": _FLAG,
    },
}
_DEFAULTS: dict[str, dict[str, Any]] = {
    "clarabel": {"tol_gap_abs": 1e-9, "tol_gap_rel": 1e-9, "tol_feas": 1e-9},
    "scs": {"eps_abs": 1e-7, "eps_rel": 1e-7, "max_iters": 20000},
    "ecos": {"abstol": 1e-9, "reltol": 1e-9, "feastol": 1e-9},
}
_LIMIT_KEY = {"clarabel": "max_iter", "scs": "max_iters", "ecos": "max_iters"}


@functools.cache  # cvxpy probes every solver's import (about 0.14 s): once per process
def installed_solvers() -> tuple[str, ...]:
    """The solvers of :data:`SOLVERS` that cvxpy finds installed."""
    import cvxpy as cp

    have = set(cp.installed_solvers())
    return tuple(k for k, v in SOLVERS.items() if v in have)


def _dense(M: ca.DM) -> np.ndarray:
    return np.asarray(ca.DM(M).full(), float)


class CvxpyBackend(Backend):
    """Linear stages, polytopic and second-order-cone sets, quadratic and norm costs, via cvxpy.

    Parameters
    ----------
    transcription : Transcription
        The OCP (linear models; checked to be a QP apart from its cone rows and norm costs).
    solver : str
        One of the installed :data:`SOLVERS` (``"clarabel"``, ``"scs"``, ``"ecos"``); default
        :data:`DEFAULT_SOLVER`.
    options : dict, optional
        Settings handed to the solver (its own names, e.g. ``{"max_iter": 200}`` for Clarabel),
        merged over mgmpc's defaults.
    polish : bool
        Refine each answer of a QP (no cone rows, no norm costs) on its active set
        (:meth:`polish`); default true.
    allow_unsafe : bool
        Hand settings outside :attr:`allowed_options` to the solver unchecked.
    **unknown : object
        Refused (a :class:`ConfigError` naming them).

    Raises
    ------
    ConfigError
        Unknown option, unknown or uninstalled solver.
    UnsupportedProblemError
        Nonlinear model or projection (named), non-quadratic smooth cost, nonlinear rows.
    """

    name: ClassVar[str] = "cvxpy"
    stateless: ClassVar[bool] = True  # every solve sets all parameters, warm_start=False
    linear_only: ClassVar[bool] = True
    supports_trees: ClassVar[bool] = True
    solvers: ClassVar[tuple[str, ...]] = tuple(SOLVERS)
    allowed_options: ClassVar[dict[str, dict[str, Opt]]] = _OPTIONS

    def __init__(self, transcription: Transcription, solver: str = DEFAULT_SOLVER,
                 options: dict[str, Any] | None = None, polish: bool = True, *,
                 allow_unsafe: bool = False, **unknown: object) -> None:
        if unknown:
            raise ConfigError(f"back end 'cvxpy': unknown option(s) {sorted(unknown)}; accepted: "
                              f"solver, options, polish.")
        if not isinstance(polish, bool):
            raise ConfigError(f"back end 'cvxpy': option 'polish' must be true or false, found "
                              f"{polish!r}.")
        self.polishing = polish
        #: Active-set corrections tried by :meth:`polish` before it gives up.
        self.polish_rounds = 8
        solver = check_solver_name(solver, self.solvers, who="back end 'cvxpy'")
        have = installed_solvers()
        if solver not in have:
            raise ConfigError(f"back end 'cvxpy': solver '{solver}' is not installed; installed: "
                              f"{list(have)}; install it (pip install {solver}) or choose one of "
                              f"those.")
        checked = check_options(options, self.allowed_options[solver], self.unsafe_options,
                                who=f"back end 'cvxpy', solver '{solver}'",
                                allow_unsafe=allow_unsafe)
        super().__init__(transcription, allow_unsafe=allow_unsafe)
        self.solver_name = solver
        self.settings = {**_DEFAULTS[solver], **checked}
        t0 = time.perf_counter()
        self._build(transcription)
        self.build_time_s = time.perf_counter() - t0

    # ------------------------------------------------------------------ build
    def _build(self, tr: Transcription) -> None:
        import cvxpy as cp
        import scipy.sparse as sp  # local: listing the plugins does not load scipy

        w, p = tr.w, tr.p
        wp = ca.vertcat(w, p)
        nw, nx0 = tr.nw, tr.nx0
        cones = list(getattr(tr, "cones", ()))
        cone_rows = np.zeros(tr.ng, bool)
        for cb in cones:
            cone_rows[cb.row] = True
        keep = np.flatnonzero(~cone_rows)
        g = tr.g[keep.tolist()] if keep.size < tr.ng else tr.g
        H = ca.hessian(tr.f, wp)[0]
        refuse_nonquadratic(tr, H, wp, "cvxpy", "quadratic, linear and norm costs")
        J = ca.jacobian(g, wp)
        refuse_nonaffine(tr, (J,), wp, "cvxpy",
                         "linear models, projections, polytopic and norm-bound sets", rows=keep)
        zero = np.zeros(nw + nx0)
        fn = ca.Function("cvxpy_data", [w, p], [H, ca.gradient(tr.f, wp), tr.f, J, g])
        Hn, c, f0, Jn, g0 = fn(zero[:nw], zero[nw:])
        Hd = _dense(Hn)
        Hd = 0.5 * (Hd + Hd.T)
        cvec = _dense(c).reshape(-1)
        g0v = _dense(g0).reshape(-1)
        A = sp.csr_matrix(_dense(Jn))
        lbg, ubg = tr.lbg[keep], tr.ubg[keep]
        # window rows (activity changes with t) apart from the rows that always hold
        tv = tr.tv
        win_mask = np.isfinite(tv.t_lo) | np.isfinite(tv.t_hi)
        pos_of = np.full(tr.ng, -1)
        pos_of[keep] = np.arange(keep.size)
        ub_const = ubg.copy()
        ub_const[pos_of[tv.rows[~win_mask]]] = tv.h[~win_mask]
        win_pos = pos_of[tv.rows[win_mask]]
        ub_const[win_pos] = np.inf
        eq = (lbg == ub_const)
        eq[win_pos] = False

        # every inequality as A v <= b (lower bounds negated)
        lo = ~eq & np.isfinite(lbg)
        hi = ~eq & np.isfinite(ub_const)
        self._Aeq = sp.vstack([A[eq], sp.hstack([sp.csr_matrix((nx0, nw)), sp.eye(nx0)])]).tocsr()
        self._beq_c = np.r_[lbg[eq] - g0v[eq], np.zeros(nx0)]
        self._Aub = sp.vstack([A[hi], -A[lo]]).tocsr()
        self._bub = np.r_[ub_const[hi] - g0v[hi], -(lbg[lo] - g0v[lo])]
        self._Awin = A[win_pos].tocsr()
        self._bwin = tv.h[win_mask] - g0v[win_pos]
        self._H, self._c = sp.csc_matrix(Hd), cvec
        # polishing: the KKT matrix of every row, regularised (see polish)
        self._Aub_all = sp.vstack([self._Aub, self._Awin]).tocsr()
        self._bub_all = np.r_[self._bub, self._bwin]
        ne, mu = self._Aeq.shape[0], self._Aub_all.shape[0]
        self._reg = np.r_[np.full(nw + nx0, 1e-11), np.full(ne + mu, -1e-11)]
        K = sp.bmat([[self._H, self._Aeq.T, self._Aub_all.T], [self._Aeq, None, None],
                     [self._Aub_all, None, None]], format="csr")
        self._Kreg = (K + sp.diags(self._reg)).tocsr()
        self._c_now = cvec  # with the reference terms of the step being solved

        v = cp.Variable(nw + nx0, name="v")
        self._x0 = cp.Parameter(nx0, name="x0")
        self._active = cp.Parameter(win_pos.size, name="window_active", nonneg=True)
        cons: list[Any] = [v[nw:] == self._x0]
        if eq.any():
            cons.append(A[eq] @ v == lbg[eq] - g0v[eq])
        self._c_ub = self._c_win = None
        if self._bub.size:
            self._c_ub = self._Aub @ v <= self._bub
            cons.append(self._c_ub)
        self._win_rows = tv.rows[win_mask]
        self._win = (tv.t_lo[win_mask], tv.t_hi[win_mask], tv.offset[win_mask])
        if win_pos.size:
            self._c_win = cp.multiply(self._active, self._Awin @ v - self._bwin) <= 1 - self._active
            cons.append(self._c_win)
        for cb in cones:  # ||M v + m||_2 <= r
            cons.append(cp.SOC(cp.Constant(cb.radius), v[cb.cols] + cb.m))
        self._polishable = not cones and not getattr(tr, "norm_terms", ())
        self._f0 = float(f0)
        obj: Any = 0.5 * cp.quad_form(v, cp.psd_wrap(sp.csc_matrix(Hd))) + cvec @ v + float(f0)
        for nt in getattr(tr, "norm_terms", ()):
            obj = obj + nt.weight * cp.norm(v[nt.cols] + nt.m, nt.p)
        # references by time: a linear term c(t)'w (a Parameter), see Transcription.reference_terms
        self._cref = cp.Parameter(nw, name="reference_cost") if tr.has_references else None
        if self._cref is not None:
            obj = obj + self._cref @ v[:nw]
            self._cref.value = np.zeros(nw)
        self.problem = cp.Problem(cp.Minimize(obj), cons)
        if not self.problem.is_dpp():  # by construction; a failure is a bug here, not user input
            raise BackendError("back end 'cvxpy': the problem is not DPP (a bug in mgmpc's cvxpy "
                               "back end); report it.")
        self._v = v
        self._nw = nw
        # canonicalise once now: the first step then pays only the per-step data map
        self._x0.value = np.zeros(nx0)
        self._active.value = np.ones(win_pos.size)
        t0 = time.perf_counter()
        self.problem.get_problem_data(SOLVERS[self.solver_name])
        self.canonicalise_s = time.perf_counter() - t0
        # the OCP's own rows, for the controller's verification (exact: they are affine)
        Jall = ca.jacobian(tr.g, wp)
        self._rows: tuple[np.ndarray, np.ndarray] | None = None
        if not (Jall.nnz() and ca.depends_on(Jall, wp)):
            Jf, gf = ca.Function("cvxpy_rows", [w, p], [Jall, tr.g])(zero[:nw], zero[nw:])
            self._rows = (_dense(Jf), _dense(gf).reshape(-1))

    # ------------------------------------------------------------------ run time
    def _activity(self, t: float) -> np.ndarray:
        lo, hi, off = self._win
        return within(t + off, lo, hi).astype(float)

    def rows(self, w: np.ndarray, x0: np.ndarray) -> np.ndarray:
        """``g(w, x0)``: the transcription's own rows, every one of them (cone rows included).

        Parameters
        ----------
        w : numpy.ndarray
            Decision vector.
        x0 : numpy.ndarray
            Measured state.

        Returns
        -------
        numpy.ndarray
        """
        if self._rows is None:
            return self.transcription.constraints(w, x0)
        Jf, gf = self._rows
        return Jf @ np.concatenate([w, x0]) + gf

    def polish(self, v: np.ndarray, x0: np.ndarray, act_w: np.ndarray) -> np.ndarray | None:
        """The exact solution on the interior point's active set, or None when it is not one.

        An interior point method stops near, not on, the constraints that are active at the
        optimum; where the cost is flat there (a state resting on its bound at the target) that
        leaves the inputs off by the square root of its tolerance. As OSQP's polishing does, the
        rows whose multiplier exceeds their slack are taken as active, the equality-constrained
        QP on them is solved (a regularised KKT system with iterative refinement), and the
        result is kept only when it satisfies every row and its multipliers have the right sign.

        Parameters
        ----------
        v : numpy.ndarray
            The conic solver's ``[w; x]``.
        x0 : numpy.ndarray
            Measured state.
        act_w : numpy.ndarray
            Activity (0/1) of the window rows.

        Returns
        -------
        numpy.ndarray or None
            The polished ``[w; x]``.
        """
        import scipy.sparse.linalg as sla

        on = np.r_[np.ones(self._bub.size, bool), act_w > 0.5]  # rows that hold now
        duals = []
        for con, mask in ((self._c_ub, None), (self._c_win, act_w > 0.5)):
            if con is None:
                continue
            d = con.dual_value
            if d is None:
                return None
            d = np.asarray(d, float).reshape(-1)
            duals.append(d if mask is None else np.where(mask, d, 0.0))
        y = np.concatenate(duals) if duals else np.zeros(0)
        Aub, bub = self._Aub_all, self._bub_all
        slack = bub - Aub @ v
        act = on & (y > np.maximum(slack, 0.0))
        beq = self._beq_c.copy()
        beq[-x0.size:] = x0
        n, neq = v.size, self._Aeq.shape[0]
        scale = np.maximum(1.0, np.abs(bub))
        tol = 1e-9
        head = np.arange(n + neq)
        # the regularised KKT matrix of every row is assembled once (build); a round takes the
        # rows of its active set out of it and factorises that (sparse LU: a dense one is no
        # faster at these sizes once BLAS threads compete)
        for _ in range(self.polish_rounds):  # a few active-set corrections of the guess
            idx = np.r_[head, n + neq + np.flatnonzero(act)]
            Kr = self._Kreg[idx][:, idx].tocsc()
            reg = self._reg[idx]
            rhs = np.r_[-self._c_now, beq, bub[act]]
            try:
                solve = sla.splu(Kr).solve
            except RuntimeError:
                return None
            z = solve(rhs)
            for _ in range(3):  # iterative refinement against the unregularised system
                z += solve(rhs - (Kr @ z - reg * z))
            if not np.all(np.isfinite(z)):
                return None
            vp, lam = z[:n], z[n + neq:]
            viol = on & ((Aub @ vp - bub) / scale > tol)
            neg = lam < -1e-8
            if viol.any():
                act |= viol
            elif neg.any():
                act[np.flatnonzero(act)[neg]] = False
            elif np.max(np.abs(self._Aeq @ vp - beq), initial=0.0) <= tol:
                return vp
            else:
                return None
        return None

    def solve(self, x0: np.ndarray, t: float, w0: np.ndarray | None = None,
              lam_g0: np.ndarray | None = None) -> SolveResult:
        import cvxpy as cp

        x0 = np.asarray(x0, float)
        self._x0.value = x0
        act_w = self._activity(t)
        k_ref = 0.0
        self._c_now = self._c
        if self._cref is not None:
            c_ref, k_ref = self.transcription.reference_terms(t)
            self._cref.value = c_ref
            self._c_now = self._c + np.r_[c_ref, np.zeros(x0.size)]
        if self._active.size:
            self._active.value = act_w
        name = self.solver_name
        t0 = time.perf_counter()
        try:
            with warnings.catch_warnings():  # "may be inaccurate": the status says so already
                warnings.simplefilter("ignore", UserWarning)
                self.problem.solve(solver=SOLVERS[name], warm_start=False, **self.settings)
            raw = str(self.problem.status)
        except cp.error.SolverError as exc:
            raw = f"solver_error ({str(exc).splitlines()[0] if str(exc) else 'no message'})"
        wall = time.perf_counter() - t0
        stats = self.problem.solver_stats
        solver_s = float(stats.solve_time) if stats is not None and stats.solve_time else wall
        ok, words = STATUSES.get(raw.split(" ")[0], (False, raw))
        status = f"cvxpy/{name}: {words}" + ("" if words == raw else f" (cvxpy status '{raw}')")
        val = self._v.value
        nw = self._nw
        polished = False
        t1 = time.perf_counter()
        if val is None:
            w, ok = np.full(nw, np.nan), False
        else:
            vv = np.asarray(val, float)
            if ok and self.polishing and self._polishable:
                vp = self.polish(vv, x0, act_w)
                if vp is not None:
                    vv, polished = vp, True
            w = np.array(vv[:nw], dtype=float)
        polish_s = time.perf_counter() - t1
        if polished:
            obj = 0.5 * float(vv @ (self._H @ vv)) + float(self._c_now @ vv) + self._f0
        else:
            obj = float(self.problem.value) if ok and self.problem.value is not None else np.inf
        obj += k_ref
        g = self.rows(w, x0) if ok else None
        iters = int(stats.num_iters) if stats is not None and stats.num_iters is not None else 0
        return SolveResult(w=w, status=status, success=ok, objective=obj, solve_time_s=solver_s,
                           iterations=iters, g=g,
                           extra={"data_s": max(wall - solver_s, 0.0), "solver_s": solver_s,
                                  "polish_s": polish_s, "polished": polished,
                                  "cvxpy_status": raw})

    def limit_hint(self, kind: str) -> str:
        """Which setting of the solver to raise (``kind`` as in :meth:`Backend.limit_hint`)."""
        if kind != "iteration-limit":
            return "raise the solver's time limit" if kind == "time-limit" else ""
        key = _LIMIT_KEY[self.solver_name]
        now = self.settings.get(key)
        return f"raise backend option 'options.{key}'" + (f" (now {now})" if now is not None else "")
