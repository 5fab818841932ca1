"""The one linear-programming layer: HiGHS through highspy, with normalised statuses.

Every LP of the framework and the checker goes through here:

* :func:`solve_lp` solves one LP ``min/max c^T x`` subject to ``A_ub x <= b_ub``, ``A_eq x = b_eq``
  and variable bounds. When HiGHS cannot tell "unbounded" from "infeasible" in presolve (scipy's
  status 4), or presolve ends in an error, the LP is solved again without presolve.
* :class:`FixedLP` keeps one polytope ``{lo <= A y <= hi}`` and maximises changing objectives over
  it, warm-started from the last basis: the shape of the checker's exact obligations (one
  polytope, one LP per row of the next OCP).

Statuses are normalised to ``"optimal"``, ``"infeasible"``, ``"unbounded"`` and ``"error"``; the
solver's own status string is kept in :attr:`LPResult.raw_status`.

highspy (HiGHS's own Python interface, the solver behind :func:`scipy.optimize.linprog`) is used
directly: it keeps a model between solves, and importing it takes milliseconds where
``scipy.optimize`` takes about 0.3 s (``mgmpc run`` pays its imports on every start).
"""

from __future__ import annotations

import os
import sys
import threading
from collections.abc import Sequence
from dataclasses import dataclass
from typing import Any, Literal

import numpy as np
from numpy.typing import ArrayLike

__all__ = ["LPResult", "LPStatus", "solve_lp", "FixedLP", "quiet_highs", "feasibility_lp",
           "FeasibilityLP", "implied_box", "DualBounds", "compressed_columns"]

LPStatus = Literal["optimal", "infeasible", "unbounded", "error"]

_BANNER_DONE = False


@dataclass(frozen=True)
class LPResult:
    """The outcome of one LP.

    Attributes
    ----------
    status : {"optimal", "infeasible", "unbounded", "error"}
        The normalised status.
    x : numpy.ndarray or None
        The solution (``None`` unless optimal).
    fun : float
        The objective value (``inf`` / ``-inf`` for an infeasible / unbounded minimisation, the
        opposite signs for a maximisation, ``nan`` on error).
    raw_status : str
        HiGHS's model status, as it names it.
    """

    status: LPStatus
    x: np.ndarray | None
    fun: float
    raw_status: str

    @property
    def success(self) -> bool:
        """The LP was solved to optimality."""
        return self.status == "optimal"


def quiet_highs() -> Any:
    """A ``highspy.Highs`` instance that prints nothing.

    The first instance of a process prints HiGHS's banner on the C-level standard output before any
    option can be set, which would land in a command's table or JSON: that one is created with file
    descriptor 1 pointed at ``os.devnull``.

    Returns
    -------
    highspy.Highs
        With ``output_flag`` off.
    """
    import highspy

    global _BANNER_DONE
    if _BANNER_DONE:
        h = highspy.Highs()
    else:
        sys.stdout.flush()
        saved = os.dup(1)
        try:
            with open(os.devnull, "w") as null:
                os.dup2(null.fileno(), 1)
                h = highspy.Highs()
        finally:
            os.dup2(saved, 1)
            os.close(saved)
        _BANNER_DONE = True
    h.setOptionValue("output_flag", False)
    return h


def _colwise(A: Any) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """(start, index, value) of ``A`` in compressed-column form (dense or scipy sparse)."""
    if hasattr(A, "tocsc"):
        Ac = A.tocsc()
        Ac.sort_indices()
        return (np.asarray(Ac.indptr, np.int32), np.asarray(Ac.indices, np.int32),
                np.asarray(Ac.data, float))
    A = np.asarray(A, float)
    cols, rows = np.nonzero(A.T)  # sorted by column, then row
    start = np.searchsorted(cols, np.arange(A.shape[1] + 1)).astype(np.int32)
    return start, rows.astype(np.int32), A[rows, cols]


