"""Scheme ``tube``: tube-based robust MPC for a linear stage (Assumption 2.4, Section V).

The error ``e = x_d - x`` between the uncertain system ``x_d+ = A x_d + B u_d + c + d`` (``d`` in
the disturbance set ``D``) and the nominal one ``x+ = A x + B u + c`` under the ancillary law
``u_d = u + K e`` evolves as ``e+ = A_K e + d`` with ``A_K = A + B K``. Its invariant tube
``Omega`` is the outer approximation of the minimal robust positively invariant (mRPI) set of
Rakovic, Kerrigan, Kouramas and Mayne (2005)::

    Omega = (1 - alpha)^-1 (D ⊕ A_K D ⊕ ... ⊕ A_K^(s-1) D),

with ``s`` the smallest integer for which ``A_K^s D ⊆ alpha_req D`` and ``alpha`` the factor that
``s`` actually achieves (``alpha <= alpha_req``; ``alpha = 0`` for a dead-beat ``K``, when the
sum is the exact mRPI set). Both are computed with support functions: for ``D = {d : F d <= g}``,
``alpha(s) = max_i h_D((A_K^s)^T F_i) / g_i``. ``Omega`` is robust positively invariant:
``A_K Omega ⊕ D ⊆ Omega``.

The nominal sets are tightened by the tube (Pontryagin differences)::

    X_n = X ⊖ Omega   (the base and every time window)
    U_n = U ⊖ K Omega

so that ``x in X_n``, ``u in U_n`` and ``e in Omega`` give ``x_d in X`` and ``u_d in U``.

Position in the chain
---------------------
* A later stage (the paper's coarse stage with model (3)): the segment gets the tightened sets
  only; the ancillary law lives in the proof (Assumption 2.4), not in the plant.
* The first stage (Section V, a robust first stage): the segment also gets
  ``initial_tube = InitialTube(Omega, K)``, so the nominal ``x(0)`` is a decision variable with
  ``x0 - x(0) in Omega`` and the plant receives ``u(0) + K (x0 - x(0))``.

Segment metadata
----------------
``segment.meta`` carries exactly these keys (read by the checker's ``tube-feasible`` obligation):

``"scheme"``
    ``"tube"``.
``"D"``
    The disturbance set, a :class:`~mgmpc.sets.Polytope` (a :class:`~mgmpc.sets.Box` when given
    by half-widths).
``"K"``
    The ancillary gain, ``numpy.ndarray`` of shape ``(nu, nx)`` (``u_d = u + K (x_d - x)``).
``"tube"``
    ``Omega``, a :class:`~mgmpc.sets.Polytope` (minimal H-representation).
``"alpha"``
    The achieved factor ``alpha`` (float, ``A_K^s D ⊆ alpha D``, ``alpha <= alpha_req``).
``"s"``
    The number of terms of the sum (int).
``"original_state_set"``
    The stage's state set before tightening (:class:`~mgmpc.sets.TimeVaryingSet`).
``"original_input_set"``
    The stage's input set before tightening (:class:`~mgmpc.sets.Polytope`).

A Minkowski sum of general polytopes grows fast, so ``Omega`` is computed per independent block
of coordinates when ``A_K`` and ``D`` decouple (the robot's ``x`` and ``y`` axes are two planar
problems) and assembled as a Cartesian product, which is exact. After every sum the
H-representation is reduced with :meth:`~mgmpc.sets.Polytope.minimal`.
"""

from __future__ import annotations

import difflib
from typing import Any, ClassVar, Literal

import numpy as np
import scipy.linalg
from pydantic import BaseModel, ConfigDict, Field

from mgmpc._arrays import as_float_array
from mgmpc.errors import DimensionError, EmptySetError, SchemeError
from mgmpc.graph import InitialTube, Segment
from mgmpc.model import Model
from mgmpc.problem import Stage
from mgmpc.scheme import Scheme, SchemeContext
from mgmpc.sets import Box, Polytope, TimeVaryingSet, TimeWindow

