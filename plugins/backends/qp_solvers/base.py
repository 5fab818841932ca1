"""The base classes of the QP solver adapters: the sparse form and the condensed form.

An adapter turns :class:`~mgmpc.qp_form.QPData` into one solver's calls and its answer into an
:class:`Answer` whose ``status`` is normalised (one of :data:`mgmpc.backend.NORMALISED_STATUSES`)
by the adapter's :attr:`QPSolver.status_map`, with the solver's own status kept in
``raw_status``. One file per solver (:mod:`.osqp`, :mod:`.piqp`, :mod:`.daqp`).
"""

from __future__ import annotations

from typing import Any, ClassVar, NamedTuple

import numpy as np

from mgmpc.memo import Memo, exact_key
from mgmpc.qp_form import QPData

__all__ = ["Answer", "QPSolver", "CondensedQPSolver"]


class Answer(NamedTuple):
    """One solve of a QP solver adapter.

    Attributes
    ----------
    w : numpy.ndarray
        The solution.
    raw_status : str
        ``"solver: status"`` as the solver names it.
    status : str
        The normalised status (:data:`mgmpc.backend.NORMALISED_STATUSES`).
    objective : float
        The objective (without :meth:`QPData.constant`).
    solve_time : float
        The solver's own time in seconds.
    iterations : int
        Its iterations.
    """

    w: np.ndarray
    raw_status: str
    status: str
    objective: float
    solve_time: float
    iterations: int

    @property
    def success(self) -> bool:
        """The solver claims an optimal solution."""
        return self.status == "optimal"


class QPSolver:
    """One QP solver adapter: ``solve(q, l, u, w0) -> Answer``.

    ``solve_at(x0, t, w0)`` is the per-step entry: with affine bounds (``QPData.affine``) the
    constant part of the solver's data is computed once per activity pattern of the time
    windows (:meth:`QPData.pattern`) and cached, so a step costs one small matrix-vector product
    in ``x0`` before the solver runs (:meth:`_prepare`, :meth:`_data`).
    """

    name: ClassVar[str] = ""
    settings_default: ClassVar[dict[str, Any]] = {}
    #: The solver's own statuses (as :meth:`raw_key` gives them) -> normalised statuses
    #: (:data:`mgmpc.backend.NORMALISED_STATUSES`); anything else is ``"error"``.
    status_map: ClassVar[dict[object, str]] = {}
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

    def answer(self, w: np.ndarray, raw: object, text: str, objective: float, solve_time: float,
               iterations: int) -> Answer:
        """An :class:`Answer` with the raw status ``text`` and its normalised status.

        Parameters
        ----------
        w : numpy.ndarray
            The solution.
        raw : object
            The solver's status as a key of :attr:`status_map`.
        text : str
            The solver's status as it names it.
        objective : float
            The objective value.
        solve_time : float
            The solver's own time in seconds.
        iterations : int
            Its iterations.

        Returns
        -------
        Answer
        """
        return Answer(w, f"{self.name}: {text}", self.status_map.get(raw, "error"),
                      float(objective), float(solve_time), int(iterations))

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
                 dq: np.ndarray | None = None) -> Answer:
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
              ) -> Answer:
        raise NotImplementedError


#: ``(W_p, Z)`` per equality matrix, and the whole condensed form per QP, the last few (by the
#: exact entries, :func:`mgmpc.memo.exact_key`): a problem built again (a controller per back end, a file
#: loaded twice) reuses its SVD and its products, the same bits (read-only arrays)
_ELIMINATIONS: Memo[tuple[np.ndarray, np.ndarray]] = Memo(8)
_CONDENSED: Memo[tuple[np.ndarray, ...]] = Memo(8)


def _readonly(*arrays: np.ndarray) -> tuple[np.ndarray, ...]:
    for a in arrays:
        a.setflags(write=False)
    return arrays


def _eliminate(Aeq_sparse: Any, Aeq: np.ndarray, sla: Any) -> tuple[np.ndarray, np.ndarray]:
    """``(W_p, Z)`` of ``A_eq``: its pseudo-inverse and an orthonormal basis of its null space,
    from one SVD with the rank threshold of scipy's ``pinv``/``null_space`` (read-only arrays,
    cached in :data:`_ELIMINATIONS` by the exact entries of ``A_eq``).

    Parameters
    ----------
    Aeq_sparse : scipy.sparse matrix
        ``A_eq`` as given (the cache key).
    Aeq : numpy.ndarray
        The same matrix, dense.
    sla : module
        :mod:`scipy.linalg`.
    """
    key = exact_key(Aeq_sparse)
    hit = _ELIMINATIONS.get(key)
    if hit is not None:
        return hit
    U, sv, Vh = sla.svd(Aeq, full_matrices=True)
    r = int(np.sum(sv > max(Aeq.shape) * np.finfo(float).eps * sv[0])) if sv.size else 0
    Wp = (Vh[:r].T / sv[:r]) @ U[:, :r].T
    Z = Vh[r:].T
    return _ELIMINATIONS.put(key, _readonly(Wp, Z))