def compressed_columns(A: Any) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """``A`` in the compressed-column form HiGHS takes (:class:`FixedLP`'s ``cols``).

    Parameters
    ----------
    A : array_like or scipy.sparse matrix, shape (m, n)
        The rows.

    Returns
    -------
    (start, index, value) : tuple of numpy.ndarray
    """
    if A.shape[0] == 0:
        return np.zeros(int(A.shape[1]) + 1, np.int32), np.zeros(0, np.int32), np.zeros(0)
    return _colwise(A)


def _bounds(bounds: Any, n: int) -> tuple[np.ndarray, np.ndarray]:
    """Lower and upper variable bounds from scipy's forms (None, a pair, or a list of pairs)."""
    if bounds is None:
        return np.zeros(n), np.full(n, np.inf)  # scipy's default: x >= 0
    if isinstance(bounds, tuple) and len(bounds) == 2 and not isinstance(bounds[0], tuple):
        lo, hi = bounds
        lo = np.full(n, -np.inf) if lo is None else np.broadcast_to(np.asarray(lo, float), (n,))
        hi = np.full(n, np.inf) if hi is None else np.broadcast_to(np.asarray(hi, float), (n,))
        return lo.copy(), hi.copy()
    pairs = list(bounds)
    if len(pairs) != n:
        raise ValueError(f"bounds: expected {n} (lower, upper) pairs, found {len(pairs)}")
    lo = np.array([-np.inf if p[0] is None else float(p[0]) for p in pairs])
    hi = np.array([np.inf if p[1] is None else float(p[1]) for p in pairs])
    return lo, hi


def _pass(h: Any, highspy: Any, c: np.ndarray, A: Any, lo_row: np.ndarray, hi_row: np.ndarray,
          lo: np.ndarray, hi: np.ndarray, maximize: bool,
          cols: tuple[np.ndarray, np.ndarray, np.ndarray] | None = None) -> None:
    """Pass the LP to ``h`` as arrays (replacing its model, basis and solution); ``cols``: the
    compressed columns of ``A`` when already computed."""
    inf = highspy.kHighsInf
    n, m = c.shape[0], lo_row.shape[0]
    start, index, value = compressed_columns(A) if cols is None else cols
    sense = highspy.ObjSense.kMaximize if maximize else highspy.ObjSense.kMinimize
    h.passModel(n, m, int(value.shape[0]), int(highspy.MatrixFormat.kColwise), int(sense), 0.0,
                c, np.where(np.isfinite(lo), lo, -inf), np.where(np.isfinite(hi), hi, inf),
                np.where(np.isfinite(lo_row), lo_row, -inf),
                np.where(np.isfinite(hi_row), hi_row, inf), start, index, value,
                np.zeros(n, np.int32))


def _run(h: Any, highspy: Any, maximize: bool) -> LPResult:
    """Run ``h`` on its model from scratch; when presolve cannot tell unbounded from infeasible,
    or ends in an error, solve again without presolve (then set presolve back to its default)."""
    h.run()
    res = _result(h, highspy, maximize)
    if res.status == "error" or h.getModelStatus() == highspy.HighsModelStatus.kUnboundedOrInfeasible:
        # presolve could not tell unbounded from infeasible, or ended in trouble: solve plainly
        h.setOptionValue("presolve", "off")
        try:
            h.clearSolver()
            h.run()
            res = _result(h, highspy, maximize)
        finally:
            h.setOptionValue("presolve", "choose")  # the shared instance's default again
    return res


def _result(h: Any, highspy: Any, maximize: bool) -> LPResult:
    st = h.getModelStatus()
    raw = h.modelStatusToString(st)
    S = highspy.HighsModelStatus
    worst = -np.inf if maximize else np.inf
    if st == S.kOptimal:
        return LPResult("optimal", np.asarray(h.getSolution().col_value, float),
                        float(h.getInfo().objective_function_value), raw)
    if st == S.kInfeasible:
        return LPResult("infeasible", None, worst, raw)
    if st == S.kUnbounded:
        return LPResult("unbounded", None, -worst, raw)
    return LPResult("error", None, float("nan"), raw)


