"""Convex polyhedral sets: :class:`Polytope`, :class:`Box` and time-varying sets.

A :class:`Polytope` is stored in H-representation ``{x : H x <= h}``.  Linear programs are
solved with HiGHS (:func:`mgmpc.lp.solve_lp`).  Facet enumeration (convex hulls) and
vertex enumeration reduce the problem to its affine hull, condition it, and use Qhull
(:mod:`scipy.spatial`) with cddlib (``pycddlib-standalone``, module :mod:`cdd`) as the
fallback: cddlib's floating-point arithmetic was measured to drop facets silently on
degenerate inputs such as Minkowski sums of thin boxes, and its exact (GMP) variant is not
part of ``pycddlib-standalone``.

:class:`Box` is an axis-aligned polytope with analytic fast paths.  :class:`TimeVaryingSet` is
a base polytope plus :class:`TimeWindow` s of *absolute* time during which extra constraints
hold (the obstacles of the paper).

All sets are immutable: their arrays are read-only and every operation returns a new set.

Conventions
-----------
* Rows with ``h_i = +inf`` are inactive (they constrain nothing).  They are kept in ``H``/``h``
  so that row indices stay stable (a :class:`Box` always has ``2 n`` rows), and dropped by
  :meth:`Polytope.minimal`.
* Membership tolerances are absolute on the stored rows: ``x`` is in the set when
  ``H x - h <= tol`` row by row.
* The empty set is representable; its canonical form is the single row ``0 x <= -1``.
"""

from __future__ import annotations

from collections.abc import Callable, Sequence
from dataclasses import dataclass
from typing import Any

import cdd
import numpy as np
from numpy.typing import ArrayLike, NDArray

from mgmpc.errors import DimensionError, EmptySetError, SetError, UnboundedSetError
from mgmpc.lp import solve_lp
from mgmpc.tolerances import TOLERANCES

__all__ = [
    "Polytope",
    "Box",
    "as_polytope",
    "TimeWindow",
    "TimeVaryingSet",
    "tightened_rhs",
    "Ellipsoid",
]

FloatArray = NDArray[np.float64]
BoolArray = NDArray[np.bool_]

#: Largest number of corners :meth:`Box.vertices` will enumerate.
MAX_BOX_VERTICES = 2**16

_ZERO_ROW = 1e-12  # rows with a smaller norm are treated as 0 x <= h_i


# --------------------------------------------------------------------------------------------
# small helpers
# --------------------------------------------------------------------------------------------


def _readonly(a: FloatArray) -> FloatArray:
    a.setflags(write=False)
    return a


def _shape_str(shape: tuple[int, ...]) -> str:
    return "(" + ", ".join(str(s) for s in shape) + ("," if len(shape) == 1 else "") + ")"


def _vector(value: ArrayLike, n: int, what: str, fix: str) -> FloatArray:
    arr = np.asarray(value, dtype=float)
    if arr.shape != (n,):
        raise DimensionError(
            f"{what}: expected shape {_shape_str((n,))}, found {_shape_str(arr.shape)}; {fix}"
        )
    return arr


def _matrix(
    value: ArrayLike, shape: tuple[int | None, int | None], what: str, fix: str
) -> FloatArray:
    arr = np.asarray(value, dtype=float)
    ok = arr.ndim == 2 and all(s is None or s == f for s, f in zip(shape, arr.shape, strict=True))
    if not ok:
        exp = "(" + ", ".join("k" if s is None else str(s) for s in shape) + ")"
        raise DimensionError(f"{what}: expected shape {exp}, found {_shape_str(arr.shape)}; {fix}")
    return arr


class _LPResult:
    """Outcome of one LP: status 'optimal', 'infeasible' or 'unbounded'."""

    __slots__ = ("status", "x", "fun")

    def __init__(self, status: str, x: FloatArray | None, fun: float) -> None:
        self.status = status
        self.x = x
        self.fun = fun


def _solve_lp(
    c: FloatArray,
    A: FloatArray | None,
    b: FloatArray | None,
    bounds: Any,
    what: str,
) -> _LPResult:
    """Minimise ``c^T x`` s.t. ``A x <= b`` (:func:`mgmpc.lp.solve_lp`, HiGHS)."""
    res = solve_lp(c, A, b, bounds=bounds)
    if res.status == "optimal":
        assert res.x is not None
        return _LPResult("optimal", res.x, res.fun)
    if res.status in ("infeasible", "unbounded"):
        return _LPResult(res.status, None, res.fun)
    raise SetError(
        f"{what}: the linear program solved by HiGHS ended with status '{res.raw_status}'; "
        "expected an optimal, infeasible or unbounded outcome. The set is probably badly "
        "scaled: rescale its rows (Polytope.minimal() may help)."
    )


def _null_space(M: FloatArray, rcond: float | None = None) -> FloatArray:
    """An orthonormal basis of the null space of ``M`` (as :func:`scipy.linalg.null_space`).

    Parameters
    ----------
    M : numpy.ndarray, shape (m, n)
    rcond : float, optional
        Singular values below ``rcond * max(singular values)`` count as zero (default
        ``eps * max(m, n)``).

    Returns
    -------
    numpy.ndarray, shape (n, n - rank)
    """
    u, sv, vh = np.linalg.svd(M, full_matrices=True)
    if rcond is None:
        rcond = float(np.finfo(float).eps * max(M.shape))
    rank = int(np.sum(sv > rcond * sv[0])) if sv.size else 0
    return vh[rank:, :].T.conj()


def _free(n: int) -> list[tuple[None, None]]:
    return [(None, None)] * n


# --------------------------------------------------------------------------------------------
# convex hulls (V -> H) and vertex enumeration (H -> V)
# --------------------------------------------------------------------------------------------


def _hull(points: FloatArray) -> tuple[FloatArray, FloatArray, FloatArray]:
    """Facets ``A x <= b`` (unit rows) and extreme points of the convex hull of ``points``.

    The points are first reduced to their affine hull (SVD) and whitened there, so the hull
    code always sees a full-dimensional, isotropic point cloud; the equalities of a
    lower-dimensional hull come from the SVD (as two inequalities each).  The facets of a
    ``d >= 2`` dimensional cloud come from Qhull (:class:`scipy.spatial.ConvexHull`), with
    cddlib as the fallback; ``d = 1`` (a segment) and ``d = 0`` (a point) are analytic.

    Parameters
    ----------
    points : numpy.ndarray, shape (k, n), k >= 1
        Finite points.

    Returns
    -------
    A : numpy.ndarray, shape (m, n)
    b : numpy.ndarray, shape (m,)
    ext : numpy.ndarray, shape (v, n)
        The extreme points (vertices) among ``points``.
    """
    k, n = points.shape
    center = points.mean(axis=0)
    X = points - center
    size = 1.0 + float(np.max(np.abs(points)))
    spread = float(np.max(np.abs(X)))
    if spread <= 1e-12 * size:  # a single point
        eye = np.eye(n)
        return np.vstack([eye, -eye]), np.concatenate([center, -center]), center[None, :]
    _, sv, Vt = np.linalg.svd(X / spread, full_matrices=False)  # Vt: (min(k, n), n)
    d = int(np.sum(sv > 1e-9 * sv[0]))
    U = Vt[:d].T  # directions of the affine hull
    N = _null_space(U.T) if d < n else np.zeros((n, 0))  # its normals
    sigma = sv[:d] * spread / np.sqrt(k)
    T = U / sigma  # (n, d):  whitened coordinates y = T^T (x - center)
    Y = X @ T
    if d == 1:
        Ay, by = np.array([[1.0], [-1.0]]), np.array([Y.max(), -Y.min()])
        ext = points[[int(np.argmax(Y[:, 0])), int(np.argmin(Y[:, 0]))]]
    else:
        Ay, by, idx = _facets_of_cloud(Y)
        ext = points[idx]
    A = np.vstack([Ay @ T.T, N.T, -N.T])
    b = np.concatenate([by + Ay @ (T.T @ center), N.T @ center, -(N.T @ center)])
    norms = np.linalg.norm(A, axis=1)
    A, b = A / norms[:, None], b / norms
    viol = float(np.max(A @ points.T - b[:, None], initial=0.0))
    if viol > 1e-7 * size:
        raise SetError(
            f"Convex hull of {k} points in R^{n}: the facets found cut off input points by "
            f"{viol:.3g}; expected all points inside. The points are probably nearly "
            "degenerate: round them or remove near-duplicates."
        )
    return A, b, ext


def _facets_of_cloud(Y: FloatArray) -> tuple[FloatArray, FloatArray, NDArray[np.intp]]:
    """Facets ``A y <= b`` and extreme-point indices of a full-dimensional cloud (d >= 2)."""
    from scipy.spatial import ConvexHull, QhullError  # local: Qhull only where hulls are built

    try:
        hull = ConvexHull(Y)
    except QhullError:
        A, b = _cdd_facets(Y)
        slack = b[:, None] - A @ Y.T
        on = slack <= 1e-9 * (1.0 + np.abs(b))[:, None]
        # an extreme point lies on at least d facets (a cheap, sufficient filter here)
        idx = np.flatnonzero(on.sum(axis=0) >= Y.shape[1])
        return A, b, idx
    eq = hull.equations  # a y + off <= 0, one row per simplicial facet
    _, first = np.unique(np.round(eq, 10), axis=0, return_index=True)
    eq = eq[np.sort(first)]
    return eq[:, :-1], -eq[:, -1], np.asarray(hull.vertices, dtype=np.intp)


