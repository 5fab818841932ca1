"""The QP standard form of a transcription: its constant matrices, read once, and the per-step bounds.

The transcription is ``min f(w, p) s.t. lbg(t) <= g(w, p) <= ubg(t)``. For linear stages with
polytopic sets and quadratic costs ``f`` is quadratic in ``w`` with a constant Hessian and ``g`` is
affine in ``(w, p)``; :class:`QPData` checks both symbolically, evaluates the constant matrices once,
and states

    min 1/2 w'Pw + q'w   s.t.   l <= A w + Ap x0 + g0 <= u

Rows that say the same thing (``x <= 3`` and ``-x <= 3``, a base bound and a time window on the
same variable) are merged into one two-sided row, rows that are never finite are dropped. The
bounds depend on ``t`` only through which time windows are active (:meth:`QPData.pattern`), so a
solver's data are affine in ``x0`` for each activity pattern. Solver adapters
(:mod:`mgmpc.plugins.backends.qp_solvers`) read this form; any back end that needs a QP can too.
"""

from __future__ import annotations

from typing import TYPE_CHECKING

import casadi as ca
import numpy as np

from mgmpc.errors import UnsupportedProblemError
from mgmpc.transcription import Transcription

if TYPE_CHECKING:
    import scipy.sparse as sp

__all__ = ["QPData", "refuse_nonaffine", "refuse_nonquadratic"]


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
        refuse_nonquadratic(tr, H, wp, "qp", "quadratic stage and terminal costs")
        grad = ca.gradient(tr.f, w)
        J = ca.jacobian(tr.g, w)
        Jp = ca.jacobian(tr.g, p)
        refuse_nonaffine(tr, (J, Jp), wp, "qp", "linear models, projections and polytopic sets")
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

    def _reduce(self, tr: Transcription, J: sp.csr_matrix, g0: np.ndarray, Ap: np.ndarray) -> None:
        """Merge rows with the same (normalised) coefficients; drop rows never finite."""
        import scipy.sparse as sp  # local: not at plugin load (mgmpc start-up)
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
    import scipy.sparse as sp  # local: not at plugin load (mgmpc start-up)

    r, c = M.sparsity().get_triplet()
    return sp.csc_matrix((np.asarray(M.nonzeros(), float), (r, c)), shape=M.shape)


def refuse_nonquadratic(tr: Transcription, H: ca.SX, wp: ca.SX, backend: str, expected: str
                        ) -> None:
    """Raise when the objective's Hessian ``H`` depends on the variables ``wp``.

    One check for every back end that needs a QP (the ``qp`` and ``cvxpy`` back ends).

    Parameters
    ----------
    tr : Transcription
        The OCP (named in the message).
    H : casadi.SX
        Hessian of the (smooth part of the) objective.
    wp : casadi.SX
        The symbols it must not depend on (decision variables, measured state).
    backend : str
        The back end's name, for the message.
    expected : str
        What the back end accepts, for the message (e.g. "quadratic stage and terminal costs").

    Raises
    ------
    UnsupportedProblemError
        When ``H`` is not constant.
    """
    if ca.depends_on(H, wp):
        raise UnsupportedProblemError(
            f"back end '{backend}': the objective of problem '{tr.graph.segments[0].label}' is "
            f"not quadratic in the decision variables (its Hessian depends on them); expected "
            f"{expected}; use back end 'casadi'.")


def refuse_nonaffine(tr: Transcription, mats: tuple[ca.SX, ...], wp: ca.SX, backend: str,
                     expected: str, rows: np.ndarray | None = None) -> None:
    """Raise, naming the rows, when a constraint Jacobian in ``mats`` depends on ``wp``.

    Parameters
    ----------
    tr : Transcription
        The OCP (its row labels name the nonlinear rows).
    mats : tuple of casadi.SX
        Jacobians of the constraint rows (one row per constraint row).
    wp : casadi.SX
        The symbols they must not depend on.
    backend : str
        The back end's name, for the message.
    expected : str
        What the back end accepts (e.g. "linear models, projections and polytopic sets").
    rows : numpy.ndarray, optional
        The transcription row of each Jacobian row (default: the same index).

    Raises
    ------
    UnsupportedProblemError
        When a row is not affine in ``wp``.
    """
    bad: set[int] = set()
    for M in mats:
        if M.nnz() and ca.depends_on(M, wp):
            dep = ca.jacobian(M.nz[:], wp).sparsity()  # which nonzeros depend on (w, p)
            rows_nz = np.unique(np.asarray(dep.get_triplet()[0], int))
            r_of_nz = np.asarray(M.sparsity().get_triplet()[0], int)
            bad.update(int(r) for r in np.unique(r_of_nz[rows_nz]))
    if bad:
        of = (lambda r: int(rows[r])) if rows is not None else (lambda r: r)
        names = "; ".join(tr.label(of(r), 0.0) for r in sorted(bad)[:3])
        raise UnsupportedProblemError(
            f"back end '{backend}': constraints are not affine in the decision variables and the "
            f"measured state (expected {expected}); found {len(bad)} nonlinear row(s), e.g. "
            f"{names}; use back end 'casadi'.")