__all__ = [
    "TubeScheme",
    "TubeDesign",
    "lqr_gain",
    "deadbeat_gain",
    "mrpi_outer",
    "disturbance_set",
]

FloatArray = np.ndarray


class RowParam(BaseModel):
    """One general disturbance row ``sum coeffs[name] * d_name <= le``."""

    model_config = ConfigDict(extra="forbid")
    coeffs: dict[str, float]
    le: float


# --------------------------------------------------------------------------------------------
# gains
# --------------------------------------------------------------------------------------------


def _weight(value: list[float] | list[list[float]] | None, n: int, what: str) -> FloatArray:
    """Identity, a diagonal (list) or a full matrix (list of lists) of size ``n``."""
    if value is None:
        return np.eye(n)
    arr = as_float_array(value, f"scheme 'tube': {what}")
    if arr.ndim == 1:
        arr = np.diag(arr)
    if arr.shape != (n, n):
        raise DimensionError(
            f"scheme 'tube': {what} must be {n} diagonal entries or a {n}x{n} matrix, found shape "
            f"{arr.shape}; give one weight per {'state' if what == 'Q_K' else 'input'}."
        )
    return arr


def lqr_gain(A: FloatArray, B: FloatArray, Q: FloatArray, R: FloatArray) -> FloatArray:
    """The discrete LQR gain ``K`` (``u = K x``) from :func:`scipy.linalg.solve_discrete_are`.

    Parameters
    ----------
    A, B : numpy.ndarray
        System matrices, shapes ``(nx, nx)`` and ``(nx, nu)``.
    Q, R : numpy.ndarray
        Weights, positive semi-definite ``(nx, nx)`` and positive definite ``(nu, nu)``.

    Returns
    -------
    numpy.ndarray, shape (nu, nx)
        ``K = -(R + B^T P B)^-1 B^T P A``, so that ``A + B K`` is Schur stable.

    Raises
    ------
    SchemeError
        If the Riccati equation has no stabilising solution (``(A, B)`` not stabilisable).
    """
    try:
        P = scipy.linalg.solve_discrete_are(A, B, Q, R)
    except (ValueError, np.linalg.LinAlgError) as exc:
        raise SchemeError(
            f"scheme 'tube': the discrete Riccati equation for the LQR gain has no stabilising "
            f"solution ({exc}); expected a stabilisable (A, B) and R positive definite. Check "
            f"Q_K/R_K or give K explicitly."
        ) from exc
    K: FloatArray = -np.linalg.solve(R + B.T @ P @ B, B.T @ P @ A)
    return K


def _components(adj: np.ndarray) -> list[np.ndarray]:
    """Connected components of an undirected graph given by a boolean adjacency matrix."""
    n = adj.shape[0]
    seen = np.zeros(n, dtype=bool)
    out: list[np.ndarray] = []
    for start in range(n):
        if seen[start]:
            continue
        stack, comp = [start], []
        seen[start] = True
        while stack:
            i = stack.pop()
            comp.append(i)
            for j in np.flatnonzero(adj[i] & ~seen):
                seen[j] = True
                stack.append(int(j))
        out.append(np.array(sorted(comp)))
    return out


def _nonzero(M: FloatArray) -> np.ndarray:
    scale = float(np.max(np.abs(M), initial=0.0))
    return np.abs(M) > 1e-12 * max(scale, 1.0)


