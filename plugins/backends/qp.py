"""QP back end: the transcription read once as a sparse QP, then only bounds updated per step.

The transcription is ``min f(w, p) s.t. lbg(t) <= g(w, p) <= ubg(t)``. For linear stages with
polytopic sets and quadratic costs ``f`` is quadratic in ``w`` with a constant Hessian and ``g`` is
affine in ``(w, p)``; this back end checks both symbolically, evaluates the constant matrices once,
and solves

    min 1/2 w'Pw + q'w   s.t.   l <= A w + Ap x0 + g0 <= u

with one of several QP solvers. Built once: rows that say the same thing (``x <= 3`` and
``-x <= 3``, a base bound and an obstacle window on the same variable) are merged into one
two-sided row, rows that are never finite are dropped. Per step only ``l``/``u`` (and ``q`` when the
cost depends on ``x0``) are recomputed, with a few vectorised numpy operations, and the solver's
data are updated in place and warm-started.

Sparse solvers (OSQP, PIQP) see that form. The dense active-set solver DAQP
sees the *condensed* form: the equality rows (dynamics, links, initial state) are eliminated once
through an orthonormal null-space basis, ``w = w_p(x0) + Z y``, which leaves a small dense strictly
convex QP in ``y``.
"""

from __future__ import annotations

from typing import Any, ClassVar

import casadi as ca
import numpy as np
import scipy.linalg as sla
import scipy.sparse as sp

from mgmpc.backend import Backend, SolveResult
from mgmpc.errors import BackendError, ConfigError, UnsupportedProblemError
from mgmpc.transcription import Transcription

__all__ = ["QPBackend", "QPData", "SOLVERS", "DEFAULT_SOLVER"]

#: QP solvers this back end drives; the value says which form the solver sees.
SOLVERS: dict[str, str] = {"daqp": "condensed", "osqp": "sparse", "piqp": "sparse"}
#: Fastest on the robot example (docs/benchmarks.md).
DEFAULT_SOLVER = "daqp"


