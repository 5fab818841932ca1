"""SQP back end: sequential quadratic programming on OSQP or DAQP, for nonlinear OCPs.

Built once from the transcription (docs/sqp.md):

- the OCP as the IPOPT back end hands it over: rows that bound one variable are variable bounds,
  the other rows ``r(w, x0)`` (merged where they say the same thing) are constraints
  (:meth:`~mgmpc.transcription.Transcription.variable_bounds`);
- one CasADi Function for ``f``, ``grad f``, ``r`` and the nonzeros of ``A = [I; dr/dw]`` in
  CasADi's column-compressed order, the fixed sparsity OSQP is set up with once (only ``Ax``,
  ``q``, ``l``, ``u`` change per QP);
- the Hessian: the cost Hessian (Gauss-Newton; constant for quadratic costs, so it is evaluated
  once) or the exact Lagrangian Hessian, eigenvalues clipped at ``regularisation``.

A QP in the step ``dw`` at the point ``w``::

    min 1/2 dw' H dw + grad f(w)' dw   s.t.   lbw - w <= dw <= ubw - w,
                                               lbr - r(w) <= (dr/dw) dw <= ubr - r(w)

Modes: ``"rti"`` solves one QP per step at the warm start the controller passes (the shifted
previous solution); without a warm start (the first step, the controller's cold retry) it runs
full SQP from the roll-out. ``"sqp"`` iterates to ``tol`` with an l1 merit-function line search
(Armijo backtracking). After either, the equality rows are *restored*: Gauss-Newton projections
onto ``r_eq(w) = b_eq`` with minimal-norm corrections, active and violated inequality rows held,
variables at a bound left alone, so the answer the controller verifies is feasible, not
O(|dw|^2) away from it. :meth:`SQPBackend.fallback_solve` is full SQP from the last warm start.
"""

from __future__ import annotations

import threading
import time
from dataclasses import dataclass
from typing import Any, ClassVar

import casadi as ca
import numpy as np

from mgmpc.backend import Backend, SolveResult
from mgmpc.backend_options import Opt, check_choice, check_number, check_options, check_solver_name
from mgmpc.casadi_buffer import BufferedFunction
from mgmpc.errors import ConfigError
from mgmpc.features import refuse_features
from mgmpc.plugins.backends.qp import _QP_OPTIONS
from mgmpc.plugins.backends.qp_solvers.daqp import _FLAGS as _DAQP_FLAGS
from mgmpc.plugins.backends.qp_solvers.daqp import DAQPSolver
from mgmpc.plugins.backends.qp_solvers.osqp import OSQPSolver
from mgmpc.plugins.backends.sqp_condensing import CondensedQP, Elimination
from mgmpc.transcription import Transcription

__all__ = ["SQPBackend", "MODES", "HESSIANS", "GLOBALISATIONS"]

#: ``"rti"``: one QP per step (real-time iteration); ``"sqp"``: iterate to ``tol``.
MODES = ("rti", "sqp")
#: ``"gauss-newton"``: the cost Hessian; ``"exact"``: the Lagrangian's, eigenvalues clipped.
HESSIANS = ("gauss-newton", "exact")
#: ``"merit"``: l1 merit-function line search (Armijo); ``"none"``: full steps.
GLOBALISATIONS = ("merit", "none")
#: DAQP's infinity: larger bounds are absent.
_DAQP_INF = 1e30
#: Sufficient-decrease constant of the Armijo test and the backtracking factor.
_ARMIJO, _BACKTRACK, _MAX_LS = 1e-4, 0.5, 30
#: Largest row violation of a converged SQP iterate (the QP's own tolerance leaves up to 2.3e-7
#: on the vehicle; the restoration then takes it to 1e-11; the controller verifies at 1e-6)
_VIOL_TOL = 1e-5
#: OSQP's settings under SQP: polished answers at 1e-5 (the vehicle's QPs need 2025 iterations
#: at 1e-5 and 34200 at 1e-7; polishing recovers the active set's exact solution)
_OSQP_SQP = {"eps_abs": 1e-5, "eps_rel": 1e-5, "max_iter": 20000}


@dataclass
class _QPStep:
    """One QP's answer: the step, the multipliers ``[bounds; rows]``, statuses, time."""

    dw: np.ndarray
    y: np.ndarray
    normalised: str
    raw: str
    time_s: float
    iterations: int