def deadbeat_gain(A: FloatArray, B: FloatArray, model: str = "model") -> FloatArray:
    """A dead-beat gain ``K`` (``A + B K`` nilpotent) where each coupled block has one input.

    The states and inputs are split into independent blocks (coupled through ``A`` or ``B``);
    each block with a single input gets Ackermann's gain for the characteristic polynomial
    ``z^n``: ``K = -e_n^T C^-1 A^n`` with ``C`` the block's controllability matrix. A block
    without inputs must already be nilpotent.

    Parameters
    ----------
    A, B : numpy.ndarray
        System matrices.
    model : str
        Model name for messages.

    Returns
    -------
    numpy.ndarray, shape (nu, nx)

    Raises
    ------
    SchemeError
        If a block has several inputs, or is not controllable, or has no input and is not
        nilpotent.
    """
    nx, nu = B.shape
    adj = np.zeros((nx + nu, nx + nu), dtype=bool)
    adj[:nx, :nx] = _nonzero(A) | _nonzero(A).T
    adj[:nx, nx:] = _nonzero(B)
    adj[nx:, :nx] = _nonzero(B).T
    K = np.zeros((nu, nx))
    for comp in _components(adj):
        xs = comp[comp < nx]
        us = comp[comp >= nx] - nx
        if xs.size == 0:
            continue
        Ab = A[np.ix_(xs, xs)]
        n = xs.size
        if us.size == 0:
            if np.max(np.abs(np.linalg.matrix_power(Ab, n)), initial=0.0) > 1e-9:
                raise SchemeError(
                    f"scheme 'tube': K = \"deadbeat\" needs A + B K nilpotent, but the states "
                    f"{xs.tolist()} of '{model}' are not driven by any input and their dynamics "
                    f"are not nilpotent; use K = \"lqr\" or give K explicitly."
                )
            continue
        if us.size > 1:
            raise SchemeError(
                f"scheme 'tube': K = \"deadbeat\" is implemented for blocks driven by one input, "
                f"but in '{model}' the states {xs.tolist()} are coupled to the inputs "
                f"{us.tolist()}; use K = \"lqr\" or give K explicitly."
            )
        b = B[xs, us[0]].reshape(n, 1)
        C = np.hstack([np.linalg.matrix_power(Ab, k) @ b for k in range(n)])
        if np.linalg.matrix_rank(C) < n:
            raise SchemeError(
                f"scheme 'tube': K = \"deadbeat\" needs a controllable model, but the states "
                f"{xs.tolist()} of '{model}' are not controllable from input {int(us[0])}; use "
                f"K = \"lqr\" or give K explicitly."
            )
        e_n = np.zeros(n)
        e_n[-1] = 1.0
        K[us[0], xs] = -e_n @ np.linalg.solve(C, np.linalg.matrix_power(Ab, n))
    return K


# --------------------------------------------------------------------------------------------
# the invariant tube
# --------------------------------------------------------------------------------------------


def _alpha_of(Ms: FloatArray, D: Polytope, F: FloatArray, g: FloatArray) -> float:
    """``min {a : M D ⊆ a D}`` = ``max_i h_D(M^T F_i) / g_i`` (needs ``g > 0``)."""
    return float(np.max(D.support_many(F @ Ms) / g))


def _sum_block(AK: FloatArray, D: Polytope, s: int) -> Polytope:
    """``D ⊕ AK D ⊕ ... ⊕ AK^(s-1) D`` with :meth:`Polytope.minimal` after every sum."""
    out: Polytope = D
    M = np.eye(AK.shape[0])
    VD = D.vertices()
    for _ in range(1, s):
        M = AK @ M
        # the image from D's vertices: H M^-1 would have rows growing like |eig|^-i
        out = out.minkowski_sum(Polytope.from_vertices(VD @ M.T)).minimal()
    return out


def _restrict(D: Polytope, idx: np.ndarray) -> Polytope | None:
    """``D`` restricted to the coordinates ``idx`` when no active row couples them to others."""
    Hf, hf = D.finite_rows()
    inside = ~np.any(_nonzero(Hf)[:, np.setdiff1d(np.arange(D.dim), idx)], axis=1)
    touches = np.any(_nonzero(Hf)[:, idx], axis=1)
    if np.any(touches & ~inside):
        return None
    if isinstance(D, Box):
        return Box(D.lb[idx], D.ub[idx])
    return Polytope(Hf[inside][:, idx], hf[inside])