def _condense(qp: QPData) -> tuple[np.ndarray, ...]:
    """``(Z, W_p, H, Z'P W_p, Z'q0, C, A_in W_p, S)`` of the condensed form (``S``: the affine
    map of :meth:`CondensedQPSolver._affine_maps`, empty when the bounds are not affine), cached
    in :data:`_CONDENSED` by the exact entries of everything it reads.

    Parameters
    ----------
    qp : QPData
        The QP.
    """
    key = exact_key(qp.eq, qp.A, qp.P, qp.q0, qp.G, qp.Gq, qp.affine)
    hit = _CONDENSED.get(key)
    if hit is not None:
        return hit
    import scipy.linalg as sla  # local: not at plugin load (mgmpc start-up)
    eq = qp.eq
    Aeq_sparse = qp.A[eq]
    Aeq = Aeq_sparse.toarray()
    Ain = qp.A[~eq].toarray()
    n = Aeq.shape[1]
    if Aeq.shape[0]:
        Wp, Z = _eliminate(Aeq_sparse, Aeq, sla)
    else:
        Wp, Z = np.zeros((n, 0)), np.eye(n)
    P = qp.P.toarray()
    H = Z.T @ P @ Z
    H = 0.5 * (H + H.T)
    ZPWp = Z.T @ P @ Wp
    Zq0 = Z.T @ qp.q0
    C = Ain @ Z
    AinWp = Ain @ Wp
    S = np.zeros((0, 0))
    if qp.affine:
        G, Gq, Ps = qp.G, qp.Gq, qp.P
        Geq = G[eq]
        D = Wp @ Geq  # w_p = a + D x0
        F = ZPWp @ Geq + Z.T @ Gq
        K = G[~eq] - AinWp @ Geq
        PD = Ps @ D
        R2 = D.T @ PD + D.T @ Gq + Gq.T @ D
        S = np.vstack([F, K, K, D, 0.5 * R2])  # R2 symmetric
    return _CONDENSED.put(key, _readonly(Z, Wp, H, ZPWp, Zq0, C, AinWp, S))


class CondensedQPSolver(QPSolver):
    """Equalities eliminated once: ``w = Wp b_eq + Z y``; the solver sees a dense QP in ``y``.

    The condensed form's arrays are read-only and may be shared with other instances of the
    same QP (:func:`_condense`): a solver gets its own copies of what it may write into."""

    inf: ClassVar[float] = 1e30

    def __init__(self, qp: QPData, settings: dict[str, Any]) -> None:
        super().__init__(qp, settings)
        self.Z, self.Wp, self.H, self._ZPWp, self._Zq0, self.C, self._AinWp, S = _condense(qp)
        self._eq, self._in = qp.eq, ~qp.eq
        self._bigM = self.inf
        if qp.affine:
            self._affine_maps(S)

    def _affine_maps(self, S: np.ndarray) -> None:
        """``S`` of ``[f_y; l_y; u_y; w_p; r] = c[pattern] + S x0`` (see :meth:`solve_at`).

        ``w_p = Wp b_eq(x0)`` is the particular solution; ``f(w) = y'(f_y + H y / 2) + r0 + x0'r``
        with ``r = r1 + R2 x0 / 2``, the objective without :meth:`QPData.constant`.

        Parameters
        ----------
        S : numpy.ndarray
            The map, from :func:`_condense`.
        """
        self._S = S
        ny, mi = self.Z.shape[1], int(np.count_nonzero(self._in))
        e = ny + 2 * mi
        self._Hh = 0.5 * self.H
        self._sl = (slice(0, ny), slice(ny, ny + mi), slice(ny + mi, e), slice(e, e + self.Z.shape[0]))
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
                 dq: np.ndarray | None = None) -> Answer:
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
        return self.answer(w, int(flag), self.status_text(flag), obj, st, it)

    def _run(self, f: np.ndarray, lo: np.ndarray, hi: np.ndarray
             ) -> tuple[np.ndarray, float, int, float, int]:
        """Solve the condensed QP: ``(y, value, flag, solve time, iterations)``."""
        raise NotImplementedError

    def status_text(self, flag: int) -> str:
        """The solver's name for its exit ``flag``."""
        return f"exit flag {flag}"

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