def solve_lp(c: ArrayLike, A_ub: Any = None, b_ub: ArrayLike | None = None, *,
             A_eq: Any = None, b_eq: ArrayLike | None = None,
             bounds: Any = None, maximize: bool = False) -> LPResult:
    """Solve ``min`` (or ``max``) ``c^T x`` s.t. ``A_ub x <= b_ub``, ``A_eq x = b_eq``, bounds.

    Parameters
    ----------
    c : array_like, shape (n,)
        The objective.
    A_ub : array_like or scipy.sparse matrix, shape (m, n), optional
        Inequality rows.
    b_ub : array_like, shape (m,), optional
        Their right-hand sides (``inf`` entries are allowed and mean "no row").
    A_eq : array_like or scipy.sparse matrix, shape (p, n), optional
        Equality rows.
    b_eq : array_like, shape (p,), optional
        Their right-hand sides.
    bounds : None, (lower, upper) or sequence of (lower, upper)
        As :func:`scipy.optimize.linprog`: ``None`` means ``x >= 0``; ``None`` inside a pair means
        unbounded on that side; ``(None, None)`` frees every variable.
    maximize : bool
        Maximise instead of minimise.

    Returns
    -------
    LPResult
        ``fun`` is the objective value in the requested sense.
    """
    import highspy

    c = np.asarray(c, float).reshape(-1)
    n = c.shape[0]
    blocks: list[Any] = []
    lo_rows: list[np.ndarray] = []
    hi_rows: list[np.ndarray] = []
    for A, b, eq in ((A_ub, b_ub, False), (A_eq, b_eq, True)):
        if A is None:
            continue
        if not hasattr(A, "tocsc"):
            A = np.asarray(A, float).reshape(-1, n)
        if A.shape[0] == 0:
            continue
        bb = np.asarray(b, float).reshape(-1)
        blocks.append(A)
        hi_rows.append(bb)
        lo_rows.append(bb.copy() if eq else np.full(bb.shape, -np.inf))
    if blocks:
        if any(hasattr(B, "tocsc") for B in blocks):
            import scipy.sparse as sp

            A_all: Any = sp.vstack([sp.csr_matrix(B) for B in blocks])
        else:
            A_all = np.vstack(blocks)
        lo_row, hi_row = np.concatenate(lo_rows), np.concatenate(hi_rows)
    else:
        A_all, lo_row, hi_row = np.zeros((0, n)), np.zeros(0), np.zeros(0)
    lo, hi = _bounds(bounds, n)
    h = _shared_highs()
    _LOCAL.owner = None  # before the model is replaced, also if passing it fails
    _pass(h, highspy, c, A_all, lo_row, hi_row, lo, hi, maximize)
    return _run(h, highspy, maximize)


_LOCAL = threading.local()


def _shared_highs() -> Any:
    """The ``Highs`` instance :func:`solve_lp` reuses in this thread.

    Creating an instance costs about as much as solving a small LP; ``passModel`` replaces the
    previous model, basis and solution, so each LP is solved from scratch as by a new instance.
    """
    h = getattr(_LOCAL, "highs", None)
    if h is None:
        h = _LOCAL.highs = quiet_highs()
    return h


