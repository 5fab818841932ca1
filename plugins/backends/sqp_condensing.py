"""Condensing of the SQP back end's QP: the equality rows eliminated by a triangular solve.

Every equality row of a chain transcription (initial state, dynamics, links) has one variable with
a constant nonzero coefficient that comes after every other variable of the row in ``w`` (the
node's state it defines, or the linked input). Taken as that row's *pivot*, the rows' Jacobian
restricted to the pivot columns ``D`` is lower triangular with a constant diagonal, hence
invertible at every linearisation point, and the QP's equalities ``J_D dD + J_I dI = b`` give

    dD = t + T dI,    t = J_D^{-1} b,    T = -J_D^{-1} J_I,

so the QP becomes a dense QP in the other variables ``dI`` only (the inputs, for these
transcriptions), with ``H_c = Z' H Z`` (``Z = [T; I]``), the pivot variables' bounds as rows
``t + T dI`` and the inequality rows ``K (z0 + Z dI)``. :meth:`Elimination.find` detects the
structure from the sparsity and the constant coefficients once (``None``: not this structure;
the back end then solves the QP uncondensed). The answer is mapped back to ``dw`` and to the
multipliers of the uncondensed QP (those of the equality rows from the stationarity of the
pivot columns), so the callers see the same QP answer either way.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

__all__ = ["Elimination", "CondensedQP"]


def _triangular_order(n: int, rows: np.ndarray, cols: np.ndarray, piv: np.ndarray
                      ) -> np.ndarray | None:
    """An order of the ``n`` (row, pivot) pairs in which ``J_D`` is lower triangular: pair ``i``
    after every pair ``j`` whose pivot has a nonzero in row ``i`` (None if that is cyclic)."""
    owner = np.full(int(max(piv.max(), cols.max(initial=0))) + 1, -1)
    owner[piv] = np.arange(n)
    dep = owner[cols]
    keep = (dep >= 0) & (dep != rows)
    succ: list[list[int]] = [[] for _ in range(n)]
    indeg = np.zeros(n, int)
    for i, j in set(zip(rows[keep].tolist(), dep[keep].tolist(), strict=True)):
        succ[j].append(i)
        indeg[i] += 1
    ready = [i for i in range(n) if indeg[i] == 0]
    order: list[int] = []
    while ready:
        j = ready.pop()
        order.append(j)
        for i in succ[j]:
            indeg[i] -= 1
            if indeg[i] == 0:
                ready.append(i)
    return np.asarray(order, int) if len(order) == n else None


def _symmetric(M: np.ndarray) -> np.ndarray:
    """``(M + M') / 2``, C-contiguous (a new array)."""
    return 0.5 * (M + M.T)


def _min_norm(A: np.ndarray, b: np.ndarray) -> np.ndarray:
    """The minimal-norm least-squares solution of ``A x = b`` for a wide ``A`` with few rows
    (``A' z``, ``z`` from the rows' Gram matrix, its eigenvalues below ``1e-12`` of the largest
    dropped, i.e. singular values below ``1e-6`` of the largest: the Gram matrix holds the
    eigenvalue of two equal rows, e.g. held pivots tied by a link, only to ``~1e-16`` of the
    largest, so such rows count once). The callers check the residual."""
    if A.shape[0] == 1:
        nn = float(A[0] @ A[0])
        return A[0] * (float(b[0]) / nn) if nn > 0.0 else np.zeros(A.shape[1])
    ev, V = np.linalg.eigh(A @ A.T)
    big = float(ev[-1]) if ev.size else 0.0
    inv = np.where(ev > 1e-12 * big, 1.0 / np.where(ev > 0.0, ev, 1.0), 0.0) if big > 0.0 \
        else np.zeros_like(ev)
    return A.T @ (V @ (inv * (V.T @ b)))


@dataclass
class CondensedQP:
    """One condensed QP (DAQP's form: simple bounds on ``dI`` first, then the rows) and what
    :meth:`Elimination.expand` needs to map its answer back.

    Attributes
    ----------
    H, f : numpy.ndarray
        Hessian and linear term in ``dI``.
    KZ : numpy.ndarray
        The inequality rows in ``dI``, ``K Z`` (the last rows of :attr:`A`).
    lower, upper : numpy.ndarray
        Bounds of ``[dI; rows]`` (DAQP's order).
    t, T : numpy.ndarray
        ``dD = t + T dI``.
    bounded : numpy.ndarray
        Positions in ``D`` of the pivot variables with a finite bound (their rows in ``A``).
    """

    H: np.ndarray
    f: np.ndarray
    KZ: np.ndarray
    lower: np.ndarray
    upper: np.ndarray
    t: np.ndarray
    T: np.ndarray
    bounded: np.ndarray

    @property
    def A(self) -> np.ndarray:  # noqa: N802 (the matrix's name in the docs)
        """The rows: the bounded pivot variables' ``T``, then the inequality rows ``K Z``."""
        n = self.f.size
        return self.rows_of(np.arange(n, n + self.bounded.size + self.KZ.shape[0]))

    def rows_of(self, idx: np.ndarray) -> np.ndarray:
        """Rows ``idx`` of ``[I; A]`` (the simple bounds' then :attr:`A`'s; ascending),
        C-contiguous.

        Parameters
        ----------
        idx : numpy.ndarray
            Positions in ``[I; A]``, ascending (those of :attr:`lower`, :attr:`upper`).

        Returns
        -------
        numpy.ndarray
        """
        n, nb = self.f.size, self.bounded.size
        c1 = int(np.count_nonzero(idx < n))
        c2 = int(np.count_nonzero(idx < n + nb))
        out = np.zeros((idx.size, n))
        if c1:
            out.flat[np.arange(c1) * n + idx[:c1]] = 1.0
        if c2 > c1:
            out[c1:c2] = self.T[self.bounded[idx[c1:c2] - n]]
        if idx.size > c2:
            out[c2:] = self.KZ[idx[c2:] - n - nb]
        return out

    def times(self, x: np.ndarray) -> np.ndarray:
        """``A x`` (without forming :attr:`A`).

        Parameters
        ----------
        x : numpy.ndarray
            A point ``dI``.

        Returns
        -------
        numpy.ndarray
        """
        return np.concatenate([(self.T @ x)[self.bounded], self.KZ @ x])

    def likely_rows(self, active: np.ndarray | None = None, x: np.ndarray | None = None
                    ) -> np.ndarray:
        """The constraints (simple bounds, then the rows of :attr:`A`) likely active at the
        solution: those active or violated at ``dI = 0`` or at ``x`` (e.g. the last QP's
        solution), and ``active`` (e.g. the last QP's active ones). Measured on the closed
        loops of the vehicle and the quadrotor (rows alone: 128 and 110): 4-7 rows a QP, and
        in 4 of 65 and 4 of 77 QPs an active row missed.

        A guess: :meth:`violated` tells which constraints a solution without the others
        breaks (a QP solution that breaks none is the QP's solution, the left-out ones'
        multipliers 0).

        Parameters
        ----------
        active : numpy.ndarray, optional
            Per constraint: kept whatever the test says (ignored when of another length).
        x : numpy.ndarray, optional
            A point ``dI`` whose active and violated constraints are kept (ignored when of
            another length).

        Returns
        -------
        numpy.ndarray
            Per constraint (:attr:`lower`'s order): kept.
        """
        lo, hi = self.lower, self.upper
        near = 1e-6 * (1.0 + np.minimum(np.abs(lo), np.abs(hi)))
        keep = (hi <= near) | (lo >= -near)
        if x is not None and x.size == self.f.size:
            ax = np.concatenate([x, self.times(x)])
            keep |= (ax >= hi - near) | (ax <= lo + near)
        if active is not None and active.size == keep.size:
            keep |= active
        return keep

    def violated(self, x: np.ndarray, tol: float) -> np.ndarray:
        """Per constraint (simple bounds, then the rows of :attr:`A`): violated at ``x`` by
        more than ``tol``.

        Parameters
        ----------
        x : numpy.ndarray
            A point ``dI``.
        tol : float
            The allowance (the QP solver's primal tolerance).

        Returns
        -------
        numpy.ndarray
        """
        ax = np.concatenate([x, self.times(x)])
        return (ax > self.upper + tol) | (ax < self.lower - tol)


class Elimination:
    """The equality rows of the QP solved for their pivot variables (module docstring).

    Parameters
    ----------
    nw, nr : int
        Variables and rows of the QP (``A = [I; dr/dw]``).
    jr, jc, jk : numpy.ndarray
        Row, column and position in the nonzeros of ``A`` of each nonzero of ``dr/dw``.
    eq_rows : numpy.ndarray
        The equality rows ordered by their pivot.
    pivots : numpy.ndarray
        Their pivot variables, pair by pair in an order that makes ``J_D`` lower triangular.
    constant : numpy.ndarray, optional
        Per nonzero of ``dr/dw``: its value depends on neither ``w`` nor ``x0`` (the columns
        of ``T`` made of such entries only are computed once; None: every column each time).
    """

    def __init__(self, nw: int, nr: int, jr: np.ndarray, jc: np.ndarray, jk: np.ndarray,
                 eq_rows: np.ndarray, pivots: np.ndarray, constant: np.ndarray | None = None
                 ) -> None:
        self.nw, self.nr = nw, nr
        self.rows, self.D = eq_rows, pivots  # in an order that makes J_D lower triangular
        is_d = np.zeros(nw, bool)
        is_d[pivots] = True
        is_eq = np.zeros(nr, bool)
        is_eq[eq_rows] = True
        self.in_rows = np.flatnonzero(~is_eq)
        ne, ni = eq_rows.size, self.in_rows.size
        pos_row = np.full(nr, -1)
        pos_row[eq_rows] = np.arange(ne)
        pos_row[self.in_rows] = np.arange(ni)
        # the independent variables whose column of T = -J_D^{-1} J_I changes with the point
        # first, then the others, whose columns condense computes once. Column j is nonzero
        # on the rows that J_I's column reaches through J_D (the pattern of J_D^{-1} J_I, by a
        # triangular solve on the patterns with ones: sums of positive terms, no cancellation)
        # and made of J_I's column and J_D's columns on those rows: constant when they all are
        I0 = np.flatnonzero(~is_d)
        varying = np.ones(I0.size, bool)
        if constant is not None:
            from scipy.linalg import solve_triangular  # local: not at plugin load

            pos_d = np.full(nw, -1)
            pos_d[pivots] = np.arange(ne)
            pos_i = np.full(nw, -1)
            pos_i[I0] = np.arange(I0.size)
            e = is_eq[jr]
            ed, ei = e & is_d[jc], e & ~is_d[jc]
            L = np.zeros((ne, ne))
            L[pos_row[jr[ed]], pos_d[jc[ed]]] = -1.0
            np.fill_diagonal(L, 1.0)
            R = np.zeros((ne, I0.size))
            R[pos_row[jr[ei]], pos_i[jc[ei]]] = 1.0
            with np.errstate(over="ignore", invalid="ignore"):
                reach = solve_triangular(L, R, lower=True, unit_diagonal=True) != 0.0
            vary_d = np.zeros(ne, bool)  # J_D's columns with an entry that changes
            vary_d[pos_d[jc[ed & ~constant]]] = True
            varying = np.zeros(I0.size, bool)
            varying[pos_i[jc[ei & ~constant]]] = True
            varying |= (reach & vary_d[:, None]).any(axis=0)
        self.I = np.concatenate([I0[varying], I0[~varying]])
        nI = self.I.size
        #: independent variables (the first of :attr:`I`) whose columns of ``T`` change
        self.n_varying = nv = int(varying.sum())
        # where each nonzero of dr/dw goes: J_D and [b, -J_I] (one buffer, the triangular
        # solve's right-hand side) for the equality rows, K_D and K_I for the others
        pos_col = np.full(nw, -1)
        pos_col[pivots] = np.arange(ne)
        pos_col[self.I] = np.arange(nI)
        e, d = is_eq[jr], is_d[jc]
        r, c = pos_row[jr], pos_col[jc]
        self._nz = [(jk[m], (r[m] * width + c[m] + off)) for m, width, off in (
            (e & d, ne, 0), (e & ~d, nI + 1, 1), (~e & d, ne, 0), (~e & ~d, nI, 0),
            (e & ~d & (c < nv), nv + 1, 1))]  # the last: [b, -J_I] on the varying columns
        self.rhs_v = np.zeros((ne, nv + 1))
        self._Tc: np.ndarray | None = None  # T's constant columns (the last nI - nv)
        self._Hcc: tuple[np.ndarray, np.ndarray] | None = None  # diag(hD) Tc, Tc' diag(hD) Tc
        self.JD = np.zeros((ne, ne))
        # pivot_correction's own J_D and [0, -J_I] (condense's are expand's)
        self._JD_corr = np.zeros((ne, ne))
        self._rhs_corr = np.zeros((ne, nI + 1))
        self.rhs = np.zeros((ne, nI + 1))
        self.KD = np.zeros((ni, ne))
        self.KI = np.zeros((ni, nI))
        self._diag_src: np.ndarray | None = None
        self._last_T: tuple[np.ndarray, np.ndarray] | None = None  # condense's Anz and T
        self._diag_H: tuple[np.ndarray, np.ndarray] | None = None

    @classmethod
    def find(cls, nw: int, nr: int, jr: np.ndarray, jc: np.ndarray, jk: np.ndarray,
             constant: np.ndarray, values: np.ndarray, is_eq: np.ndarray) -> Elimination | None:
        """The elimination, when the equality rows have distinct pivots (module docstring).

        The pivots are a matching of the equality rows to variables with a constant nonzero
        coefficient in them, of least total weight ``1 / |coefficient|`` (a node's own state, of
        coefficient 1, rather than an input scaled by the step), ties to later variables.

        Parameters
        ----------
        nw, nr : int
            Variables and rows of the QP.
        jr, jc, jk : numpy.ndarray
            Row, column and position in the nonzeros of ``A`` of each nonzero of ``dr/dw``.
        constant : numpy.ndarray
            Per nonzero of ``dr/dw``: its value depends on neither ``w`` nor ``x0``.
        values : numpy.ndarray
            Per nonzero of ``dr/dw``: its value (at any point; read where ``constant``).
        is_eq : numpy.ndarray
            Per row: an equality at every time.

        Returns
        -------
        Elimination or None
            None without equality rows, or when no matching gives every one a pivot.
        """
        import scipy.sparse as sp  # local: not at plugin load (mgmpc start-up)
        from scipy.sparse.csgraph import min_weight_full_bipartite_matching

        eq_rows = np.flatnonzero(is_eq)
        if eq_rows.size == 0 or eq_rows.size >= nw:
            return None
        cand = constant & (np.abs(values) > 1e-12) & is_eq[jr]
        pos = np.full(nr, -1)
        pos[eq_rows] = np.arange(eq_rows.size)
        weight = 1.0 / np.abs(values[cand]) + 1e-6 * (nw - jc[cand]) / nw
        B = sp.csr_matrix((weight, (pos[jr[cand]], jc[cand])), shape=(eq_rows.size, nw))
        try:
            match = min_weight_full_bipartite_matching(B)[1]
        except ValueError:  # some row has no pivot
            return None
        piv = np.asarray(match, int)
        if np.any(piv < 0) or np.unique(piv).size != piv.size:
            return None
        order = _triangular_order(eq_rows.size, pos[jr[is_eq[jr]]], jc[is_eq[jr]], piv)
        if order is None:
            return None
        return cls(nw, nr, jr, jc, jk, eq_rows[order], piv[order], constant)

    def use_diagonal_hessian(self, H: np.ndarray) -> None:
        """Use the diagonal of ``H`` in the products of :meth:`condense` when ``H`` is diagonal
        (and :meth:`condense` is passed this very array; any other takes the general path).

        Parameters
        ----------
        H : numpy.ndarray
            The QP's Hessian, ``nw x nw``, constant from now on.
        """
        self._diag_src, self._diag_H, self._Hcc = None, None, None
        if not np.count_nonzero(H - np.diag(np.diag(H))):
            h = np.diag(H)
            self._diag_src, self._diag_H = H, (h[self.D].copy(), h[self.I].copy())

    def condense(self, Anz: np.ndarray, H: np.ndarray, g: np.ndarray, lo: np.ndarray,
                 hi: np.ndarray, big: float) -> CondensedQP:
        """The condensed QP of ``min dw'H dw / 2 + g'dw, lo <= [dw; J dw] <= hi``.

        Parameters
        ----------
        Anz : numpy.ndarray
            The nonzeros of ``A = [I; dr/dw]`` at the linearisation point.
        H : numpy.ndarray
            The Hessian (``nw x nw``, regularised as the solver needs it).
        g : numpy.ndarray
            The linear term.
        lo, hi : numpy.ndarray
            Bounds of ``[dw; J dw]`` (equal on the equality rows).
        big : float
            Bounds beyond it are clipped to it (the solver's infinity).

        Returns
        -------
        CondensedQP
        """
        from scipy.linalg import blas  # local: not at plugin load (mgmpc start-up)

        (kdd, fdd), (kdi, fdi), (kkd, fkd), (kki, fki), (kv, fv) = self._nz
        self.JD.flat[fdd] = Anz[kdd]
        nw, D, I, nv = self.nw, self.D, self.I, self.n_varying
        nI = I.size
        Tc = self._Tc
        # J_D X = rhs by BLAS directly (J_D' is J_D's memory in Fortran order; X' Y = rhs')
        if Tc is None:  # every column (the first time: the constant ones kept)
            rhs = self.rhs
            rhs.flat[fdi] = -Anz[kdi]
            rhs[:, 0] = lo[nw + self.rows]
            X = blas.dtrsm(1.0, self.JD.T, rhs.T, side=1, lower=0).T
            t, T = X[:, 0], X[:, 1:]
            if nv < nI:
                self._Tc = T[:, nv:].copy()
        else:  # the columns that change, the others as computed once
            rhs = self.rhs_v
            rhs.flat[fv] = -Anz[kv]
            rhs[:, 0] = lo[nw + self.rows]
            Xv = blas.dtrsm(1.0, self.JD.T, rhs.T, side=1, lower=0).T
            t = Xv[:, 0]
            T = np.empty((D.size, nI))
            T[:, :nv] = Xv[:, 1:]
            T[:, nv:] = Tc
        # pivot_correction's at the same point (this very array: the caller's Anz is not
        # changed in place; comparing its values cost 0.02 ms a correction)
        self._last_T = (Anz, T)
        if self._diag_H is not None and H is self._diag_src:
            hD, hI = self._diag_H
            if self._Tc is None:
                Hc = _symmetric(T.T @ (hD[:, None] * T))
            else:  # [[Tv' h Tv, Tv' h Tc], [.', Tc' h Tc]], the last block computed once
                Tc = self._Tc
                if self._Hcc is None:
                    HTc = hD[:, None] * Tc
                    self._Hcc = (HTc, _symmetric(Tc.T @ HTc))
                HTc, Hcc = self._Hcc
                Tv = T[:, :nv]
                Hc = np.empty((nI, nI))
                # each block symmetric (or mirrored) as it is placed: the whole matrix's
                # 0.5 (Hc + Hc') would give the same numbers, at 0.015 ms a QP
                Hc[:nv, :nv] = _symmetric(Tv.T @ (hD[:, None] * Tv))
                Hc[:nv, nv:] = Tv.T @ HTc
                Hc[nv:, :nv] = Hc[:nv, nv:].T
                Hc[nv:, nv:] = Hcc
            diag = Hc.reshape(-1)[::nI + 1]  # a view (Hc is contiguous)
            diag += hI
            v_d, v_i = g[D] + hD * t, g[I]
        else:
            HZ = H[:, D] @ T + H[:, I]
            Hc = _symmetric(T.T @ HZ[D] + HZ[I])
            v = g + H[:, D] @ t
            v_d, v_i = v[D], v[I]
            diag = Hc.reshape(-1)[::nI + 1]
        # the regularised Hessian's 1e-10 (relative) comes out as that much in the directions
        # without cost (an input at a switch node no link reads), a curvature at which DAQP's
        # factorisation of the dense condensed Hessian reports "nonconvex": 1e-10 relative to
        # the condensed Hessian's diagonal instead (measured: the step moves by < 1e-6)
        diag += 1e-10 * max(1.0, float(np.max(diag, initial=1.0)))
        f = v_i + T.T @ v_d
        self.KD.flat[fkd] = Anz[kkd]
        self.KI.flat[fki] = Anz[kki]
        KZ = self.KD @ T + self.KI
        Kt = self.KD @ t
        lo_d, hi_d = lo[D] - t, hi[D] - t
        bounded = np.flatnonzero(np.isfinite(lo_d) | np.isfinite(hi_d))
        rows_in = nw + self.in_rows
        lower = np.concatenate([lo[I], lo_d[bounded], lo[rows_in] - Kt])
        upper = np.concatenate([hi[I], hi_d[bounded], hi[rows_in] - Kt])
        np.maximum(lower, -big, out=lower)
        np.minimum(upper, big, out=upper)
        return CondensedQP(Hc, f, KZ, lower, upper, t, T, bounded)

    def pivot_correction(self, Anz: np.ndarray, res: np.ndarray, held: np.ndarray,
                         movable: np.ndarray) -> tuple[np.ndarray, np.ndarray] | None:
        """``(dD, dI)`` with ``J_D dD + J_I dI = -res``, ``dD = 0`` on the ``held`` pivot
        variables: the change that removes the equality rows' residuals ``res`` to first order.

        Without held pivots, ``dI = 0`` and ``dD = -J_D^{-1} res`` (one triangular solve, a
        forward pass through the chain). With ``k`` held ones, ``dD = -J_D^{-1}(res + J_I dI)``
        vanishes on them for the minimal-norm ``dI`` over the ``movable`` independent
        variables, from a ``k x k`` system (the held rows of ``T = -J_D^{-1} J_I`` by ``k``
        transposed triangular solves, solved by least squares: the rows of held pivots tied
        by a link are equal).

        Parameters
        ----------
        Anz : numpy.ndarray
            The nonzeros of ``A = [I; dr/dw]`` the Jacobians ``J_D``, ``J_I`` are read from
            (the very array last passed to :meth:`condense`, unchanged: its ``T`` is reused).
        res : numpy.ndarray
            The equality rows' residuals, ``r - b``, in :attr:`rows` order.
        held : numpy.ndarray
            Per pivot variable (:attr:`D` order): kept where it is.
        movable : numpy.ndarray
            Per independent variable (:attr:`I` order): may move.

        Returns
        -------
        tuple of numpy.ndarray or None
            ``(dD, dI)`` in :attr:`D` and :attr:`I` order; None when the movable variables
            cannot keep the held pivots (the ``k x k`` system inconsistent).
        """
        from scipy.linalg import blas  # local: not at plugin load (mgmpc start-up)

        last = self._last_T
        if last is not None and last[0] is Anz:
            JD, T = self.JD, last[1]  # condense's J_D and T at this point
        else:
            (kdd, fdd), (kdi, fdi) = self._nz[0], self._nz[1]
            JD, mJI = self._JD_corr, self._rhs_corr
            JD.flat[fdd] = Anz[kdd]
            mJI.flat[fdi] = -Anz[kdi]  # [0, -J_I]
            T = None
        t = blas.dtrsv(JD.T, -res, lower=0, trans=1)  # J_D t = -res
        F = np.flatnonzero(held)
        if not np.any(np.abs(t[F]) > 1e-13):  # the held pivots stay without moving an input
            t[held] = 0.0
            return t, np.zeros(self.I.size)
        if T is None:
            # rows F of J_D^{-1}: J_D' Y = E_F (J_D' is J_D.T, upper triangular)
            E = np.zeros((F.size, JD.shape[0]))
            E[np.arange(F.size), F] = 1.0
            Y = blas.dtrsm(1.0, JD.T, E.T, lower=0)  # J_D.T: J_D' in Fortran order
            TF = (Y.T @ mJI[:, 1:])[:, movable]  # rows F of T over the movable columns
        else:
            TF = T[F][:, movable]
        # a row for each held pivot the residual or a movable input moves; the others (e.g.
        # a fixed initial state's, |t| <= 1e-13) stay without one (a held pivot left out of
        # the system while dI moves it would get that move as its row's residual, which
        # stalled the steps near 1e-11 and handed them over to the projections)
        rows = (np.abs(t[F]) > 1e-13) | np.any(TF != 0.0, axis=1)
        F, TF = F[rows], TF[rows]
        tF = t[F]
        d = _min_norm(TF, -tF)
        if not float(np.max(np.abs(TF @ d + tF))) <= 1e-6 * float(np.max(np.abs(tF))):
            return None  # held pivots no movable variable keeps
        dI = np.zeros(self.I.size)
        dI[movable] = d
        # (J_D')' dD = -res - J_I dI, or dD = t + T dI with condense's T
        dD = blas.dtrsv(JD.T, -res + mJI[:, 1:] @ dI, lower=0, trans=1) if T is None else \
            t + T @ dI
        dD[held] = 0.0
        return dD, dI

    def expand(self, qp: CondensedQP, x: np.ndarray, lam: np.ndarray, H: np.ndarray,
               g: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """``(dw, y)``: the step and the multipliers ``[bounds; rows]`` of the uncondensed QP.

        Parameters
        ----------
        qp : CondensedQP
            The condensed QP solved.
        x, lam : numpy.ndarray
            Its solution and multipliers (DAQP's order: ``dI``, then the rows).
        H, g : numpy.ndarray
            The uncondensed QP's Hessian and linear term (the equality rows' multipliers make
            ``H dw + g + [I; J]' y`` vanish on the pivot columns).

        Returns
        -------
        tuple of numpy.ndarray
        """
        from scipy.linalg import blas  # local: not at plugin load (mgmpc start-up)

        nw, D, I = self.nw, self.D, self.I
        nI, nb = I.size, qp.bounded.size
        dw = np.empty(nw)
        dw[I] = x
        dw[D] = qp.t + qp.T @ x
        y = np.zeros(nw + self.nr)
        y[I] = lam[:nI]
        y[D[qp.bounded]] = lam[nI:nI + nb]
        y_in = lam[nI + nb:]
        y[nw + self.in_rows] = y_in
        Hdw = self._diag_H[0] * dw[D] if self._diag_H is not None and H is self._diag_src \
            else H[D] @ dw
        res = -(Hdw + g[D]) - y[D] - self.KD.T @ y_in
        y[nw + self.rows] = blas.dtrsv(self.JD.T, res, lower=0, trans=0)  # J_D' y = res
        return dw, y