def _cdd_facets(Y: FloatArray) -> tuple[FloatArray, FloatArray]:
    """Facets ``A y <= b`` of a point cloud with cddlib (floating point)."""
    k, d = Y.shape
    mat = cdd.matrix_from_array(
        np.hstack([np.ones((k, 1)), Y]).tolist(), rep_type=cdd.RepType.GENERATOR
    )
    try:
        ineq = cdd.copy_inequalities(cdd.polyhedron_from_matrix(mat))
    except RuntimeError as err:  # "numerical inconsistency"
        raise SetError(
            f"Convex hull of {k} points in R^{d}: Qhull and cddlib both failed ({err}); "
            "expected a usable point cloud. Round the points or remove near-duplicates."
        ) from err
    arr = np.array(ineq.array, dtype=float).reshape(-1, d + 1)
    lin = np.zeros(arr.shape[0], dtype=bool)
    lin[list(ineq.lin_set)] = True
    b, A = arr[:, 0], -arr[:, 1:]  # cdd: b + A' y >= 0  <=>  -A' y <= b
    A, b = np.vstack([A, -A[lin]]), np.concatenate([b, -b[lin]])
    keep = np.linalg.norm(A, axis=1) > 1e-9
    return A[keep], b[keep]


def _vertices_full_dim(A: FloatArray, b: FloatArray, x0: FloatArray, size: float) -> FloatArray:
    """Vertices of the bounded full-dimensional set ``{A x <= b}`` with interior point ``x0``.

    Polar duality: with ``s = b - A x0 > 0`` the vertices ``y`` of ``{A y <= s}`` are the
    facets ``y^T p <= 1`` of the hull of the points ``A_i / s_i``, found by Qhull (cddlib as the
    fallback).  One dimension is analytic.
    """
    s = b - A @ x0
    if float(np.min(s)) <= 1e-12 * size:
        raise SetError(
            "Vertex enumeration: expected a full-dimensional set with an interior point, found "
            f"a row at distance {float(np.min(s)):.3g} from the centre; the set is nearly flat. "
            "Remove the near-duplicate rows (Polytope.minimal()) or describe it exactly."
        )
    n = A.shape[1]
    if n == 1:
        a = A[:, 0]
        hi = float(np.min(s[a > 0] / a[a > 0]))
        lo = float(np.max(s[a < 0] / a[a < 0]))
        return x0 + np.array([[lo], [hi]])
    from scipy.spatial import ConvexHull, QhullError  # local: Qhull only where hulls are built

    try:
        eq = ConvexHull(A / s[:, None]).equations  # f^T p + off <= 0, off < 0
        Y = eq[:, :-1] / -eq[:, -1:]
    except QhullError:
        mat = cdd.matrix_from_array(
            np.hstack([s[:, None], -A]).tolist(), rep_type=cdd.RepType.INEQUALITY
        )
        try:
            gen = cdd.copy_generators(cdd.polyhedron_from_matrix(mat))
        except RuntimeError as err:
            raise SetError(
                f"Vertex enumeration in R^{n}: Qhull and cddlib both failed ({err}); expected "
                "a well-conditioned set. Call minimal() or rescale the set."
            ) from err
        arr = np.array(gen.array, dtype=float).reshape(-1, n + 1)
        Y = arr[arr[:, 0] > 0.5, 1:]
    out: FloatArray = x0 + Y
    return out


def _empty_rows(n: int) -> tuple[FloatArray, FloatArray]:
    return np.zeros((1, n)), np.array([-1.0])


def _dedupe(points: FloatArray) -> FloatArray:
    if points.shape[0] <= 1:
        return points
    scale = 1.0 + float(np.max(np.abs(points)))
    _, idx = np.unique(np.round(points / scale, 10), axis=0, return_index=True)
    return points[np.sort(idx)]


# --------------------------------------------------------------------------------------------
# Polytope
# --------------------------------------------------------------------------------------------


