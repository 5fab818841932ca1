"""The ellipsoid ``{c + L u : ||u||_2 <= 1}`` (:class:`Ellipsoid`) with exact checks."""

from __future__ import annotations

import numpy as np
from numpy.typing import ArrayLike

from mgmpc.errors import SetError
from mgmpc.sets._kernels import FloatArray
from mgmpc.sets.polytope import Box, Polytope
from mgmpc.tolerances import TOLERANCES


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

    def contains(self, x: ArrayLike, tol: float = TOLERANCES.equality) -> bool:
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

    def inside(self, P: Polytope, tol: float = TOLERANCES.equality) -> bool:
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

    def contains_polytope(self, P: Polytope, tol: float = TOLERANCES.equality) -> bool:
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
