"""QP back end: the transcription read once as a sparse QP, then only bounds updated per step.

The transcription is ``min f(w, p) s.t. lbg(t) <= g(w, p) <= ubg(t)``. For linear stages with
polytopic sets and quadratic costs ``f`` is quadratic in ``w`` with a constant Hessian and ``g`` is
affine in ``(w, p)``; this back end checks both symbolically, evaluates the constant matrices once,
and solves

    min 1/2 w'Pw + q'w   s.t.   l <= A w + Ap x0 + g0 <= u

with one of several QP solvers. Built once: rows that say the same thing (``x <= 3`` and
``-x <= 3``, a base bound and an obstacle window on the same variable) are merged into one
two-sided row, rows that are never finite are dropped. The bounds depend on ``t`` only through which
obstacle windows are active, so the solver's data are affine in ``x0`` for each such activity
pattern: their constant part is computed once per pattern seen and cached, and a step is one
comparison (the pattern), a dictionary look-up, one small matrix-vector product in ``x0``, the
solver's in-place update and its warm-started solve. (When merged rows differ in how they depend on
``x0`` the bounds are not affine and are recomputed per step with a few vectorised operations.)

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
from mgmpc.backend_options import Opt, check_options, check_solver_name
from mgmpc.errors import BackendError, ConfigError, UnsupportedProblemError
from mgmpc.features import refuse_features
from mgmpc.transcription import Transcription

__all__ = ["QPBackend", "QPData", "SOLVERS", "DEFAULT_SOLVER"]

#: QP solvers this back end drives; the value says which form the solver sees.
SOLVERS: dict[str, str] = {"daqp": "condensed", "osqp": "sparse", "piqp": "sparse"}
#: OSQP (sparse, updatable, warm-started) is the default: on the robot it meets every target of the
#: benchmark issue (0.20 ms per step, 18 % overhead, multi-granularity / full 0.50). DAQP is the
#: fastest in absolute terms (0.025 ms) but, on the condensed form, no faster for the
#: multi-granularity problem than for the full one; choose it with ``solver = "daqp"``.
DEFAULT_SOLVER = "osqp"


# --------------------------------------------------------------------------- the QP data

# DAQP's exit flags (daqp/include/constants.h): 1 optimal, 2 soft optimal (soft constraints
# relaxed; mgmpc has none, so it does not occur), negative: failures
_DAQP_FLAGS = {1: "optimal", 2: "soft optimal", -1: "primal infeasible", -2: "cycling detected",
               -3: "unbounded", -4: "iteration limit", -5: "nonconvex", -6: "overdetermined initial set"}
_DAQP_OK = (1,)


def _daqp_status(flag: int) -> str:
    """``"daqp: optimal"`` and the like, the numeric flag kept for unknown values."""
    return f"daqp: {_DAQP_FLAGS.get(int(flag), f'exit flag {flag}')}"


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
        # the linear term changes per step with x0, or with t (references by time)
        self.q_depends_on_p = bool(ca.depends_on(grad, p)) or tr.has_references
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
        # the OCP's own rows g(w, x0) = J w + Jp x0 + g0, unreduced (for verifying solutions)
        self._J, self._Jp, self._gc = J_csr, Ap, g0v
        # small problems: one dense product [J Jp] [w; x0] is several times cheaper than scipy's
        # sparse product (its Python overhead dominates at a few hundred rows)
        self._Jdense = (np.hstack([J_csr.toarray(), Ap])
                        if J_csr.shape[0] * (J_csr.shape[1] + Ap.shape[1]) <= 400_000 else None)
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
            row = data[a:b]
            # normalise by the first coefficient that is not negligible against the row's largest
            # (a subnormal first entry would make 1/c overflow and poison the merged row)
            c = row[np.argmax(np.abs(row) > 1e-15 * np.abs(row).max())]
            key = (indices[a:b].tobytes(), np.round(row / c, 12).tobytes())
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
        # Affine form per activity pattern: when the rows merged into one share their (scaled)
        # dependence on x0, then for a fixed set of active obstacle windows l, u = l0, u0 + G x0.
        Aps, g0s = self._Ap * inv[:, None], self._g0 * inv
        head = np.repeat(starts, np.diff(np.r_[starts, src.size]))
        self.affine = bool(np.allclose(Aps, Aps[head], rtol=1e-12, atol=1e-14)
                           and np.allclose(g0s, g0s[head], rtol=1e-12, atol=1e-14))
        self.G = -Aps[starts]  # (m, nx0)
        self._zero = np.zeros(tr.nx0)

    # ------------------------------------------------------------------ run time
    def pattern(self, t: float) -> bytes:
        """Which obstacle windows are active at time ``t`` (the only way the bounds depend on
        ``t``), as a dictionary key; the comparisons are the ones of ``Transcription.bounds``."""
        return self.tr.pattern(t)

    def rows(self, w: np.ndarray, x0: np.ndarray) -> np.ndarray:
        """``g(w, x0)``: the transcription's own rows (not the merged ones), evaluated exactly
        because they are affine."""
        if self._Jdense is not None:
            return self._Jdense @ np.concatenate([w, x0]) + self._gc
        return self._J @ w + self._Jp @ x0 + self._gc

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
    """One QP solver: ``solve(q, l, u, w0) -> (w, status, success, obj, time, iters)``.

    ``solve_at(x0, t, w0)`` is the per-step entry: with affine bounds (``QPData.affine``) the
    constant part of the solver's data is computed once per activity pattern of the obstacle
    windows (:meth:`QPData.pattern`) and cached, so a step costs one small matrix-vector product
    in ``x0`` before the solver runs (:meth:`_prepare`, :meth:`_data`).
    """

    name: ClassVar[str] = ""
    settings_default: ClassVar[dict[str, Any]] = {}
    #: The solver keeps its own warm start (the controller need not pass one).
    self_warm_start: ClassVar[bool] = True
    #: Patterns cached at most (cleared when full; a closed loop sees a handful).
    cache_size: ClassVar[int] = 4096

    def __init__(self, qp: QPData, settings: dict[str, Any]) -> None:
        self.qp = qp
        self.settings = {**self.settings_default, **settings}
        self._cache: dict[bytes, np.ndarray] = {}
        self._S = np.vstack([qp.G, qp.G, qp.Gq])  # rows of [l; u; q] (Gq = 0: q constant)

    def reset(self) -> None:
        """Forget the solver's own warm start (iterates, active set, adapted step sizes)."""

    def _prepare(self, l0: np.ndarray, u0: np.ndarray) -> np.ndarray:
        """Constant part of :meth:`_data` for one pattern, from the bounds at ``x0 = 0``."""
        return np.concatenate([l0, u0, self.qp.q0])

    def _data(self, x0: np.ndarray, t: float) -> np.ndarray:
        """``c[pattern(t)] + S x0``: for sparse solvers ``[l; u; q]``."""
        qp = self.qp
        key = qp.pattern(t)
        c = self._cache.get(key)
        if c is None:
            if len(self._cache) >= self.cache_size:
                self._cache.clear()
            c = self._cache[key] = self._prepare(*qp.bounds(qp._zero, t))
        v = self._S @ x0
        v += c
        return v

    def solve_at(self, x0: np.ndarray, t: float, w0: np.ndarray | None,
                 dq: np.ndarray | None = None) -> tuple[np.ndarray, str, bool, float, float, int]:
        """Solve at state ``x0`` and time ``t`` (objective without ``QPData.constant``); ``dq``
        is added to the linear cost term (references by time)."""
        qp = self.qp
        if not qp.affine:
            l, u = qp.bounds(x0, t)
            q = qp.q(x0)
            return self.solve(q if dq is None else q + dq, l, u, w0)
        v = self._data(x0, t)
        m = qp.m
        q = v[2 * m:]
        if dq is not None:
            q += dq
        return self.solve(q, v[:m], v[m:2 * m], w0)

    def solve(self, q: np.ndarray, l: np.ndarray, u: np.ndarray, w0: np.ndarray | None
              ) -> tuple[np.ndarray, str, bool, float, float, int]:
        raise NotImplementedError


