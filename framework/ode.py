"""Continuous-time models: an ODE right-hand side, discretised per stage.

An :class:`ODE` holds ``dx/dt = rhs(x, u, p)`` with named states, inputs and parameters (CasADi
expressions). :meth:`ODE.discretise` turns it into the discrete-time :class:`~mgmpc.model.Model`
that the transcription, the back ends and the checker use, for one sampling time, so stages with
different ``dt`` share one ODE:

- ``zoh``: exact zero-order hold for an ODE that is affine in ``(x, u)``, with one matrix
  exponential of the augmented matrix ``[[A_c, I], [0, 0]] dt`` (``scipy.linalg.expm``), giving
  ``A = e^{A_c dt}`` and ``Gamma = int_0^dt e^{A_c s} ds``, so ``B = Gamma B_c`` and
  ``c = Gamma k`` (``k`` the constant term of the right-hand side);
- ``rk4``: the classical Runge-Kutta scheme with ``substeps`` steps of ``dt / substeps``;
- ``collocation``: CasADi's collocation integrator (``substeps`` finite elements of polynomial
  ``degree``, ``radau`` or ``legendre`` points);
- ``integrator``: CasADi's CVODES integrator (adaptive, tolerance ``tol``).

For an ODE affine in ``(x, u)`` every method gives a :class:`~mgmpc.model.LinearModel` (the
one-step maps of RK4 and collocation are then affine; CVODES' is affine to its tolerance), so the
QP back end and the checker's exact obligations see a discrete linear model. For a nonlinear ODE
``zoh`` is refused and the other methods give a :class:`~mgmpc.model.Model` whose dynamics are
CasADi expressions (RK4) or calls of a CasADi integrator (collocation, CVODES); all of them can
be embedded in the OCP.

In a problem file an ODE-based model plugin takes the method as a parameter table, for example
``model = { plugin = "linear-ode", params = { ..., discretisation = { method = "rk4", substeps = 4 } } }``;
:class:`Discretisation` validates it.
"""

from __future__ import annotations

from collections.abc import Callable, Mapping, Sequence
from typing import Any, Literal

import casadi as ca
import numpy as np
from pydantic import BaseModel, ConfigDict, Field, ValidationError, model_validator

from mgmpc._arrays import casadi_name, check_names
from mgmpc.errors import ConfigError, DimensionError, ModelError
from mgmpc.model import LinearModel, Model, Sizes
from mgmpc.sets import Polytope

__all__ = ["ODE", "Discretisation", "METHODS", "MAX_SUBSTEPS"]

#: The discretisation methods, in the order of the module docstring.
METHODS = ("zoh", "rk4", "collocation", "integrator")
#: Upper bound on ``substeps`` (a typo such as ``substeps = 1e6`` fails fast).
MAX_SUBSTEPS = 1000

# which keys each method reads besides ``method``
_KEYS_OF = {"zoh": (), "rk4": ("substeps",), "collocation": ("substeps", "degree", "points"),
            "integrator": ("tol",)}


class Discretisation(BaseModel):
    """How an ODE becomes a discrete-time model (the ``discretisation`` table of a model plugin).

    Parameters
    ----------
    method : {"zoh", "rk4", "collocation", "integrator"}
        The scheme (module docstring). Default ``"zoh"``.
    substeps : int
        RK4 steps or collocation finite elements per sampling interval (1 to ``MAX_SUBSTEPS``).
    degree : int
        Collocation polynomial degree (1 to 9).
    points : {"radau", "legendre"}
        Collocation points.
    tol : float
        Absolute and relative tolerance of the CVODES integrator (0 < tol < 1e-2).

    Notes
    -----
    A key the chosen method does not read is an error (``substeps`` with ``zoh`` would be
    silently ignored otherwise).
    """

    model_config = ConfigDict(extra="forbid", frozen=True)
    method: Literal["zoh", "rk4", "collocation", "integrator"] = "zoh"
    substeps: int = Field(default=1, ge=1, le=MAX_SUBSTEPS)
    degree: int = Field(default=3, ge=1, le=9)
    points: Literal["radau", "legendre"] = "radau"
    tol: float = Field(default=1e-10, gt=0.0, lt=1e-2, allow_inf_nan=False)

    @model_validator(mode="after")
    def _keys_of_method(self) -> Discretisation:
        extra = sorted(k for k in self.model_fields_set - {"method"} if k not in _KEYS_OF[self.method])
        if extra:
            takes = ", ".join(_KEYS_OF[self.method]) or "no other key"
            raise ValueError(
                f"method '{self.method}' does not read {extra} (it takes {takes}); remove "
                f"{'them' if len(extra) > 1 else 'it'} or choose a method that uses "
                f"{'them' if len(extra) > 1 else 'it'}"
            )
        return self