class Polytope:
    """H-representation ``{x : H x <= h}``. Immutable (arrays set read-only).

    Parameters
    ----------
    H : array_like, shape (m, n)
        Constraint matrix; must be finite.  ``m`` may be 0 (then the set is the whole
        ``R^n`` with ``n = H.shape[1]``).
    h : array_like, shape (m,)
        Right-hand side; entries may be ``+inf`` (the row is inactive), never NaN or ``-inf``.
    name : str, optional
        Name used in messages and reports.

    Attributes
    ----------
    H : numpy.ndarray, shape (m, n)
        Read-only constraint matrix.
    h : numpy.ndarray, shape (m,)
        Read-only right-hand side.
    name : str or None
        The set's name.

    Raises
    ------
    DimensionError
        If ``H`` is not a matrix with at least one column or ``h`` does not have ``m`` entries.
    SetError
        If ``H`` is not finite or ``h`` contains NaN or ``-inf``.
    """

    H: FloatArray
    h: FloatArray
    name: str | None

    def __init__(self, H: ArrayLike, h: ArrayLike, *, name: str | None = None) -> None:
        self.name = None if name is None else str(name)
        Hm = np.array(H, dtype=float, copy=True)
        hv = np.array(h, dtype=float, copy=True)
        if Hm.ndim != 2 or Hm.shape[1] < 1:
            raise DimensionError(
                f"{self._label()}: expected H of shape (m, n) with n >= 1, found "
                f"{_shape_str(Hm.shape)}; pass a 2-D array (use np.zeros((0, n)) for R^n)."
            )
        m = Hm.shape[0]
        if hv.shape != (m,):
            raise DimensionError(
                f"{self._label()}: H has shape {_shape_str(Hm.shape)} so h must have shape "
                f"{_shape_str((m,))} (expected), found {_shape_str(hv.shape)}; give one "
                "right-hand side per row of H."
            )
        if not np.all(np.isfinite(Hm)):
            bad = np.argwhere(~np.isfinite(Hm))[0]
            raise SetError(
                f"{self._label()}: expected a finite H, found {Hm[tuple(bad)]} at H[{bad[0]}, "
                f"{bad[1]}]; drop that row or express an inactive row with h = +inf."
            )
        if np.any(np.isnan(hv) | (hv == -np.inf)):
            i = int(np.flatnonzero(np.isnan(hv) | (hv == -np.inf))[0])
            raise SetError(
                f"{self._label()}: expected h finite or +inf, found {hv[i]} at h[{i}]; use +inf "
                "for an inactive row and a finite value (e.g. the row 0 x <= -1) for an empty set."
            )
        self.H = _readonly(Hm)
        self.h = _readonly(hv)
        self._cache: dict[str, Any] = {}

    # ---------------------------------------------------------------- basic properties

    @property
    def dim(self) -> int:
        """Dimension ``n`` of the ambient space."""
        return int(self.H.shape[1])

    @property
    def n_constraints(self) -> int:
        """Number of stored rows ``m`` (including inactive rows with ``h = +inf``)."""
        return int(self.H.shape[0])

    def _label(self) -> str:
        kind = type(self).__name__
        return f"{kind} '{self.name}'" if self.name else f"unnamed {kind}"

    def finite_rows(self) -> tuple[FloatArray, FloatArray]:
        """The active rows ``(H, h)`` (finite ``h``; a row with ``h = +inf`` constrains nothing).

        Cached; the arrays are shared, do not modify them.
        """
        if "finite" not in self._cache:
            mask = np.isfinite(self.h)
            self._cache["finite"] = (self.H[mask], self.h[mask])
        out: tuple[FloatArray, FloatArray] = self._cache["finite"]
        return out

    def _check_dim(self, other: Polytope, op: str) -> None:
        if not isinstance(other, Polytope):
            raise SetError(
                f"{op} of {self._label()} with {other!r}: expected a Polytope, found "
                f"{type(other).__name__}; wrap the set in mgmpc.sets.Polytope."
            )
        if other.dim != self.dim:
            raise DimensionError(
                f"{op} of {self._label()} (in R^{self.dim}) with {other._label()}: expected "
                f"both sets in R^{self.dim}, found R^{other.dim}; project or lift one of them."
            )

    def _combined_name(self, other: Polytope, sym: str) -> str | None:
        if self.name is None or other.name is None:
            return None
        return f"({self.name} {sym} {other.name})"

    # ---------------------------------------------------------------- constructors

    @classmethod
    def from_box(cls, lb: ArrayLike, ub: ArrayLike, *, name: str | None = None) -> Box:
        """Return the :class:`Box` ``{x : lb <= x <= ub}`` (bounds may be infinite).

        Parameters
        ----------
        lb, ub : array_like, shape (n,)
            Lower and upper bounds.
        name : str, optional
            Name of the set.

        Returns
        -------
        Box
        """
        return Box(lb, ub, name=name)

    @classmethod
    def from_vertices(cls, V: ArrayLike, *, name: str | None = None) -> Polytope:
        """Return the convex hull of the rows of ``V`` (facet enumeration with cddlib).

        Lower-dimensional hulls are returned with their equalities as pairs of inequalities.
        The rows of the result have unit Euclidean norm.

        Parameters
        ----------
        V : array_like, shape (k, n)
            Points, one per row.  ``k = 0`` gives the empty set in ``R^n``.
        name : str, optional
            Name of the set.

        Returns
        -------
        Polytope

        Raises
        ------
        DimensionError
            If ``V`` is not a 2-D array with at least one column.
        SetError
            If a point is not finite or cddlib's result fails the containment check.
        """
        P = np.asarray(V, dtype=float)
        if P.ndim != 2 or P.shape[1] < 1:
            raise DimensionError(
                f"Polytope.from_vertices{f' ({name!r})' if name else ''}: expected V of shape "
                f"(k, n), found {_shape_str(P.shape)}; pass one point per row."
            )
        if not np.all(np.isfinite(P)):
            raise SetError(
                f"Polytope.from_vertices{f' ({name!r})' if name else ''}: expected finite "
                "points, found inf or NaN; remove those rows."
            )
        if P.shape[0] == 0:
            return Polytope._empty(P.shape[1], name)
        H, h, ext = _hull(_dedupe(P))
        out = Polytope(H, h, name=name)
        out._cache["vertices"] = _readonly(ext.copy())  # known already: no enumeration later
        return out

    @classmethod
    def _empty(cls, n: int, name: str | None = None) -> Polytope:
        H, h = _empty_rows(n)
        return Polytope(H, h, name=name)

    # ---------------------------------------------------------------- membership

    def contains(self, x: ArrayLike, tol: float = TOLERANCES.equality) -> bool:
        """Return whether ``H x - h <= tol`` holds row by row.

        Parameters
        ----------
        x : array_like, shape (n,)
            The point.
        tol : float
            Absolute tolerance on each row.

        Returns
        -------
        bool

        Raises
        ------
        DimensionError
            If ``x`` does not have shape ``(n,)``.
        """
        xv = _vector(x, self.dim, f"{self._label()}.contains(x)", "pass one value per coordinate.")
        if self.n_constraints == 0:
            return bool(np.all(np.isfinite(xv)))
        return bool(np.all(self.H @ xv - self.h <= tol))

    def contains_points(self, X: ArrayLike, tol: float = TOLERANCES.equality) -> BoolArray:
        """Vectorised :meth:`contains` for the rows of ``X``.

        Parameters
        ----------
        X : array_like, shape (k, n)
            Points, one per row.
        tol : float
            Absolute tolerance on each row.

        Returns
        -------
        numpy.ndarray of bool, shape (k,)
        """
        P = _matrix(X, (None, self.dim), f"{self._label()}.contains_points(X)",
                    "pass one point per row.")
        if self.n_constraints == 0:
            return np.all(np.isfinite(P), axis=1)
        return np.all(self.H @ P.T - self.h[:, None] <= tol, axis=0)

    def violation(self, x: ArrayLike) -> float:
        """Return ``max(0, max_i (H x - h)_i)`` (0.0 inside the set).

        Parameters
        ----------
        x : array_like, shape (n,)
            The point.

        Returns
        -------
        float
        """
        xv = _vector(x, self.dim, f"{self._label()}.violation(x)", "pass one value per coordinate.")
        if self.n_constraints == 0:
            return 0.0
        return float(max(0.0, float(np.max(self.H @ xv - self.h))))

    # ---------------------------------------------------------------- LP-based queries

    def support(self, a: ArrayLike) -> float:
        """Return the support function ``max {a^T x : x in P}``.

        Parameters
        ----------
        a : array_like, shape (n,)
            Direction.

        Returns
        -------
        float
            ``np.inf`` if the set is unbounded in direction ``a``.

        Raises
        ------
        EmptySetError
            If the set is empty.
        """
        av = _vector(a, self.dim, f"{self._label()}.support(a)", "pass one value per coordinate.")
        return self._support(av)

    def _support(self, a: FloatArray) -> float:
        A, b = self.finite_rows()
        if A.shape[0] == 0:
            return 0.0 if not np.any(a) else np.inf
        r = _solve_lp(-a, A, b, _free(self.dim), f"{self._label()}.support")
        if r.status == "optimal":
            return -r.fun
        if r.status == "unbounded":
            if self.is_empty():
                raise self._empty_error("support")
            return np.inf
        self._cache["empty"] = True
        raise self._empty_error("support")

    def _empty_error(self, op: str) -> EmptySetError:
        return EmptySetError(
            f"{self._label()}.{op}: expected a non-empty set, found that {self._label()} is "
            "empty (its constraints are infeasible); relax or remove conflicting rows."
        )

    def support_many(self, A: ArrayLike) -> FloatArray:
        """Return the support function for every row of ``A``.

        Parameters
        ----------
        A : array_like, shape (k, n)
            Directions, one per row.

        Returns
        -------
        numpy.ndarray, shape (k,)

        Raises
        ------
        EmptySetError
            If the set is empty.
        """
        D = _matrix(A, (None, self.dim), f"{self._label()}.support_many(A)",
                    "pass one direction per row.")
        out = np.empty(D.shape[0])
        for i in range(D.shape[0]):
            out[i] = self._support(D[i])
        return out

    def is_empty(self) -> bool:
        """Return whether the set is empty (one feasibility LP, cached).

        Returns
        -------
        bool
        """
        if "empty" not in self._cache:
            A, b = self.finite_rows()
            if A.shape[0] == 0:
                self._cache["empty"] = False
            else:
                r = _solve_lp(np.zeros(self.dim), A, b, _free(self.dim),
                              f"{self._label()}.is_empty")
                self._cache["empty"] = r.status == "infeasible"
        return bool(self._cache["empty"])

    def is_bounded(self) -> bool:
        """Return whether the set is bounded (the empty set is bounded).

        Returns
        -------
        bool
        """
        if self.is_empty():
            return True
        return bool(np.all(np.isfinite(self._axis_support())))

    def _axis_support(self) -> FloatArray:
        """Support values on ``[I; -I]`` (cached)."""
        if "axis" not in self._cache:
            eye = np.eye(self.dim)
            self._cache["axis"] = _readonly(self.support_many(np.vstack([eye, -eye])))
        out: FloatArray = self._cache["axis"]
        return out

    def bounding_box(self) -> Box:
        """Return the smallest axis-aligned box containing the set (``2 n`` LPs).

        Returns
        -------
        Box

        Raises
        ------
        EmptySetError
            If the set is empty.
        UnboundedSetError
            If the set is unbounded.
        """
        if self.is_empty():
            raise self._empty_error("bounding_box")
        s = self._axis_support()
        n = self.dim
        if not np.all(np.isfinite(s)):
            raise UnboundedSetError(
                f"{self._label()}.bounding_box: expected a bounded set, found it unbounded "
                f"along coordinates {np.flatnonzero(~np.isfinite(s)) % n}; add bounds on them."
            )
        lb, ub = -s[n:], s[:n]
        return Box(np.minimum(lb, ub), np.maximum(lb, ub), name=self.name)

    def chebyshev_center(self) -> tuple[FloatArray, float]:
        """Return the centre and radius of the largest inscribed Euclidean ball (one LP).

        Returns
        -------
        center : numpy.ndarray, shape (n,)
        radius : float
            0.0 for a lower-dimensional (flat) non-empty set.

        Raises
        ------
        EmptySetError
            If the set is empty.
        UnboundedSetError
            If the set contains balls of every radius.
        """
        A, b = self.finite_rows()
        n = self.dim
        if A.shape[0] == 0:
            raise UnboundedSetError(
                f"{self._label()}.chebyshev_center: expected a set with a finite inscribed "
                "ball, found no active constraint (the whole space); add constraints."
            )
        norms = np.linalg.norm(A, axis=1)
        Aub = np.hstack([A, norms[:, None]])
        c = np.zeros(n + 1)
        c[-1] = -1.0
        r = _solve_lp(c, Aub, b, _free(n + 1), f"{self._label()}.chebyshev_center")
        if r.status == "infeasible":
            raise self._empty_error("chebyshev_center")
        if r.status == "unbounded":
            raise UnboundedSetError(
                f"{self._label()}.chebyshev_center: expected a finite inscribed ball, found "
                "balls of every radius inside the set; add constraints to bound it."
            )
        assert r.x is not None
        radius = float(r.x[-1])
        if radius < -1e-9:
            self._cache["empty"] = True
            raise self._empty_error("chebyshev_center")
        return r.x[:n].copy(), radius if radius > 0.0 else 0.0

    # ---------------------------------------------------------------- enumeration

    def vertices(self) -> FloatArray:
        """Return the vertices, one per row.

        The set is reduced to its affine hull (implicit equalities found with LPs) and the
        vertices are the facets of the polar of the set around its Chebyshev centre (Qhull,
        cddlib as the fallback).  Sets built by :meth:`from_vertices` know their vertices.

        Returns
        -------
        numpy.ndarray, shape (k, n)

        Raises
        ------
        EmptySetError
            If the set is empty.
        UnboundedSetError
            If the set is unbounded.
        """
        if "vertices" in self._cache:
            out: FloatArray = self._cache["vertices"].copy()  # callers may edit their copy
            return out
        if self.is_empty():
            raise self._empty_error("vertices")
        if not self.is_bounded():
            raise UnboundedSetError(
                f"{self._label()}.vertices: expected a bounded set, found it unbounded (it has "
                "rays); intersect it with a box first."
            )
        V = _dedupe(self._enumerate_vertices(depth=0))
        A, b = self.finite_rows()
        viol = float(np.max(A @ V.T - b[:, None], initial=0.0)) if V.shape[0] else np.inf
        if V.shape[0] == 0 or viol > 1e-7 * (1.0 + float(np.max(np.abs(V)))):
            raise SetError(
                f"{self._label()}.vertices: the enumerated vertices lie outside the set "
                f"(violation {viol:.3g}); expected them inside. The rows are probably nearly "
                "degenerate: call minimal() or rescale the set."
            )
        self._cache["vertices"] = _readonly(V.copy())
        return V

    def _enumerate_vertices(self, depth: int) -> FloatArray:
        """Vertices of a non-empty bounded set (reduce to the affine hull, then polar hull)."""
        A, b = self.finite_rows()
        norms = np.linalg.norm(A, axis=1)
        keep = norms > _ZERO_ROW
        A, b = A[keep] / norms[keep, None], b[keep] / norms[keep]
        x0, r = self.chebyshev_center()
        size = 1.0 + float(np.max(np.abs(x0))) + float(np.max(np.abs(b), initial=0.0))
        if r > 1e-9 * size or depth > 0:
            return _vertices_full_dim(A, b, x0, size)
        # flat set: find the implicit equalities (rows with zero slack everywhere)
        slack_max = b + np.array([self._support(-a) for a in A])
        E = slack_max <= 1e-8 * size
        if not np.any(E):
            return _vertices_full_dim(A, b, x0, size)
        x_p = np.linalg.lstsq(A[E], b[E], rcond=None)[0]
        Z = _null_space(A[E], rcond=1e-9)  # x = x_p + Z z
        if Z.shape[1] == 0:
            return x_p[None, :]
        Az, bz = A[~E] @ Z, b[~E] - A[~E] @ x_p
        nz = np.linalg.norm(Az, axis=1) > 1e-9
        Vz = Polytope(Az[nz], bz[nz])._enumerate_vertices(depth + 1)
        out: FloatArray = x_p + Vz @ Z.T
        return out

    def minimal(self, tol: float = TOLERANCES.equality) -> Polytope:
        """Return the same set with redundant rows removed (one LP per row).

        Rows with ``h = +inf`` and rows ``0 x <= h_i`` (``h_i >= 0``) are dropped; a row is
        redundant when maximising it over the other remaining rows does not exceed its right
        hand side by more than ``tol`` (on the unit-normalised row).  The kept rows keep their
        scaling.  An empty set becomes the canonical empty set ``0 x <= -1``.

        Parameters
        ----------
        tol : float
            Redundancy tolerance.

        Returns
        -------
        Polytope
        """
        A, b = self.finite_rows()
        n = self.dim
        if self.is_empty():
            return Polytope._empty(n, self.name)
        norms = np.linalg.norm(A, axis=1)
        nz = norms > _ZERO_ROW
        A, b, norms = A[nz], b[nz], norms[nz]
        An, bn = A / norms[:, None], b / norms
        # exact duplicates of direction: keep the tightest copy
        key = np.round(An, 12)
        order = np.lexsort(np.vstack([bn, key.T[::-1]]))
        first = np.ones(len(order), dtype=bool)
        if len(order) > 1:
            first[1:] = np.any(key[order[1:]] != key[order[:-1]], axis=1)
        keep = np.zeros(A.shape[0], dtype=bool)
        keep[order[first]] = True
        for i in np.flatnonzero(keep):
            keep[i] = False
            others = np.flatnonzero(keep)
            Aub = np.vstack([An[others], An[i]])
            bub = np.concatenate([bn[others], [bn[i] + 1.0]])
            r = _solve_lp(-An[i], Aub, bub, _free(n), f"{self._label()}.minimal")
            if r.status != "optimal" or -r.fun > bn[i] + tol:
                keep[i] = True
        return Polytope(A[keep], b[keep], name=self.name)

    # ---------------------------------------------------------------- set operations

    def linear_image(self, M: ArrayLike, c: ArrayLike | None = None) -> Polytope:
        """Return ``{M x + c : x in P}``.

        A square, well-conditioned ``M`` is applied exactly to the H-representation
        (``H M^{-1} y <= h + H M^{-1} c``, unbounded sets allowed).  Any other ``M`` maps the
        vertices and takes their convex hull in ``R^p`` (lower-dimensional images get equality
        rows, stored as two inequalities).

        Parameters
        ----------
        M : array_like, shape (p, n)
            Linear map.
        c : array_like, shape (p,), optional
            Offset (default zero).

        Returns
        -------
        Polytope
            A set in ``R^p``; the empty set maps to the empty set.

        Raises
        ------
        DimensionError
            If ``M`` or ``c`` has the wrong shape.
        UnboundedSetError
            If ``M`` is not square invertible and the set is unbounded.
        """
        Mm = _matrix(M, (None, self.dim), f"{self._label()}.linear_image(M)",
                     f"give a matrix with {self.dim} columns.")
        p = Mm.shape[0]
        if p == 0:
            raise DimensionError(
                f"{self._label()}.linear_image(M): expected M with at least one row, found "
                f"shape {_shape_str(Mm.shape)}; the image must live in R^p with p >= 1."
            )
        cv = np.zeros(p) if c is None else _vector(
            c, p, f"{self._label()}.linear_image(c)", "give one offset per row of M.")
        name = None if self.name is None else f"M({self.name})"
        if p == self.dim and np.linalg.cond(Mm) < 1e10:
            HMinv = np.linalg.solve(Mm.T, self.H.T).T
            with np.errstate(invalid="ignore"):
                h = self.h + HMinv @ cv
            h = np.where(np.isinf(self.h), np.inf, h)
            return Polytope(HMinv, h, name=name)
        if self.is_empty():
            return Polytope._empty(p, name)
        if not self.is_bounded():
            raise UnboundedSetError(
                f"{self._label()}.linear_image: expected a bounded set for a non-invertible "
                f"map of shape {_shape_str(Mm.shape)}, found an unbounded set; intersect it "
                "with a box first."
            )
        W = self.vertices() @ Mm.T + cv
        return Polytope.from_vertices(W, name=name)

    def preimage(self, M: ArrayLike, c: ArrayLike | None = None) -> Polytope:
        """Return ``{x : M x + c in P}``, i.e. ``H M x <= h - H c``.

        Parameters
        ----------
        M : array_like, shape (n, q)
            Linear map from ``R^q`` into the set's space.
        c : array_like, shape (n,), optional
            Offset (default zero).

        Returns
        -------
        Polytope
            A set in ``R^q``.
        """
        Mm = _matrix(M, (self.dim, None), f"{self._label()}.preimage(M)",
                     f"give a matrix with {self.dim} rows.")
        if Mm.shape[1] == 0:
            raise DimensionError(
                f"{self._label()}.preimage(M): expected M with at least one column, found "
                f"shape {_shape_str(Mm.shape)}; the preimage must live in R^q with q >= 1."
            )
        cv = np.zeros(self.dim) if c is None else _vector(
            c, self.dim, f"{self._label()}.preimage(c)", "give one offset per row of M.")
        h = np.where(np.isinf(self.h), np.inf, self.h - self.H @ cv)
        return Polytope(self.H @ Mm, h, name=None if self.name is None else f"pre({self.name})")

    def minkowski_sum(self, other: Polytope) -> Polytope:
        """Return ``P ⊕ Q = {x + y : x in P, y in Q}`` (vertex sums, then convex hull).

        Parameters
        ----------
        other : Polytope
            A set of the same dimension.

        Returns
        -------
        Polytope
            Empty if either operand is empty.

        Raises
        ------
        DimensionError
            If the dimensions differ.
        UnboundedSetError
            If an operand is unbounded.
        """
        self._check_dim(other, "Minkowski sum")
        name = self._combined_name(other, "+")
        if self.is_empty() or other.is_empty():
            return Polytope._empty(self.dim, name)
        for s in (self, other):
            if not s.is_bounded():
                raise UnboundedSetError(
                    f"Minkowski sum of {self._label()} and {other._label()}: expected bounded "
                    f"operands, found {s._label()} unbounded; intersect it with a box first."
                )
        V1, V2 = self.vertices(), other.vertices()
        S = (V1[:, None, :] + V2[None, :, :]).reshape(-1, self.dim)
        return Polytope.from_vertices(S, name=name)

    def __add__(self, other: Polytope) -> Polytope:
        """Alias of :meth:`minkowski_sum`."""
        return self.minkowski_sum(other)

    def pontryagin_difference(self, other: Polytope) -> Polytope:
        """Return ``P ⊖ Q = {x : x + Q ⊆ P}`` (rows ``h_i - support_Q(H_i)``).

        Parameters
        ----------
        other : Polytope
            The non-empty subtrahend, same dimension.

        Returns
        -------
        Polytope
            Same rows as ``self``; inactive rows stay inactive.

        Raises
        ------
        DimensionError
            If the dimensions differ.
        EmptySetError
            If ``other`` is empty, or if the result is empty.
        """
        self._check_dim(other, "Pontryagin difference")
        if other.is_empty():
            raise EmptySetError(
                f"Pontryagin difference {self._label()} ⊖ {other._label()}: expected a "
                f"non-empty subtrahend, found {other._label()} empty; check its constraints."
            )
        A, b = self.finite_rows()
        mask = np.isfinite(self.h)
        h = self.h.copy()
        if A.shape[0]:
            h[mask] = b - other.support_many(A)
        return self._finish_difference(other, self.H, h)

    def _finish_difference(self, other: Polytope, H: FloatArray, h: FloatArray) -> Polytope:
        name = self._combined_name(other, "-")
        if np.any(h == -np.inf):
            raise self._difference_empty(other)
        out = Polytope(H, h, name=name)
        if out.is_empty():
            raise self._difference_empty(other)
        return out

    def _difference_empty(self, other: Polytope) -> EmptySetError:
        return EmptySetError(
            f"Pontryagin difference {self._label()} ⊖ {other._label()}: expected a non-empty "
            f"result, found it empty ({other._label()} does not fit inside {self._label()} "
            "under any translation); shrink the subtracted set or enlarge the other one."
        )

    def __sub__(self, other: Polytope) -> Polytope:
        """Alias of :meth:`pontryagin_difference`."""
        return self.pontryagin_difference(other)

    def tighten(self, other: Polytope, M: ArrayLike | None = None) -> Polytope:
        """Return ``P ⊖ M Q = {x : x + M q in P for all q in Q}`` by support functions.

        Every active row ``a^T x <= b`` becomes ``a^T x <= b - h_Q(M^T a)``; all rows are passed
        to ``other.support_many`` at once (one call, so an implicitly known ``Q`` such as
        :class:`mgmpc.invariant.ImplicitTube` is never built). A :class:`Box` stays a Box.

        Parameters
        ----------
        other : Polytope
            The non-empty set ``Q`` (in ``R^q``).
        M : array_like, shape (n, q), optional
            Linear map applied to ``Q`` (default identity, then ``q = n``).

        Returns
        -------
        Polytope
            Same rows as ``self``; inactive rows stay inactive.

        Raises
        ------
        DimensionError
            If the shapes do not match.
        EmptySetError
            If ``other`` or the result is empty.
        """
        h = tightened_rhs(self.H, self.h, other, M, f"{self._label()}.tighten")
        out = _with_rhs(self, h)
        if out is None or out.is_empty():
            raise self._difference_empty(other)
        return out

    def intersect(self, other: Polytope) -> Polytope:
        """Return ``P ∩ Q`` (rows stacked, no redundancy removal).

        Parameters
        ----------
        other : Polytope
            A set of the same dimension.

        Returns
        -------
        Polytope
        """
        self._check_dim(other, "Intersection")
        return Polytope(np.vstack([self.H, other.H]), np.concatenate([self.h, other.h]),
                        name=self._combined_name(other, "&"))

    def __and__(self, other: Polytope) -> Polytope:
        """Alias of :meth:`intersect`."""
        return self.intersect(other)

    def contains_set(self, other: Polytope, tol: float = TOLERANCES.equality) -> bool:
        """Return whether ``other ⊆ self`` (support of ``other`` on every row of ``self``).

        Parameters
        ----------
        other : Polytope
            A set of the same dimension; the empty set is contained in everything.
        tol : float
            Absolute tolerance on each row.

        Returns
        -------
        bool
        """
        self._check_dim(other, "Containment test")
        if other.is_empty():
            return True
        A, b = self.finite_rows()
        if A.shape[0] == 0:
            return True
        return bool(np.all(other.support_many(A) <= b + tol))

    def equals(self, other: Polytope, tol: float = TOLERANCES.lp) -> bool:
        """Return whether the two sets are equal (mutual containment within ``tol``).

        Parameters
        ----------
        other : Polytope
            A set of the same dimension.
        tol : float
            Absolute tolerance on each row.

        Returns
        -------
        bool
        """
        return self.contains_set(other, tol) and other.contains_set(self, tol)

    def scaled(self, alpha: float) -> Polytope:
        """Return ``alpha P = {alpha x : x in P}`` for ``alpha > 0``.

        Parameters
        ----------
        alpha : float
            Positive finite factor.

        Returns
        -------
        Polytope
        """
        a = self._check_alpha(alpha)
        return Polytope(self.H, a * self.h, name=self.name)

    def _check_alpha(self, alpha: float) -> float:
        a = float(alpha)
        if not (np.isfinite(a) and a > 0):
            raise SetError(
                f"{self._label()}.scaled: expected a finite factor alpha > 0, found {alpha}; "
                "use linear_image(-I) to reflect a set."
            )
        return a

    def __repr__(self) -> str:
        label = repr(self.name) if self.name else "unnamed"
        return f"Polytope({label}, {self.n_constraints} constraints in R^{self.dim})"


