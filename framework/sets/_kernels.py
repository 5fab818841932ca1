"""Numerical kernels of :mod:`mgmpc.sets`: LPs, convex hulls, vertex enumeration, small helpers.

Linear programs are solved with HiGHS (:func:`mgmpc.lp.solve_lp`).  Facet enumeration (convex
hulls) and vertex enumeration reduce the problem to its affine hull and condition it.  Small
problems are then solved without Qhull, so that loading a problem file does not import
:mod:`scipy` (about 0.3 s of start-up):

* the facets of a planar cloud by Andrew's monotone chain, those of a box's image (a zonotope)
  from the generators (:func:`_zonotope`);
* the vertices of ``{A x <= b}`` in the plane by the same chain on the polar points, in three or
  more dimensions by solving every ``n``-subset of rows when there are at most
  :data:`MAX_ROW_SUBSETS` of them.

Larger problems use Qhull (:mod:`scipy.spatial`) with cddlib (``pycddlib-standalone``, module
:mod:`cdd`) as the fallback: cddlib's floating-point arithmetic was measured to drop facets
silently on degenerate inputs such as Minkowski sums of thin boxes, and its exact (GMP) variant
is not part of ``pycddlib-standalone`` (docs/design-notes.md, note 9).  Facets are returned in
one canonical order (:func:`_canonical_rows`), whichever route found them.

These are private helpers of the set classes; :mod:`mgmpc.sets` re-exports them under their
old names.
"""

from __future__ import annotations

from itertools import combinations
from math import comb
from typing import Any

import numpy as np
from numpy.typing import ArrayLike, NDArray

from mgmpc.errors import DimensionError, SetError
from mgmpc.lp import LPResult, solve_lp

FloatArray = NDArray[np.float64]
BoolArray = NDArray[np.bool_]

_ZERO_ROW = 1e-12  # rows with a smaller norm are treated as 0 x <= h_i

#: Vertex enumeration in three or more dimensions solves every ``n``-subset of the rows (one
#: small linear system each) up to this many subsets, and uses Qhull above it.
MAX_ROW_SUBSETS = 4096
#: The facets of a zonotope in ``R^d`` come from every ``(d-1)``-subset of its generators up to
#: this many subsets (Qhull on its vertices above it).
MAX_GENERATOR_SUBSETS = 4096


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


#: the former name of the LPs' result here: the one :class:`mgmpc.lp.LPResult`
_LPResult = LPResult


def _solve_lp(
    c: FloatArray,
    A: FloatArray | None,
    b: FloatArray | None,
    bounds: Any,
    what: str,
) -> LPResult:
    """Minimise ``c^T x`` s.t. ``A x <= b`` (:func:`mgmpc.lp.solve_lp`, HiGHS); an outcome other
    than optimal, infeasible or unbounded is a :class:`~mgmpc.errors.SetError`."""
    res = solve_lp(c, A, b, bounds=bounds)
    if res.status in ("optimal", "infeasible", "unbounded"):
        return res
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
    ``d >= 3`` dimensional cloud come from Qhull (:class:`scipy.spatial.ConvexHull`), with
    cddlib as the fallback; ``d = 2`` is the monotone chain, ``d = 1`` (a segment) and ``d = 0``
    (a point) are analytic.  The rows are in the canonical order of :func:`_canonical_rows`.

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
    A, b = _canonical_rows(A / norms[:, None], b / norms)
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
    if Y.shape[1] == 2:
        idx = _chain(Y)
        A, b = _polygon_edges(Y[idx])
        return A, b, np.sort(idx)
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
    return eq[:, :-1], -eq[:, -1], np.sort(np.asarray(hull.vertices, dtype=np.intp))


def _canonical_rows(A: FloatArray, b: FloatArray) -> tuple[FloatArray, FloatArray]:
    """The rows ``(A, b)`` sorted lexicographically (by ``A`` rounded to 9 digits, then ``b``).

    Parameters
    ----------
    A : numpy.ndarray, shape (m, n)
    b : numpy.ndarray, shape (m,)

    Returns
    -------
    A, b : numpy.ndarray
        The same rows in an order that does not depend on the algorithm that found them.
    """
    key = np.round(A, 9) + 0.0  # + 0.0: -0.0 sorts as 0.0
    order = np.lexsort(np.vstack([b, key.T[::-1]]))
    return A[order], b[order]