def _blocks(AK: FloatArray, D: Polytope) -> list[np.ndarray]:
    """Independent coordinate blocks of ``e+ = AK e + d`` (coupled through ``AK`` or ``D``)."""
    n = AK.shape[0]
    adj = _nonzero(AK) | _nonzero(AK).T
    Hf, _ = D.finite_rows()
    for row in _nonzero(Hf):
        idx = np.flatnonzero(row)
        adj[np.ix_(idx, idx)] = True
    adj[np.arange(n), np.arange(n)] = False
    return _components(adj)


def mrpi_outer(AK: FloatArray, D: Polytope, alpha: float = 0.05, max_s: int = 100,
               where: str = "scheme 'tube'") -> tuple[Polytope, float, int]:
    """Rakovic et al. (2005) outer approximation ``F(alpha, s)`` of the mRPI set of ``AK``, ``D``.

    Parameters
    ----------
    AK : numpy.ndarray, shape (n, n)
        Closed-loop error dynamics ``A + B K`` (Schur stable).
    D : Polytope
        Disturbance set: bounded, with the origin in its interior.
    alpha : float
        Requested factor ``0 < alpha < 1``.
    max_s : int
        Largest number of terms tried.
    where : str
        Context for messages.

    Returns
    -------
    Omega : Polytope
        ``(1 - alpha_s)^-1 ⊕_{i<s} AK^i D`` in minimal H-representation; robust positively
        invariant for ``e+ = AK e + d``.
    alpha_s : float
        The achieved factor, ``AK^s D ⊆ alpha_s D`` with ``alpha_s <= alpha``.
    s : int
        The number of terms.

    Raises
    ------
    SchemeError
        If ``AK`` is not Schur stable, ``D`` does not contain the origin in its interior or is
        unbounded, or no ``s <= max_s`` reaches ``alpha``.
    """
    n = AK.shape[0]
    rho = float(np.max(np.abs(np.linalg.eigvals(AK))))
    if not rho < 1.0:
        raise SchemeError(
            f"{where}: the error dynamics A + B K must be Schur stable (spectral radius < 1) for "
            f"an invariant tube to exist, found spectral radius {rho:.6g}; choose K = \"lqr\" or a "
            f"stabilising K."
        )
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
    F, g = Hf / nrm[:, None], hf / nrm
    s, Ms, a = 0, np.eye(n), np.inf
    while a > alpha:
        s += 1
        if s > max_s:
            raise SchemeError(
                f"{where}: no s <= max_s = {max_s} gives A_K^s D ⊆ alpha D with alpha = {alpha:g} "
                f"(reached alpha = {a:.3g}; spectral radius of A + B K {rho:.4g}); increase max_s "
                f"or alpha, or choose a faster K."
            )
        Ms = AK @ Ms
        a = _alpha_of(Ms, D, F, g)
    a = max(a, 0.0)
    blocks = _blocks(AK, D)
    if len(blocks) > 1:
        pieces: list[tuple[np.ndarray, Polytope]] = []
        for idx in blocks:
            Db = _restrict(D, idx)
            if Db is None:  # a row of D couples blocks: fall back to the full sum
                pieces = []
                break
            pieces.append((idx, _sum_block(AK[np.ix_(idx, idx)], Db, s)))
        if pieces:
            rows, rhs = [], []
            for idx, P in pieces:
                Hb = np.zeros((P.n_constraints, n))
                Hb[:, idx] = P.H
                rows.append(Hb)
                rhs.append(P.h)
            F_s = Polytope(np.vstack(rows), np.concatenate(rhs))
        else:
            F_s = _sum_block(AK, D, s)
    else:
        F_s = _sum_block(AK, D, s)
    Omega = Polytope(F_s.H, F_s.h / (1.0 - a), name="Omega").minimal()
    return Polytope(Omega.H, Omega.h, name="Omega"), a, s