def tightened_rhs(H: FloatArray, h: FloatArray, other: Polytope, M: ArrayLike | None,
                  what: str) -> FloatArray:
    """``h_i - h_Q(M^T H_i)`` on the finite rows (``+inf`` rows unchanged), one support call.

    Parameters
    ----------
    H : numpy.ndarray, shape (k, n)
        Rows.
    h : numpy.ndarray, shape (k,)
        Right-hand sides (``+inf`` for inactive rows).
    other : Polytope
        ``Q``, non-empty.
    M : array_like, shape (n, q), optional
        Map applied to ``Q`` (identity by default).
    what : str
        Context for messages.

    Returns
    -------
    numpy.ndarray, shape (k,)

    Raises
    ------
    DimensionError
        If the shapes do not match.
    EmptySetError
        If ``other`` is empty.
    """
    n = H.shape[1]
    Mm = np.eye(n) if M is None else _matrix(M, (n, other.dim), f"{what}(M)",
                                             f"give {n} rows and {other.dim} columns.")
    if M is None and other.dim != n:
        raise DimensionError(
            f"{what}: expected a subtrahend in R^{n}, found R^{other.dim}; pass M to map it."
        )
    if other.is_empty():
        raise EmptySetError(
            f"{what}: expected a non-empty subtrahend, found {other._label()} empty; check its "
            "constraints."
        )
    fin = np.isfinite(h)
    out = np.array(h, dtype=float, copy=True)
    if fin.any():
        out[fin] = h[fin] - other.support_many(H[fin] @ Mm)
    return out