# --------------------------------------------------------------------------- the QP data
class QPData:
    """The constant matrices of the transcription and the per-step bound update.

    Parameters
    ----------
    tr : Transcription
        Must be a QP: ``f`` quadratic in ``w`` with constant Hessian, ``g`` affine in ``(w, p)``.

    Attributes
    ----------
    P : scipy.sparse.csc_matrix, shape (nw, nw)
        Hessian of the objective.
    A : scipy.sparse.csc_matrix, shape (m, nw)
        Reduced (merged, normalised) constraint rows.
    eq : numpy.ndarray of bool, shape (m,)
        Rows that are equalities at every time.

    Raises
    ------
    UnsupportedProblemError
        When the objective is not quadratic or a constraint is not affine; the message names the
        offending stage and constraint.
    """

    def __init__(self, tr: Transcription) -> None:
        self.tr = tr
        w, p = tr.w, tr.p
        wp = ca.vertcat(w, p)
        H = ca.hessian(tr.f, w)[0]
        if ca.depends_on(H, wp):
            raise UnsupportedProblemError(
                f"back end 'qp': the objective of problem '{tr.graph.segments[0].label}' is not "
                f"quadratic in the decision variables (its Hessian depends on them); expected "
                f"quadratic stage and terminal costs; use back end 'casadi'."
            )
        grad = ca.gradient(tr.f, w)
        J = ca.jacobian(tr.g, w)
        Jp = ca.jacobian(tr.g, p)
        self._refuse_nonaffine(tr, J, Jp, wp)
        self.q_depends_on_p = bool(ca.depends_on(grad, p))
        Gq = ca.jacobian(grad, p)
        f0 = ca.substitute(tr.f, w, ca.DM.zeros(tr.nw))
        fn = ca.Function("qp_data", [w, p], [H, grad, Gq, J, Jp, tr.g, f0, ca.gradient(f0, p),
                                             ca.hessian(f0, p)[0]])
        Hn, q0, Gqn, Jn, Jpn, g0, c0, c1, c2 = fn(np.zeros(tr.nw), np.zeros(tr.nx0))
        self.P = _csc(Hn)
        self.q0 = np.asarray(q0, float).reshape(-1)
        self.Gq = np.asarray(Gqn, float)  # (nw, nx0)
        self._f0 = (float(c0), np.asarray(c1, float).reshape(-1), np.asarray(c2, float))
        self._f0_depends_on_p = bool(ca.depends_on(f0, p))
        J_csr = _csc(Jn).tocsr()
        g0v = np.asarray(g0, float).reshape(-1)
        Ap = np.asarray(Jpn, float)
        self._reduce(tr, J_csr, g0v, Ap)

    # ------------------------------------------------------------------ build helpers
    @staticmethod
    def _refuse_nonaffine(tr: Transcription, J: ca.SX, Jp: ca.SX, wp: ca.SX) -> None:
        bad: list[int] = []
        for M in (J, Jp):
            if M.nnz() and ca.depends_on(M, wp):
                dep = ca.jacobian(M.nz[:], wp).sparsity()  # which nonzeros depend on (w, p)
                rows_nz = np.unique(np.asarray(dep.get_triplet()[0], int))
                r_of_nz = np.asarray(M.sparsity().get_triplet()[0], int)
                bad.extend(int(r) for r in np.unique(r_of_nz[rows_nz]))
        if bad:
            names = "; ".join(tr.label(r, 0.0) for r in sorted(set(bad))[:3])
            raise UnsupportedProblemError(
                f"back end 'qp': constraints are not affine in the decision variables and the "
                f"measured state (expected linear models, projections and polytopic sets); found "
                f"{len(set(bad))} nonlinear row(s), e.g. {names}; use back end 'casadi'."
            )

    def _reduce(self, tr: Transcription, J: sp.csr_matrix, g0: np.ndarray, Ap: np.ndarray) -> None:
        """Merge rows with the same (normalised) coefficients; drop rows never finite."""
        ng = tr.ng
        ub_any = tr.ubg.copy()
        ub_any[tr.tv.rows] = tr.tv.h  # upper bounds with every window active
        is_eq = tr.lbg == tr.ubg
        is_eq[tr.tv.rows] = False
        keys: dict[tuple[bytes, bytes], int] = {}
        group = np.full(ng, -1)
        scale = np.ones(ng)
        indptr, indices, data = J.indptr, J.indices, J.data
        for i in range(ng):  # build time only
            a, b = indptr[i], indptr[i + 1]
            if a == b or (tr.lbg[i] == -np.inf and ub_any[i] == np.inf):
                continue
            c = data[a]
            key = (indices[a:b].tobytes(), np.round(data[a:b] / c, 12).tobytes())
            group[i] = keys.setdefault(key, len(keys))
            scale[i] = c
        src = np.flatnonzero(group >= 0)
        order = np.argsort(group[src], kind="stable")
        src = src[order]
        grp = group[src]
        self.m = len(keys)
        starts = np.flatnonzero(np.r_[True, grp[1:] != grp[:-1]])
        first = src[starts]
        self.A = sp.csc_matrix(sp.diags(1.0 / scale[first]) @ J[first])
        self.A.sort_indices()
        self.eq = np.maximum.reduceat(is_eq[src].astype(np.int8), starts).astype(bool)
        self._src, self._starts = src, starts
        inv = 1.0 / scale[src]
        self._inv, self._pos = inv, inv > 0
        self._g0 = g0[src]
        self._Ap = Ap[src]
        nnz_row = np.diff(self.A.tocsr().indptr)
        self.is_bound = (nnz_row == 1) & ~self.eq
        self.bound_var = self.A.tocsr().indices[self.A.tocsr().indptr[:-1]]

    # ------------------------------------------------------------------ run time
    def q(self, x0: np.ndarray) -> np.ndarray:
        """Linear cost term at measured state ``x0``."""
        return self.q0 + self.Gq @ x0 if self.q_depends_on_p else self.q0

    def constant(self, x0: np.ndarray) -> float:
        """``f(0, x0)``: the objective's constant term (so objectives match the NLP's)."""
        c0, c1, c2 = self._f0
        if not self._f0_depends_on_p:
            return c0
        return c0 + float(c1 @ x0) + 0.5 * float(x0 @ c2 @ x0)

    def bounds(self, x0: np.ndarray, t: float) -> tuple[np.ndarray, np.ndarray]:
        """``(l, u)`` of the reduced rows at state ``x0`` and time ``t`` (vectorised)."""
        lbg, ubg = self.tr.bounds(t)
        src = self._src
        off = self._g0 + self._Ap @ x0  # finite, so inf - off never gives nan
        lo = (lbg[src] - off) * self._inv
        hi = (ubg[src] - off) * self._inv
        pos = self._pos
        l_all = np.where(pos, lo, hi)
        u_all = np.where(pos, hi, lo)
        return (np.maximum.reduceat(l_all, self._starts),
                np.minimum.reduceat(u_all, self._starts))