class FixedLP:
    """``max c^T y`` over one fixed polytope ``{lo <= A y <= hi}``, for changing ``c``.

    The model is passed to HiGHS once; each :meth:`maximise` changes the costs and warm-starts from
    the previous basis.

    Parameters
    ----------
    A : array_like or scipy.sparse matrix, shape (m, n)
        The rows.
    lo, hi : array_like, shape (m,)
        Row bounds (``-inf`` / ``inf`` for one-sided rows).
    cols : tuple, optional
        ``A`` in compressed-column form (:func:`compressed_columns`), when already computed: polytopes
        that share their rows pass it once.
    """

    def __init__(self, A: Any, lo: ArrayLike, hi: ArrayLike,
                 cols: tuple[np.ndarray, np.ndarray, np.ndarray] | None = None) -> None:
        import highspy

        self.A = A
        self._cols = compressed_columns(A) if cols is None else cols
        self.lo, self.hi = np.asarray(lo, float), np.asarray(hi, float)
        self.n = int(A.shape[1])
        self.solves = 0
        self._hs = highspy
        self._h = quiet_highs()
        self._idx = np.arange(self.n, dtype=np.int32)
        self.restart()

    def restart(self) -> None:
        """Pass the polytope again: the next :meth:`maximise` starts from scratch (no basis,
        presolve on), as the first one of a new instance."""
        free = np.full(self.n, np.inf)
        self._h.setOptionValue("presolve", "choose")
        _pass(self._h, self._hs, np.zeros(self.n), self.A, self.lo, self.hi, -free, free,
              maximize=True, cols=self._cols)

    def maximise(self, c: ArrayLike) -> LPResult:
        """Maximise ``c^T y`` over the polytope.

        Parameters
        ----------
        c : array_like, shape (n,)
            The objective.

        Returns
        -------
        LPResult
            ``fun`` is the maximum (``inf`` when unbounded, ``-inf`` when the polytope is empty).
        """
        self.solves += 1
        h, hs = self._h, self._hs
        h.changeColsCost(self.n, self._idx, np.asarray(c, float))
        h.run()
        res = _result(h, hs, maximize=True)
        if res.status == "error" or h.getModelStatus() == hs.HighsModelStatus.kUnboundedOrInfeasible:
            h.setOptionValue("presolve", "off")  # decide it plainly, then keep presolve off
            h.run()
            res = _result(h, hs, maximize=True)
        return res

    def row_duals(self) -> np.ndarray:
        """The row multipliers ``lam`` of the last :meth:`maximise` (optimal): ``c = A^T lam``
        up to rounding, ``lam_i > 0`` only at an active upper bound, ``< 0`` at a lower one.

        Returns
        -------
        numpy.ndarray, shape (m,)
        """
        return np.asarray(self._h.getSolution().row_dual, float)


def implied_box(A: np.ndarray, lo: np.ndarray, hi: np.ndarray, rounds: int = 50,
                start: tuple[np.ndarray, np.ndarray] | None = None
                ) -> tuple[np.ndarray, np.ndarray]:
    """A box ``[ylo, yhi]`` containing ``{y : lo <= A y <= hi}`` (``-inf`` / ``inf`` where the
    rows imply no bound), by interval propagation: each row bounds each of its variables by its
    own bounds and the box of the others, repeated until nothing tightens (at most ``rounds``
    times). Variables that no single row bounds (a state fixed only by a coupled system of
    equalities) are then bounded together: with ``S`` those variables and ``R`` the two-sided
    rows that meet them, ``A_RS y_S`` lies in a box (the other terms are bounded), and where
    ``A_RS`` has full column rank ``|y_S| <= |pinv(A_RS)| |A_RS y_S|``; propagation goes on from
    there. Sound but not tight: an LP-free bound on ``|y|`` over the polytope.

    Parameters
    ----------
    A : numpy.ndarray, shape (m, n)
        The rows.
    lo, hi : numpy.ndarray, shape (m,)
        Their bounds (``-inf`` / ``inf`` for one-sided rows).
    rounds : int
        Largest number of passes over the rows.
    start : (numpy.ndarray, numpy.ndarray), optional
        A box already known to contain the polytope (default: no bound).

    Returns
    -------
    ylo, yhi : numpy.ndarray, shape (n,)
    """
    A = np.asarray(A, float)
    n = A.shape[1]
    ylo, yhi = ((np.full(n, -np.inf), np.full(n, np.inf)) if start is None else
                (np.array(start[0], float), np.array(start[1], float)))
    lo, hi = np.asarray(lo, float), np.asarray(hi, float)
    ylo, yhi = _propagate(A, lo, hi, ylo, yhi, rounds)
    free = ~(np.isfinite(ylo) & np.isfinite(yhi))
    if free.any():
        bound = _coupled_bound(A, lo, hi, ylo, yhi, free)
        if bound is not None:
            ylo[free], yhi[free] = np.maximum(ylo[free], -bound), np.minimum(yhi[free], bound)
            ylo, yhi = _propagate(A, lo, hi, ylo, yhi, rounds)
    return ylo, yhi