def omega_support(AK: FloatArray, D: Polytope, alpha: float, s: int, A: FloatArray) -> FloatArray:
    """Exact support of ``(1 - alpha)^-1 ⊕_{i<s} AK^i D`` on the rows of ``A`` (no polytope).

    Parameters
    ----------
    AK : numpy.ndarray, shape (n, n)
    D : Polytope
    alpha : float
    s : int
    A : numpy.ndarray, shape (m, n)
        Directions, one per row.

    Returns
    -------
    numpy.ndarray, shape (m,)
    """
    A = np.atleast_2d(np.asarray(A, float))
    total = np.zeros(A.shape[0])
    M = np.eye(AK.shape[0])
    for _ in range(s):
        total += D.support_many(A @ M)
        M = AK @ M
    return total / (1.0 - alpha)


# --------------------------------------------------------------------------------------------
# parameters
# --------------------------------------------------------------------------------------------


def _closest(name: str, options: tuple[str, ...]) -> str:
    close = difflib.get_close_matches(name, list(options), n=1, cutoff=0.4)
    return f"did you mean '{close[0]}'? " if close else ""


def disturbance_set(spec: dict[str, float] | list[RowParam], model: Model,
                    where: str = "scheme 'tube'") -> Polytope:
    """The disturbance set ``D`` of ``model`` from half-widths by state name or general rows.

    Parameters
    ----------
    spec : dict of str to float, or list of RowParam
        ``{"px": 0.02, ...}``: the box ``|d_px| <= 0.02`` (states not named get half-width 0);
        rows: ``{coeffs = {px = 1, vx = 1}, le = 0.03}`` each.
    model : Model
        The stage's model (its state names).
    where : str
        Context for messages.

    Returns
    -------
    Polytope
        A :class:`Box` for half-widths.

    Raises
    ------
    SchemeError
        If a name is not a state of the model or a half-width is negative.
    """
    names = model.states

    def index(k: str) -> int:
        if k not in names:
            raise SchemeError(
                f"{where}: disturbance names '{k}', which is not a state of '{model.name}'; "
                f"{_closest(k, names)}expected one of {list(names)}."
            )
        return names.index(k)

    if isinstance(spec, dict):
        half = np.zeros(len(names))
        for k, v in spec.items():
            if not (np.isfinite(v) and v >= 0):
                raise SchemeError(
                    f"{where}: disturbance half-width of '{k}' must be a finite number >= 0, "
                    f"found {v}; give the bound |d_{k}| <= value."
                )
            half[index(k)] = v
        return Box(-half, half, name="D")
    H = np.zeros((len(spec), len(names)))
    h = np.zeros(len(spec))
    for r, row in enumerate(spec):
        for k, a in row.coeffs.items():
            H[r, index(k)] = a
        h[r] = row.le
    return Polytope(H, h, name="D")


# --------------------------------------------------------------------------------------------
# the scheme
# --------------------------------------------------------------------------------------------


class TubeDesign:
    """What the tube scheme derived for one stage (the values of ``segment.meta``).

    Attributes
    ----------
    D : Polytope
    K : numpy.ndarray, shape (nu, nx)
    tube : Polytope
        ``Omega``.
    alpha : float
    s : int
    """

    def __init__(self, D: Polytope, K: FloatArray, tube: Polytope, alpha: float, s: int) -> None:
        self.D, self.K, self.tube, self.alpha, self.s = D, K, tube, alpha, s