def _csc(M: ca.DM) -> sp.csc_matrix:
    r, c = M.sparsity().get_triplet()
    return sp.csc_matrix((np.asarray(M.nonzeros(), float), (r, c)), shape=M.shape)


# --------------------------------------------------------------------------- solver adapters
class _Solver:
    """One QP solver: ``solve(q, l, u, w0) -> (w, status, success, obj, time, iters)``."""

    name: ClassVar[str] = ""
    settings_default: ClassVar[dict[str, Any]] = {}

    def __init__(self, qp: QPData, settings: dict[str, Any]) -> None:
        self.qp = qp
        self.settings = {**self.settings_default, **settings}

    def solve(self, q: np.ndarray, l: np.ndarray, u: np.ndarray, w0: np.ndarray | None
              ) -> tuple[np.ndarray, str, bool, float, float, int]:
        raise NotImplementedError


class _OSQP(_Solver):
    name = "osqp"
    settings_default = {"eps_abs": 1e-7, "eps_rel": 1e-7, "polishing": True, "verbose": False,
                        "max_iter": 20000, "warm_starting": True}

    def __init__(self, qp: QPData, settings: dict[str, Any]) -> None:
        import osqp

        super().__init__(qp, settings)
        self._ok = {osqp.SolverStatus.OSQP_SOLVED}
        self._s = osqp.OSQP()
        l0, u0 = np.full(qp.m, -np.inf), np.full(qp.m, np.inf)
        self._s.setup(sp.triu(qp.P, format="csc"), qp.q0, qp.A, l0, u0, **self.settings)

    def solve(self, q: np.ndarray, l: np.ndarray, u: np.ndarray, w0: np.ndarray | None
              ) -> tuple[np.ndarray, str, bool, float, float, int]:
        s = self._s
        if self.qp.q_depends_on_p:
            s.update(q=q, l=l, u=u)
        else:
            s.update(l=l, u=u)
        if w0 is not None:
            s.warm_start(x=w0)
        r = s.solve(raise_error=False)
        info = r.info
        return (r.x, str(info.status), info.status_val in self._ok, float(info.obj_val),
                float(info.solve_time + info.polish_time), int(info.iter))