def _coupled_bound(A: np.ndarray, lo: np.ndarray, hi: np.ndarray, ylo: np.ndarray,
                   yhi: np.ndarray, free: np.ndarray) -> np.ndarray | None:
    """``|y_S|`` bounded through the two-sided rows that meet the unbounded variables ``S``
    (``free``), or None when those rows do not determine ``y_S`` (see :func:`implied_box`)."""
    AS, AR = A[:, free], A[:, ~free]
    rows = np.any(AS != 0.0, axis=1) & np.isfinite(lo) & np.isfinite(hi)
    if not rows.any():
        return None
    AS, AR = AS[rows], AR[rows]
    bl, bh = ylo[~free], yhi[~free]
    # the other terms: sum_j a_ij y_j over the box of the bounded variables
    smin = np.where(AR > 0, AR * bl, AR * bh).sum(axis=1)
    smax = np.where(AR > 0, AR * bh, AR * bl).sum(axis=1)
    r = np.maximum(np.abs(lo[rows] - smax), np.abs(hi[rows] - smin))
    if not np.all(np.isfinite(r)) or np.linalg.matrix_rank(AS) < AS.shape[1]:
        return None
    bound = np.abs(np.linalg.pinv(AS)) @ r
    return np.asarray(bound * (1.0 + 1e-6) + 1e-9, float)


def _propagate(A: np.ndarray, lo: np.ndarray, hi: np.ndarray, ylo: np.ndarray, yhi: np.ndarray,
               rounds: int) -> tuple[np.ndarray, np.ndarray]:
    """Interval propagation of :func:`implied_box` from the box ``[ylo, yhi]`` (over the
    nonzeros of ``A`` only)."""
    m = A.shape[0]
    r, c = np.nonzero(A)
    a = A[r, c]
    pos = a > 0.0
    b_fin = {True: np.isfinite(hi)[r], False: np.isfinite(lo)[r]}
    b_val = {True: np.where(np.isfinite(hi), hi, 0.0)[r], False: np.where(np.isfinite(lo), lo, 0.0)[r]}
    ylo, yhi = ylo.copy(), yhi.copy()
    for _ in range(rounds):
        # the smallest and largest value of each term a_ij y_j
        t_min = np.where(pos, a * ylo[c], a * yhi[c])
        t_max = np.where(pos, a * yhi[c], a * ylo[c])
        new_lo, new_hi = ylo.copy(), yhi.copy()
        for t_, upper in ((t_min, True), (t_max, False)):
            # row i bounds a_ik y_k by b_i minus the other terms' extreme (upper: their minimum)
            fin = np.isfinite(t_)
            n_inf = np.bincount(r, weights=~fin, minlength=m)[r]
            s = np.bincount(r, weights=np.where(fin, t_, 0.0), minlength=m)[r]
            rest = np.where(fin, s - np.where(fin, t_, 0.0), s)
            ok = b_fin[upper] & ((n_inf == 0) | ((n_inf == 1) & ~fin))
            q = (b_val[upper] - rest) / a
            # a_ik > 0: y_k <= q (upper) or y_k >= q (lower); a_ik < 0 the other way
            to_hi = ok & (pos if upper else ~pos)
            to_lo = ok & (~pos if upper else pos)
            np.minimum.at(new_hi, c[to_hi], q[to_hi])
            np.maximum.at(new_lo, c[to_lo], q[to_lo])
        with np.errstate(invalid="ignore"):
            tighter = np.any(new_lo > ylo + 1e-9 * (1 + np.abs(ylo))) or np.any(
                new_hi < yhi - 1e-9 * (1 + np.abs(yhi)))
        ylo, yhi = new_lo, new_hi
        if not tighter:
            break
    return ylo, yhi