class TubeScheme(Scheme):
    """Plugin ``scheme:tube``: invariant tube, tightened sets, initial tube on the first stage.

    Parameters
    ----------
    disturbance : dict of str to float, or list of RowParam
        The disturbance set ``D`` (half-widths by state name, or general rows).
    K : "lqr", "deadbeat" or list of lists
        The ancillary gain (``u_d = u + K (x_d - x)``).
    Q_K, R_K : list, optional
        LQR weights (diagonal or full); default identity.
    alpha : float
        Requested factor of Rakovic's outer approximation (default 0.05).
    max_s : int
        Cap on the number of terms of the Minkowski sum (default 100).

    Notes
    -----
    ``segment.meta`` holds ``"scheme"`` (``"tube"``), ``"D"`` (Polytope), ``"K"`` (ndarray
    ``(nu, nx)``), ``"tube"`` (``Omega``, Polytope), ``"alpha"`` (achieved, float), ``"s"`` (int),
    ``"original_state_set"`` (TimeVaryingSet) and ``"original_input_set"`` (Polytope); see the
    module docstring.
    """

    name: ClassVar[str] = "tube"
    requires_linear: ClassVar[bool] = True
    allowed_positions: ClassVar[tuple[str, ...]] = ("first", "later")

    class Params(BaseModel):
        """Parameters of ``scheme = { plugin = "tube", params = {...} }``."""

        model_config = ConfigDict(extra="forbid")
        disturbance: dict[str, float] | list[RowParam]
        K: Literal["lqr", "deadbeat"] | list[list[float]] = "lqr"
        Q_K: list[float] | list[list[float]] | None = None
        R_K: list[float] | list[list[float]] | None = None
        alpha: float = Field(default=0.05, gt=0, lt=1)
        max_s: int = Field(default=100, ge=1, le=10_000)

    def __init__(self, disturbance: dict[str, float] | list[RowParam],
                 K: str | list[list[float]] | FloatArray = "lqr",
                 Q_K: Any = None, R_K: Any = None, alpha: float = 0.05, max_s: int = 100) -> None:
        self.disturbance = disturbance
        self.K_spec = K
        self.Q_K, self.R_K = Q_K, R_K
        self.alpha = float(alpha)
        self.max_s = int(max_s)
        self.design: TubeDesign | None = None

    @classmethod
    def create(cls, params: TubeScheme.Params) -> TubeScheme:
        """The scheme object from validated parameters."""
        return cls(params.disturbance, params.K, params.Q_K, params.R_K, params.alpha,
                   params.max_s)

    # ------------------------------------------------------------------ design
    def gain(self, model: Model, where: str) -> FloatArray:
        """The ancillary gain ``K`` for ``model`` (shape ``(nu, nx)``)."""
        A, B = model.A, model.B  # type: ignore[attr-defined]
        if isinstance(self.K_spec, str):
            if self.K_spec == "lqr":
                return lqr_gain(A, B, _weight(self.Q_K, model.nx, "Q_K"),
                                _weight(self.R_K, model.nu, "R_K"))
            if self.K_spec == "deadbeat":
                return deadbeat_gain(A, B, model.name)
            raise SchemeError(
                f"{where}: K must be \"lqr\", \"deadbeat\" or a matrix, found '{self.K_spec}'."
            )
        K = as_float_array(self.K_spec, f"{where}: K")
        if K.shape != (model.nu, model.nx):
            raise DimensionError(
                f"{where}: K must have shape ({model.nu}, {model.nx}) (inputs {list(model.inputs)} "
                f"by states {list(model.states)}), found {K.shape}; give one row per input."
            )
        return K

    def design_for(self, model: Model, where: str = "scheme 'tube'") -> TubeDesign:
        """Compute ``D``, ``K``, ``Omega``, ``alpha`` and ``s`` for a linear ``model``."""
        if not model.is_linear:
            raise SchemeError(
                f"{where} requires a linear model (it needs A and B for the tube), but "
                f"'{model.name}' is nonlinear; use scheme 'scenario-tree' or 'nominal' for it."
            )
        D = disturbance_set(self.disturbance, model, where)
        K = self.gain(model, where)
        AK = model.A + model.B @ K  # type: ignore[attr-defined]
        Omega, a, s = mrpi_outer(AK, D, self.alpha, self.max_s, where)
        return TubeDesign(D, K, Omega, a, s)

    # ------------------------------------------------------------------ expansion
    def expand(self, stage: Stage, ctx: SchemeContext) -> list[Segment]:
        """One segment with the tightened sets (and the initial tube on the first stage)."""
        self.check(stage, ctx)
        where = f"scheme 'tube' on stage {ctx.index + 1} ('{stage.name}')"
        d = self.design_for(stage.model, where)
        self.design = d
        X_n = tighten_states(stage.state_set, d.tube, where)
        U_n = tighten_inputs(stage.input_set, d.K, d.tube, where)
        overrides: dict[str, object] = {"state_set": X_n, "input_set": U_n}
        if ctx.is_first:
            overrides["initial_tube"] = InitialTube(d.tube, d.K)
        seg = self.segment(stage, ctx, **overrides)
        seg.meta.update(self.describe())
        seg.meta.update(original_state_set=stage.state_set, original_input_set=stage.input_set)
        return [seg]

    def describe(self) -> dict[str, object]:
        """The derived numbers (the ``segment.meta`` keys except the original sets)."""
        if self.design is None:
            return {"scheme": self.name}
        d = self.design
        return {"scheme": self.name, "D": d.D, "K": d.K, "tube": d.tube, "alpha": d.alpha,
                "s": d.s}