class _OSQP(_Solver):
    name = "osqp"
    self_warm_start = False  # warm-started from the controller's shifted solution
    settings_default = {"eps_abs": 1e-7, "eps_rel": 1e-7, "polishing": True, "verbose": False,
                        "max_iter": 4000, "warm_starting": True}

    def __init__(self, qp: QPData, settings: dict[str, Any]) -> None:
        import osqp

        super().__init__(qp, settings)
        self._osqp = osqp
        self._ok = {osqp.SolverStatus.OSQP_SOLVED}
        self._P = sp.triu(qp.P, format="csc")
        self.reset()

    def reset(self) -> None:
        """A new OSQP workspace: OSQP keeps its iterates and its adapted rho between solves."""
        qp = self.qp
        self._s = self._osqp.OSQP()
        l0, u0 = np.full(qp.m, -np.inf), np.full(qp.m, np.inf)
        self._s.setup(self._P, qp.q0, qp.A, l0, u0, **self.settings)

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

    def reset(self) -> None:
        """Set PIQP up again at the next solve (it keeps its iterates otherwise)."""
        self._inf_pattern = None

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
        if qp.affine:
            self._affine_maps()

    def _affine_maps(self) -> None:
        """``S`` of ``[f_y; l_y; u_y; w_p; r] = c[pattern] + S x0`` (see :meth:`solve_at`).

        ``w_p = Wp b_eq(x0)`` is the particular solution; ``f(w) = y'(f_y + H y / 2) + r0 + x0'r``
        with ``r = r1 + R2 x0 / 2``, the objective without :meth:`QPData.constant`."""
        qp, Z, Wp = self.qp, self.Z, self.Wp
        G, Gq, P = qp.G, qp.Gq, qp.P
        Geq = G[self._eq]
        D = Wp @ Geq  # w_p = a + D x0
        F = self._ZPWp @ Geq + Z.T @ Gq
        K = G[self._in] - self._AinWp @ Geq
        PD = P @ D
        R2 = D.T @ PD + D.T @ Gq + Gq.T @ D
        self._S = np.vstack([F, K, K, D, 0.5 * R2])  # R2 symmetric
        ny, mi = Z.shape[1], K.shape[0]
        e = ny + 2 * mi
        self._Hh = 0.5 * self.H
        self._sl = (slice(0, ny), slice(ny, ny + mi), slice(ny + mi, e), slice(e, e + Z.shape[0]))
        self._r0 = 0.0

    def _prepare(self, l0: np.ndarray, u0: np.ndarray) -> np.ndarray:
        qp, P = self.qp, self.qp.P
        beq = l0[self._eq]
        a = self.Wp @ beq
        f = self._ZPWp @ beq + self._Zq0
        shift = self._AinWp @ beq
        D = self._S[self._sl[3]]
        r1 = D.T @ (P @ a) + D.T @ qp.q0 + qp.Gq.T @ a
        self._r0 = 0.5 * float(a @ (P @ a)) + float(qp.q0 @ a)  # the same for every pattern
        # clipped here, not per step: -M + K x0 rounds back to -M (|K x0| < 1e14), and DAQP
        # treats finite bounds beyond its DAQP_INF = M as infinite, as it does M itself
        M = self._bigM
        return np.concatenate([f, np.maximum(l0[self._in] - shift, -M),
                               np.minimum(u0[self._in] - shift, M), a, r1])

    def solve_at(self, x0: np.ndarray, t: float, w0: np.ndarray | None,
                 dq: np.ndarray | None = None) -> tuple[np.ndarray, str, bool, float, float, int]:
        if not self.qp.affine:
            return super().solve_at(x0, t, w0, dq)
        v = self._data(x0, t)
        sf, sl, su, sw = self._sl
        f = v[sf]
        extra = 0.0
        if dq is not None:  # c'w = (Z'c)'y + c'w_p
            f += self.Z.T @ dq
            extra = float(dq @ v[sw])
        y, _, flag, st, it = self._run(f, v[sl], v[su])
        w = self.Z @ y
        w += v[sw]
        # not DAQP's value: with a singular H (scenario trees) it is that of a regularised QP
        with np.errstate(over="ignore", invalid="ignore"):  # absurd x0: verification rejects it
            f += self._Hh @ y
            obj = float(y @ f) + self._r0 + float(x0 @ v[sw.stop:]) + extra
        return w, _daqp_status(flag), flag in _DAQP_OK, obj, st, it

    def _run(self, f: np.ndarray, lo: np.ndarray, hi: np.ndarray
             ) -> tuple[np.ndarray, float, int, float, int]:
        """Solve the condensed QP: ``(y, value, flag, solve time, iterations)``."""
        raise NotImplementedError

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
        self._daqp = daqp
        self._f = np.zeros(self.H.shape[0])
        self.reset()

    def reset(self) -> None:
        """A new DAQP workspace: DAQP starts each solve from the previous active set."""
        m = self.C.shape[0]
        self._d = self._daqp.Model()
        st = self._d.settings
        for k, v in self.settings.items():
            st[k] = v
        self._d.settings = st
        flag, _ = self._d.setup(np.ascontiguousarray(self.H), self._f,
                                np.ascontiguousarray(self.C), np.full(m, self.inf),
                                np.full(m, -self.inf), np.zeros(m, dtype=np.int32))
        if flag < 0:
            raise BackendError(f"back end 'qp', solver 'daqp': setup failed (exit flag {flag}); "
                               f"expected a strictly convex condensed QP; try solver 'osqp'.")

    def _run(self, f: np.ndarray, lo: np.ndarray, hi: np.ndarray
             ) -> tuple[np.ndarray, float, int, float, int]:
        d = self._d
        d.update(f=f, bupper=hi, blower=lo)
        y, fval, flag, info = d.solve()
        return np.asarray(y), float(fval), flag, float(info["solve_time"]), int(info["iterations"])

    def solve(self, q: np.ndarray, l: np.ndarray, u: np.ndarray, w0: np.ndarray | None
              ) -> tuple[np.ndarray, str, bool, float, float, int]:
        f, lo, hi, beq = self.condense(q, l, u)
        self._d.update(f=f, bupper=hi, blower=lo)
        y, fval, flag, info = self._d.solve()
        w = self.expand(np.asarray(y), beq)
        obj = 0.5 * float(w @ (self.qp.P @ w)) + float(q @ w)  # fval lacks the condensed constant
        return (w, _daqp_status(flag), flag in _DAQP_OK, obj,
                float(info["solve_time"]), int(info["iterations"]))