def _with_rhs(S: Polytope, h: FloatArray) -> Polytope | None:
    """``S``'s rows with new right-hand sides: a Box stays a Box (``None`` if it crosses)."""
    if isinstance(S, Box):
        n = S.dim
        lb, ub = -h[n:], h[:n]
        if np.any(lb > ub):
            return None
        return Box(lb, ub, name=S.name)
    return Polytope(S.H, h, name=S.name)


# --------------------------------------------------------------------------------------------
# Box
# --------------------------------------------------------------------------------------------


class Box(Polytope):
    """Axis-aligned box ``{x : lb <= x <= ub}`` with ``H = [I; -I]``, ``h = [ub; -lb]``.

    Bounds may be infinite (``lb = -inf`` / ``ub = +inf`` make the row inactive).  Most queries
    have analytic fast paths; results that are boxes again are returned as :class:`Box`.

    Parameters
    ----------
    lb, ub : array_like, shape (n,)
        Lower and upper bounds, ``lb <= ub`` elementwise.
    name : str, optional
        Name of the set.

    Attributes
    ----------
    lb, ub : numpy.ndarray, shape (n,)
        Read-only bounds.

    Raises
    ------
    DimensionError
        If ``lb`` and ``ub`` are not vectors of one common length ``n >= 1``.
    SetError
        If a bound is NaN, or ``lb = +inf`` / ``ub = -inf``.
    EmptySetError
        If ``lb[i] > ub[i]`` for some index ``i``.
    """

    lb: FloatArray
    ub: FloatArray

    def __init__(self, lb: ArrayLike, ub: ArrayLike, *, name: str | None = None) -> None:
        lo = np.array(lb, dtype=float, copy=True)
        hi = np.array(ub, dtype=float, copy=True)
        label = f"Box '{name}'" if name else "unnamed Box"
        if lo.ndim != 1 or lo.shape[0] < 1 or hi.shape != lo.shape:
            raise DimensionError(
                f"{label}: expected lb and ub of one common shape (n,), found lb "
                f"{_shape_str(lo.shape)} and ub {_shape_str(hi.shape)}; give one bound per "
                "coordinate in each."
            )
        if np.any(np.isnan(lo) | np.isnan(hi) | (lo == np.inf) | (hi == -np.inf)):
            raise SetError(
                f"{label}: expected lb < +inf and ub > -inf without NaN, found lb={lo} and "
                f"ub={hi}; use -inf/+inf only for missing lower/upper bounds."
            )
        if np.any(lo > hi):
            i = int(np.flatnonzero(lo > hi)[0])
            raise EmptySetError(
                f"{label}: expected lb <= ub, found lb[{i}] = {lo[i]} > ub[{i}] = {hi[i]}; "
                "swap or correct the bounds."
            )
        n = lo.shape[0]
        eye = np.eye(n)
        super().__init__(np.vstack([eye, -eye]), np.concatenate([hi, -lo]), name=name)
        self.lb = _readonly(lo)
        self.ub = _readonly(hi)

    # ---------------------------------------------------------------- membership

    def contains(self, x: ArrayLike, tol: float = TOLERANCES.equality) -> bool:
        """Return whether ``lb - tol <= x <= ub + tol`` (see :meth:`Polytope.contains`)."""
        xv = _vector(x, self.dim, f"{self._label()}.contains(x)", "pass one value per coordinate.")
        return bool(np.all((xv >= self.lb - tol) & (xv <= self.ub + tol)))

    def contains_points(self, X: ArrayLike, tol: float = TOLERANCES.equality) -> BoolArray:
        """Vectorised :meth:`contains` (see :meth:`Polytope.contains_points`)."""
        P = _matrix(X, (None, self.dim), f"{self._label()}.contains_points(X)",
                    "pass one point per row.")
        return np.all((self.lb - tol <= P) & (self.ub + tol >= P), axis=1)

    # ---------------------------------------------------------------- analytic queries

    def support(self, a: ArrayLike) -> float:
        """Return ``sum_i max(a_i lb_i, a_i ub_i)`` (see :meth:`Polytope.support`)."""
        av = _vector(a, self.dim, f"{self._label()}.support(a)", "pass one value per coordinate.")
        return float(self._support_rows(av[None, :])[0])

    def _support(self, a: FloatArray) -> float:
        return float(self._support_rows(a[None, :])[0])

    def _support_rows(self, D: FloatArray) -> FloatArray:
        with np.errstate(invalid="ignore"):
            val = np.where(D > 0, D * self.ub, np.where(D < 0, D * self.lb, 0.0))
        out: FloatArray = val.sum(axis=1)
        return out

    def support_many(self, A: ArrayLike) -> FloatArray:
        """Analytic :meth:`Polytope.support_many`."""
        D = _matrix(A, (None, self.dim), f"{self._label()}.support_many(A)",
                    "pass one direction per row.")
        return self._support_rows(D)

    def is_empty(self) -> bool:
        """Return False (a box is never empty: ``lb <= ub`` is checked on construction)."""
        return False

    def is_bounded(self) -> bool:
        """Return whether all bounds are finite."""
        return bool(np.all(np.isfinite(self.lb) & np.isfinite(self.ub)))

    def bounding_box(self) -> Box:
        """Return the box itself (it is immutable); raise if it is unbounded."""
        if not self.is_bounded():
            raise UnboundedSetError(
                f"{self._label()}.bounding_box: expected a bounded set, found infinite bounds "
                f"at coordinates {np.flatnonzero(~(np.isfinite(self.lb) & np.isfinite(self.ub)))}"
                "; give finite bounds."
            )
        return self

    def chebyshev_center(self) -> tuple[FloatArray, float]:
        """Return the centre and half the smallest side (see :meth:`Polytope.chebyshev_center`).

        For coordinates with one infinite bound the centre coordinate is the valid one closest
        to zero; for doubly infinite coordinates it is 0.
        """
        width = self.ub - self.lb
        radius = float(np.min(width)) / 2.0
        if not np.isfinite(radius):
            raise UnboundedSetError(
                f"{self._label()}.chebyshev_center: expected a set with a finite inscribed "
                "ball, found no coordinate with two finite bounds; give finite bounds."
            )
        finite = np.isfinite(width)
        with np.errstate(invalid="ignore"):
            mid = 0.5 * (self.lb + self.ub)
        center = np.clip(0.0, self.lb + radius, self.ub - radius)
        center = np.where(finite, mid, center)
        return center, radius

    def vertices(self) -> FloatArray:
        """Return the ``2^k`` corners (``k`` = number of non-degenerate sides).

        Raises
        ------
        UnboundedSetError
            If a bound is infinite.
        SetError
            If there are more than :data:`MAX_BOX_VERTICES` corners.
        """
        if not self.is_bounded():
            raise UnboundedSetError(
                f"{self._label()}.vertices: expected a bounded set, found infinite bounds; "
                "give finite bounds."
            )
        flat = self.lb == self.ub
        k = int(np.sum(~flat))
        if 2**k > MAX_BOX_VERTICES:
            raise SetError(
                f"{self._label()}.vertices: expected at most {MAX_BOX_VERTICES} corners, found "
                f"2^{k}; use support functions (support_many) instead of vertices."
            )
        bits = ((np.arange(2**k)[:, None] >> np.arange(k - 1, -1, -1)) & 1).astype(bool)
        V = np.tile(self.lb, (bits.shape[0], 1))
        free = np.flatnonzero(~flat)
        V[:, free] = np.where(bits, self.ub[free], self.lb[free])
        return V

    def minimal(self, tol: float = TOLERANCES.equality) -> Polytope:
        """Return the finite rows (none of them is redundant in a non-empty box)."""
        A, b = self.finite_rows()
        return Polytope(A, b, name=self.name)

    # ---------------------------------------------------------------- set operations

    def minkowski_sum(self, other: Polytope) -> Polytope:
        """Box ⊕ Box is the box of summed bounds; other operands use the general path."""
        if isinstance(other, Box):
            self._check_dim(other, "Minkowski sum")
            return Box(self.lb + other.lb, self.ub + other.ub,
                       name=self._combined_name(other, "+"))
        return super().minkowski_sum(other)

    def pontryagin_difference(self, other: Polytope) -> Polytope:
        """Box ⊖ Q is the box ``[lb - min_Q x, ub - max_Q x]`` (analytic when Q is a Box)."""
        self._check_dim(other, "Pontryagin difference")
        if other.is_empty():
            return super().pontryagin_difference(other)  # raises the common message
        n = self.dim
        if isinstance(other, Box):
            olb, oub = other.lb, other.ub
        else:
            eye = np.eye(n)
            s = other.support_many(np.vstack([eye, -eye]))
            olb, oub = -s[n:], s[:n]
        with np.errstate(invalid="ignore"):
            ub = np.where(self.ub == np.inf, np.inf, self.ub - oub)
            lb = np.where(self.lb == -np.inf, -np.inf, self.lb - olb)
        if np.any(np.isnan(ub) | np.isnan(lb) | (ub == -np.inf) | (lb == np.inf) | (lb > ub)):
            raise self._difference_empty(other)
        return Box(lb, ub, name=self._combined_name(other, "-"))

    def intersect(self, other: Polytope) -> Polytope:
        """Box ∩ Box is a Box (or a general empty Polytope if they do not meet)."""
        if isinstance(other, Box):
            self._check_dim(other, "Intersection")
            lb, ub = np.maximum(self.lb, other.lb), np.minimum(self.ub, other.ub)
            name = self._combined_name(other, "&")
            if np.any(lb > ub):
                return Polytope._empty(self.dim, name)
            return Box(lb, ub, name=name)
        return super().intersect(other)

    def linear_image(self, M: ArrayLike, c: ArrayLike | None = None) -> Polytope:
        """Like :meth:`Polytope.linear_image`; a scaled permutation ``M`` gives a Box."""
        Mm = np.asarray(M, dtype=float)
        if Mm.ndim == 2 and Mm.shape == (self.dim, self.dim):
            nz = Mm != 0
            if np.all(nz.sum(axis=0) == 1) and np.all(nz.sum(axis=1) == 1):
                cv = np.zeros(self.dim) if c is None else _vector(
                    c, self.dim, f"{self._label()}.linear_image(c)",
                    "give one offset per row of M.")
                j = np.argmax(nz, axis=1)  # y_i = M[i, j_i] x_{j_i} + c_i
                g = Mm[np.arange(self.dim), j]
                a, b = g * self.lb[j], g * self.ub[j]
                name = None if self.name is None else f"M({self.name})"
                return Box(np.minimum(a, b) + cv, np.maximum(a, b) + cv, name=name)
        return super().linear_image(M, c)

    def scaled(self, alpha: float) -> Box:
        """Return the box ``[alpha lb, alpha ub]``."""
        a = self._check_alpha(alpha)
        return Box(a * self.lb, a * self.ub, name=self.name)

    def __repr__(self) -> str:
        label = repr(self.name) if self.name else "unnamed"
        fmt = {"float_kind": lambda v: f"{v:g}"}
        lo = np.array2string(self.lb, formatter=fmt, threshold=8)  # type: ignore[arg-type]
        hi = np.array2string(self.ub, formatter=fmt, threshold=8)  # type: ignore[arg-type]
        return f"Box({label}, R^{self.dim}, lb={lo}, ub={hi})"