class FeasibilityLP:
    """The residual LP of :func:`feasibility_lp` for one ``E`` and fixed soft and hard rows, for
    changing right-hand sides ``e`` (a family of LPs that differ only in ``e``).

    The rows are assembled once. Each :meth:`solve` is solved from scratch, as a new LP
    (presolve, no warm start): the same answer as :func:`feasibility_lp` with that ``e``, without
    rebuilding the matrix (only the row bounds of ``E`` change when the previous LP of the thread
    was this one's).

    Parameters
    ----------
    n : int
        Number of variables.
    E : numpy.ndarray
        Equalities (their right-hand sides are :meth:`solve`'s argument).
    soft, hard : sequence of (G, g)
        Inequality rows measured by the residual, and rows that must hold.
    """

    def __init__(self, n: int, E: np.ndarray,
                 soft: Sequence[tuple[np.ndarray, np.ndarray]] = (),
                 hard: Sequence[tuple[np.ndarray, np.ndarray]] = ()) -> None:
        E = np.asarray(E, float).reshape(-1, n)
        blocks = [np.hstack([E, -np.ones((E.shape[0], 1))]),
                  np.hstack([-E, -np.ones((E.shape[0], 1))])]
        rhs = []
        for G, g in soft:
            blocks.append(np.hstack([G, -np.ones((G.shape[0], 1))]))
            rhs.append(np.asarray(g, float).reshape(-1))
        for G, g in hard:
            blocks.append(np.hstack([G, np.zeros((G.shape[0], 1))]))
            rhs.append(np.asarray(g, float).reshape(-1))
        self.n, self.m_eq = n, E.shape[0]
        self._A = np.vstack(blocks)
        self._rest = np.concatenate(rhs) if rhs else np.zeros(0)
        self._cols = _colwise(self._A) if self._A.shape[0] else None
        self._c = np.zeros(n + 1)
        self._c[-1] = 1.0
        self._lo, self._hi = _bounds([(None, None)] * n + [(0, None)], n + 1)
        self._eq_rows = np.arange(2 * self.m_eq, dtype=np.int32)

    def solve(self, e: ArrayLike, warm: bool = False) -> tuple[np.ndarray | None, float]:
        """The best ``y`` and its residual for the right-hand sides ``e`` (see
        :func:`feasibility_lp`).

        Parameters
        ----------
        e : array_like, shape (m,)
            Right-hand sides of ``E y = e``.
        warm : bool
            Start from the basis of this family's previous solve (when it was the thread's last
            LP): the same optimal residual, several times faster for a family of small LPs, but
            ``y`` may be another optimal point than a new LP's.
        """
        import highspy

        e = np.asarray(e, float).reshape(-1)
        b = np.concatenate([e, -e, self._rest])
        h = _shared_highs()
        if getattr(_LOCAL, "owner", None) is self and self.m_eq:
            inf = highspy.kHighsInf
            hi_eq = b[:2 * self.m_eq]
            h.changeRowsBounds(2 * self.m_eq, self._eq_rows, np.full(2 * self.m_eq, -inf),
                               np.where(np.isfinite(hi_eq), hi_eq, inf))
            if not warm:
                h.clearSolver()  # no warm start: solved as a new LP
        else:
            _LOCAL.owner = None  # before the model is replaced, also if passing it fails
            _pass(h, highspy, self._c, self._A, np.full(b.shape, -np.inf), b, self._lo, self._hi,
                  False, self._cols)
            _LOCAL.owner = self
        res = _run(h, highspy, False)
        if res.x is None:
            return None, float("inf")
        y = np.asarray(res.x, float)
        return y[:self.n], float(max(y[-1], 0.0))


def feasibility_lp(n: int, E: np.ndarray, e: np.ndarray,
                   soft: Sequence[tuple[np.ndarray, np.ndarray]] = (),
                   hard: Sequence[tuple[np.ndarray, np.ndarray]] = (),
                   ) -> tuple[np.ndarray | None, float]:
    """Find ``y`` in R^n with ``E y = e`` (and soft rows ``G y <= g``) up to the smallest residual.

    One LP (HiGHS): minimise ``s`` subject to ``|E y - e| <= s``, ``G y - g <= s`` for the soft
    rows and ``G y <= g`` for the hard rows (rows in that order). The residual-minimising LP of
    the shifted candidate's steps and of the checker's exact obligations. For many ``e`` with
    the same rows, keep a :class:`FeasibilityLP`.

    Parameters
    ----------
    n : int
        Number of variables.
    E, e : numpy.ndarray
        Equalities.
    soft, hard : sequence of (G, g)
        Inequality rows measured by the residual, and rows that must hold.

    Returns
    -------
    y : numpy.ndarray or None
        The best point (None when the hard rows are infeasible).
    residual : float
        ``s`` at the optimum (``inf`` when infeasible).
    """
    return FeasibilityLP(n, E, soft, hard).solve(e)


