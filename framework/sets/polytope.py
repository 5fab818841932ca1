"""Polytopes in H-representation: :class:`Polytope`, :class:`Box` and :func:`as_polytope`.

They live together because each references the other: :meth:`Polytope.from_box` and
:meth:`Polytope.bounding_box` return a :class:`Box`, and :class:`Box` subclasses
:class:`Polytope`.  The conventions (inactive ``+inf`` rows, absolute membership tolerances,
the canonical empty set) are those of :mod:`mgmpc.sets`.
"""

from __future__ import annotations

from typing import Any

import numpy as np
from numpy.typing import ArrayLike

from mgmpc.errors import DimensionError, EmptySetError, SetError, UnboundedSetError
from mgmpc.sets._kernels import (
    _ZERO_ROW,
    BoolArray,
    FloatArray,
    _dedupe,
    _empty_rows,
    _free,
    _hull,
    _matrix,
    _null_space,
    _readonly,
    _shape_str,
    _solve_lp,
    _vector,
    _vertices_full_dim,
    _zonotope,
)
from mgmpc.tolerances import TOLERANCES

#: Largest number of corners :meth:`Box.vertices` will enumerate.
MAX_BOX_VERTICES = 2**16
#: Supports (LPs) a set remembers, per direction, before it starts again.
_SUPPORT_CACHE_SIZE = 4096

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
        """Return the convex hull of the rows of ``V`` (facet enumeration, :mod:`mgmpc.sets`).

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
            If a point is not finite or the facets found fail the containment check.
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
        out._cache["minimal"] = True  # a hull's rows are its facets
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
        known = self._known_support(a[None, :])
        if known is not None:
            return float(known[0])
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
        known = self._known_support(D)
        if known is not None:
            return known
        out = np.empty(D.shape[0])
        seen: dict[bytes, float] = self._cache.setdefault("support", {})
        for i in range(D.shape[0]):
            key = D[i].tobytes()  # the set is immutable: a direction's support is computed once
            if key not in seen:
                if len(seen) >= _SUPPORT_CACHE_SIZE:
                    seen.clear()
                seen[key] = self._support(D[i])
            out[i] = seen[key]
        return out

    def is_empty(self) -> bool:
        """Return whether the set is empty (one feasibility LP, cached).

        Returns
        -------
        bool
        """
        if "empty" not in self._cache:
            A, b = self.finite_rows()
            if A.shape[0] == 0 or self._axis_bounds() is not None:
                self._cache["empty"] = False
            else:
                r = _solve_lp(np.zeros(self.dim), A, b, _free(self.dim),
                              f"{self._label()}.is_empty")
                self._cache["empty"] = r.status == "infeasible"
        return bool(self._cache["empty"])

    def _known_support(self, D: FloatArray) -> FloatArray | None:
        """Supports without LPs when the set is a box in disguise (:meth:`_axis_bounds`), else
        None.

        Supports over known vertices would save the LPs of hulls too, but they differ from the
        LPs' in the last bits, and the QP solvers' paths on degenerate OCPs follow such bits (the
        first OCP of examples/robot_tube_first.toml then converges in OSQP instead of reaching its
        iteration limit): the compiled OCPs are kept bit for bit.
        """
        box = self._axis_bounds()
        if box is not None:
            return _box_support(*box, D)
        return None

    def _axis_bounds(self) -> tuple[FloatArray, FloatArray] | None:
        """``(lb, ub)`` when every finite row bounds a single coordinate and no bounds cross:
        the set is then that box, and its supports are analytic (no LP).  None otherwise, also
        for the whole space and for crossing bounds (the LPs decide those).  Cached."""
        if "axis_bounds" not in self._cache:
            A, b = self.finite_rows()
            out = None
            if A.shape[0] and np.all(np.count_nonzero(A, axis=1) == 1):
                j = np.argmax(A != 0, axis=1)
                a = A[np.arange(A.shape[0]), j]
                v = b / a
                lb, ub = np.full(self.dim, -np.inf), np.full(self.dim, np.inf)
                np.minimum.at(ub, j[a > 0], v[a > 0])
                np.maximum.at(lb, j[a < 0], v[a < 0])
                if np.all(lb <= ub):
                    out = (_readonly(lb), _readonly(ub))
            self._cache["axis_bounds"] = out
        box: tuple[FloatArray, FloatArray] | None = self._cache["axis_bounds"]
        return box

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
        vertices are the solutions of its ``n``-subsets of rows in small problems, else the
        facets of the polar of the set around its Chebyshev centre (the monotone chain in the
        plane, Qhull with cddlib as the fallback above).  Sets built by :meth:`from_vertices`
        know their vertices.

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
        scaling.  An empty set becomes the canonical empty set ``0 x <= -1``.  A set whose rows
        are known to be facets (a convex hull, a box's image, a result of ``minimal``) keeps
        all of them, without LPs.

        Parameters
        ----------
        tol : float
            Redundancy tolerance.

        Returns
        -------
        Polytope
        """
        if self._cache.get("minimal"):
            out = Polytope(self.H, self.h, name=self.name)  # its vertices are not carried (as
            out._cache["minimal"] = True                    # below: see _known_support)
            return out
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
        out = Polytope(A[keep], b[keep], name=self.name)
        out._cache["minimal"] = True
        return out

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
        return self._bounded_image(Mm, cv, name)

    def _bounded_image(self, M: FloatArray, c: FloatArray, name: str | None) -> Polytope:
        """``{M x + c}`` of the non-empty bounded set: the hull of its mapped vertices."""
        return Polytope.from_vertices(self.vertices() @ M.T + c, name=name)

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


def product(*sets: Polytope) -> Polytope:
    """Return the Cartesian product ``P1 x P2 x ...`` as one H-representation (block diagonal
    of the sets' finite rows).

    Parameters
    ----------
    *sets : Polytope
        The factors, in order.

    Returns
    -------
    Polytope
    """
    Hs = [P.finite_rows() for P in sets]
    H = np.zeros((sum(h.shape[0] for _, h in Hs), sum(P.dim for P in sets)))
    r = c = 0
    for (A, _), P in zip(Hs, sets, strict=True):
        H[r:r + A.shape[0], c:c + P.dim] = A
        r += A.shape[0]
        c += P.dim
    return Polytope(H, np.concatenate([h for _, h in Hs]))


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


def _box_support(lb: FloatArray, ub: FloatArray, D: FloatArray) -> FloatArray:
    """``sum_i max(d_i lb_i, d_i ub_i)`` for every row ``d`` of ``D`` (``inf`` where unbounded)."""
    with np.errstate(invalid="ignore"):
        val = np.where(D > 0, D * ub, np.where(D < 0, D * lb, 0.0))
    out: FloatArray = val.sum(axis=1)
    return out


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
        return _box_support(self.lb, self.ub, D)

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

    def _bounded_image(self, M: FloatArray, c: FloatArray, name: str | None) -> Polytope:
        """The image is a zonotope: its facets come from the generators ``M diag(ub - lb) / 2``
        (:func:`~mgmpc.sets._kernels._zonotope`), not from the hull of ``2^n`` mapped corners."""
        rows = _zonotope(M @ (0.5 * (self.lb + self.ub)) + c, M * (0.5 * (self.ub - self.lb)))
        if rows is None:
            return super()._bounded_image(M, c, name)
        out = Polytope(*rows, name=name)
        out._cache["minimal"] = True  # the zonotope's rows are its facets
        return out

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