def as_polytope(s: Polytope) -> Polytope:
    """Return ``s`` as a :class:`Polytope` (identity; a typing helper).

    Parameters
    ----------
    s : Polytope
        The set.

    Returns
    -------
    Polytope

    Raises
    ------
    SetError
        If ``s`` is not a Polytope.
    """
    if not isinstance(s, Polytope):
        raise SetError(
            f"as_polytope: expected a Polytope (or Box), found {type(s).__name__}; build one "
            "with Polytope(H, h) or Box(lb, ub)."
        )
    return s


# --------------------------------------------------------------------------------------------
# time-varying sets
# --------------------------------------------------------------------------------------------


@dataclass(frozen=True)
class TimeWindow:
    """A set that must hold during the closed interval ``[t_start, t_end]`` of absolute time.

    Parameters
    ----------
    t_start, t_end : float
        Interval ends (seconds of absolute time), ``t_start <= t_end``; may be infinite.
    set : Polytope
        The extra constraints active in the window.

    Raises
    ------
    SetError
        If ``t_end < t_start``, an end is NaN, or ``set`` is not a Polytope.
    """

    t_start: float
    t_end: float
    set: Polytope

    def __post_init__(self) -> None:
        t0, t1 = float(self.t_start), float(self.t_end)
        if np.isnan(t0) or np.isnan(t1) or t1 < t0:
            raise SetError(
                f"TimeWindow: expected t_start <= t_end, found t_start={self.t_start} and "
                f"t_end={self.t_end}; give the window's interval of absolute time in order."
            )
        if not isinstance(self.set, Polytope):
            raise SetError(
                f"TimeWindow [{t0:g}, {t1:g}]: expected a Polytope as set, found "
                f"{type(self.set).__name__}; build one with Polytope(H, h) or Box(lb, ub)."
            )
        object.__setattr__(self, "t_start", t0)
        object.__setattr__(self, "t_end", t1)

    def active(self, t: ArrayLike, tol: float = TOLERANCES.equality) -> BoolArray:
        """Return ``t_start - tol <= t <= t_end + tol`` elementwise.

        Parameters
        ----------
        t : array_like
            Absolute time(s), any shape.
        tol : float
            Tolerance on both ends.

        Returns
        -------
        numpy.ndarray of bool, same shape as ``t``
        """
        tv = np.asarray(t, dtype=float)
        return np.asarray((tv >= self.t_start - tol) & (tv <= self.t_end + tol), dtype=bool)