_ADAPTERS: dict[str, type[_Solver]] = {
    "osqp": _OSQP, "piqp": _PIQP, "daqp": _DAQP,
}


# --------------------------------------------------------------------------- the back end
_TOL, _FLAG, _ITER = Opt("number", lo=0.0), Opt("bool"), Opt("int", lo=1)
#: Per solver, the settings a problem file may give: tolerances, iteration limits, verbosity,
#: polishing, warm starting, step parameters (none of these solvers' settings write files).
_QP_OPTIONS: dict[str, dict[str, Opt]] = {
    "osqp": {
        **dict.fromkeys(("eps_abs", "eps_rel", "eps_prim_inf", "eps_dual_inf", "time_limit",
                         "adaptive_rho_tolerance", "adaptive_rho_fraction", "delta"), _TOL),
        **dict.fromkeys(("rho", "sigma"), Opt("number", lo=1e-12)),
        "alpha": Opt("number", lo=1e-6, hi=2.0),
        **dict.fromkeys(("max_iter", "polish_refine_iter", "check_termination",
                         "adaptive_rho_interval", "scaling"), Opt("int", lo=0)),
        **dict.fromkeys(("verbose", "polishing", "warm_starting", "adaptive_rho",
                         "scaled_termination", "check_dualgap"), _FLAG),
    },
    "piqp": {
        **dict.fromkeys(("eps_abs", "eps_rel", "eps_duality_gap_abs", "eps_duality_gap_rel",
                         "eps_primal_inf", "eps_dual_inf", "rho_init", "delta_init",
                         "reg_lower_limit", "reg_finetune_lower_limit", "tau",
                         "infeasibility_threshold"), _TOL),
        **dict.fromkeys(("max_iter", "max_factor_retires", "preconditioner_iter",
                         "reg_finetune_primal_update_threshold",
                         "reg_finetune_dual_update_threshold"), Opt("int", lo=0)),
        **dict.fromkeys(("verbose", "check_duality_gap", "preconditioner_scale_cost",
                         "preconditioner_reuse_on_update", "compute_timings"), _FLAG),
    },
    "daqp": {
        **dict.fromkeys(("primal_tol", "dual_tol", "zero_tol", "pivot_tol", "progress_tol",
                         "rho_soft", "rel_subopt", "abs_subopt", "time_limit"), _TOL),
        **dict.fromkeys(("fval_bound", "eps_prox", "eta_prox"), Opt("number")),
        **dict.fromkeys(("iter_limit", "cycle_tol"), _ITER),
    },
}