class DualBounds:
    """Upper bounds of ``max c_k^T y`` over ``{lo <= A y <= hi}`` for fixed objectives ``c_k``
    and any row bounds, from row multipliers found once (weak duality, no LP).

    For ``lam`` with ``c = A^T lam + mu``: ``c^T y = lam^T A y + mu^T y <= sum_i lam_i b_i +
    |mu|^T |y|`` with ``b_i = hi_i`` where ``lam_i > 0`` and ``lo_i`` where ``lam_i < 0``, for
    every ``y`` of the polytope. The multipliers of an optimal solution at some bounds are dual
    feasible at every bound (dual feasibility does not involve ``lo``, ``hi``), so the bound is
    the exact maximum where that basis stays optimal, and an upper bound everywhere. The dual
    residual ``mu`` (rounding) is paid for through ``box``, a box containing every polytope the
    bounds are asked for (:func:`implied_box` of a polytope containing them all), and the
    rounding of the sum by a relative ``1e-12``; :meth:`upper` takes a tighter box for the
    bounds at hand where that one leaves a residual's variable unbounded.

    Parameters
    ----------
    A : numpy.ndarray, shape (m, n)
        The rows.
    C : numpy.ndarray, shape (K, n)
        The objectives.
    L : numpy.ndarray, shape (K, m)
        Their row multipliers (:meth:`FixedLP.row_duals` of the optimal solutions).
    box : (numpy.ndarray, numpy.ndarray)
        ``(ylo, yhi)`` of shape (n,).
    """

    def __init__(self, A: np.ndarray, C: np.ndarray, L: np.ndarray,
                 box: tuple[np.ndarray, np.ndarray]) -> None:
        A, C, L = (np.asarray(M, float) for M in (A, C, L))
        self.residual = np.abs(C - L @ A)  # |mu| per objective and variable
        self.allow = self._allowance(box)
        self.Lp, self.Ln = np.maximum(L, 0.0), np.minimum(L, 0.0)
        self._up, self._dn = (self.Lp > 0).astype(float), (self.Ln < 0).astype(float)

    def _allowance(self, box: tuple[np.ndarray, np.ndarray]) -> np.ndarray:
        """``|mu|^T |y|`` over the box, per objective (``inf`` where a residual meets an
        unbounded variable)."""
        yabs = np.maximum(np.abs(box[0]), np.abs(box[1])) * (1.0 + 1e-9)
        with np.errstate(invalid="ignore"):
            return np.where(self.residual != 0.0, self.residual * yabs, 0.0).sum(axis=1)

    def upper(self, lo: np.ndarray, hi: np.ndarray,
              box: tuple[np.ndarray, np.ndarray] | None = None) -> np.ndarray:
        """Per objective an upper bound of its maximum over ``{lo <= A y <= hi}`` (``inf``
        where a multiplier meets an infinite bound, or the residual an unbounded variable).

        Parameters
        ----------
        lo, hi : numpy.ndarray, shape (m,)
            Row bounds (their polytope inside the box given at construction).
        box : (numpy.ndarray, numpy.ndarray), optional
            A box containing this polytope, used where the construction's box leaves the
            allowance infinite.

        Returns
        -------
        numpy.ndarray, shape (K,)
        """
        lo_inf, hi_inf = ~np.isfinite(lo), ~np.isfinite(hi)
        lo_f, hi_f = np.where(lo_inf, 0.0, lo), np.where(hi_inf, 0.0, hi)
        val = self.Lp @ hi_f + self.Ln @ lo_f
        mag = self.Lp @ np.abs(hi_f) - self.Ln @ np.abs(lo_f)
        allow = self.allow
        if box is not None and not np.all(np.isfinite(allow)):
            allow = np.minimum(allow, self._allowance(box))
        out = val + allow + 1e-12 * mag
        bad = (self._up @ hi_inf.astype(float) + self._dn @ lo_inf.astype(float)) > 0
        return np.where(bad | ~np.isfinite(out), np.inf, out)
