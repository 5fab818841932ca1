"""Invariant sets of linear systems: the mRPI outer approximation, the MPI set, the maximal
control invariant set, and the implicit tube.

Notation: ``e+ = A_K e + d`` with ``d`` in a polytope ``D`` (the error of a tube under the
ancillary law), or ``x+ = A_K x`` (a closed loop without disturbance). All linear programs are
solved with HiGHS through :mod:`mgmpc.sets`.

mRPI outer approximation (Rakovic, Kerrigan, Kouramas, Mayne 2005)
    ``F(alpha, s) = (1 - alpha)^-1 (D ⊕ A_K D ⊕ ... ⊕ A_K^(s-1) D)`` is robust positively
    invariant when ``A_K^s D ⊆ alpha D`` (``0 <= alpha < 1``). For ``D = {d : F d <= g}``,
    ``g > 0``, the smallest such ``alpha`` for a given ``s`` is
    ``alpha(s) = max_i h_D((A_K^s)^T F_i) / g_i`` (:func:`mrpi_alpha_s`).

Implicit tube (:class:`ImplicitTube`)
    Tightening a row ``a`` by ``F(alpha, s)`` needs only its support function
    ``h(a) = (1 - alpha)^-1 sum_{i<s} h_D((A_K^i)^T a)``, computed for all rows at once
    without building the polytope. The H-representation is built only when something reads
    ``H``/``h`` (cached), and the invariance is certified from ``alpha`` and ``s`` by support
    functions (:meth:`ImplicitTube.certificate`).

Maximal positively invariant set (Gilbert and Tan 1991, :func:`mpi_set`)
    ``O_inf = {x : A_K^k x in Y for all k >= 0}`` with ``Y = X ∩ {x : K x in U}``. Rows
    ``H A_K^k x <= h`` are added for ``k = 0, 1, ...`` until the rows of step ``k + 1`` are
    redundant for ``O_k`` (the finite-determination test: one LP per row); then
    ``O_inf = O_k``. A row redundant at step ``k`` stays redundant later, so it is dropped at
    once; the remaining redundant rows are removed at the end.

Maximal control invariant set (:func:`max_control_invariant`)
    ``C_0 = X``, ``C_{k+1} = C_k ∩ Pre(C_k)`` with
    ``Pre(C) = {x : exists u in U, A x + B u in C}`` (a projection, computed by vertex
    enumeration: small dimensions only), until ``C_{k+1} = C_k``. The iterations are capped;
    reaching the cap raises :class:`~mgmpc.errors.SetError` (an unconverged ``C_k`` is only an
    outer approximation, not invariant).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from numpy.typing import ArrayLike

from mgmpc.errors import DimensionError, SchemeError, SetError
from mgmpc.gains import coupled_blocks, nonzero, spectral_radius
from mgmpc.memo import Memo, exact_key
from mgmpc.progress import report
from mgmpc.sets import Box, Polytope
from mgmpc.tolerances import TOLERANCES

__all__ = [
    "support_of",
    "mrpi_alpha_s",
    "mrpi_support",
    "ImplicitTube",
    "MrpiCertificate",
    "mrpi_outer",
    "mpi_set",
    "maximal_rpi_set",
    "max_control_invariant",
    "pre_set",
    "MAX_TUBE_VERTICES",
    "zonotope_vertex_bound",
]

FloatArray = np.ndarray

#: Explicit tubes stop (SetError) when a partial Minkowski sum has more vertices than this.
MAX_TUBE_VERTICES = 20_000

#: ``D.vertices()`` is used for general support values up to this dimension (LPs above it).
_VERTEX_DIM = 6


def support_of(D: Polytope, C: ArrayLike) -> FloatArray:
    """``h_D(c)`` for every row ``c`` of ``C`` (analytic for a Box, vertices in low dimension).

    Parameters
    ----------
    D : Polytope
        Non-empty, bounded in the directions asked.
    C : array_like, shape (k, n)
        Directions, one per row.

    Returns
    -------
    numpy.ndarray, shape (k,)
    """
    Cm = np.atleast_2d(np.asarray(C, dtype=float))
    if isinstance(D, (Box, ImplicitTube)) or D.dim > _VERTEX_DIM or Cm.shape[0] <= 2 * D.dim:
        return D.support_many(Cm)
    V = D.vertices()
    out: FloatArray = np.max(Cm @ V.T, axis=1)
    return out


def _check_stable(AK: FloatArray, where: str) -> float:
    rho = spectral_radius(AK)
    if not rho < 1.0:
        raise SchemeError(
            f"{where}: the error dynamics A + B K must be Schur stable (spectral radius < 1) for "
            f"an invariant tube to exist, found spectral radius {rho:.6g}; choose K = \"lqr\" or a "
            f"stabilising K."
        )
    return rho


def _normalised_rows(D: Polytope, where: str) -> tuple[FloatArray, FloatArray]:
    """Unit rows ``F d <= g`` of ``D``; ``D`` must be bounded with 0 in its interior."""
    if not D.is_bounded():
        raise SchemeError(
            f"{where}: the disturbance set D must be bounded, found it unbounded; give finite "
            f"half-widths or closing rows."
        )
    Hf, hf = D.finite_rows()
    nrm = np.linalg.norm(Hf, axis=1)
    if Hf.shape[0] == 0 or np.any(hf <= 1e-12 * np.maximum(nrm, 1.0)):
        raise SchemeError(
            f"{where}: the disturbance set D must contain the origin in its interior (Assumption "
            f"2.5), found a row with right-hand side <= 0 (a zero half-width?); give every "
            f"disturbed coordinate a positive bound (a tiny one such as 1e-6 where there is none)."
        )
    return Hf / nrm[:, None], hf / nrm


def mrpi_alpha_s(AK: ArrayLike, D: Polytope, alpha: float = 0.05, max_s: int = 1000,
                 where: str = "mRPI outer approximation") -> tuple[float, int]:
    """The smallest ``s`` with ``A_K^s D ⊆ alpha D`` and the factor it achieves.

    Parameters
    ----------
    AK : array_like, shape (n, n)
        Schur-stable closed-loop matrix.
    D : Polytope
        Bounded, the origin in its interior.
    alpha : float
        Requested factor, ``0 < alpha < 1``.
    max_s : int
        Largest ``s`` tried.
    where : str
        Context for messages.

    Returns
    -------
    alpha_s : float
        ``max_i h_D((A_K^s)^T F_i) / g_i`` (``<= alpha``; 0 for a nilpotent ``A_K``).
    s : int

    Raises
    ------
    SchemeError
        If ``A_K`` is not Schur stable, ``D`` is unbounded or does not contain the origin in its
        interior, or no ``s <= max_s`` reaches ``alpha``.
    """
    AKm = np.asarray(AK, dtype=float)
    if not 0.0 < alpha < 1.0:
        raise SchemeError(f"{where}: alpha must lie in (0, 1), found {alpha}; the default is 0.05.")
    rho = _check_stable(AKm, where)
    F, g = _normalised_rows(D, where)
    Ms, a, s = np.eye(AKm.shape[0]), np.inf, 0
    while a > alpha:
        s += 1
        if s > max_s:
            raise SchemeError(
                f"{where}: no s <= max_s = {max_s} gives A_K^s D ⊆ alpha D with alpha = {alpha:g} "
                f"(reached alpha = {a:.3g}; spectral radius of A + B K {rho:.4g}); increase max_s "
                f"or alpha, or choose a faster K."
            )
        Ms = AKm @ Ms  # A_K^s (this order: the same floating-point alpha as ever)
        a = float(np.max(support_of(D, F @ Ms) / g))
    return max(a, 0.0), s


def mrpi_support(AK: ArrayLike, D: Polytope, alpha: float, s: int, A: ArrayLike) -> FloatArray:
    """``h(a) = (1 - alpha)^-1 sum_{i<s} h_D((A_K^i)^T a)`` for every row ``a`` of ``A``.

    The exact support function of ``F(alpha, s)``, vectorised: one support evaluation of ``D``
    on all ``s`` images of all rows.

    Parameters
    ----------
    AK : array_like, shape (n, n)
    D : Polytope
    alpha : float
        ``0 <= alpha < 1``.
    s : int
        Number of terms, ``>= 1``.
    A : array_like, shape (m, n)
        Directions, one per row.

    Returns
    -------
    numpy.ndarray, shape (m,)
    """
    AKm = np.asarray(AK, dtype=float)
    Am = np.atleast_2d(np.asarray(A, dtype=float))
    m, n = Am.shape
    if m == 0:
        return np.zeros(0)
    stack = np.empty((s, m, n))
    stack[0] = Am
    for i in range(1, s):
        stack[i] = stack[i - 1] @ AKm  # a^T A_K^i
    out: FloatArray = support_of(D, stack.reshape(s * m, n)).reshape(s, m).sum(axis=0)
    return out / (1.0 - alpha)


@dataclass(frozen=True)
class MrpiCertificate:
    """Why ``F(alpha, s)`` is robust positively invariant, checked by support functions.

    ``A_K^s D ⊆ alpha D`` on every row ``F_i d <= g_i`` of ``D`` gives
    ``A_K F ⊕ D = (1 - alpha)^-1 (sum_{1<=i<s} A_K^i D ⊕ A_K^s D) ⊕ D
    ⊆ (1 - alpha)^-1 (sum_{1<=i<s} A_K^i D ⊕ alpha D) ⊕ D = F``.

    Attributes
    ----------
    holds : bool
        ``max_ratio <= alpha + tol``.
    ratios : numpy.ndarray
        ``h_D((A_K^s)^T F_i) / g_i`` per row of ``D``.
    max_ratio : float
    alpha : float
    s : int
    n_lp : int
        Support evaluations used.
    """

    holds: bool
    ratios: FloatArray
    max_ratio: float
    alpha: float
    s: int
    n_lp: int


class ImplicitTube(Polytope):
    """``F(alpha, s) = (1 - alpha)^-1 ⊕_{i<s} A_K^i D`` known by its support function.

    A :class:`~mgmpc.sets.Polytope` whose ``support``/``support_many`` use
    :func:`mrpi_support` (no polytope is built); reading ``H``, ``h`` or any method that needs
    them builds the minimal H-representation once (blockwise Minkowski sums, cached, progress
    through :func:`mgmpc.progress.report`).

    Parameters
    ----------
    AK : array_like, shape (n, n)
        Schur-stable closed-loop matrix.
    D : Polytope
        Bounded disturbance set with the origin in its interior.
    alpha : float
        The achieved factor (``A_K^s D ⊆ alpha D``).
    s : int
        Number of terms.
    name : str, optional
        Name of the set (default ``"Omega"``).
    where : str
        Context for messages of the explicit build.
    """

    def __init__(self, AK: ArrayLike, D: Polytope, alpha: float, s: int, *,
                 name: str | None = "Omega", where: str = "tube") -> None:
        self.name = None if name is None else str(name)
        self.AK = np.asarray(AK, dtype=float)
        self.AK.setflags(write=False)
        self.D = D
        self.alpha = float(alpha)
        self.s = int(s)
        self.where = where
        self._cache = {"empty": False}
        self._explicit: Polytope | None = None
        if self.AK.ndim != 2 or self.AK.shape != (D.dim, D.dim):
            raise DimensionError(
                f"{where}: A_K must be ({D.dim}, {D.dim}) like D, found {self.AK.shape}; pass "
                f"the closed loop of the disturbed model."
            )

    # the H-representation, built on first use ------------------------------------------------
    @property  # type: ignore[override]
    def H(self) -> FloatArray:  # noqa: N802
        return self.explicit().H

    @H.setter
    def H(self, value: FloatArray) -> None:  # noqa: N802
        raise SetError(f"{self._label()}: the rows of an implicit tube are derived, not set.")

    @property  # type: ignore[override]
    def h(self) -> FloatArray:
        return self.explicit().h

    @h.setter
    def h(self, value: FloatArray) -> None:
        raise SetError(f"{self._label()}: the rows of an implicit tube are derived, not set.")

    @property
    def dim(self) -> int:
        """Dimension of the space."""
        return int(self.D.dim)

    @property
    def is_built(self) -> bool:
        """Whether the H-representation has been built."""
        return self._explicit is not None

    def enumerable(self) -> bool | None:
        """Whether :meth:`explicit` stays within :data:`MAX_TUBE_VERTICES` (a-priori bound).

        Returns
        -------
        bool or None
            ``True``/``False`` from the zonotope bound of each decoupled block when ``D`` is a
            Box (so the answer costs no hull); ``None`` (unknown) for a general ``D``.
        """
        if self._explicit is not None:
            return True
        bounds = []
        for idx in _blocks(self.AK, self.D):
            Db = _restrict(self.D, idx) if len(idx) < self.dim else self.D
            if Db is None:
                Db, idx = self.D, np.arange(self.dim)
            bounds.append(_box_sum_bound(self.AK[np.ix_(idx, idx)], Db, self.s))
        if any(b is None for b in bounds):
            return None
        return all(b is not None and b <= MAX_TUBE_VERTICES for b in bounds)

    def rpi_in_box(self, factor: float = 1.25, max_iter: int = 1000) -> tuple[Polytope, int]:
        """A robust positively invariant set with few rows: :func:`maximal_rpi_set` in a box.

        The box is the bounding box of this tube (support functions) scaled by ``factor``
        about the origin; the result contains the minimal RPI set, is RPI for the same ``A_K``
        and ``D``, and lies in the box. For a first-stage initial tube where :meth:`explicit` is
        too large. Its rows are not reduced further (each cut the previous iterate when added).

        Parameters
        ----------
        factor : float
            Scale of the bounding box, ``> 1``.
        max_iter : int
            Cap of :func:`maximal_rpi_set`.

        Returns
        -------
        Polytope
            Named like the tube.
        int
            The determinedness index ``k*``.
        """
        if not factor > 1.0:
            raise SetError(f"{self.where}: the box factor must be > 1, found {factor}; the mRPI set "
                           "must lie in the interior of the box.")
        n = self.dim
        sup = self.support_many(np.vstack([np.eye(n), -np.eye(n)]))
        Y = Box(-factor * sup[n:], factor * sup[:n])
        O, k = maximal_rpi_set(self.AK, self.D, Y, max_iter,
                               where=f"{self.where}: RPI set in {factor:g} x the tube's box",
                               reduce=False)
        return Polytope(O.H, O.h, name=self.name), k

    def explicit(self) -> Polytope:
        """The minimal H-representation (built once; see the class docstring).

        Returns
        -------
        Polytope

        Raises
        ------
        SetError
            If a partial sum exceeds :data:`MAX_TUBE_VERTICES` vertices.
        """
        if self._explicit is None:
            self._explicit = _explicit_tube(self.AK, self.D, self.alpha, self.s, self.name,
                                            self.where)
        return self._explicit

    # support functions without the polytope ---------------------------------------------------
    def _support(self, a: FloatArray) -> float:
        return float(mrpi_support(self.AK, self.D, self.alpha, self.s, a[None, :])[0])

    def support_many(self, A: ArrayLike) -> FloatArray:
        """Return ``h(a)`` for every row ``a`` of ``A`` (:func:`mrpi_support`, no polytope).

        Parameters
        ----------
        A : array_like, shape (k, n)
            Directions, one per row.

        Returns
        -------
        numpy.ndarray, shape (k,)
        """
        Am = np.asarray(A, dtype=float)
        if Am.ndim != 2 or Am.shape[1] != self.dim:
            raise DimensionError(
                f"{self._label()}.support_many(A): expected shape (k, {self.dim}), found "
                f"{Am.shape}; pass one direction per row."
            )
        return mrpi_support(self.AK, self.D, self.alpha, self.s, Am)

    def argmax(self, a: ArrayLike) -> tuple[float, FloatArray]:
        """``max a^T e`` over the tube and a maximiser ``e = (1-alpha)^-1 sum_i A_K^i d_i``.

        Each ``d_i`` maximises ``(A_K^i)^T a`` over ``D`` (one LP each, vertices for a Box).

        Parameters
        ----------
        a : array_like, shape (n,)
            Direction.

        Returns
        -------
        value : float
        e : numpy.ndarray, shape (n,)
        """
        av = np.asarray(a, dtype=float).reshape(self.dim)
        e = np.zeros(self.dim)
        M = np.eye(self.dim)
        for _ in range(self.s):
            c = M.T @ av
            e += M @ _maximiser(self.D, c)
            M = self.AK @ M
        e /= 1.0 - self.alpha
        return float(av @ e), e

    def is_bounded(self) -> bool:
        """Always true (``D`` is bounded)."""
        return True

    def certificate(self, tol: float = TOLERANCES.equality) -> MrpiCertificate:
        """Check ``A_K^s D ⊆ alpha D`` row by row of ``D`` (support functions, no polytope).

        Parameters
        ----------
        tol : float
            Absolute tolerance on each ratio.

        Returns
        -------
        MrpiCertificate
        """
        F, g = _normalised_rows(self.D, self.where)
        FM = F @ np.linalg.matrix_power(self.AK, self.s)
        ratios = support_of(self.D, FM) / g
        mx = float(np.max(ratios))
        return MrpiCertificate(bool(mx <= self.alpha + tol), ratios, mx, self.alpha, self.s,
                               int(F.shape[0]))

    def __repr__(self) -> str:
        label = repr(self.name) if self.name else "unnamed"
        built = f"{self._explicit.n_constraints} constraints" if self._explicit else "implicit"
        return f"ImplicitTube({label}, R^{self.dim}, s={self.s}, alpha={self.alpha:.3g}, {built})"


def _maximiser(D: Polytope, c: FloatArray) -> FloatArray:
    if isinstance(D, Box):
        return np.where(c > 0, D.ub, np.where(c < 0, D.lb, 0.5 * (D.lb + D.ub)))
    V = D.vertices()
    out: FloatArray = V[int(np.argmax(V @ c))]
    return out


def _too_large(task: str, what: str) -> SetError:
    return SetError(
        f"{task}: the explicit tube has {what} (more than MAX_TUBE_VERTICES = "
        f"{MAX_TUBE_VERTICES}); expected a tube small enough to enumerate. Use its support "
        "function (ImplicitTube.support_many) instead of its rows: put the tube on a later stage "
        "(the first stage's initial tube needs its rows), or raise alpha or choose a faster K to "
        "reduce s."
    )


def zonotope_vertex_bound(G: FloatArray) -> int:
    """Upper bound ``2 sum_{i<n} C(m-1, i)`` on the vertices of the zonotope ``G [-1, 1]^m``.

    Parallel generators are merged first (they add up to one), zero ones dropped.

    Parameters
    ----------
    G : numpy.ndarray, shape (n, m)
        Generators, one per column.

    Returns
    -------
    int
    """
    n = G.shape[0]
    nrm = np.linalg.norm(G, axis=0)
    keep = nrm > 1e-12 * max(float(np.max(nrm, initial=0.0)), 1e-300)
    U = G[:, keep] / nrm[keep]
    lead = U[np.argmax(np.abs(U) > 1e-9, axis=0), np.arange(U.shape[1])]
    U = U * np.sign(lead)  # one sign per direction
    m = int(np.unique(np.round(U.T, 9), axis=0).shape[0]) if U.shape[1] else 0
    return 2 * sum(math.comb(m - 1, i) for i in range(min(n, m))) if m else 1


def _box_sum_bound(AK: FloatArray, D: Polytope, s: int) -> int | None:
    """Vertex bound of ``⊕_{i<s} AK^i D`` for a Box ``D`` (a zonotope); ``None`` otherwise."""
    if not isinstance(D, Box):
        return None
    half = 0.5 * (D.ub - D.lb)
    G = np.hstack([np.linalg.matrix_power(AK, i) * half for i in range(s)])
    return zonotope_vertex_bound(G)


def _sum_block(AK: FloatArray, D: Polytope, s: int, task: str,
               reports: list[tuple[str, int, int]]) -> Polytope:
    """``D ⊕ AK D ⊕ ... ⊕ AK^(s-1) D`` with :meth:`Polytope.minimal` after every sum.

    The same operations, in the same order, as the tube scheme has always used, so the rows of
    an explicit tube (and what solvers do with them) are unchanged. Each progress report is also
    appended to ``reports`` (replayed when the tube comes from :data:`_TUBES`).
    """
    bound = _box_sum_bound(AK, D, s)
    if bound is not None and bound > MAX_TUBE_VERTICES:
        raise _too_large(task, f"up to {bound} vertices ({s} terms of a box in R^{AK.shape[0]})")
    out: Polytope = D
    M = np.eye(AK.shape[0])
    VD = D.vertices()
    for i in range(1, s):
        M = AK @ M
        # the image from D's vertices: H M^-1 would have rows growing like |eig|^-i
        out = out.minkowski_sum(Polytope.from_vertices(VD @ M.T)).minimal()
        nv = out.vertices().shape[0]
        if nv > MAX_TUBE_VERTICES:
            raise _too_large(task, f"{nv} vertices after {i + 1} of {s} terms")
        report(task, i + 1, s)
        reports.append((task, i + 1, s))
    return out


def _restrict(D: Polytope, idx: np.ndarray) -> Polytope | None:
    """``D`` restricted to the coordinates ``idx`` when no active row couples them to others."""
    Hf, hf = D.finite_rows()
    inside = ~np.any(nonzero(Hf)[:, np.setdiff1d(np.arange(D.dim), idx)], axis=1)
    touches = np.any(nonzero(Hf)[:, idx], axis=1)
    if np.any(touches & ~inside):
        return None
    if isinstance(D, Box):
        return Box(D.lb[idx], D.ub[idx])
    return Polytope(Hf[inside][:, idx], hf[inside])


def _blocks(AK: FloatArray, D: Polytope) -> list[np.ndarray]:
    """Independent coordinate blocks of ``e+ = AK e + d`` (coupled through ``AK`` or ``D``)."""
    adj = nonzero(AK).copy()
    Hf, _ = D.finite_rows()
    for row in nonzero(Hf):
        idx = np.flatnonzero(row)
        adj[np.ix_(idx, idx)] = True
    return coupled_blocks(adj)


#: The rows of the explicit tubes built last, and their progress reports, by the exact bytes of
#: their inputs: a problem built again in one process (a file loaded twice, a controller per
#: back end) reuses its tube's Minkowski sums, the same rows bit for bit
_TUBES: Memo[tuple[FloatArray, FloatArray, list[tuple[str, int, int]]]] = Memo(16)


def _tube_key(AK: FloatArray, D: Polytope, a: float, s: int, name: str | None, where: str) -> bytes:
    """Everything :func:`_explicit_tube` reads, as bytes: ``A_K``, ``D``'s class and rows, the
    vertices ``D`` knows already (a hull's are its points, not those enumerated from its rows; none
    are enumerated here: the blockwise sums never need all of a large box's), a box's bounds,
    ``a``, ``s``, the name, the context and :data:`MAX_TUBE_VERTICES` (the size refused)."""
    box = (D.lb, D.ub) if isinstance(D, Box) else None
    return exact_key(AK, type(D).__qualname__, D.H, D.h, D._cache.get("vertices"), box,
                     float(a), s, name, where, MAX_TUBE_VERTICES)


def _explicit_tube(AK: FloatArray, D: Polytope, a: float, s: int, name: str | None,
                   where: str) -> Polytope:
    """The minimal H-representation of ``F(a, s)``, blockwise when ``AK`` and ``D`` decouple
    (kept in :data:`_TUBES`; a repeated build replays its progress reports)."""
    key = _tube_key(AK, D, a, s, name, where)
    hit = _TUBES.get(key)
    if hit is None:
        reports: list[tuple[str, int, int]] = []
        Omega = _build_explicit_tube(AK, D, a, s, name, where, reports)
        hit = _TUBES.put(key, (Omega.H, Omega.h, reports))
    else:
        for r in hit[2]:
            report(*r)
    return Polytope(hit[0], hit[1], name=name)


def _build_explicit_tube(AK: FloatArray, D: Polytope, a: float, s: int, name: str | None,
                         where: str, reports: list[tuple[str, int, int]]) -> Polytope:
    """:func:`_explicit_tube` computed (``reports``: its progress reports, appended)."""
    n = AK.shape[0]
    task = f"{where}: Minkowski sum of the tube ({s} terms)"
    blocks = _blocks(AK, D)
    F_s: Polytope | None = None
    if len(blocks) > 1:
        pieces: list[tuple[np.ndarray, Polytope]] = []
        for idx in blocks:
            Db = _restrict(D, idx)
            if Db is None:  # a row of D couples blocks: fall back to the full sum
                pieces = []
                break
            pieces.append((idx, _sum_block(AK[np.ix_(idx, idx)], Db, s, task, reports)))
        if pieces:
            rows, rhs = [], []
            for idx, P in pieces:
                Hb = np.zeros((P.n_constraints, n))
                Hb[:, idx] = P.H
                rows.append(Hb)
                rhs.append(P.h)
            F_s = Polytope(np.vstack(rows), np.concatenate(rhs))
    if F_s is None:
        F_s = _sum_block(AK, D, s, task, reports)
    return Polytope(F_s.H, F_s.h / (1.0 - a), name=name).minimal()


def mrpi_outer(AK: ArrayLike, D: Polytope, alpha: float = 0.05, max_s: int = 1000,
               where: str = "mRPI outer approximation", *,
               implicit: bool = False) -> tuple[Polytope, float, int]:
    """Rakovic et al. (2005) outer approximation ``F(alpha_s, s)`` of the mRPI set.

    Parameters
    ----------
    AK : array_like, shape (n, n)
        Closed-loop error dynamics ``A + B K`` (Schur stable).
    D : Polytope
        Disturbance set: bounded, with the origin in its interior.
    alpha : float
        Requested factor ``0 < alpha < 1``.
    max_s : int
        Largest number of terms tried.
    where : str
        Context for messages.
    implicit : bool
        Return an :class:`ImplicitTube` (rows built on first use) instead of building the
        minimal H-representation now.

    Returns
    -------
    Omega : Polytope
        Robust positively invariant for ``e+ = A_K e + d``; an :class:`ImplicitTube` when
        ``implicit``.
    alpha_s : float
        The achieved factor, ``A_K^s D ⊆ alpha_s D`` with ``alpha_s <= alpha``.
    s : int
        The number of terms.

    Raises
    ------
    SchemeError
        See :func:`mrpi_alpha_s`.
    SetError
        If the explicit tube is too large to enumerate (see :data:`MAX_TUBE_VERTICES`).
    """
    AKm = np.asarray(AK, dtype=float)
    a, s = mrpi_alpha_s(AKm, D, alpha, max_s, where)
    tube = ImplicitTube(AKm, D, a, s, where=where)
    return (tube if implicit else tube.explicit()), a, s


# --------------------------------------------------------------------------------------------
# maximal positively invariant set
# --------------------------------------------------------------------------------------------


def _constraint_rows(X: Polytope, U: Polytope | None, K: FloatArray | None, n: int,
                     where: str) -> tuple[FloatArray, FloatArray]:
    if X.dim != n:
        raise DimensionError(f"{where}: X must live in R^{n} like A_K, found R^{X.dim}; pass the "
                             f"state set of the model.")
    H, h = X.finite_rows()
    if U is not None:
        if K is None:
            raise SetError(f"{where}: an input set U needs the gain K (u = K x) to become a "
                           f"state constraint; pass K or omit U.")
        Km = np.asarray(K, dtype=float)
        if Km.shape != (U.dim, n):
            raise DimensionError(f"{where}: K must have shape ({U.dim}, {n}), found {Km.shape}; "
                                 f"one row per input.")
        Hu, hu = U.finite_rows()
        H, h = np.vstack([H, Hu @ Km]), np.concatenate([h, hu])
    if H.shape[0] == 0:
        raise SetError(f"{where}: X (and U) constrain nothing, so the invariant set is the whole "
                       f"space; give finite bounds.")
    return H, h


def mpi_set(AK: ArrayLike, X: Polytope, U: Polytope | None = None, K: ArrayLike | None = None,
            max_iter: int = 200, where: str = "MPI set") -> tuple[Polytope, int]:
    """The maximal positively invariant set of ``x+ = A_K x`` in ``X ∩ {x : K x in U}``.

    Gilbert and Tan (1991): ``O_k = {x : H A_K^j x <= h, j = 0..k}``; stop at the first ``k``
    for which every row of step ``k + 1`` is redundant for ``O_k`` (one LP per row), then
    ``O_inf = O_k``. Finite determination needs ``A_K`` Schur stable and the constraint set
    bounded with the origin in its interior; otherwise the cap ``max_iter`` is reached.

    Parameters
    ----------
    AK : array_like, shape (n, n)
        Closed-loop matrix.
    X : Polytope
        State constraints.
    U : Polytope, optional
        Input constraints, applied to ``u = K x``.
    K : array_like, shape (nu, n), optional
        The gain (needed with ``U``).
    max_iter : int
        Cap on ``k``.
    where : str
        Context for messages.

    Returns
    -------
    O_inf : Polytope
        Minimal H-representation (redundant rows removed).
    k_star : int
        The determinedness index (``O_inf = O_k_star``).

    Raises
    ------
    SetError
        If ``O_k`` becomes empty, or the test does not succeed within ``max_iter`` steps.
    """
    AKm = np.asarray(AK, dtype=float)
    n = AKm.shape[0]
    H, h = _constraint_rows(X, U, None if K is None else np.asarray(K, float), n, where)
    return _finitely_determined(
        AKm, H, h, None, max_iter, where, reduce=True,
        empty="(the origin is not admissible?); expected constraints that contain the origin.",
        cap="expected a Schur-stable A_K and bounded constraints with the origin in their "
            "interior. Raise max_iter or bound every state.")


def _finitely_determined(AKm: FloatArray, H: FloatArray, h: FloatArray, D: Polytope | None,
                         max_iter: int, where: str, *, reduce: bool, empty: str,
                         cap: str) -> tuple[Polytope, int]:
    """Rows ``H A_K^k x <= h - sum_{i<k} h_D((A_K^i)^T H^T)`` until step ``k + 1`` is redundant.

    A row redundant for ``O_k`` stays redundant at every later step (``A_K O_(k+1) ⊕ D ⊆ O_k``),
    so only the rows that cut ``O_k`` are kept and carried on. ``D = None``: no disturbance.
    """
    rows, rhs = [H], [h]
    HM, hM = H, h
    for k in range(max_iter + 1):
        O_k = Polytope(np.vstack(rows), np.concatenate(rhs))
        if O_k.is_empty():
            raise SetError(f"{where}: O_{k} is empty {empty}")
        if D is not None:
            hM = hM - support_of(D, HM)  # h - h_{F_(k+1)}(H^T rows)
        HM = HM @ AKm  # rows of step k + 1
        cut = O_k.support_many(HM) > hM + 1e-9 * (1.0 + np.abs(hM))
        if not np.any(cut):
            report(where, max_iter, max_iter)
            O = Polytope(O_k.H, O_k.h, name="O_inf")
            return (O.minimal() if reduce else O), k
        HM, hM = HM[cut], hM[cut]
        rows.append(HM)
        rhs.append(hM)
        report(where, k + 1, max_iter)
    raise SetError(
        f"{where}: the finite-determination test did not succeed within max_iter = {max_iter} "
        f"steps (spectral radius of A_K {spectral_radius(AKm):.4g}); {cap}"
    )


def maximal_rpi_set(AK: ArrayLike, D: Polytope, Y: Polytope, max_iter: int = 1000,
                    where: str = "maximal RPI set", reduce: bool = True) -> tuple[Polytope, int]:
    """The maximal robust positively invariant set of ``e+ = A_K e + d`` (``d`` in ``D``) in ``Y``.

    Kolmanovsky and Gilbert (1998): ``O_inf = {e : A_K^k e ⊕ F_k ⊆ Y for all k >= 0}`` with
    ``F_k = ⊕_{i<k} A_K^i D``, i.e. the rows ``H A_K^k e <= h - sum_{i<k} h_D((A_K^i)^T H^T)``
    (support functions, no Minkowski sum), added until those of step ``k + 1`` are redundant
    (one LP per live row; a row redundant once stays redundant, so it is dropped at once).
    Finite determination needs ``A_K`` Schur stable and the mRPI set in the interior of ``Y``.
    The result has a few rows even where the mRPI approximation has far too many to enumerate.

    Parameters
    ----------
    AK : array_like, shape (n, n)
        Schur-stable closed-loop matrix.
    D : Polytope
        Bounded disturbance set.
    Y : Polytope
        The set to stay in (bounded, containing the mRPI set in its interior).
    max_iter : int
        Cap on ``k``.
    where : str
        Context for messages.
    reduce : bool
        Remove the remaining redundant rows at the end (one LP per row). Every kept row cut
        the previous iterate when it was added, so without it the rows are few already.

    Returns
    -------
    O_inf : Polytope
        ``A_K O_inf ⊕ D ⊆ O_inf ⊆ Y``; minimal H-representation when ``reduce``.
    k_star : int

    Raises
    ------
    SetError
        If ``O_k`` becomes empty (``Y`` too small for the disturbance), or the test does not
        succeed within ``max_iter`` steps.
    """
    AKm = np.asarray(AK, dtype=float)
    _check_stable(AKm, where)
    H, h = Y.finite_rows()
    return _finitely_determined(
        AKm, H, h, D, max_iter, where, reduce=reduce,
        empty="(the disturbance set D pushes the error out of Y); expected Y to contain the "
              "minimal RPI set in its interior. Enlarge Y or shrink D.",
        cap="expected the minimal RPI set well inside Y. Raise max_iter or enlarge Y.")


# --------------------------------------------------------------------------------------------
# maximal control invariant set
# --------------------------------------------------------------------------------------------


def pre_set(A: ArrayLike, B: ArrayLike, C: Polytope, U: Polytope) -> Polytope:
    """``Pre(C) = {x : exists u in U with A x + B u in C}`` (projection by vertices).

    Parameters
    ----------
    A, B : array_like
        System matrices, ``(n, n)`` and ``(n, m)``.
    C : Polytope
        Bounded target set in ``R^n``.
    U : Polytope
        Bounded input set in ``R^m``.

    Returns
    -------
    Polytope
        Empty when no state reaches ``C``.
    """
    Am, Bm = np.asarray(A, float), np.asarray(B, float)
    n, m = Bm.shape
    Hc, hc = C.finite_rows()
    Hu, hu = U.finite_rows()
    lifted = Polytope(np.vstack([np.hstack([Hc @ Am, Hc @ Bm]),
                                 np.hstack([np.zeros((Hu.shape[0], n)), Hu])]),
                      np.concatenate([hc, hu]))
    if lifted.is_empty():
        return Polytope(np.zeros((1, n)), [-1.0])
    return lifted.linear_image(np.hstack([np.eye(n), np.zeros((n, m))])).minimal()


def max_control_invariant(A: ArrayLike, B: ArrayLike, X: Polytope, U: Polytope,
                          max_iter: int = 50, where: str = "control invariant set",
                          tol: float = TOLERANCES.lp) -> tuple[Polytope, int]:
    """The maximal control invariant set of ``x+ = A x + B u`` in ``X`` with ``u`` in ``U``.

    ``C_{k+1} = C_k ∩ Pre(C_k)`` from ``C_0 = X`` until ``C_k ⊆ C_{k+1}`` (within ``tol``).
    Each step enumerates vertices in ``R^(n+m)``: meant for small dimensions (``n + m <= 5``
    or so).

    Parameters
    ----------
    A, B : array_like
        System matrices, ``(n, n)`` and ``(n, m)``.
    X : Polytope
        Bounded state set.
    U : Polytope
        Bounded input set.
    max_iter : int
        Cap on the iterations.
    where : str
        Context for messages.
    tol : float
        Tolerance of the convergence test.

    Returns
    -------
    C_inf : Polytope
        Minimal H-representation; every ``x`` in it has a ``u`` in ``U`` keeping ``A x + B u`` in
        it.
    iterations : int

    Raises
    ------
    SetError
        If the set becomes empty, or ``max_iter`` iterations do not converge (the last iterate
        is then only an outer approximation and is not returned).
    """
    C = X.minimal()
    for k in range(1, max_iter + 1):
        nxt = C.intersect(pre_set(A, B, C, U)).minimal()
        if nxt.is_empty():
            raise SetError(f"{where}: C_{k} is empty: no state of X can be kept in X with inputs "
                           f"in U; expected a non-empty invariant set. Enlarge X or U.")
        report(where, k, max_iter)
        if nxt.contains_set(C, tol=tol):
            return nxt, k
        C = nxt
    raise SetError(
        f"{where}: the pre-set iteration did not converge within max_iter = {max_iter} "
        "iterations; the last iterate is only an outer approximation of the maximal control "
        "invariant set. Raise max_iter, or use mpi_set with a stabilising gain instead."
    )
