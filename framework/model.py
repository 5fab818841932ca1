"""Models: named states and inputs, a sampling time, one-step dynamics and constraint sets.

A :class:`Model` evaluates ``f(x, u)`` on numbers and on CasADi symbols alike. A
:class:`LinearModel` additionally exposes ``(A, B, c)`` with ``x+ = A x + B u + c`` so that
convex back ends and exact set-based checks can use it.
"""

from __future__ import annotations

from collections.abc import Callable, Sequence
from typing import Any

import casadi as ca
import numpy as np
from numpy.typing import ArrayLike

from mgmpc._arrays import as_matrix, as_vector, check_names
from mgmpc._arrays import casadi_name as _cname
from mgmpc.errors import DimensionError, ModelError
from mgmpc.sets import Box, Polytope

__all__ = ["Model", "LinearModel"]


def _whole_space(n: int, name: str) -> Polytope:
    return Box(np.full(n, -np.inf), np.full(n, np.inf), name=name)


class Sizes:
    """``nx`` and ``nu`` of anything with ``states`` and ``inputs`` names (models, ODEs)."""

    states: tuple[str, ...]
    inputs: tuple[str, ...]

    @property
    def nx(self) -> int:
        """Number of states."""
        return len(self.states)

    @property
    def nu(self) -> int:
        """Number of inputs."""
        return len(self.inputs)


class Model(Sizes):
    """A discrete-time model ``x+ = f(x, u)`` with state set X and input set U.

    Parameters
    ----------
    name : str
        Identifier used in messages and reports.
    states, inputs : sequence of str
        Names of the state and input components (their order is the vector order).
    dt : float
        Sampling time in seconds (> 0).
    dynamics : callable
        ``dynamics(x, u)`` returning the successor; must work on numpy arrays and on
        ``casadi.SX``/``casadi.MX`` column vectors.
    state_set, input_set : Polytope, optional
        Constraint sets; default: the whole space.
    parameters : dict, optional
        Physical parameters, kept for reporting and for schemes that derive tightenings.
    """

    is_linear: bool = False

    def __init__(
        self,
        name: str,
        states: Sequence[str],
        inputs: Sequence[str],
        dt: float,
        dynamics: Callable[[Any, Any], Any],
        *,
        state_set: Polytope | None = None,
        input_set: Polytope | None = None,
        parameters: dict[str, Any] | None = None,
    ) -> None:
        self.name = str(name)
        self.states = check_names(states, f"model '{name}' state")
        self.inputs = check_names(inputs, f"model '{name}' input")
        if not (np.isfinite(dt) and dt > 0):
            raise ModelError(f"model '{name}': dt must be a positive number of seconds, found {dt!r}.")
        self.dt = float(dt)
        self._dynamics = dynamics
        self.parameters: dict[str, Any] = dict(parameters or {})
        self.state_set = self._check_set(state_set, self.nx, "state_set")
        self.input_set = self._check_set(input_set, self.nu, "input_set")
        self._function: ca.Function | None = None

    def _check_set(self, s: Polytope | None, n: int, what: str) -> Polytope:
        if s is None:
            return _whole_space(n, f"{self.name}.{what}")
        if s.dim != n:
            raise DimensionError(
                f"model '{self.name}': {what} lives in R^{s.dim} but the model has {n} "
                f"{'states' if what == 'state_set' else 'inputs'}; give a set of dimension {n}."
            )
        return s

    def with_sets(self, state_set: Polytope | None = None, input_set: Polytope | None = None) -> Model:
        """Return a copy with other constraint sets (schemes tighten sets this way)."""
        clone = object.__new__(type(self))
        clone.__dict__.update(self.__dict__)
        clone.state_set = self._check_set(state_set or self.state_set, self.nx, "state_set")
        clone.input_set = self._check_set(input_set or self.input_set, self.nu, "input_set")
        return clone

    # --------------------------------------------------------------- dynamics
    def f(self, x: Any, u: Any) -> Any:
        """Successor state; numbers in, numbers out; symbols in, symbols out."""
        if isinstance(x, (ca.SX, ca.MX, ca.DM)) or isinstance(u, (ca.SX, ca.MX, ca.DM)):
            return self._dynamics(x, u)
        xv = as_vector(x, self.nx, f"state of model '{self.name}'")
        uv = as_vector(u, self.nu, f"input of model '{self.name}'")
        return np.asarray(self.casadi_function()(xv, uv), dtype=float).reshape(self.nx)

    def casadi_function(self) -> ca.Function:
        """The dynamics as a ``casadi.Function`` ``(x, u) -> x+`` (built once, cached)."""
        if self._function is None:
            x = ca.SX.sym("x", self.nx)
            u = ca.SX.sym("u", self.nu)
            xn = self._dynamics(x, u)
            try:
                xn = ca.SX(xn) if not isinstance(xn, ca.SX) else xn
            except Exception as exc:  # casadi raises plain RuntimeError/NotImplementedError
                raise ModelError(
                    f"model '{self.name}': dynamics(x, u) must accept CasADi symbols and return "
                    f"a vector; evaluating it on SX symbols failed with: {exc}"
                ) from exc
            if xn.shape != (self.nx, 1):
                xn = ca.reshape(xn, -1, 1) if xn.numel() == self.nx else xn
            if xn.shape != (self.nx, 1):
                raise DimensionError(
                    f"model '{self.name}': dynamics(x, u) must return {self.nx} values, "
                    f"found shape {xn.shape}."
                )
            self._function = ca.Function(_cname("f", self.name), [x, u], [xn], ["x", "u"], ["x_next"])
        return self._function

    def __repr__(self) -> str:
        kind = "LinearModel" if self.is_linear else "Model"
        return f"{kind}({self.name!r}, states={list(self.states)}, inputs={list(self.inputs)}, dt={self.dt})"


