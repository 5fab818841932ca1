"""Quadratic tracking costs ``(x - x_ref)' Q (x - x_ref) + (u - u_ref)' R (u - u_ref)``."""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

import casadi as ca
import numpy as np
from numpy.typing import ArrayLike

from mgmpc._arrays import as_float_array, as_matrix, as_vector
from mgmpc.errors import DimensionError, ModelError

__all__ = ["QuadraticCost"]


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

    Use :meth:`build`, which checks shapes, symmetry and definiteness.
    """

    Q: np.ndarray
    R: np.ndarray
    P: np.ndarray
    x_ref: np.ndarray
    u_ref: np.ndarray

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
            return ca.bilin(ca.DM(self.Q), dx, dx) + ca.bilin(ca.DM(self.R), du, du)
        return float(dx @ self.Q @ dx + du @ self.R @ du)

    def terminal(self, x: Any) -> Any:
        """``V_f(x)`` on CasADi symbols or numbers."""
        if isinstance(x, (ca.SX, ca.MX)):
            dx = x - ca.DM(self.x_ref)
            return ca.bilin(ca.DM(self.P), dx, dx)
        dx = np.asarray(x) - self.x_ref
        return float(dx @ self.P @ dx)
