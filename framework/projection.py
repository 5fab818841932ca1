"""Projections ``(x, u) -> (z, v)`` from one model to the next coarser one (Assumption 2.1).

A :class:`LinearProjection` is a pair of matrices; it can map sets (Assumption 2.3), and
:func:`mgmpc.shift.lift_input` finds an admissible right inverse at a fixed state by LP, which is
what the shift in the proof of Proposition 3.2 needs.
"""

from __future__ import annotations

from collections.abc import Callable
from typing import Any

import casadi as ca
import numpy as np
from numpy.typing import ArrayLike

from mgmpc._arrays import as_matrix, as_vector
from mgmpc._arrays import casadi_name as _cname
from mgmpc.errors import DimensionError, ModelError
from mgmpc.model import Model

__all__ = ["Projection", "LinearProjection"]


class Projection:
    """A map from the states/inputs of ``source`` to those of ``target``.

    Parameters
    ----------
    name : str
        Identifier used in messages.
    source, target : Model
        The finer and the coarser model.
    fn : callable
        ``fn(x, u) -> (z, v)``; must work on numbers and CasADi symbols.
    lift : callable, optional
        A right inverse ``lift(z, v) -> (x, u)`` witnessing surjectivity.
    """

    is_linear = False

    def __init__(
        self,
        name: str,
        source: Model,
        target: Model,
        fn: Callable[[Any, Any], tuple[Any, Any]],
        *,
        lift: Callable[[Any, Any], tuple[Any, Any]] | None = None,
    ) -> None:
        self.name = str(name)
        self.source = source
        self.target = target
        self._fn = fn
        self._lift = lift
        self._function: ca.Function | None = None

    @property
    def has_lift(self) -> bool:
        """Whether a right inverse was supplied."""
        return self._lift is not None

    def __call__(self, x: Any, u: Any) -> tuple[Any, Any]:
        """Return ``(z, v) = Proj(x, u)`` (numbers or symbols)."""
        if isinstance(x, (ca.SX, ca.MX)) or isinstance(u, (ca.SX, ca.MX)):
            return self._fn(x, u)
        z, v = self.casadi_function()(
            as_vector(x, self.source.nx, f"state given to projection '{self.name}'"),
            as_vector(u, self.source.nu, f"input given to projection '{self.name}'"),
        )
        return (np.asarray(z, dtype=float).reshape(self.target.nx),
                np.asarray(v, dtype=float).reshape(self.target.nu))

    def casadi_function(self) -> ca.Function:
        """``casadi.Function`` ``(x, u) -> (z, v)``, built once."""
        if self._function is None:
            x = ca.SX.sym("x", self.source.nx)
            u = ca.SX.sym("u", self.source.nu)
            z, v = self._fn(x, u)
            z, v = ca.SX(z), ca.SX(v)
            if z.numel() != self.target.nx or v.numel() != self.target.nu:
                raise DimensionError(
                    f"projection '{self.name}' from '{self.source.name}' to '{self.target.name}': "
                    f"expected (z, v) of sizes ({self.target.nx}, {self.target.nu}) but found "
                    f"({z.numel()}, {v.numel()}); return one value per state and input of "
                    f"'{self.target.name}'."
                )
            self._function = ca.Function(
                _cname("proj", self.name), [x, u], [ca.reshape(z, -1, 1), ca.reshape(v, -1, 1)],
                ["x", "u"], ["z", "v"],
            )
        return self._function

    def lift(self, z: ArrayLike, v: ArrayLike) -> tuple[np.ndarray, np.ndarray]:
        """A pair ``(x, u)`` with ``Proj(x, u) = (z, v)`` (the supplied right inverse)."""
        if self._lift is None:
            raise ModelError(f"projection '{self.name}' has no right inverse (lift) defined.")
        x, u = self._lift(np.asarray(z, float), np.asarray(v, float))
        return np.asarray(x, float).reshape(-1), np.asarray(u, float).reshape(-1)

    def __repr__(self) -> str:
        return f"{type(self).__name__}({self.name!r}: {self.source.name} -> {self.target.name})"


class LinearProjection(Projection):
    """``z = Pzx x + Pzu u + cz``, ``v = Pvx x + Pvu u + cv``.

    Parameters
    ----------
    name : str
        Identifier used in messages.
    source, target : Model
        The finer and the coarser model.
    Pzx, Pzu, Pvx, Pvu : array_like
        Blocks of the projection matrix.
    cz, cv : array_like, optional
        Offsets, default zero.
    """

    is_linear = True

    def __init__(
        self,
        name: str,
        source: Model,
        target: Model,
        Pzx: ArrayLike,
        Pzu: ArrayLike,
        Pvx: ArrayLike,
        Pvu: ArrayLike,
        cz: ArrayLike | None = None,
        cv: ArrayLike | None = None,
    ) -> None:
        nx, nu, nz, nv = source.nx, source.nu, target.nx, target.nu
        self.Pzx = as_matrix(Pzx, (nz, nx), f"Pzx of projection '{name}'")
        self.Pzu = as_matrix(Pzu, (nz, nu), f"Pzu of projection '{name}'")
        self.Pvx = as_matrix(Pvx, (nv, nx), f"Pvx of projection '{name}'")
        self.Pvu = as_matrix(Pvu, (nv, nu), f"Pvu of projection '{name}'")
        self.cz = np.zeros(nz) if cz is None else as_vector(cz, nz, f"cz of projection '{name}'")
        self.cv = np.zeros(nv) if cv is None else as_vector(cv, nv, f"cv of projection '{name}'")
        M = self.matrix

        def fn(x: Any, u: Any) -> tuple[Any, Any]:
            zv = ca.mtimes(ca.DM(M[:, :nx]), x) + ca.mtimes(ca.DM(M[:, nx:]), u)
            return zv[:nz] + ca.DM(self.cz), zv[nz:] + ca.DM(self.cv)

        super().__init__(name, source, target, fn, lift=self._pinv_lift)

    @property
    def matrix(self) -> np.ndarray:
        """The full matrix ``[[Pzx, Pzu], [Pvx, Pvu]]`` acting on ``(x, u)``."""
        return np.block([[self.Pzx, self.Pzu], [self.Pvx, self.Pvu]])

    @property
    def offset(self) -> np.ndarray:
        """The offset ``(cz, cv)``."""
        return np.concatenate([self.cz, self.cv])

    def __call__(self, x: Any, u: Any) -> tuple[Any, Any]:
        if isinstance(x, (ca.SX, ca.MX)) or isinstance(u, (ca.SX, ca.MX)):
            return self._fn(x, u)
        xv = as_vector(x, self.source.nx, f"state given to projection '{self.name}'")
        uv = as_vector(u, self.source.nu, f"input given to projection '{self.name}'")
        return self.Pzx @ xv + self.Pzu @ uv + self.cz, self.Pvx @ xv + self.Pvu @ uv + self.cv

    def _pinv_lift(self, z: np.ndarray, v: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        rhs = np.concatenate([z, v]) - self.offset
        xu = np.linalg.pinv(self.matrix) @ rhs
        return xu[: self.source.nx], xu[self.source.nx:]
