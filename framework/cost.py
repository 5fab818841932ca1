"""Stage costs: quadratic tracking ``(x - x_ref)' Q (x - x_ref) + (u - u_ref)' R (u - u_ref)``,
linear (economic) terms ``q'x + r'u``, 1- and inf-norm terms, and the exact penalties of soft
constraints; and the stage's Euclidean norm bounds (second-order cones).

The penalties of soft constraints and the norm bounds ride on the cost object because it is the one
stage datum every robust scheme hands to its prediction segments unchanged (``Segment.cost``), so
the transcription finds them there whatever the scheme did to the sets.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass
from typing import Any

import casadi as ca
import numpy as np
from numpy.typing import ArrayLike

from mgmpc._arrays import as_float_array, as_matrix, as_vector
from mgmpc.errors import DimensionError, ModelError

__all__ = ["QuadraticCost", "SoftPenalty", "NormBound", "NormCost", "ReferenceTable",
           "SOFT_NORMS"]

#: Penalties of soft constraints: ``l1`` (exact: a weight above the constraint's multiplier
#: leaves a feasible OCP's solution unchanged) and ``l2`` (smooth, never exact).
SOFT_NORMS = ("l1", "l2")


@dataclass(frozen=True)
class SoftPenalty:
    """Exact penalty of a soft constraint: rows ``a x <= b + s``, ``s >= 0``, cost ``weight * |s|``.

    Parameters
    ----------
    weight : float
        Positive weight of the slack.
    norm : str
        ``"l1"`` (``weight * sum(s)``) or ``"l2"`` (``weight * sum(s**2)``).
    """

    weight: float
    norm: str = "l1"

    def __post_init__(self) -> None:
        if not (np.isfinite(self.weight) and self.weight > 0):
            raise ModelError(f"soft constraint: weight must be a finite number > 0, found "
                             f"{self.weight}; give e.g. weight = 1000.")
        if self.norm not in SOFT_NORMS:
            raise ModelError(f"soft constraint: norm must be one of {list(SOFT_NORMS)}, found "
                             f"{self.norm!r}.")

    def penalty(self, s: Any) -> Any:
        """The penalty of the slack vector ``s`` (CasADi symbols or numbers)."""
        if isinstance(s, (ca.SX, ca.MX)):
            return self.weight * (ca.sum1(s) if self.norm == "l1" else ca.sumsqr(s))
        s = np.asarray(s, float)
        return float(self.weight * (s.sum() if self.norm == "l1" else s @ s))


@dataclass(frozen=True)
class NormBound:
    """A Euclidean bound ``||z[index] - center||_2 <= radius`` on a stage's states or inputs
    (a second-order cone), at every node of the stage.

    Parameters
    ----------
    on : str
        ``"states"`` or ``"inputs"``.
    index : tuple of int
        Which components.
    radius : float
        ``> 0``.
    names : tuple of str
        Their names (for labels and messages).
    center : tuple of float
        The ball's centre (default: the origin).
    """

    on: str
    index: tuple[int, ...]
    radius: float
    names: tuple[str, ...]
    center: tuple[float, ...] = ()

    @property
    def centre(self) -> np.ndarray:
        """The centre as an array (zeros when not given)."""
        return np.asarray(self.center, float) if self.center else np.zeros(len(self.index))

    def ellipsoid(self) -> Any:
        """The ball in the coordinates ``index`` (:class:`mgmpc.sets.Ellipsoid`)."""
        from mgmpc.sets import Ellipsoid

        return Ellipsoid.ball(self.centre, self.radius, name=self.describe())

    def inner_polytope(self, n: int) -> Any:
        """A polytope in all ``n`` coordinates inside the bound: the ball's inscribed box on
        ``index`` (half-width ``radius / sqrt(k)``), the other coordinates free.

        Parameters
        ----------
        n : int
            Number of states or inputs of the stage.

        Returns
        -------
        mgmpc.sets.Polytope
        """
        from mgmpc.sets import Box

        lb, ub = np.full(n, -np.inf), np.full(n, np.inf)
        box = self.ellipsoid().inner_box()
        lb[list(self.index)], ub[list(self.index)] = box.lb, box.ub
        return Box(lb, ub, name=f"inner box of {self.describe()}")

    def describe(self) -> str:
        """``||(vx, vy)||_2 <= 1.5``."""
        c = self.centre
        inner = ", ".join(n if c[k] == 0 else f"{n} - {c[k]:g}" for k, n in enumerate(self.names))
        return f"||({inner})||_2 <= {self.radius:g}"


@dataclass(frozen=True)
class NormCost:
    """A cost term ``weight * ||z[index] - ref||_p`` (``p`` 1 or inf) at every node of a stage.

    Parameters
    ----------
    on : str
        ``"states"`` or ``"inputs"``.
    index : tuple of int
        Which components.
    p : float
        ``1`` or ``inf``.
    weight : float
        ``> 0``.
    ref : tuple of float
        Reference of those components (default zero).
    """

    on: str
    index: tuple[int, ...]
    p: float
    weight: float
    ref: tuple[float, ...] = ()


@dataclass(frozen=True)
class ReferenceTable:
    """A state reference by absolute time: ``values`` at ``times``, linear in between, held
    beyond the ends; the states not in ``index`` keep ``base``.

    Parameters
    ----------
    times : numpy.ndarray, shape (n,)
        Strictly increasing, finite.
    values : numpy.ndarray, shape (n, k)
        Reference of the states ``index`` at each time.
    index : tuple of int
        Which states the table gives.
    base : numpy.ndarray, shape (nx,)
        The reference of every state (the stage's ``x_ref``).
    """

    times: np.ndarray
    values: np.ndarray
    index: tuple[int, ...]
    base: np.ndarray

    def __call__(self, t: Any) -> np.ndarray:
        """References at the times ``t``: shape ``(len(t), nx)``."""
        tt = np.atleast_1d(np.asarray(t, float))
        out = np.tile(self.base, (tt.size, 1))
        for col, k in enumerate(self.index):
            out[:, k] = np.interp(tt, self.times, self.values[:, col])
        return out


@dataclass(frozen=True)
class QuadraticCost:
    """Stage cost ``l(x, u)`` and terminal cost ``V_f(x)`` of one stage.

    Parameters
    ----------
    Q, R : numpy.ndarray
        Positive semi-definite state and input weights.
    P : numpy.ndarray
        Terminal weight (:meth:`build` defaults it to ``Q``: the paper's terminal cost equals the
        stage cost).
    x_ref, u_ref : numpy.ndarray
        References (:meth:`build` defaults them to zero).
    q, r : numpy.ndarray or None
        Linear (economic) terms ``q'x + r'u`` of the stage cost (``q'x`` also at the last node).
    norm_costs : tuple of NormCost
        1- and inf-norm terms (only back ends that take conic costs accept them).
    norm_bounds : tuple of NormBound
        Euclidean bounds of the stage (second-order cones).
    soft_states : SoftPenalty or None
        Penalty making the stage's own state bounds and rows soft (``soft_state_names``: only the
        rows on those states; empty: all).
    soft_state_names : tuple of str
        See ``soft_states``.
    soft_windows : tuple of (SoftPenalty or None)
        Per time window of the stage's state set (in its order), the penalty making it soft.
    x_ref_t : callable or None
        A time-varying state reference: ``x_ref_t(times)`` gives shape ``(len(times), nx)``
        for absolute times (e.g. a :class:`ReferenceTable`, or any function of ``t``); it
        replaces ``x_ref`` in the stage and terminal costs at each node's own time.

    Use :meth:`build`, which checks shapes, symmetry and definiteness.
    """

    Q: np.ndarray
    R: np.ndarray
    P: np.ndarray
    x_ref: np.ndarray
    u_ref: np.ndarray
    q: np.ndarray | None = None
    r: np.ndarray | None = None
    norm_costs: tuple[NormCost, ...] = ()
    norm_bounds: tuple[NormBound, ...] = ()
    soft_states: SoftPenalty | None = None
    soft_state_names: tuple[str, ...] = ()
    soft_windows: tuple[SoftPenalty | None, ...] = ()
    x_ref_t: Callable[[np.ndarray], np.ndarray] | None = None

    @classmethod
    def build(
        cls, nx: int, nu: int, Q: ArrayLike, R: ArrayLike, P: ArrayLike | None = None,
        x_ref: ArrayLike | None = None, u_ref: ArrayLike | None = None, *, where: str = "cost",
    ) -> QuadraticCost:
        """Check shapes and symmetry, fill defaults, return the cost."""
        def mat(value: ArrayLike, n: int, name: str) -> np.ndarray:
            arr = as_float_array(value, f"{where}.{name}")
            if not np.all(np.isfinite(arr)):
                raise ModelError(f"{where}.{name} must contain finite numbers; found {arr.tolist()}.")
            if arr.ndim == 1:
                if arr.shape != (n,):
                    raise DimensionError(
                        f"Incompatible dimensions of {where}.{name}: expected {n} diagonal entries "
                        f"or a ({n}, {n}) matrix but found {arr.shape[0]} entries; give one weight "
                        f"per {'state' if name != 'R' else 'input'}."
                    )
                arr = np.diag(arr)
            arr = as_matrix(arr, (n, n), f"{where}.{name}")
            if not np.allclose(arr, arr.T):
                raise ModelError(f"{where}.{name} must be symmetric; found {arr.tolist()}.")
            if n and np.linalg.eigvalsh(arr).min() < -1e-10:
                raise ModelError(
                    f"{where}.{name} must be positive semi-definite; its smallest eigenvalue is "
                    f"{np.linalg.eigvalsh(arr).min():.3g}."
                )
            return arr

        Qm, Rm = mat(Q, nx, "Q"), mat(R, nu, "R")
        Pm = Qm if P is None else mat(P, nx, "P")
        xr = np.zeros(nx) if x_ref is None else as_vector(x_ref, nx, f"{where}.x_ref")
        ur = np.zeros(nu) if u_ref is None else as_vector(u_ref, nu, f"{where}.u_ref")
        return cls(Qm, Rm, Pm, xr, ur)

    def stage(self, x: Any, u: Any) -> Any:
        """``l(x, u)`` on CasADi symbols or numbers."""
        dx = x - ca.DM(self.x_ref) if isinstance(x, (ca.SX, ca.MX)) else np.asarray(x) - self.x_ref
        du = u - ca.DM(self.u_ref) if isinstance(u, (ca.SX, ca.MX)) else np.asarray(u) - self.u_ref
        if isinstance(dx, (ca.SX, ca.MX)):
            return (ca.bilin(ca.DM(self.Q), dx, dx) + ca.bilin(ca.DM(self.R), du, du)
                    + self._linear(x, u))
        return float(dx @ self.Q @ dx + du @ self.R @ du) + float(self._linear(x, u))

    def _linear(self, x: Any, u: Any = None) -> Any:
        """``q'x + r'u`` (0 without linear terms)."""
        out: Any = 0.0
        sym = isinstance(x, (ca.SX, ca.MX))
        for vec, z in ((self.q, x), (self.r, u)):
            if vec is not None and z is not None:
                out = out + (ca.dot(ca.DM(vec), z) if sym else float(np.asarray(vec) @ np.asarray(z)))
        return out

    def terminal(self, x: Any) -> Any:
        """``V_f(x)`` on CasADi symbols or numbers."""
        if isinstance(x, (ca.SX, ca.MX)):
            dx = x - ca.DM(self.x_ref)
            return ca.bilin(ca.DM(self.P), dx, dx) + self._linear(x)
        dx = np.asarray(x) - self.x_ref
        return float(dx @ self.P @ dx) + float(self._linear(x))