class ODE(Sizes):
    """``dx/dt = rhs(x, u, p)`` with named states, inputs and parameters.

    Parameters
    ----------
    name : str
        Identifier used in messages and as the default name of discretised models.
    states, inputs : sequence of str
        Names of the state and input components (their order is the vector order).
    rhs : callable
        ``rhs(x, u, p)`` returning ``dx/dt``: ``x`` and ``u`` are ``casadi.SX`` column vectors,
        ``p`` a dict from parameter name to a ``casadi.SX`` scalar; use CasADi operations
        (``ca.exp``, ``ca.sin``, ...) so that the expression stays symbolic.
    parameters : mapping of str to float, optional
        Parameter names and their (nominal) values, finite numbers.

    Raises
    ------
    ModelError
        ``rhs`` fails on symbols, or a parameter value is not a finite number.
    DimensionError
        ``rhs`` returns a vector of the wrong length.
    """

    def __init__(
        self,
        name: str,
        states: Sequence[str],
        inputs: Sequence[str],
        rhs: Callable[[Any, Any, dict[str, Any]], Any],
        *,
        parameters: Mapping[str, float] | None = None,
    ) -> None:
        self.name = str(name)
        self.states = check_names(states, f"ODE '{name}' state")
        self.inputs = check_names(inputs, f"ODE '{name}' input")
        params = dict(parameters or {})
        for k, v in params.items():
            if not isinstance(v, (int, float, np.floating, np.integer)) or not np.isfinite(v):
                raise ModelError(f"ODE '{name}': parameter '{k}' must be a finite number, found {v!r}.")
        self.parameters: dict[str, float] = {str(k): float(v) for k, v in params.items()}
        self._x = ca.SX.sym("x", self.nx)
        self._u = ca.SX.sym("u", self.nu)
        self._p = ca.SX.sym("p", len(self.parameters))
        p_dict = {k: self._p[i] for i, k in enumerate(self.parameters)}
        try:
            xdot = rhs(self._x, self._u, p_dict)
            xdot = ca.reshape(ca.SX(xdot), -1, 1)
        except Exception as exc:  # casadi raises plain RuntimeError/NotImplementedError
            raise ModelError(
                f"ODE '{name}': rhs(x, u, p) must accept CasADi SX symbols (x, u vectors, p a dict "
                f"of scalars) and return a vector; evaluating it failed with: {exc}"
            ) from exc
        if xdot.shape != (self.nx, 1):
            raise DimensionError(
                f"ODE '{name}': rhs(x, u, p) must return {self.nx} values (one per state "
                f"{list(self.states)}), found {xdot.numel()}."
            )
        if not ca.depends_on(xdot, ca.vertcat(self._x, self._u, self._p)) and not np.all(
                np.isfinite(np.asarray(ca.evalf(xdot), dtype=float))):
            raise ModelError(
                f"ODE '{name}': rhs(x, u, p) returned the constant {np.asarray(ca.evalf(xdot)).ravel().tolist()}, "
                f"which is not finite (float() of a CasADi symbol is nan); write it with CasADi "
                f"operations on x, u and p."
            )
        self._xdot = xdot
        self._rhs = ca.Function(casadi_name("rhs", self.name), [self._x, self._u, self._p], [xdot],
                                ["x", "u", "p"], ["xdot"])
        self._cache: dict[tuple[float, Discretisation], Model] = {}

    def _p_nominal(self) -> ca.DM:
        return ca.DM(list(self.parameters.values()))

    def rhs(self, x: Any, u: Any) -> np.ndarray:
        """``dx/dt`` at numbers ``x``, ``u`` with the nominal parameters.

        Parameters
        ----------
        x, u : array_like
            State and input.

        Returns
        -------
        numpy.ndarray
            The derivative, shape ``(nx,)``.
        """
        out = self._rhs(np.asarray(x, float).reshape(-1), np.asarray(u, float).reshape(-1),
                        self._p_nominal())
        return np.asarray(out, dtype=float).reshape(self.nx)

    # --------------------------------------------------------------- linearity
    @property
    def is_linear(self) -> bool:
        """Whether the right-hand side is affine in ``(x, u)`` at the nominal parameters."""
        xu = ca.vertcat(self._x, self._u)
        xdot = ca.substitute(self._xdot, self._p, self._p_nominal())
        return not bool(ca.depends_on(ca.jacobian(xdot, xu), xu))

    def matrices(self) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """``(A_c, B_c, k)`` with ``dx/dt = A_c x + B_c u + k`` (nominal parameters).

        Returns
        -------
        tuple of numpy.ndarray
            Shapes ``(nx, nx)``, ``(nx, nu)``, ``(nx,)``.

        Raises
        ------
        ModelError
            The ODE is not affine in ``(x, u)``.
        """
        if not self.is_linear:
            raise ModelError(
                f"ODE '{self.name}': the right-hand side is not affine in the states and inputs "
                f"{list(self.states + self.inputs)}, so it has no matrices (A_c, B_c); use a "
                f"nonlinear method (rk4, collocation or integrator)."
            )
        J = ca.Function("J", [self._x, self._u, self._p],
                        [ca.jacobian(self._xdot, self._x), ca.jacobian(self._xdot, self._u), self._xdot])
        z_x, z_u, p = np.zeros(self.nx), np.zeros(self.nu), self._p_nominal()
        Ac, Bc, k = (np.asarray(m, float) for m in J(z_x, z_u, p))
        return Ac.reshape(self.nx, self.nx), Bc.reshape(self.nx, self.nu), k.reshape(self.nx)

    # ----------------------------------------------------------- discretising
    @staticmethod
    def _method(discretisation: Discretisation | Mapping[str, Any] | None, linear: bool) -> Discretisation:
        if discretisation is None:
            return Discretisation(method="zoh" if linear else "rk4")
        if isinstance(discretisation, Discretisation):
            return discretisation
        try:
            return Discretisation.model_validate(dict(discretisation))
        except ValidationError as exc:
            problems = "; ".join(f"{'.'.join(str(p) for p in e['loc']) or 'discretisation'}: {e['msg']}"
                                 for e in exc.errors())
            raise ConfigError(f"discretisation {dict(discretisation)}: {problems}; the methods are "
                              f"{list(METHODS)} (mgmpc.ode.Discretisation).") from None

    def _check_dt(self, dt: float) -> float:
        if not (isinstance(dt, (int, float, np.floating, np.integer)) and np.isfinite(dt) and dt > 0):
            raise ModelError(f"ODE '{self.name}': dt must be a positive number of seconds, found {dt!r}.")
        return float(dt)

    def step_function(self, dt: float, discretisation: Discretisation | Mapping[str, Any] | None = None
                      ) -> ca.Function:
        """The one-step map ``(x, u, p) -> x(dt)`` of a method, as a ``casadi.Function``.

        Parameters
        ----------
        dt : float
            Sampling time in seconds (> 0).
        discretisation : Discretisation or mapping, optional
            The method; default ``zoh`` for an affine ODE and ``rk4`` otherwise.

        Returns
        -------
        casadi.Function
            Inputs ``x``, ``u``, ``p`` (parameter values in the order of :attr:`parameters`),
            output ``x_next``; callable on numbers and on CasADi symbols.

        Raises
        ------
        ModelError
            ``zoh`` for an ODE that is not affine in ``(x, u)``, or a bad ``dt``.
        """
        dt = self._check_dt(dt)
        d = self._method(discretisation, self.is_linear)
        x, u, p = self._x, self._u, self._p
        fname = casadi_name("step", self.name)
        if d.method == "zoh":
            Ad, Bd, cd = self._zoh(dt, d)
            xn = ca.mtimes(ca.DM(Ad), x) + ca.mtimes(ca.DM(Bd), u) + ca.DM(cd)
        elif d.method == "rk4":
            h = dt / d.substeps
            xn = x
            for _ in range(d.substeps):
                k1 = self._rhs(xn, u, p)
                k2 = self._rhs(xn + h / 2 * k1, u, p)
                k3 = self._rhs(xn + h / 2 * k2, u, p)
                k4 = self._rhs(xn + h * k3, u, p)
                xn = xn + h / 6 * (k1 + 2 * k2 + 2 * k3 + k4)
        else:
            dae = {"x": x, "u": u, "p": p, "ode": self._xdot}
            if d.method == "collocation":
                plugin = "collocation"
                opts: dict[str, Any] = {"number_of_finite_elements": d.substeps,
                                        "interpolation_order": d.degree, "collocation_scheme": d.points}
            else:
                plugin = "cvodes"
                opts = {"abstol": d.tol, "reltol": d.tol}
            F = ca.integrator(casadi_name("int", self.name), plugin, dae, 0.0, dt, opts)
            xn = F(x0=x, u=u, p=p)["xf"]
        return ca.Function(fname, [x, u, p], [xn], ["x", "u", "p"], ["x_next"])

    def _zoh(self, dt: float, d: Discretisation) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        if not self.is_linear:
            raise ModelError(
                f"ODE '{self.name}': discretisation method 'zoh' (exact zero-order hold through the "
                f"matrix exponential) needs a right-hand side affine in the states and inputs, but "
                f"rhs is nonlinear in {list(self.states + self.inputs)}; use method 'rk4', "
                f"'collocation' or 'integrator'."
            )
        Ac, Bc, k = self.matrices()
        A, G = self._exp_and_integral(Ac, dt)
        return A, G @ Bc, G @ k

    def _exp_and_integral(self, Ac: np.ndarray, dt: float) -> tuple[np.ndarray, np.ndarray]:
        """``e^{A_c dt}`` and ``int_0^dt e^{A_c s} ds`` from one exponential of ``[[A_c, I], [0, 0]] dt``."""
        n = self.nx
        import scipy.linalg  # local: only a zero-order hold needs it, not every start-up

        M = scipy.linalg.expm(np.block([[Ac, np.eye(n)], [np.zeros((n, 2 * n))]]) * dt)
        return M[:n, :n], M[:n, n:]

    def discretise(
        self,
        dt: float,
        discretisation: Discretisation | Mapping[str, Any] | None = None,
        *,
        name: str | None = None,
        state_set: Polytope | None = None,
        input_set: Polytope | None = None,
    ) -> Model:
        """The discrete-time model of one sampling time (cached per ``dt`` and method).

        Parameters
        ----------
        dt : float
            Sampling time in seconds (> 0).
        discretisation : Discretisation or mapping, optional
            The method; default ``zoh`` for an affine ODE and ``rk4`` otherwise.
        name : str, optional
            Name of the model (default: the ODE's name).
        state_set, input_set : Polytope, optional
            Constraint sets of the model.

        Returns
        -------
        Model
            A :class:`~mgmpc.model.LinearModel` when the ODE is affine in ``(x, u)``, else a
            nonlinear :class:`~mgmpc.model.Model`. ``parameters`` records the ODE's parameters,
            ``dt`` and the method.

        Raises
        ------
        ModelError
            ``zoh`` for a nonlinear ODE, or a bad ``dt``.
        ConfigError
            ``discretisation`` is a mapping with bad keys or values.
        """
        dt = self._check_dt(dt)
        linear = self.is_linear
        d = self._method(discretisation, linear)
        key = (dt, d)
        if key not in self._cache:
            self._cache[key] = self._build(dt, d, linear)
        model = self._cache[key]
        out = model.with_sets(state_set, input_set)
        out.name = str(name) if name is not None else model.name
        return out

    def _build(self, dt: float, d: Discretisation, linear: bool) -> Model:
        info: dict[str, Any] = {**self.parameters, "dt": dt, "ode": self.name,
                                "discretisation": d.model_dump()}
        if d.method == "zoh":
            A, B, c = self._zoh(dt, d)
            return LinearModel(self.name, self.states, self.inputs, dt, A, B, c, parameters=info)
        F = self.step_function(dt, d)
        p = self._p_nominal()
        if linear:  # the step map is affine: read (A, B, c) off it at the origin
            xs, us = ca.SX.sym("xs", self.nx), ca.SX.sym("us", self.nu)
            xn = F(xs, us, p)
            J = ca.Function("J", [xs, us], [ca.jacobian(xn, xs), ca.jacobian(xn, us), xn])
            A, B, c = (np.asarray(m, float) for m in J(np.zeros(self.nx), np.zeros(self.nu)))
            return LinearModel(self.name, self.states, self.inputs, dt, A, B, c.reshape(-1),
                               parameters=info)

        def dynamics(x: Any, u: Any) -> Any:
            return F(x, u, p)

        return Model(self.name, self.states, self.inputs, dt, dynamics, parameters=info)

    def parameter_gain(self, dt: float, parameter: str,
                       discretisation: Discretisation | Mapping[str, Any] | None = None,
                       x: Any = None, u: Any = None) -> np.ndarray:
        """``d x(dt) / d p``: how a change of one parameter over a step moves the successor.

        For a parameter held constant over the step (an outdoor temperature, a load) and entering
        the right-hand side additively, this is the exact gain ``Gamma dk/dp`` for ``zoh``; for the
        other methods it is the derivative of their one-step map (CasADi's algorithmic
        differentiation), at ``(x, u)``.

        Parameters
        ----------
        dt : float
            Sampling time in seconds.
        parameter : str
            One of :attr:`parameters`.
        discretisation : Discretisation or mapping, optional
            The method; default as in :meth:`discretise`.
        x, u : array_like, optional
            Where to differentiate (default: zeros); irrelevant for an affine ODE whose parameter
            enters additively.

        Returns
        -------
        numpy.ndarray
            Shape ``(nx,)``.

        Raises
        ------
        ModelError
            Unknown parameter, or ``zoh`` with a parameter that multiplies a state or an input.
        """
        dt = self._check_dt(dt)
        if parameter not in self.parameters:
            raise ModelError(f"ODE '{self.name}': no parameter '{parameter}'; the parameters are "
                             f"{list(self.parameters)}.")
        j = list(self.parameters).index(parameter)
        d = self._method(discretisation, self.is_linear)
        xv = np.zeros(self.nx) if x is None else np.asarray(x, float).reshape(-1)
        uv = np.zeros(self.nu) if u is None else np.asarray(u, float).reshape(-1)
        if d.method == "zoh":
            dk = ca.jacobian(self._xdot, self._p[j])
            if ca.depends_on(dk, ca.vertcat(self._x, self._u)):
                raise ModelError(
                    f"ODE '{self.name}': parameter '{parameter}' multiplies a state or an input, so "
                    f"the zero-order-hold gain Gamma dk/dp is not its derivative; use method 'rk4'."
                )
            gk = ca.Function("gk", [self._x, self._u, self._p], [dk])
            _, G = self._exp_and_integral(self.matrices()[0], dt)
            return G @ np.asarray(gk(xv, uv, self._p_nominal()), float).reshape(self.nx)
        F = self.step_function(dt, d)
        ps = ca.SX.sym("ps", len(self.parameters))
        J = ca.Function("Jp", [ps], [ca.jacobian(F(ca.DM(xv), ca.DM(uv), ps), ps)])
        return np.asarray(J(self._p_nominal()), float)[:, j].reshape(self.nx)

    def __repr__(self) -> str:
        return (f"ODE({self.name!r}, states={list(self.states)}, inputs={list(self.inputs)}, "
                f"parameters={list(self.parameters)})")