def _chain(P: FloatArray) -> NDArray[np.intp]:
    """Indices of the extreme points of a planar cloud, counter-clockwise (Andrew's monotone
    chain); a vertex within ``1e-12`` (relative) of the segment joining its neighbours is not
    extreme.

    The chain itself keeps every strict left turn, so rounding noise (points ``1e-16`` apart in
    the sort order) cannot remove a true vertex; the near-collinear vertices it leaves are merged
    afterwards, on the convex polygon, where dropping one moves the boundary by at most the
    tolerance.

    Parameters
    ----------
    P : numpy.ndarray, shape (k, 2)
        A cloud with at least three points not on one line.

    Returns
    -------
    numpy.ndarray of int
    """
    order = np.lexsort((P[:, 1], P[:, 0]))
    xs, ys = P[:, 0].tolist(), P[:, 1].tolist()

    def cross(o: int, a: int, i: int) -> float:
        return (xs[a] - xs[o]) * (ys[i] - ys[o]) - (ys[a] - ys[o]) * (xs[i] - xs[o])

    def half(idx: list[int]) -> list[int]:
        out: list[int] = []
        for i in idx:
            while len(out) >= 2 and cross(out[-2], out[-1], i) <= 0.0:
                out.pop()
            out.append(i)
        return out

    idx = order.tolist()
    hull = half(idx)[:-1] + half(idx[::-1])[:-1]
    tol = 1e-12 * float(np.max(np.abs(P)))
    j = 0
    while j < len(hull) and len(hull) > 3:
        o, a, i = hull[j - 1], hull[j], hull[(j + 1) % len(hull)]
        if cross(o, a, i) <= tol * float(np.hypot(xs[i] - xs[o], ys[i] - ys[o])):
            del hull[j]
            j = max(j - 1, 0)  # the previous vertex has a new neighbour: test it again
        else:
            j += 1
    return np.array(hull, dtype=np.intp)


def _polygon_edges(V: FloatArray) -> tuple[FloatArray, FloatArray]:
    """The edges ``A y <= b`` (unit rows) of the convex polygon with counter-clockwise vertices
    ``V``."""
    E = np.roll(V, -1, axis=0) - V
    A = np.column_stack([E[:, 1], -E[:, 0]])  # outward normals of a counter-clockwise polygon
    A /= np.linalg.norm(A, axis=1)[:, None]
    return A, np.einsum("ij,ij->i", A, V)


def _zonotope(center: FloatArray, G: FloatArray) -> tuple[FloatArray, FloatArray] | None:
    """Facets of the zonotope ``{center + G t : |t|_inf <= 1}`` from its generators.

    In the span of the generators (dimension ``d``, from an SVD), every hyperplane spanned by
    ``d - 1`` generators is a facet direction ``f``, with the support ``f^T center +
    sum_i |f^T g_i|`` on either side; the span's normals give equalities (two rows each).  No
    facet is missed and none is redundant, whatever the degeneracy of the generators.

    Parameters
    ----------
    center : numpy.ndarray, shape (n,)
    G : numpy.ndarray, shape (n, k)
        Generators, one per column.

    Returns
    -------
    (A, b) or None
        Unit rows in the canonical order (:func:`_canonical_rows`); None when there are more
        than :data:`MAX_GENERATOR_SUBSETS` subsets to try.
    """
    n = center.shape[0]
    norms = np.linalg.norm(G, axis=0)
    G = G[:, norms > 1e-12 * (1.0 + float(np.max(norms, initial=0.0)))]
    if G.shape[1] == 0:  # a point
        eye = np.eye(n)
        return _canonical_rows(np.vstack([eye, -eye]), np.concatenate([center, -center]))
    U, sv, _ = np.linalg.svd(G, full_matrices=True)
    d = int(np.sum(sv > 1e-9 * sv[0]))
    Gr = U[:, :d].T @ G
    Gr /= np.linalg.norm(Gr, axis=0)
    k = Gr.shape[1]
    if d == 1:
        F = np.array([[1.0]])
    else:
        if comb(k, d - 1) > MAX_GENERATOR_SUBSETS:
            return None
        S = np.array(list(combinations(range(k), d - 1)))
        M = np.transpose(Gr[:, S], (1, 2, 0))  # (subsets, d - 1, d): generators as rows
        _, s2, vt = np.linalg.svd(M, full_matrices=True)
        F = vt[s2[:, -1] > 1e-9 * s2[:, 0], -1, :]  # the normals of the spanned hyperplanes
    F = np.vstack([F, -F])
    _, first = np.unique(np.round(F, 9) + 0.0, axis=0, return_index=True)
    A = F[np.sort(first)] @ U[:, :d].T
    b = A @ center + np.abs(A @ G).sum(axis=1)
    N = U[:, d:].T
    return _canonical_rows(np.vstack([A, N, -N]), np.concatenate([b, N @ center, -(N @ center)]))