def tighten_states(X: TimeVaryingSet, Omega: Polytope, where: str) -> TimeVaryingSet:
    """``X ⊖ Omega`` on the base and every window; EmptySetError names the emptied set.

    Parameters
    ----------
    X : TimeVaryingSet
    Omega : Polytope
    where : str
        Context for messages.

    Returns
    -------
    TimeVaryingSet
    """
    label = X.name or "state set"
    try:
        base = X.base.pontryagin_difference(Omega)
    except EmptySetError as exc:
        raise EmptySetError(
            f"{where}: the tightened state set X ⊖ Omega ({label}) is empty: the tube Omega "
            f"(bounding box half-widths {_half_widths(Omega)}) does not fit inside the state set; "
            f"expected a smaller disturbance set D or a faster gain K. ({exc})"
        ) from None
    wins = []
    for j, w in enumerate(X.windows):
        try:
            Wn = w.set.pontryagin_difference(Omega)
            if base.intersect(Wn).is_empty():
                raise EmptySetError("the tightened window leaves no point of the tightened base")
        except EmptySetError as exc:
            raise EmptySetError(
                f"{where}: the tightened state set ({label}) is empty during time window {j} "
                f"([{w.t_start:g}, {w.t_end:g}] s): the tube Omega (bounding box half-widths "
                f"{_half_widths(Omega)}) does not fit in the free space next to that obstacle; "
                f"expected a smaller disturbance set D or a faster gain K. ({exc})"
            ) from None
        wins.append(TimeWindow(w.t_start, w.t_end, Wn))
    return TimeVaryingSet(base, wins, name=X.name)


def tighten_inputs(U: Polytope, K: FloatArray, Omega: Polytope, where: str) -> Polytope:
    """``U ⊖ K Omega`` through support functions (``h_{K Omega}(a) = h_Omega(K^T a)``).

    Parameters
    ----------
    U : Polytope
    K : numpy.ndarray, shape (nu, nx)
    Omega : Polytope
    where : str
        Context for messages.

    Returns
    -------
    Polytope
        A :class:`Box` when ``U`` is one.
    """
    label = U.name or "input set"
    fin = np.isfinite(U.h)
    h = U.h.copy()
    if fin.any():
        h[fin] = U.h[fin] - Omega.support_many(U.H[fin] @ K)
    out: Polytope
    if isinstance(U, Box):
        n = U.dim
        lb, ub = -h[n:], h[:n]
        out = (Polytope(np.zeros((1, n)), np.array([-1.0])) if np.any(lb > ub)
               else Box(lb, ub, name=U.name))
    else:
        out = Polytope(U.H, h, name=U.name)
    if out.is_empty():
        raise EmptySetError(
            f"{where}: the tightened input set U ⊖ K Omega ({label}) is empty: the ancillary "
            f"law needs inputs up to {_half_widths(Omega.linear_image(K))} around the nominal "
            f"one, more than the input set allows; expected a smaller disturbance set D, a "
            f"gentler gain K (larger R_K) or a larger input set."
        )
    return out


def _half_widths(P: Polytope) -> list[float]:
    s = P.support_many(np.vstack([np.eye(P.dim), -np.eye(P.dim)]))
    return [float(f"{v:.4g}") for v in 0.5 * (s[: P.dim] + s[P.dim:])]