class LinearModel(Model):
    """An affine model ``x+ = A x + B u + c``.

    Parameters
    ----------
    name : str
        Identifier used in messages and reports.
    states, inputs : sequence of str
        Names of the state and input components.
    dt : float
        Sampling time in seconds (> 0).
    A, B : array_like
        System matrices, shapes ``(nx, nx)`` and ``(nx, nu)``.
    c : array_like, optional
        Affine term, default zero.
    state_set, input_set : Polytope, optional
        Constraint sets; default: the whole space.
    parameters : dict, optional
        Physical parameters, kept for reporting and for schemes that derive tightenings.
    """

    is_linear = True

    def __init__(
        self,
        name: str,
        states: Sequence[str],
        inputs: Sequence[str],
        dt: float,
        A: ArrayLike,
        B: ArrayLike,
        c: ArrayLike | None = None,
        *,
        state_set: Polytope | None = None,
        input_set: Polytope | None = None,
        parameters: dict[str, Any] | None = None,
    ) -> None:
        nx, nu = len(states), len(inputs)
        self.A = as_matrix(A, (nx, nx), f"A of model '{name}'")
        self.B = as_matrix(B, (nx, nu), f"B of model '{name}'")
        self.c = np.zeros(nx) if c is None else as_vector(c, nx, f"c of model '{name}'")
        A_, B_, c_ = self.A, self.B, self.c

        def dynamics(x: Any, u: Any) -> Any:
            return ca.mtimes(ca.DM(A_), x) + ca.mtimes(ca.DM(B_), u) + ca.DM(c_)

        super().__init__(
            name, states, inputs, dt, dynamics,
            state_set=state_set, input_set=input_set, parameters=parameters,
        )

    def f(self, x: Any, u: Any) -> Any:
        """Successor ``A x + B u + c`` (numpy fast path for numbers)."""
        if isinstance(x, (ca.SX, ca.MX)) or isinstance(u, (ca.SX, ca.MX)):
            return self._dynamics(x, u)
        xv = as_vector(x, self.nx, f"state of model '{self.name}'")
        uv = as_vector(u, self.nu, f"input of model '{self.name}'")
        return self.A @ xv + self.B @ uv + self.c