class TimeVaryingSet:
    """A base polytope plus windows of absolute time in which extra constraints hold.

    These are the paper's obstacles: during a window the state must also satisfy the
    window's set (for example ``0.4 <= p_y`` while an obstacle occupies ``p_y < 0.4``).

    Parameters
    ----------
    base : Polytope
        Constraints that hold at all times.
    windows : sequence of TimeWindow
        Extra constraints with their time intervals.
    name : str, optional
        Name of the set.

    Attributes
    ----------
    base : Polytope
    windows : tuple of TimeWindow
    name : str or None

    Raises
    ------
    DimensionError
        If a window's set does not live in the base's space.
    SetError
        If ``base`` is not a Polytope or a window is not a TimeWindow.
    """

    def __init__(
        self, base: Polytope, windows: Sequence[TimeWindow] = (), *, name: str | None = None
    ) -> None:
        self.name = None if name is None else str(name)
        label = self._label()
        if not isinstance(base, Polytope):
            raise SetError(
                f"{label}: expected a Polytope as base, found {type(base).__name__}; build one "
                "with Polytope(H, h) or Box(lb, ub)."
            )
        wins = tuple(windows)
        for j, w in enumerate(wins):
            if not isinstance(w, TimeWindow):
                raise SetError(
                    f"{label}: expected TimeWindow objects, found {type(w).__name__} at "
                    f"windows[{j}]; wrap it as TimeWindow(t_start, t_end, set)."
                )
            if w.set.dim != base.dim:
                raise DimensionError(
                    f"{label}: expected windows[{j}].set in R^{base.dim} like the base, found "
                    f"R^{w.set.dim}; give the window constraints on the full state."
                )
        self.base: Polytope = base
        self.windows: tuple[TimeWindow, ...] = wins
        self._stack: tuple[FloatArray, FloatArray, NDArray[np.int_]] | None = None

    def _label(self) -> str:
        return f"TimeVaryingSet '{self.name}'" if self.name else "unnamed TimeVaryingSet"

    @property
    def dim(self) -> int:
        """Dimension of the space."""
        return self.base.dim

    def at(self, t: float) -> Polytope:
        """Return the set at absolute time ``t``: the base intersected with active windows.

        Parameters
        ----------
        t : float
            Absolute time.

        Returns
        -------
        Polytope
            The base itself when no window is active.
        """
        out = self.base
        for w in self.windows:
            if bool(w.active(t)):
                out = out.intersect(w.set)
        return out

    def stacked(self) -> tuple[FloatArray, FloatArray, NDArray[np.int_]]:
        """Return all rows: base rows first, then each window's rows in order.

        Returns
        -------
        H_all : numpy.ndarray, shape (M, n)
        h_all : numpy.ndarray, shape (M,)
        owner : numpy.ndarray of int, shape (M,)
            -1 for base rows, ``j`` for the rows of window ``j``.
        """
        if self._stack is None:
            sets = [self.base] + [w.set for w in self.windows]
            H = np.vstack([s.H for s in sets])
            h = np.concatenate([s.h for s in sets])
            owner = np.concatenate(
                [np.full(s.n_constraints, j - 1, dtype=int) for j, s in enumerate(sets)]
            )
            H.setflags(write=False)
            h.setflags(write=False)
            owner.setflags(write=False)
            self._stack = (H, h, owner)
        return self._stack

    def rhs(self, times: ArrayLike, tol: float = TOLERANCES.equality) -> FloatArray:
        """Return the right-hand sides of :meth:`stacked` rows at each time.

        Parameters
        ----------
        times : array_like, shape (T,)
            Absolute times (a scalar counts as ``T = 1``).
        tol : float
            Tolerance of the window ends (see :meth:`TimeWindow.active`).

        Returns
        -------
        numpy.ndarray, shape (T, M)
            ``h_all`` where the owning window is active (base rows always), ``+inf`` elsewhere.
        """
        tv = np.asarray(times, dtype=float)
        if tv.ndim == 0:
            tv = tv.reshape(1)
        if tv.ndim != 1:
            raise DimensionError(
                f"{self._label()}.rhs(times): expected shape (T,), found "
                f"{_shape_str(tv.shape)}; pass a 1-D array of absolute times."
            )
        _, h, owner = self.stacked()
        starts = np.array([w.t_start for w in self.windows], dtype=float)
        ends = np.array([w.t_end for w in self.windows], dtype=float)
        act = (tv[:, None] >= starts[None, :] - tol) & (tv[:, None] <= ends[None, :] + tol)
        act = np.hstack([np.ones((tv.shape[0], 1), dtype=bool), act])  # column 0: base
        mask = act[:, owner + 1]
        return np.where(mask, h[None, :], np.inf)

    def contains(self, x: ArrayLike, t: float, tol: float = TOLERANCES.equality) -> bool:
        """Return whether ``x`` lies in the set at time ``t`` (rows within ``tol``).

        Parameters
        ----------
        x : array_like, shape (n,)
        t : float
        tol : float

        Returns
        -------
        bool
        """
        return self._residual(x, t) <= tol

    def violation(self, x: ArrayLike, t: float) -> float:
        """Return ``max(0, max_i (H_all x - rhs(t))_i)``.

        Parameters
        ----------
        x : array_like, shape (n,)
        t : float

        Returns
        -------
        float
        """
        return max(0.0, self._residual(x, t))

    def _residual(self, x: ArrayLike, t: float) -> float:
        xv = _vector(x, self.dim, f"{self._label()}(x)", "pass one value per coordinate.")
        H, _, _ = self.stacked()
        if H.shape[0] == 0:
            return -np.inf
        return float(np.max(H @ xv - self.rhs(np.array([float(t)]))[0]))

    def map_sets(
        self, fn: Callable[[Polytope], Polytope], *, windows_only: bool = False
    ) -> TimeVaryingSet:
        """Apply ``fn`` to the base (unless ``windows_only``) and to every window's set.

        Parameters
        ----------
        fn : callable
            Maps a Polytope to a Polytope of the same dimension.
        windows_only : bool
            Leave the base unchanged.

        Returns
        -------
        TimeVaryingSet
        """
        base = self.base if windows_only else fn(self.base)
        wins = [TimeWindow(w.t_start, w.t_end, fn(w.set)) for w in self.windows]
        return TimeVaryingSet(base, wins, name=self.name)

    def tighten_windows(self, margin: float | ArrayLike) -> TimeVaryingSet:
        """Tighten every window row that cuts the base by ``margin`` (on both sides of a band).

        A window row ``a_i x <= h_i`` *cuts* the base when ``h_i < base.support(a_i) - eps``
        (``eps = 1e-9 (1 + |support|)``, to absorb LP round-off); such a row becomes
        ``h_i - margin * ||a_i||_2`` for a scalar ``margin`` (the obstacle grows by a Euclidean
        ball) or ``h_i - |a_i| · margin`` for a vector ``margin`` of shape ``(n,)`` (it grows
        by the box ``[-margin, margin]``).  Rows that do not cut the base (for example
        ``p_y <= 1`` when the base already says ``p_y <= 1``) and inactive rows are left
        unchanged, so the outer limits of the state space are not tightened twice.  The base
        is unchanged.  Box windows stay boxes.

        Parameters
        ----------
        margin : float or array_like, shape (n,)
            Non-negative margin.

        Returns
        -------
        TimeVaryingSet

        Raises
        ------
        DimensionError
            If a vector margin does not have shape ``(n,)``.
        SetError
            If the margin is negative or not finite.
        EmptySetError
            If the base is empty, or a tightened window leaves no point of the base.
        """
        mv = np.asarray(margin, dtype=float)
        if mv.ndim != 0:
            mv = _vector(mv, self.dim, f"{self._label()}.tighten_windows(margin)",
                         "pass a scalar or one margin per coordinate.")
        if not (np.all(np.isfinite(mv)) and np.all(mv >= 0)):
            raise SetError(
                f"{self._label()}.tighten_windows: expected a finite margin >= 0, found "
                f"{mv}; pass the (non-negative) obstacle enlargement."
            )
        new_windows = []
        for j, w in enumerate(self.windows):
            S = w.set
            h = S.h.copy()
            fin = np.flatnonzero(np.isfinite(h))
            if fin.size:
                A = S.H[fin]
                sb = self.base.support_many(A)
                cuts = h[fin] < sb - 1e-9 * (1.0 + np.abs(np.where(np.isfinite(sb), sb, 0.0)))
                # scalar: Euclidean ball of radius margin; vector: box [-margin, margin]
                shift = float(mv) * np.linalg.norm(A, axis=1) if mv.ndim == 0 else np.abs(A) @ mv
                h[fin] = np.where(cuts, h[fin] - shift, h[fin])
            new_set = _with_rhs(S, h)
            if new_set is None or self.base.intersect(Polytope(S.H, h)).is_empty():
                raise EmptySetError(
                    f"{self._label()}.tighten_windows: expected window {j} "
                    f"([{w.t_start:g}, {w.t_end:g}] s, {S._label()}) to keep points of the base "
                    f"after tightening by {mv}, found it empty; use a smaller margin or "
                    "check the obstacle geometry."
                )
            new_windows.append(TimeWindow(w.t_start, w.t_end, new_set))
        return TimeVaryingSet(self.base, new_windows, name=self.name)

    def pontryagin_difference(self, other: Polytope) -> TimeVaryingSet:
        """Apply :meth:`Polytope.pontryagin_difference` to the base and every window set.

        Parameters
        ----------
        other : Polytope

        Returns
        -------
        TimeVaryingSet
        """
        return self.map_sets(lambda s: s.pontryagin_difference(other))

    def tighten(self, other: Polytope, M: ArrayLike | None = None) -> TimeVaryingSet:
        """Return ``X ⊖ M Q`` on the base and on every window (support functions, one call).

        The rows of the base and of all windows (:meth:`stacked`) are tightened together with
        :func:`tightened_rhs`; Box windows stay boxes. Each tightened window must keep a point
        of the tightened base.

        Parameters
        ----------
        other : Polytope
            The non-empty set ``Q``.
        M : array_like, shape (n, q), optional
            Linear map applied to ``Q`` (identity by default).

        Returns
        -------
        TimeVaryingSet

        Raises
        ------
        EmptySetError
            If the tightened base is empty, or a tightened window leaves no point of it (the
            message names the window and its interval).
        """
        label = self._label()
        H, h, owner = self.stacked()
        hn = tightened_rhs(H, h, other, M, f"{label}.tighten")
        base = _with_rhs(self.base, hn[owner == -1])
        if base is None or base.is_empty():
            raise EmptySetError(
                f"{label}.tighten: expected a non-empty result, found the tightened base empty "
                f"({other._label()} does not fit inside {self.base._label()}); shrink the "
                "subtracted set or enlarge the base."
            )
        wins = []
        for j, w in enumerate(self.windows):
            Wn = _with_rhs(w.set, hn[owner == j])
            if Wn is None or base.intersect(Wn).is_empty():
                raise EmptySetError(
                    f"{label}.tighten: expected time window {j} ([{w.t_start:g}, "
                    f"{w.t_end:g}] s) to keep a point of the tightened base, found none; "
                    f"{other._label()} does not fit in the free space of that window. Shrink "
                    "the subtracted set or relax the window."
                )
            wins.append(TimeWindow(w.t_start, w.t_end, Wn))
        return TimeVaryingSet(base, wins, name=self.name)

    def intersect_base(self, other: Polytope) -> TimeVaryingSet:
        """Return the same windows over the base ``base ∩ other``.

        Parameters
        ----------
        other : Polytope

        Returns
        -------
        TimeVaryingSet
        """
        return TimeVaryingSet(self.base.intersect(other), self.windows, name=self.name)

    def __repr__(self) -> str:
        label = repr(self.name) if self.name else "unnamed"
        return (f"TimeVaryingSet({label}, base={self.base!r}, "
                f"{len(self.windows)} window{'s' if len(self.windows) != 1 else ''})")