class _PIQP(_Solver):
    name = "piqp"
    settings_default = {"eps_abs": 1e-9, "eps_rel": 1e-10, "verbose": False}

    def __init__(self, qp: QPData, settings: dict[str, Any]) -> None:
        import piqp

        super().__init__(qp, settings)
        self._piqp = piqp
        s = piqp.SparseSolver()
        for k, v in self.settings.items():
            setattr(s.settings, k, v)
        s.settings.compute_timings = True
        eq, bnd = qp.eq, qp.is_bound
        gen = ~eq & ~bnd
        self._eq, self._gen, self._bnd = eq, gen, bnd
        self._bvar = qp.bound_var[bnd]
        n = qp.P.shape[0]
        self._xl, self._xu = np.full(n, -np.inf), np.full(n, np.inf)
        self._Aeq, self._G = qp.A[eq], qp.A[gen]
        self._s = s
        self._inf_pattern: np.ndarray | None = None
        self.setups = 0

    def solve(self, q: np.ndarray, l: np.ndarray, u: np.ndarray, w0: np.ndarray | None
              ) -> tuple[np.ndarray, str, bool, float, float, int]:
        xl, xu = self._xl, self._xu
        xl[self._bvar] = l[self._bnd]
        xu[self._bvar] = u[self._bnd]
        hl, hu = l[self._gen], u[self._gen]
        # PIQP drops rows that are infinite at setup: set up again only when that pattern changes
        pattern = np.isinf(hl) & np.isinf(hu)
        if self._inf_pattern is None or not np.array_equal(pattern, self._inf_pattern):
            self._s.setup(self.qp.P, q, self._Aeq, l[self._eq], self._G, hl, hu, xl, xu)
            self._inf_pattern = pattern
            self.setups += 1
        else:
            self._s.update(c=q, b=l[self._eq], h_l=hl, h_u=hu, x_l=xl, x_u=xu)
        st = self._s.solve()
        r = self._s.result
        info = r.info
        return (np.asarray(r.x), str(st), st == self._piqp.PIQP_SOLVED, float(info.primal_obj),
                float(info.solve_time + info.update_time), int(info.iter))


class _Condensed(_Solver):
    """Equalities eliminated once: ``w = Wp b_eq + Z y``; the solver sees a dense QP in ``y``."""

    inf: ClassVar[float] = 1e30

    def __init__(self, qp: QPData, settings: dict[str, Any]) -> None:
        super().__init__(qp, settings)
        eq = qp.eq
        Aeq = qp.A[eq].toarray()
        Ain = qp.A[~eq].toarray()
        n = Aeq.shape[1]
        if Aeq.shape[0]:
            Wp = sla.pinv(Aeq)  # particular solution of A_eq w = b_eq
            Z = sla.null_space(Aeq)  # orthonormal
        else:
            Wp, Z = np.zeros((n, 0)), np.eye(n)
        P = qp.P.toarray()
        self.Z, self.Wp = Z, Wp
        self.H = Z.T @ P @ Z
        self.H = 0.5 * (self.H + self.H.T)
        self._ZPWp = Z.T @ P @ Wp
        self._Zq0 = Z.T @ qp.q0
        self.C = Ain @ Z
        self._AinWp = Ain @ Wp
        self._eq, self._in = eq, ~eq
        self._bigM = self.inf

    def condense(self, q: np.ndarray, l: np.ndarray, u: np.ndarray
                 ) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
        """``(f_y, l_y, u_y, b_eq)`` of the condensed QP, infinite bounds clipped."""
        beq = l[self._eq]
        f = self._ZPWp @ beq + (self.Z.T @ q if self.qp.q_depends_on_p else self._Zq0)
        shift = self._AinWp @ beq
        M = self._bigM
        return (f, np.maximum(l[self._in] - shift, -M), np.minimum(u[self._in] - shift, M), beq)

    def expand(self, y: np.ndarray, beq: np.ndarray) -> np.ndarray:
        """``w`` from the condensed solution."""
        return self.Wp @ beq + self.Z @ y