class QPBackend(Backend):
    """Linear stages, polytopic sets, quadratic costs: a QP built once, updated per step.

    Parameters
    ----------
    transcription : Transcription
        The OCP (checked to be a QP).
    solver : str
        One of :data:`SOLVERS` (``"daqp"``, ``"osqp"``, ``"piqp"``); default
        :data:`DEFAULT_SOLVER` (OSQP; DAQP is the fastest, see docs/benchmarks.md).
    options : dict, optional
        Settings handed to the solver (its own names, e.g. ``{"eps_abs": 1e-8}`` for OSQP),
        merged over mgmpc's defaults.
    fallback : str or None
        A second solver (default ``"daqp"`` when the main one is not DAQP) tried when the main
        one fails, e.g. OSQP at its iteration limit on a degenerate QP; built on first use; the
        step's status says which solver answered. ``None``: no fallback.
    allow_unsafe : bool
        Hand settings outside :attr:`allowed_options` to the solver unchecked.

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
    solvers: ClassVar[tuple[str, ...]] = tuple(sorted(SOLVERS))
    allowed_options: ClassVar[dict[str, dict[str, Opt]]] = _QP_OPTIONS

    def __init__(self, transcription: Transcription, solver: str = DEFAULT_SOLVER,
                 options: dict[str, Any] | None = None, fallback: str | None = "daqp",
                 *, allow_unsafe: bool = False, **unknown: object) -> None:
        if unknown:
            raise ConfigError(
                f"back end 'qp': unknown option(s) {sorted(unknown)}; accepted: solver, options, "
                f"fallback."
            )
        if fallback is not None and fallback not in _ADAPTERS:
            raise ConfigError(
                f"back end 'qp': unknown fallback solver {fallback!r}; expected one of "
                f"{sorted(_ADAPTERS)} or none."
            )
        solver = check_solver_name(solver, self.solvers, who="back end 'qp'")
        checked = check_options(options, self.allowed_options[solver], self.unsafe_options,
                                who=f"back end 'qp', solver '{solver}'",
                                allow_unsafe=allow_unsafe)
        super().__init__(transcription, allow_unsafe=allow_unsafe)
        refuse_features(transcription, "qp", ("soft",))
        self.qp = QPData(transcription)
        self.solver_name = solver
        self.self_warm_start = _ADAPTERS[solver].self_warm_start
        try:
            self._solver = _ADAPTERS[solver](self.qp, checked)
        except (AttributeError, TypeError, KeyError, ValueError) as exc:
            raise ConfigError(
                f"back end 'qp', solver '{solver}': the settings {dict(options or {})} were "
                f"rejected ({exc}); use the solver's own setting names."
            ) from exc
        self.fallback_name = None if fallback == solver else fallback
        self._fallback: _Solver | None = None

    def _result(self, answer: tuple[np.ndarray, str, bool, float, float, int], x0: np.ndarray,
                name: str, k_ref: float = 0.0) -> SolveResult:
        w, status, ok, obj, st, it = answer
        obj += k_ref
        w = np.array(w, dtype=float)  # a copy: PIQP returns a view that its next solve overwrites
        if not status.startswith(name):
            status = f"{name}: {status}"
        # the rows only for an answer the controller will verify (it skips a claimed failure)
        g = self.qp.rows(w, x0) if ok and w.shape == (self.transcription.nw,) else None
        return SolveResult(w=w, status=status, success=ok, objective=obj + self.qp.constant(x0),
                           solve_time_s=st, iterations=it, g=g)

    def solve(self, x0: np.ndarray, t: float, w0: np.ndarray | None = None,
              lam_g0: np.ndarray | None = None) -> SolveResult:
        dq, k = self._reference(t)
        return self._result(self._solver.solve_at(x0, t, w0, dq), x0, self.solver_name, k)

    def _reference(self, t: float) -> tuple[np.ndarray | None, float]:
        """The linear cost term and constant of references by time (None, 0 without)."""
        tr = self.transcription
        return tr.reference_terms(t) if tr.has_references else (None, 0.0)

    def fallback_solve(self, x0: np.ndarray, t: float) -> SolveResult | None:
        """The fallback solver's answer (built on first use), or None without one."""
        if self.fallback_name is None:
            return None
        if self._fallback is None:
            self._fallback = _ADAPTERS[self.fallback_name](self.qp, {})
        dq, k = self._reference(t)
        return self._result(self._fallback.solve_at(x0, t, None, dq), x0, self.fallback_name, k)

    def reset(self) -> None:
        """Reset the main and the fallback solver's own warm starts."""
        self._solver.reset()
        if self._fallback is not None:
            self._fallback.reset()

    def limit_hint(self, kind: str) -> str:
        """Which setting of the main solver to raise for an iteration limit."""
        key = {"osqp": "max_iter", "piqp": "max_iter", "daqp": "iter_limit"}[self.solver_name]
        if kind != "iteration-limit":
            return "raise the solver's time limit" if kind == "time-limit" else ""
        now = self._solver.settings.get(key)
        return f"raise backend option 'options.{key}'" + (f" (now {now})" if now is not None else "")