# --------------------------------------------------------------------------------------------
class Ellipsoid:
    """The ellipsoid ``{c + L u : ||u||_2 <= 1}`` (a Euclidean ball when ``L = r I``).

    Its checks are exact: the support function is ``a'c + ||L'a||_2``, membership of a point is
    ``||L^-1 (x - c)||_2 <= 1`` (a least-squares solve, so a flat ``L`` is handled), containment
    in a polytope compares support functions row by row, containment of a bounded polytope
    checks its vertices (a convex function is largest at one), and whether it meets a polytope
    is one SOCP (cvxpy).

    Parameters
    ----------
    center : array_like, shape (n,)
        ``c``.
    L : array_like, shape (n, k)
        The shape matrix (any rank).
    name : str, optional
        For messages.

    Raises
    ------
    SetError
        Non-finite data or mismatched shapes.
    """

    def __init__(self, center: ArrayLike, L: ArrayLike, *, name: str | None = None) -> None:
        c = np.asarray(center, float).reshape(-1)
        Lm = np.asarray(L, float)
        if Lm.ndim != 2 or Lm.shape[0] != c.size:
            raise SetError(f"Ellipsoid: L must be a matrix with {c.size} rows (one per "
                           f"coordinate of the centre), found shape {Lm.shape}.")
        if not (np.all(np.isfinite(c)) and np.all(np.isfinite(Lm))):
            raise SetError("Ellipsoid: centre and shape matrix must be finite numbers.")
        self.center, self.L, self.name = c, Lm, name

    @classmethod
    def ball(cls, center: ArrayLike, radius: float, *, name: str | None = None) -> Ellipsoid:
        """``{x : ||x - center||_2 <= radius}``.

        Parameters
        ----------
        center : array_like
            The centre.
        radius : float
            ``>= 0``.
        name : str, optional
            For messages.

        Returns
        -------
        Ellipsoid
        """
        c = np.asarray(center, float).reshape(-1)
        if not (np.isfinite(radius) and radius >= 0):
            raise SetError(f"Ellipsoid.ball: radius must be a finite number >= 0, found {radius}.")
        return cls(c, radius * np.eye(c.size), name=name)

    @property
    def dim(self) -> int:
        """Dimension of the ambient space."""
        return int(self.center.size)

    def support(self, a: ArrayLike) -> float:
        """``max {a'x : x in E} = a'c + ||L'a||_2`` (exact).

        Parameters
        ----------
        a : array_like
            Direction.

        Returns
        -------
        float
        """
        a = np.asarray(a, float).reshape(-1)
        return float(a @ self.center + np.linalg.norm(self.L.T @ a))

    def support_many(self, A: ArrayLike) -> FloatArray:
        """:meth:`support` for every row of ``A``.

        Parameters
        ----------
        A : array_like, shape (m, n)
            Directions.

        Returns
        -------
        numpy.ndarray, shape (m,)
        """
        A = np.atleast_2d(np.asarray(A, float))
        return np.asarray(A @ self.center + np.linalg.norm(A @ self.L, axis=1), float)

    def contains(self, x: ArrayLike, tol: float = 1e-9) -> bool:
        """Whether ``x`` lies in the ellipsoid (within ``tol`` in the norm of ``u``).

        Parameters
        ----------
        x : array_like
            The point.
        tol : float
            Tolerance.

        Returns
        -------
        bool
        """
        d = np.asarray(x, float).reshape(-1) - self.center
        u, *_ = np.linalg.lstsq(self.L, d, rcond=None)
        if np.linalg.norm(self.L @ u - d) > tol * max(1.0, float(np.linalg.norm(d))):
            return False  # outside the range of a flat L
        return bool(np.linalg.norm(u) <= 1.0 + tol)

    def inside(self, P: Polytope, tol: float = 1e-9) -> bool:
        """Whether the ellipsoid lies in the polytope ``P`` (support functions, exact).

        Parameters
        ----------
        P : Polytope
            The outer set.
        tol : float
            Tolerance on each row.

        Returns
        -------
        bool
        """
        H, h = P.finite_rows()
        return bool(np.all(self.support_many(H) <= h + tol)) if H.size else True

    def contains_polytope(self, P: Polytope, tol: float = 1e-9) -> bool:
        """Whether the bounded polytope ``P`` lies in the ellipsoid (its vertices, exact).

        Parameters
        ----------
        P : Polytope
            The inner set (must be bounded).
        tol : float
            Tolerance.

        Returns
        -------
        bool
        """
        return all(self.contains(v, tol) for v in P.vertices())

    def intersects(self, P: Polytope) -> bool:
        """Whether the ellipsoid meets the polytope ``P`` (one SOCP through cvxpy).

        Parameters
        ----------
        P : Polytope
            The other set.

        Returns
        -------
        bool
        """
        import cvxpy as cp

        u = cp.Variable(self.L.shape[1])
        H, h = P.finite_rows()
        x = self.center + self.L @ u
        cons = [cp.norm(u, 2) <= 1] + ([H @ x <= h] if H.size else [])
        prob = cp.Problem(cp.Minimize(0), cons)
        prob.solve(solver=cp.CLARABEL)
        return prob.status in ("optimal", "optimal_inaccurate")

    def inner_box(self) -> Box:
        """The largest box centred at ``c`` inside the ball ``||x - c|| <= r`` that the
        ellipsoid contains (half-width ``r / sqrt(n)``, ``r`` its smallest semi-axis): a
        polytope inside the ellipsoid, for constructions that need polytopes.

        Returns
        -------
        Box
        """
        n = self.dim
        sv = np.linalg.svd(self.L, compute_uv=False)
        r = float(sv.min()) if sv.size == n else 0.0
        half = r / np.sqrt(n) if n else 0.0
        return Box(self.center - half, self.center + half, name=f"inner box of {self.name or 'ellipsoid'}")

    def __repr__(self) -> str:
        return f"Ellipsoid({self.name!r}, dim={self.dim})"