class _DAQP(_Condensed):
    name = "daqp"
    settings_default = {"primal_tol": 1e-9, "dual_tol": 1e-12, "iter_limit": 2000}
    inf = 1e30  # DAQP_INF: larger bounds are infinite

    def __init__(self, qp: QPData, settings: dict[str, Any]) -> None:
        import daqp

        super().__init__(qp, settings)
        m = self.C.shape[0]
        self._d = daqp.Model()
        st = self._d.settings
        for k, v in self.settings.items():
            st[k] = v
        self._d.settings = st
        self._f = np.zeros(self.H.shape[0])
        flag, _ = self._d.setup(np.ascontiguousarray(self.H), self._f,
                                np.ascontiguousarray(self.C), np.full(m, self.inf),
                                np.full(m, -self.inf), np.zeros(m, dtype=np.int32))
        if flag < 0:
            raise BackendError(f"back end 'qp', solver 'daqp': setup failed (exit flag {flag}); "
                               f"expected a strictly convex condensed QP; try solver 'osqp'.")

    def solve(self, q: np.ndarray, l: np.ndarray, u: np.ndarray, w0: np.ndarray | None
              ) -> tuple[np.ndarray, str, bool, float, float, int]:
        f, lo, hi, beq = self.condense(q, l, u)
        self._d.update(f=f, bupper=hi, blower=lo)
        y, fval, flag, info = self._d.solve()
        w = self.expand(np.asarray(y), beq)
        obj = 0.5 * float(w @ (self.qp.P @ w)) + float(q @ w)  # fval lacks the condensed constant
        return (w, f"daqp exit flag {flag}", flag == 1, obj,
                float(info["solve_time"]), int(info["iterations"]))


_ADAPTERS: dict[str, type[_Solver]] = {
    "osqp": _OSQP, "piqp": _PIQP, "daqp": _DAQP,
}


# --------------------------------------------------------------------------- the back end
class QPBackend(Backend):
    """Linear stages, polytopic sets, quadratic costs: a QP built once, updated per step.

    Parameters
    ----------
    transcription : Transcription
        The OCP (checked to be a QP).
    solver : str
        One of :data:`SOLVERS` (``"daqp"``, ``"osqp"``, ``"piqp"``); default the
        fastest measured on the robot example, :data:`DEFAULT_SOLVER`.
    options : dict, optional
        Settings handed to the solver (its own names, e.g. ``{"eps_abs": 1e-8}`` for OSQP),
        merged over mgmpc's defaults.

    Raises
    ------
    ConfigError
        Unknown option, unknown solver or a setting the solver rejects.
    UnsupportedProblemError
        Nonlinear model or projection, non-quadratic cost, or a branching prediction graph.
    """

    name: ClassVar[str] = "qp"
    linear_only: ClassVar[bool] = True
    supports_trees: ClassVar[bool] = True

    def __init__(self, transcription: Transcription, solver: str = DEFAULT_SOLVER,
                 options: dict[str, Any] | None = None, **unknown: object) -> None:
        if unknown:
            raise ConfigError(
                f"back end 'qp': unknown option(s) {sorted(unknown)}; accepted: solver, options."
            )
        if solver not in _ADAPTERS:
            raise ConfigError(
                f"back end 'qp': unknown solver {solver!r}; expected one of {sorted(_ADAPTERS)}."
            )
        super().__init__(transcription)
        self.qp = QPData(transcription)
        self.solver_name = solver
        try:
            self._solver = _ADAPTERS[solver](self.qp, dict(options or {}))
        except (AttributeError, TypeError, KeyError, ValueError) as exc:
            raise ConfigError(
                f"back end 'qp', solver '{solver}': the settings {dict(options or {})} were "
                f"rejected ({exc}); use the solver's own setting names."
            ) from exc

    def solve(self, x0: np.ndarray, t: float, w0: np.ndarray | None = None,
              lam_g0: np.ndarray | None = None) -> SolveResult:
        qp = self.qp
        l, u = qp.bounds(x0, t)
        w, status, ok, obj, st, it = self._solver.solve(qp.q(x0), l, u, w0)
        return SolveResult(w=w, status=status, success=ok, objective=obj + qp.constant(x0),
                           solve_time_s=st, iterations=it)