def _cdd_facets(Y: FloatArray) -> tuple[FloatArray, FloatArray]:
    """Facets ``A y <= b`` of a point cloud with cddlib (floating point)."""
    import cdd  # local: cddlib only where a hull is built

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

    One dimension is analytic.  In two, polar duality: with ``s = b - A x0 > 0`` the vertices
    ``y`` of ``{A y <= s}`` are the edges ``y^T p <= 1`` of the hull of the points ``A_i / s_i``
    (the monotone chain).  In three or more, every ``n``-subset of rows is solved when there are
    at most :data:`MAX_ROW_SUBSETS` of them (:func:`_vertices_by_subsets`), else the polar
    hull comes from Qhull (cddlib as the fallback).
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
    if n == 2:
        P = A / s[:, None]
        F, g = _polygon_edges(P[_chain(P)])
        return x0 + F / g[:, None]
    if comb(A.shape[0], n) <= MAX_ROW_SUBSETS:
        return x0 + _vertices_by_subsets(A, s, size)
    from scipy.spatial import ConvexHull, QhullError  # local: Qhull only where hulls are built

    try:
        eq = ConvexHull(A / s[:, None]).equations  # f^T p + off <= 0, off < 0
        Y = eq[:, :-1] / -eq[:, -1:]
    except QhullError:
        import cdd  # local: cddlib only where Qhull fails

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


def _vertices_by_subsets(A: FloatArray, s: FloatArray, size: float) -> FloatArray:
    """Vertices of the bounded ``{A y <= s}`` (unit rows): the feasible solutions of every
    well-conditioned ``n x n`` subsystem ``A_S y = s_S``, near-duplicates merged."""
    m, n = A.shape
    S = np.array(list(combinations(range(m), n)))
    M = A[S]
    sv = np.linalg.svd(M, compute_uv=False)
    ok = sv[:, -1] > 1e-9 * sv[:, 0]
    Y = np.linalg.solve(M[ok], s[S[ok]][..., None])[..., 0]
    Y = Y[np.all(Y @ A.T - s <= 1e-9 * size, axis=1)]
    keep: list[int] = []  # a degenerate vertex is found once per subset through it
    for i in range(Y.shape[0]):
        if not keep or np.min(np.max(np.abs(Y[keep] - Y[i]), axis=1)) > 1e-9 * size:
            keep.append(i)
    out: FloatArray = Y[keep]
    return out


def _empty_rows(n: int) -> tuple[FloatArray, FloatArray]:
    return np.zeros((1, n)), np.array([-1.0])


def _dedupe(points: FloatArray) -> FloatArray:
    if points.shape[0] <= 1:
        return points
    scale = 1.0 + float(np.max(np.abs(points)))
    _, idx = np.unique(np.round(points / scale, 10), axis=0, return_index=True)
    return points[np.sort(idx)]