class SQPBackend(Backend):
    """Nonlinear OCPs (chains of stages) by SQP on OSQP or DAQP; built once per controller.

    Parameters
    ----------
    transcription : Transcription
        The OCP.
    solver : str
        ``"osqp"`` (default) or ``"daqp"``, optionally followed by ``":rti"`` or ``":sqp"`` (the
        mode; the command line's ``--backend sqp:osqp:sqp``).
    mode : str, optional
        ``"rti"`` (default) or ``"sqp"`` (:data:`MODES`).
    options : dict, optional
        Settings handed to the QP solver (its own names, as for back end ``qp``).
    hessian : str
        ``"gauss-newton"`` (default) or ``"exact"`` (:data:`HESSIANS`).
    globalisation : str
        ``"merit"`` (default) or ``"none"`` (:data:`GLOBALISATIONS`).
    max_iter : int
        SQP iterations of a full SQP solve (>= 1).
    tol : float
        Full SQP stops when ``max|dw| <= tol (1 + max|w|)``, with no row violated by more than
        1e-5 before the restoration (> 0).
    restore : int
        Gauss-Newton projections onto the equality rows after the QP(s) (>= 0; 0: none).
    regularisation : float
        Smallest eigenvalue the exact Hessian is clipped to (> 0).
    allow_unsafe : bool
        Hand QP settings outside the allow-list to the solver unchecked.

    Raises
    ------
    ConfigError
        Unknown option, solver, mode, Hessian or globalisation, or a value out of range.
    UnsupportedProblemError
        A branching prediction graph.
    """

    name: ClassVar[str] = "sqp"
    supports_trees: ClassVar[bool] = False
    solvers: ClassVar[tuple[str, ...]] = ("daqp", "osqp")
    allowed_options: ClassVar[dict[str, dict[str, Opt]]] = {
        k: _QP_OPTIONS[k] for k in ("daqp", "osqp")}

    def __init__(self, transcription: Transcription, solver: str = "daqp",
                 mode: str | None = None, options: dict[str, Any] | None = None,
                 hessian: str = "gauss-newton", globalisation: str = "merit", max_iter: int = 50,
                 tol: float = 1e-8, restore: int = 6, regularisation: float = 1e-6, *,
                 allow_unsafe: bool = False, **unknown: object) -> None:
        if unknown:
            raise ConfigError(
                f"back end 'sqp': unknown option(s) {sorted(unknown)}; accepted: solver, mode, "
                f"options, hessian, globalisation, max_iter, tol, restore, regularisation.")
        if isinstance(solver, str) and ":" in solver:
            solver, _, suffix = solver.partition(":")
            if mode is not None and mode != suffix:
                raise ConfigError(f"back end 'sqp': solver ':{suffix}' and option 'mode' = "
                                  f"{mode!r} disagree; give the mode once.")
            mode = suffix
        self.mode = check_choice("rti" if mode is None else mode, MODES, "mode", who="sqp")
        self.hessian = check_choice(hessian, HESSIANS, "hessian", who="sqp")
        self.globalisation = check_choice(globalisation, GLOBALISATIONS, "globalisation",
                                          who="sqp")
        self.max_iter = int(check_number(max_iter, "max_iter", who="sqp", lo=1, integer=True))
        self.tol = float(check_number(tol, "tol", who="sqp", lo=1e-300))
        self.restore = int(check_number(restore, "restore", who="sqp", lo=0, integer=True))
        self.regularisation = float(check_number(regularisation, "regularisation", who="sqp",
                                                 lo=1e-300))
        solver = check_solver_name(solver, self.solvers, who="back end 'sqp'")
        checked = check_options(options, self.allowed_options[solver], self.unsafe_options,
                                who=f"back end 'sqp', solver '{solver}'",
                                allow_unsafe=allow_unsafe)
        super().__init__(transcription, allow_unsafe=allow_unsafe)
        # what the SQP iteration is not built and tested for is refused, never solved wrongly
        refuse_features(transcription, "sqp", ())
        if transcription.has_references:
            raise ConfigError(
                "back end 'sqp' cannot take references by time (cost.x_ref_table or x_ref_t); "
                "back ends that can: 'qp', 'cvxpy', 'casadi'; choose one of them (backend.plugin, "
                "or --backend) or give a constant reference.")
        self.solver_name = solver
        defaults = ({**OSQPSolver.settings_default, **_OSQP_SQP} if solver == "osqp" else
                    {**DAQPSolver.settings_default, "eps_prox": 0.0})
        self.settings: dict[str, Any] = {**defaults, **checked}
        self._build(transcription)
        self._osqp: Any = None
        self._H_daqp: np.ndarray | None = None
        self._daqp_prox = False  # set for good once the regularised QP was called infeasible
        self._last_w0: np.ndarray | None = None
        self._bound_cache: dict[bytes, tuple[np.ndarray, ...]] = {}
        self._chord = True  # restoration: chord steps (False: a fresh Jacobian every time)
        self._screen = True  # condensed QP: the likely active rows first (False: all)

    # ------------------------------------------------------------------ built once
    def _symbolic(self, tr: Transcription) -> dict[str, Any]:
        """What :meth:`_build` derives from the OCP symbolically: the rows, the sparsity of
        ``A``, the CasADi Functions and which nonzeros of ``dr/dw`` are constant. Built once per
        transcription, Hessian, QP solver and thread (kept in ``transcription.derived()``): they
        are functions of the OCP alone (the buffered Functions return copies), so every SQP back
        end on it shares them; what a back end changes (``A``, ``P``, ``J``, its elimination) is
        built from them for each."""
        key = (self.hessian, self.solver_name, threading.get_ident())
        cache: dict[tuple[Any, ...], dict[str, Any]] = tr.derived().setdefault("sqp symbolic", {})
        if key in cache:
            return cache[key]
        vb = tr.variable_bounds()
        w, p, nw = tr.w, tr.p, tr.nw
        r = tr.g[vb.rest_rows.tolist()]
        if np.any(vb.rest_scale != 1.0):
            r = r / ca.DM(vb.rest_scale)
        nr = int(r.shape[0])
        Jr = ca.jacobian(r, w)
        A = ca.vertcat(ca.SX.eye(nw), Jr)
        colind, row = A.sparsity().get_ccs()
        grad = ca.gradient(tr.f, w)
        lam = ca.SX.sym("lam", nr)
        Hf = ca.hessian(tr.f, w)[0]
        outs = [tr.f, grad, r, ca.vertcat(*A.nonzeros()) if A.nnz() else ca.SX(0, 1)]
        Hexpr = ca.hessian(tr.f + ca.dot(lam, r), w)[0] if self.hessian == "exact" else Hf
        sym: dict[str, Any] = {
            "r": r, "nr": nr, "colind": np.asarray(colind), "row": np.asarray(row),
            "H_const": self.hessian == "gauss-newton" and not ca.depends_on(Hf, ca.vertcat(w, p)),
            # evaluated into preallocated buffers (mgmpc.casadi_buffer): flat arrays out
            "lin": BufferedFunction(ca.Function("sqp_lin", [w, p], [ca.densify(o) for o in outs])),
            "merit": BufferedFunction(ca.Function("sqp_merit", [w, p],
                                                  [ca.densify(tr.f), ca.densify(r)])),
            "jac": BufferedFunction(ca.Function("sqp_jac", [w, p], [ca.densify(outs[3])])),
            "hess": ca.Function("sqp_hess", [w, p, lam], [ca.densify(Hexpr)]),
            "constant": None, "rollouts": {},
        }
        if self.solver_name == "daqp":
            # which nonzeros of dr/dw are constant: the pivots of the equality rows
            # (sqp_condensing)
            nz = outs[3]
            dep = ca.jacobian(nz, ca.vertcat(w, p)).sparsity().get_triplet()[0] if nz.numel() \
                else []
            constant = np.ones(len(row), bool)
            constant[np.asarray(dep, int)] = False
            sym["constant"] = constant
        cache[key] = sym
        return sym

    def _build(self, tr: Transcription) -> None:
        """The CasADi Functions (:meth:`_symbolic`), the fixed sparsity of ``A`` and of the
        Hessian."""
        import scipy.sparse as sp  # local: not at plugin load (mgmpc start-up)
        sym = self._symbolic(tr)
        vb = tr.variable_bounds()
        w, p, nw = tr.w, tr.p, tr.nw
        self.nr = sym["nr"]
        colind, row = sym["colind"], sym["row"]
        self._A = sp.csc_matrix((np.ones(len(row)), row.copy(), colind.copy()),
                                shape=(nw + self.nr, nw))
        self._H_const = sym["H_const"]
        self._lin, self._merit_fn, self._jac_fn = sym["lin"], sym["merit"], sym["jac"]
        self._hess = sym["hess"]
        self._Hdense = np.zeros((nw, nw))
        if self._H_const:
            self._Hdense = self._hessian(np.zeros(nw), np.zeros(tr.nx0), np.zeros(self.nr))
            self._P = sp.triu(sp.csc_matrix(self._Hdense), format="csc")
        else:  # every entry of the upper triangle (the Hessian changes per QP)
            self._P = sp.triu(np.ones((nw, nw)), format="csc")
        self._P_rows = self._P.indices
        self._P_cols = np.repeat(np.arange(nw), np.diff(self._P.indptr))
        # rows that are equalities at every time (dynamics, links, initial state)
        is_eq = tr.lbg == tr.ubg
        is_eq[tr.tv.rows] = False
        self._eq_r = is_eq[vb.rest_rows]
        self._sense = np.zeros(nw + self.nr, dtype=np.int32)
        self._sense[nw:][self._eq_r] = 5  # DAQP: equality
        # the nonzeros of A below the identity: dr/dw as a dense matrix by one scatter
        rows_a = np.asarray(row)
        self._jk = np.flatnonzero(rows_a >= nw)
        self._jr = rows_a[self._jk] - nw
        self._jc = np.repeat(np.arange(nw), np.diff(np.asarray(colind)))[self._jk]
        self._J = np.zeros((self.nr, nw))
        self._elim: Elimination | None = None
        #: condensed QPs DAQP called nonconvex (each then solved uncondensed)
        self.condensing_refused = 0
        #: DAQP solves of condensed QPs (more than the QPs where a row left out was violated)
        self.daqp_solves = 0
        # the last condensed QP's active rows and solution
        self._daqp_last: tuple[np.ndarray | None, np.ndarray | None] = (None, None)
        self._daqp_eye: np.ndarray | None = None  # DAQP's Hessian in u = R dI
        if self.solver_name == "daqp":
            # the constant nonzeros of dr/dw and their values: the pivots of the equality rows
            # (sqp_condensing)
            constant = sym["constant"]
            values = self._jac_fn(np.zeros(nw), np.zeros(tr.nx0))[0]
            self._elim = Elimination.find(nw, self.nr, self._jr, self._jc, self._jk,
                                          constant[self._jk], values[self._jk], self._eq_r)
        #: the equality rows solved for their pivots exactly, in their order (_restore_pivots)
        self._rollout = None
        if self._elim is not None:
            rows, pivots = self._elim.rows, self._elim.D
            key = (rows.tobytes(), pivots.tobytes())
            if key not in sym["rollouts"]:
                sym["rollouts"][key] = self._rollout_function(sym["r"], w, p, rows, pivots)
            self._rollout = sym["rollouts"][key]
        self.rollouts = 0  # restorations the roll-out alone did (the rest: Newton steps)

    @staticmethod
    def _rollout_function(r: Any, w: Any, p: Any, rows: np.ndarray, pivots: np.ndarray
                          ) -> BufferedFunction:
        """``(w, x0, b) -> w_D``: the pivots that solve the equality rows ``r_rows = b`` with
        the other variables as in ``w``. A pivot's coefficient is constant (the elimination's
        test), so its row is affine in it: ``w_D[i] = w_D[i] - (r_i - b_i) / c_i``, ``r_i`` at the
        pivots before it already solved (the rows in the order that makes ``J_D`` triangular:
        a forward substitution through the chain, exact in one evaluation)."""
        b = ca.SX.sym("b", rows.size)
        cur = ca.SX(w)
        for i, (row, piv) in enumerate(zip(rows.tolist(), pivots.tolist(), strict=True)):
            ri = r[row]
            c = ca.jacobian(ri, w[piv])
            cur[piv] = cur[piv] - (ca.substitute(ri, w, cur) - b[i]) / c
        return BufferedFunction(ca.Function("sqp_rollout", [w, p, b],
                                            [ca.densify(cur[pivots.tolist()])]))

    def _jacobian(self, Anz: np.ndarray) -> np.ndarray:
        """``dr/dw`` (dense) from the nonzeros of ``A``."""
        J = self._J
        J[self._jr, self._jc] = Anz[self._jk]
        return J

    def _hessian(self, w: np.ndarray, x0: np.ndarray, lam: np.ndarray) -> np.ndarray:
        """The QP's Hessian at ``w`` (exact: eigenvalues clipped at ``regularisation``)."""
        H = np.asarray(self._hess(w, x0, lam), float)
        H = 0.5 * (H + H.T)
        if self.hessian == "exact":
            ev, V = np.linalg.eigh(H)
            H = (V * np.maximum(ev, self.regularisation)) @ V.T
        return H

    def _bounds(self, t: float) -> tuple[np.ndarray, ...]:
        """``(lbw, ubw, lbr, ubr)`` at time ``t`` (cached per activity pattern of the windows)."""
        tr = self.transcription
        key = tr.pattern(t)
        got = self._bound_cache.get(key)
        if got is None:
            if len(self._bound_cache) >= 4096:
                self._bound_cache.clear()
            got = self._bound_cache[key] = tr.box_bounds(*tr.bounds(t))
        return got

    # ------------------------------------------------------------------ one QP
    def _qp(self, w: np.ndarray, x0: np.ndarray, bnd: tuple[np.ndarray, ...],
            y0: np.ndarray | None) -> tuple[_QPStep, float, np.ndarray, np.ndarray]:
        """Linearise at ``w`` and solve the QP: ``(step, f(w), grad f(w), r(w))``."""
        fv, grad, r, Anz = self._lin(w, x0)
        f = float(fv[0])
        self._last_Anz = Anz
        lbw, ubw, lbr, ubr = bnd
        nw = w.size
        with np.errstate(invalid="ignore"):
            lo = np.concatenate([lbw - w, lbr - r])
            hi = np.concatenate([ubw - w, ubr - r])
        if not self._H_const:
            lam = y0[nw:] if y0 is not None and y0.size == nw + self.nr else np.zeros(self.nr)
            self._Hdense = self._hessian(w, x0, lam)
        if self.solver_name == "osqp":
            step = self._osqp_solve(Anz, grad, lo, hi, y0)
        else:
            step = self._daqp_solve(Anz, grad, lo, hi)
        return step, f, grad, r

    def _osqp_solve(self, Anz: np.ndarray, q: np.ndarray, lo: np.ndarray, hi: np.ndarray,
                    y0: np.ndarray | None) -> _QPStep:
        """OSQP, set up once on the fixed sparsity of ``A`` and ``H``; values updated."""
        import osqp

        P = self._P
        if not self._H_const:
            P.data = self._Hdense[self._P_rows, self._P_cols]
        if self._osqp is None:
            self._A.data = Anz.copy()
            s = osqp.OSQP()
            try:
                s.setup(P, q, self._A, lo, hi, **self.settings)
            except (TypeError, ValueError) as exc:
                raise ConfigError(f"back end 'sqp', solver 'osqp': the settings were rejected "
                                  f"({exc}); use OSQP's own setting names.") from exc
            self._osqp = s
        else:
            s = self._osqp
            if self._H_const:
                s.update(q=q, l=lo, u=hi, Ax=Anz)
            else:
                s.update(q=q, l=lo, u=hi, Ax=Anz, Px=P.data)
        s.warm_start(x=np.zeros(q.size), y=y0 if y0 is not None and y0.size == lo.size
                     else np.zeros(lo.size))
        res = s.solve(raise_error=False)
        info = res.info
        raw = osqp.SolverStatus(info.status_val).name
        return _QPStep(np.asarray(res.x, float), np.asarray(res.y, float),
                       OSQPSolver.status_map.get(raw, "error"), f"osqp: {info.status}",
                       float(info.solve_time + info.polish_time), int(info.iter))

    def _daqp_solve(self, Anz: np.ndarray, f: np.ndarray, lo: np.ndarray, hi: np.ndarray
                    ) -> _QPStep:
        """DAQP on the dense QP: variable bounds as simple bounds, equality rows as such; or,
        when the equality rows have pivots, on the condensed QP (:mod:`.sqp_condensing`)."""
        spent = 0.0
        if not self._daqp_prox:
            if self._H_daqp is None or not self._H_const:
                # a singular cost Hessian (states without weight) makes DAQP run proximal-point
                # outer iterations; 1e-10 (relative) on the diagonal instead: one factorisation,
                # the step changed by ~1e-9 (measured on the vehicle: 0.55 against 0.95 ms per QP)
                H = self._Hdense
                reg = 1e-10 * max(1.0, float(np.max(np.abs(np.diag(H)), initial=1.0)))
                self._H_daqp = np.ascontiguousarray(H + reg * np.eye(H.shape[0]))
                if self._elim is not None and self._H_const:
                    self._elim.use_diagonal_hessian(self._H_daqp)
            dw, y, flag, info = self._daqp_run(self._H_daqp, f, Anz, lo, hi, self.settings)
            if flag != -1:
                return self._daqp_step(dw, y, flag, info, 0.0)
            # "infeasible" on a degenerate QP (the confirming QP of a linear problem): from now
            # on DAQP's own proximal iterations on the unregularised Hessian
            self._daqp_prox = True
            spent = float(info["solve_time"] + info["setup_time"])
        dw, y, flag, info = self._daqp_run(np.ascontiguousarray(self._Hdense), f, Anz, lo, hi,
                                           {**self.settings, "eps_prox": -1e-6})
        return self._daqp_step(dw, y, flag, info, spent)

    def _daqp_run(self, H: np.ndarray, f: np.ndarray, Anz: np.ndarray, lo: np.ndarray,
                  hi: np.ndarray, settings: dict[str, Any]
                  ) -> tuple[np.ndarray, np.ndarray, int, dict[str, Any]]:
        """One DAQP call, condensed when the elimination exists: ``(dw, y, flag, info)``."""
        import daqp

        el = self._elim
        if el is None:
            x, _fval, flag, info = daqp.solve(H, f, self._jacobian(Anz), np.minimum(hi, _DAQP_INF),
                                              np.maximum(lo, -_DAQP_INF), self._sense, **settings)
            return np.asarray(x, float), np.asarray(info["lam"], float), int(flag), info
        qp = el.condense(Anz, H, f, lo, hi, _DAQP_INF)
        x, flag, info = self._daqp_screened(qp, settings)
        if int(flag) == -5:  # "nonconvex": the condensed Hessian too ill-conditioned for DAQP
            self.condensing_refused += 1
            self._elim = None
            try:
                return self._daqp_run(H, f, Anz, lo, hi, settings)
            finally:
                self._elim = el
        dw, y = el.expand(qp, np.asarray(x, float), np.asarray(info["lam"], float), H, f)
        return dw, y, int(flag), info

    def _daqp_screened(self, qp: CondensedQP, settings: dict[str, Any]
                       ) -> tuple[np.ndarray, int, dict[str, Any]]:
        """DAQP on the condensed QP in the variables ``u = R dI`` (``H = R'R`` by LAPACK,
        so DAQP's Hessian is the identity: its own setup, a factorisation and an inverse in
        plain loops, took 0.09 ms of its 0.12 on the vehicle's 72 variables, against 0.02
        for LAPACK's), with the constraints (simple bounds and rows, all rows ``C R^{-1}`` in
        ``u``) likely active only (:meth:`CondensedQP.likely_rows`); the ones the answer
        violates are added and the QP solved again until it violates none: then it is the
        whole QP's solution (the ones left out inactive, multipliers 0; the multipliers do
        not change with the variables). ``dI = R^{-1} u``, clipped to its bounds (it
        holds them to round-off). ``(x, flag, info)``, ``info`` DAQP's summed over the solves
        (the factorisation and the products counted in its setup), ``lam`` of every
        constraint; flag -5 ("nonconvex") when ``H`` has no Cholesky factor."""
        import daqp
        from scipy.linalg import blas, lapack  # local: not at plugin load (mgmpc start-up)

        n, m = qp.f.size, qp.bounded.size + qp.KZ.shape[0]
        t0 = time.perf_counter()
        # H is symmetric: its memory in Fortran order is H itself, so R comes out as R'
        # in C order; dpotrf of H.T (F-ordered, no copy) gives R upper in Fortran order
        R, info = lapack.dpotrf(qp.H.T, lower=0, clean=1, overwrite_a=0)
        if info != 0:
            return np.zeros(n), -5, {"setup_time": time.perf_counter() - t0, "solve_time": 0.0,
                                     "iterations": 0, "lam": np.zeros(n + m)}
        fu = blas.dtrsv(R, qp.f, lower=0, trans=1)  # R' fu = f
        lo_x, hi_x = qp.lower[:n], qp.upper[:n]
        keep = (qp.likely_rows(*self._daqp_last) if self._screen else
                np.ones(n + m, bool))
        tol = float(settings.get("primal_tol", DAQPSolver.settings_default["primal_tol"]))
        setup_s, solve_s = time.perf_counter() - t0, 0.0
        iters = solves = 0
        eye = self._daqp_eye
        if eye is None or eye.shape[0] != n:
            eye = self._daqp_eye = np.eye(n)
        while True:
            rows = np.flatnonzero(keep)
            t0 = time.perf_counter()
            # the rows in u: C R^{-1}, i.e. X R = C (BLAS on the transposes: R' X' = C')
            M = blas.dtrsm(1.0, R, qp.rows_of(rows).T, side=0, lower=0, trans_a=1).T
            setup_s += time.perf_counter() - t0
            u, _fval, flag, info = daqp.solve(eye, fu, np.ascontiguousarray(M), qp.upper[rows],
                                              qp.lower[rows], np.zeros(rows.size, np.int32),
                                              **settings)
            setup_s += float(info["setup_time"])
            solve_s += float(info["solve_time"])
            iters += int(info["iterations"])
            solves += 1
            x = blas.dtrsv(R, np.asarray(u, float), lower=0)  # R x = u
            if int(flag) not in (1, 2) or rows.size == n + m:
                break
            add = qp.violated(x, tol) & ~keep  # (before the clipping, which would hide some)
            if not add.any():
                break
            keep |= add
        np.clip(x, lo_x, hi_x, out=x)
        lam = np.zeros(n + m)
        lam[rows] = np.asarray(info["lam"], float)
        self._daqp_last = (lam != 0.0, x)
        self.daqp_solves += solves
        return x, int(flag), {"setup_time": setup_s, "solve_time": solve_s,
                              "iterations": iters, "lam": lam}

    @staticmethod
    def _daqp_step(dw: np.ndarray, y: np.ndarray, flag: int, info: dict[str, Any], spent: float
                   ) -> _QPStep:
        """A DAQP answer as a step (``spent``: the time of an earlier attempt at the same QP)."""
        return _QPStep(dw, y, DAQPSolver.status_map.get(flag, "error"),
                       f"daqp: {_DAQP_FLAGS.get(flag, f'exit flag {flag}')}",
                       float(info["solve_time"] + info["setup_time"]) + spent,
                       int(info["iterations"]))

    def _elastic_qp(self, w: np.ndarray, grad: np.ndarray, r: np.ndarray,
                    bnd: tuple[np.ndarray, ...], rho: float) -> tuple[_QPStep, float]:
        """The elastic QP (Sl1QP) when the linearisation is inconsistent: every row gets slacks
        ``s+, s- >= 0`` penalised by ``rho`` (and ``1e-4 s's / 2``, which keeps it well posed):
        ``(step, sum of the slacks)``. Solved by OSQP, set up anew, whatever the main solver
        (a rare path: measured 0.2 s on the quadrotor; DAQP took 0.5-13 s on the same QP)."""
        import osqp
        import scipy.sparse as sp  # local: not at plugin load (mgmpc start-up)

        lbw, ubw, lbr, ubr = bnd
        nw, nr = w.size, self.nr
        J = sp.csc_matrix(self._jacobian(self._last_Anz))
        n = nw + 2 * nr
        P = sp.block_diag([sp.triu(sp.csc_matrix(self._Hdense)), 1e-4 * sp.eye(2 * nr)],
                          format="csc")
        I_r = sp.eye(nr, format="csc")
        A = sp.vstack([sp.eye(n, format="csc"), sp.hstack([J, I_r, -I_r])], format="csc")
        lo = np.concatenate([lbw - w, np.zeros(2 * nr), lbr - r])
        hi = np.concatenate([ubw - w, np.full(2 * nr, np.inf), ubr - r])
        s = osqp.OSQP()
        s.setup(P, np.concatenate([grad, np.full(2 * nr, rho)]), A, lo, hi, verbose=False,
                eps_abs=1e-7, eps_rel=1e-7, max_iter=20000, polishing=True)
        res = s.solve(raise_error=False)
        info = res.info
        x, yv = np.asarray(res.x, float), np.asarray(res.y, float)
        raw = osqp.SolverStatus(info.status_val).name
        step = _QPStep(x[:nw], np.concatenate([yv[:nw], yv[n:]]),
                       OSQPSolver.status_map.get(raw, "error"), f"elastic osqp: {info.status}",
                       float(info.solve_time + info.polish_time), int(info.iter))
        return step, float(np.sum(x[nw:]))

    # ------------------------------------------------------------------ merit and restoration
    @staticmethod
    def _violation(w: np.ndarray, r: np.ndarray, bnd: tuple[np.ndarray, ...]) -> np.ndarray:
        """Per-row violations of the variable bounds and the rows, ``[bounds; rows]``."""
        lbw, ubw, lbr, ubr = bnd
        return np.concatenate([np.maximum(np.maximum(lbw - w, w - ubw), 0.0),
                               np.maximum(np.maximum(lbr - r, r - ubr), 0.0)])

    def _merit(self, w: np.ndarray, x0: np.ndarray, bnd: tuple[np.ndarray, ...],
               mu: float) -> float:
        """The l1 merit ``f(w) + mu * sum of violations`` (inf for a non-finite point)."""
        f, r = self._merit_fn(w, x0)
        v = float(f[0]) + mu * float(np.sum(self._violation(w, r, bnd)))
        return v if np.isfinite(v) else np.inf

    def _eq_defect(self, w: np.ndarray, x0: np.ndarray, bnd: tuple[np.ndarray, ...]
                   ) -> tuple[float, np.ndarray, np.ndarray, np.ndarray, np.ndarray, float]:
        """The rows at ``w`` as the restoration sees them: ``(f(w), r, S, res, scale,
        residual)``, ``S`` the equality rows and the inequality rows active or violated (within
        ``1e-9`` relative of a bound or beyond), ``res`` their distance to their target (the
        bound of an equality, the nearest point of the interval of another), ``residual`` its
        largest entry relative to ``scale = 1 + |target|``."""
        lbr, ubr = bnd[2], bnd[3]
        fv, r = self._merit_fn(w, x0)  # the rows only; the Jacobian when a correction follows
        eq = self._eq_r
        target = np.minimum(np.maximum(r, lbr), ubr)
        target[eq] = lbr[eq]
        scale = np.abs(target)
        scale[~np.isfinite(scale)] = 0.0
        scale += 1.0
        near = 1e-9 * scale
        S = eq | (r <= lbr + near) | (r >= ubr - near)
        res = r[S] - target[S]
        return (float(fv[0]), r, S, res, scale,
                float(np.max(np.abs(res) / scale[S], initial=0.0)))

    def _restore_pivots(self, w: np.ndarray, x0: np.ndarray, bnd: tuple[np.ndarray, ...]
                        ) -> tuple[np.ndarray, int, float, float, bool]:
        """The equality rows restored through the condensing's pivots (:mod:`.sqp_condensing`):
        when no pivot variable is at a bound, first the roll-out (:meth:`_rollout_function`:
        the pivots solved exactly, the other variables kept; done when inside the bounds and
        meeting the test below); else, or when it is not done, Newton steps
        ``J_D dD + J_I dI = -res_eq``, each a triangular solve, ``dI = 0`` unless pivot
        variables are at a bound (they are held, and the free independent variables take
        the minimal-norm ``dI`` that keeps them); the Jacobians the last QP's while every step
        cuts the residual by 100 or more, else evaluated at ``w``. ``(w, corrections, residual,
        f(w), done)``: ``done`` when ``w`` meets the projections' own test (:meth:`_eq_defect`'s
        residual <= 1e-11) inside every bound; else ``w`` is the last point reached (inside
        every bound: a variable a step takes past a bound is set to it, and held from then
        on; the projections go on from it) when the held pivots cannot be kept, the residual
        does not decrease or an inequality row is violated (which this does not mend), or
        after ``restore`` steps."""
        el = self._elim
        assert el is not None  # the caller's test
        lbw, ubw, lbr = bnd[0], bnd[1], bnd[2]
        D, I, rows, eq = el.D, el.I, el.rows, self._eq_r
        lo_d, hi_d, lo_i, hi_i, b = lbw[D], ubw[D], lbw[I], ubw[I], lbr[rows]
        wd = w[D]
        if self._rollout is not None and np.all(wd > lo_d) and np.all(wd < hi_d):
            # no pivot held: the Newton steps keep dI = 0 and converge to the pivots that
            # solve the rows, which the roll-out gives in one evaluation (0.19 -> 0.09 ms a
            # restoration on the vehicle): done when they stay inside their bounds and the
            # projections' own test holds there; else the Newton steps from w
            wd = self._rollout(w, x0, b)[0]
            if np.all(wd >= lo_d) and np.all(wd <= hi_d):
                wr = w.copy()
                wr[D] = wd
                f, _r, _S, _res, _scale, res_max = self._eq_defect(wr, x0, bnd)
                if res_max <= 1e-11:
                    self.rollouts += 1
                    return wr, 1, res_max, f, True
        Anz, prev = self._last_Anz, np.inf
        last = w
        for k in range(self.restore + 1):
            f, r, S, res, scale, res_max = self._eq_defect(w, x0, bnd)
            if res_max <= 1e-11:
                return w, k, res_max, f, True
            ineq = ~eq[S]
            if not res_max < prev:  # not decreasing: back to the last point
                return last, k - 1, prev, f, False
            if k == self.restore or np.any(np.abs(res[ineq]) > 1e-11 * scale[S][ineq]):
                return w, k, res_max, f, False
            if res_max > 1e-2 * prev:  # the chord too slow: J_D at w
                Anz = self._jac_fn(w, x0)[0]
            prev = res_max
            wd, wi = w[D], w[I]
            held = (wd <= lo_d) | (wd >= hi_d)
            step = el.pivot_correction(Anz, r[rows] - b, held, (wi > lo_i) & (wi < hi_i))
            if step is None:
                return w, k, res_max, f, False
            last, w = w, w.copy()
            w[D] += step[0]
            w[I] += step[1]
            # a variable the step takes past a bound stays at it (held from the next step
            # on); handing over to the projections there instead cost 4 of the vehicle's 60
            # steps 2-3 Jacobians and factorisations
            np.clip(w, lbw, ubw, out=w)
        raise AssertionError("unreachable: the loop returns at k == restore")

    def _restore_eq(self, w: np.ndarray, x0: np.ndarray, bnd: tuple[np.ndarray, ...]
                    ) -> tuple[np.ndarray, int, float, float]:
        """Gauss-Newton projections onto the equality rows: ``(w, projections, residual, f(w))``.

        With the condensing's elimination the pivots' Newton steps come first
        (:meth:`_restore_pivots`); where they do not meet the test, the projections go on from
        the last point they reached inside every bound. Each projection is the minimal-norm ``d`` with
        ``J_S d = -res_S`` over the variables not at a bound, where ``S`` holds the equality
        rows and the inequality rows that are active or violated (held at their bound), so the
        correction does not move them. A correction after one that cut the residual by 100 or
        more, with the same ``S`` and the same free variables, reuses its Jacobian and
        factorisation (a chord step: the residual is then ~1e-9, and one step takes it below
        1e-11)."""
        from scipy.linalg import lapack  # local: not at plugin load (mgmpc start-up)
        lbw, ubw = bnd[0], bnd[1]
        w = np.clip(w, lbw, ubw)
        done = 0  # corrections by the pivots
        if self._elim is not None:
            w, done, res_max, f, ok = self._restore_pivots(w, x0, bnd)
            if ok:
                return w, done, res_max, f
        last: tuple[np.ndarray, np.ndarray, np.ndarray, Any] | None = None
        prev = np.inf
        for k in range(self.restore + 1):
            f, _r, S, res, _scale, res_max = self._eq_defect(w, x0, bnd)
            if res_max <= 1e-11 or k == self.restore or not np.isfinite(res_max):
                return w, done + k, res_max, f
            free = (w > lbw) & (w < ubw)
            if not (self._chord and last is not None and res_max <= 1e-2 * prev
                    and np.array_equal(S, last[0])
                    and np.array_equal(free, last[1])):
                Jf = self._jacobian(self._jac_fn(w, x0)[0])[S][:, free]
                M = Jf @ Jf.T
                diag = M.flat[::M.shape[0] + 1]
                M.flat[::M.shape[0] + 1] = diag + 1e-14 * max(1.0, float(np.max(diag,
                                                                             initial=1.0)))
                fac, info = lapack.dpotrf(M, lower=False, clean=False)
                last = (S, free, Jf, fac if info == 0 else None)
            Jf, fac = last[2], last[3]
            z, info = (lapack.dpotrs(fac, res, lower=False) if fac is not None and res.size
                       else (res, -1))
            # not positive definite (dependent rows): least squares
            d = (-Jf.T @ z if info == 0 and np.all(np.isfinite(z)) else
                 -np.linalg.lstsq(Jf, res, rcond=None)[0])
            prev = res_max
            w = w.copy()
            w[free] += d
            w = np.clip(w, lbw, ubw)
        raise AssertionError("unreachable: the loop returns at k == restore")

    # ------------------------------------------------------------------ the iterations
    def _sqp(self, w: np.ndarray, x0: np.ndarray, bnd: tuple[np.ndarray, ...], max_iter: int,
             y0: np.ndarray | None) -> tuple[np.ndarray, np.ndarray | None, str, str, dict[str, Any]]:
        """Up to ``max_iter`` QPs from ``w``: ``(w, y, normalised, raw, statistics)``."""
        lbw, ubw = bnd[0], bnd[1]
        w = np.clip(w, lbw, ubw)
        mu = 0.0
        merit: list[float] = []
        alphas: list[float] = []
        qp_time, qp_iters, it = 0.0, 0, 0
        y = y0
        elastic = 0
        normalised, raw = "max_iter", f"maximum SQP iterations ({max_iter}) reached"
        for it in range(1, max_iter + 1):
            step, f, grad, r = self._qp(w, x0, bnd, y)
            qp_time += step.time_s
            qp_iters += step.iterations
            slack = 0.0
            if step.normalised == "infeasible" and max_iter > 1:
                # an inconsistent linearisation (far from a solution): the elastic QP instead,
                # its penalty above every multiplier met so far, so the l1 merit still decreases
                mu = max(mu, 1e3)
                step, slack = self._elastic_qp(w, grad, r, bnd, mu)
                elastic += 1
                qp_time += step.time_s
                qp_iters += step.iterations
            if step.normalised not in ("optimal", "optimal_inaccurate"):
                normalised, raw = step.normalised, f"QP {it}: {step.raw}"
                break
            dw, y = step.dw, step.y
            if max_iter == 1:  # a real-time iteration: no convergence test, no line search
                w = np.clip(w + dw, lbw, ubw)
                alphas.append(1.0)
                normalised, raw = step.normalised, f"one QP (real-time iteration; {step.raw})"
                break
            viol = self._violation(w, r, bnd)
            vsum = float(np.sum(viol))
            if float(np.max(np.abs(dw), initial=0.0)) <= self.tol * (
                    1.0 + float(np.max(np.abs(w), initial=0.0))):
                merit.append(f + mu * vsum)
                if float(np.max(viol, initial=0.0)) <= _VIOL_TOL:
                    normalised, raw = "optimal", f"converged ({it} QPs; {step.raw})"
                else:
                    normalised, raw = "infeasible", (f"stationary point of the constraint "
                                                     f"violation ({vsum:.3g}) after {it} QPs")
                break
            alpha = 1.0
            if self.globalisation == "merit":
                mu = max(mu, 1.1 * float(np.max(np.abs(y), initial=0.0)) + 1e-8)
                phi0 = f + mu * vsum
                D = float(grad @ dw) - mu * (vsum - slack)
                if not merit:
                    merit.append(phi0)
                for _ in range(_MAX_LS):
                    phi = self._merit(w + alpha * dw, x0, bnd, mu)
                    # (with a rounding allowance: near a solution phi0 and phi agree to 1e-13)
                    if phi <= phi0 + _ARMIJO * alpha * min(D, 0.0) + 1e-12 * (1 + abs(phi0)):
                        break
                    alpha *= _BACKTRACK
                else:
                    normalised, raw = "error", f"line search failed at SQP iteration {it}"
                    break
                merit.append(phi)
            w = np.clip(w + alpha * dw, lbw, ubw)
            alphas.append(alpha)
        stats = {"merit": merit, "steps": alphas, "qp_time_s": qp_time, "qp_iterations": qp_iters,
                 "sqp_iterations": it, "elastic_qps": elastic}
        return w, y, normalised, raw, stats

    def _solve_from(self, w0: np.ndarray, x0: np.ndarray, t: float, max_iter: int,
                    y0: np.ndarray | None, label: str) -> SolveResult:
        """SQP (``max_iter`` QPs at most) from ``w0``, the equalities restored after it."""
        t_wall = time.perf_counter()
        bnd = self._bounds(t)
        if np.any(bnd[0] > bnd[1]) or np.any(bnd[2] > bnd[3]):
            return SolveResult(w=w0, success=False, objective=float("nan"), status=f"sqp ({label}"
                               f"): infeasible (a lower bound above its upper bound)",
                               solve_time_s=0.0, iterations=0, normalised="infeasible")
        try:
            w, y, normalised, raw, stats = self._sqp(w0, x0, bnd, max_iter, y0)
        except (RuntimeError, np.linalg.LinAlgError) as exc:  # CasADi evaluation, linear algebra
            return SolveResult(w=w0, success=False, objective=float("nan"), status=f"sqp ({label}"
                               f"): error ({type(exc).__name__}: {exc})", solve_time_s=0.0,
                               iterations=0, normalised="error")
        restored, projections, residual, f = (w, 0, 0.0, float("nan"))
        if normalised in ("optimal", "optimal_inaccurate") and self.restore:
            restored, projections, residual, f = self._restore_eq(w, x0, bnd)
            if not residual <= 1e-9:
                normalised = "error"
                raw += f"; equality restoration left a residual of {residual:.3g}"
        stats.update(restoration_projections=projections, restoration_residual=residual,
                     restoration_shift=float(np.max(np.abs(restored - w), initial=0.0)),
                     mode=label, wall_time_s=time.perf_counter() - t_wall)
        w = restored
        return SolveResult(w=w, status=f"sqp ({label}): {raw}",
                           success=normalised in ("optimal", "optimal_inaccurate"),
                           objective=f if np.isfinite(f) else self.transcription.objective(w, x0),
                           solve_time_s=float(stats["qp_time_s"]),
                           iterations=int(stats["sqp_iterations"]), lam_g=y, extra=stats,
                           normalised=normalised)

    def solve(self, x0: np.ndarray, t: float, w0: np.ndarray | None = None,
              lam_g0: np.ndarray | None = None) -> SolveResult:
        """One QP at the warm start ``w0`` (``mode = "rti"``), or SQP to ``tol``; without a warm
        start, full SQP from the roll-out with zero inputs. The equalities are restored after."""
        if w0 is None:
            return self._solve_from(self.transcription.initial_guess(x0), x0, t, self.max_iter,
                                    None, "sqp, cold")
        self._last_w0 = np.array(w0, float)
        if self.mode == "rti":
            return self._solve_from(self._last_w0, x0, t, 1, lam_g0, "rti")
        return self._solve_from(self._last_w0, x0, t, self.max_iter, lam_g0, "sqp")

    def fallback_solve(self, x0: np.ndarray, t: float) -> SolveResult | None:
        """Full SQP (line search) from the last warm start; None before any warm start or in
        ``mode = "sqp"`` (the first attempt already was)."""
        if self._last_w0 is None or self.mode == "sqp":
            return None
        return self._solve_from(self._last_w0, x0, t, self.max_iter, None, "sqp, fallback")

    def reset(self) -> None:
        """Forget the QP solver's workspace, the last warm start and DAQP's switch to proximal
        iterations."""
        self._osqp = None
        self._daqp_prox = False
        self._last_w0 = None
        self._daqp_last = (None, None)

    def limit_hint(self, kind: str) -> str:
        """Which option to raise for an iteration limit."""
        if kind != "iteration-limit":
            return ""
        return (f"raise backend option 'max_iter' (now {self.max_iter}) or the QP solver's "
                f"'options.{'max_iter' if self.solver_name == 'osqp' else 'iter_limit'}'")
