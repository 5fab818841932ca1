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
  ``x0 - x(0) in Omega`` and the plant receives ``u(0) + K (x0 - x(0))``. That constraint needs
  the rows of ``Omega``; where they are too many to enumerate (the a-priori zonotope bound of
  :meth:`~mgmpc.invariant.ImplicitTube.enumerable` for a box ``D``), ``Omega`` on the first
  stage is instead the maximal RPI set inside ``FIRST_STAGE_BOX = 1.25`` times the bounding box
  of ``F(alpha, s)`` (:meth:`~mgmpc.invariant.ImplicitTube.rpi_in_box`): robust positively
  invariant, a few rows, containing the mRPI set; ``"alpha"`` and ``"s"`` stay those of
  ``F(alpha, s)``.

What the segment carries
------------------------
The checker reads the tube from typed fields (:mod:`mgmpc.graph`), never from the scheme's name:

``segment.tube``
    A :class:`~mgmpc.graph.TubeCertificate`: ``D`` (the disturbance set, a
    :class:`~mgmpc.sets.Box` when given by half-widths), ``K`` (the ancillary gain, shape
    ``(nu, nx)``, ``u_d = u + K (x_d - x)``), ``tube`` (``Omega``, an
    :class:`~mgmpc.invariant.ImplicitTube`: its support function needs no rows; ``H``/``h`` are
    built on first use), ``alpha`` (achieved, ``A_K^s D ⊆ alpha D``) and ``s`` (terms of the sum).
``segment.tightening``
    A :class:`~mgmpc.graph.Tightening` with the stage's declared state and input sets.

The mathematics is in the framework: the gains in :mod:`mgmpc.gains`, ``alpha``, ``s`` and the
implicit tube in :mod:`mgmpc.invariant`, the tightening in :meth:`mgmpc.sets.Polytope.tighten`
and :meth:`mgmpc.sets.TimeVaryingSet.tighten`. Tightening needs only the support function of
``Omega`` (all rows at once), so no Minkowski sum is formed for it; the rows of ``Omega`` are
built where something needs them (the first stage's initial tube, the checker), per independent
block of coordinates when ``A_K`` and ``D`` decouple.
"""

from __future__ import annotations

from typing import Any, ClassVar, Literal

import numpy as np
from pydantic import BaseModel, ConfigDict, Field

from mgmpc._arrays import as_float_array
from mgmpc.errors import DimensionError, EmptySetError, SchemeError, did_you_mean
from mgmpc.gains import closed_loop, deadbeat_gain, lqr_gain
from mgmpc.graph import InitialTube, Segment, TubeCertificate
from mgmpc.invariant import ImplicitTube, mrpi_alpha_s, mrpi_outer
from mgmpc.invariant import mrpi_support as omega_support
from mgmpc.model import Model
from mgmpc.problem import Stage
from mgmpc.scheme import Scheme, SchemeContext
from mgmpc.sets import Box, Polytope, TimeVaryingSet

__all__ = [
    "TubeScheme",
    "TubeDesign",
    "lqr_gain",
    "deadbeat_gain",
    "mrpi_outer",
    "omega_support",
    "disturbance_set",
    "tighten_states",
    "tighten_inputs",
]

FloatArray = np.ndarray

#: On a first stage whose ``Omega`` is too large to enumerate, the tube is the maximal RPI set
#: inside this multiple of ``Omega``'s bounding box (:meth:`ImplicitTube.rpi_in_box`).
FIRST_STAGE_BOX = 1.25


class RowParam(BaseModel):
    """One general disturbance row ``sum coeffs[name] * d_name <= le``."""

    model_config = ConfigDict(extra="forbid")
    coeffs: dict[str, float]
    le: float


# --------------------------------------------------------------------------------------------
# parameters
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
                f"{did_you_mean(k, names)}expected one of {list(names)}."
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
    """What the tube scheme derived for one stage (becomes ``segment.tube``).

    Attributes
    ----------
    D : Polytope
    K : numpy.ndarray, shape (nu, nx)
    tube : ImplicitTube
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
        Cap on the number of terms of the sum (default 1000; the tube is implicit, so a
        large ``s`` costs support evaluations only).

    Notes
    -----
    The segment carries ``tube`` (a :class:`~mgmpc.graph.TubeCertificate`) and ``tightening``
    (the declared sets); see the module docstring.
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
        max_s: int = Field(default=1000, ge=1, le=100_000)

    def __init__(self, disturbance: dict[str, float] | list[RowParam],
                 K: str | list[list[float]] | FloatArray = "lqr",
                 Q_K: Any = None, R_K: Any = None, alpha: float = 0.05, max_s: int = 1000) -> None:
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
                                _weight(self.R_K, model.nu, "R_K"), where)
            if self.K_spec == "deadbeat":
                return deadbeat_gain(A, B, model.name, where)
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
        AK = closed_loop(model.A, model.B, K)  # type: ignore[attr-defined]
        a, s = mrpi_alpha_s(AK, D, self.alpha, self.max_s, where)
        # implicit: tightening uses the support function; rows are built on first use only
        return TubeDesign(D, K, ImplicitTube(AK, D, a, s, name="Omega", where=where), a, s)

    # ------------------------------------------------------------------ expansion
    def expand(self, stage: Stage, ctx: SchemeContext) -> list[Segment]:
        """One segment with the tightened sets (and the initial tube on the first stage)."""
        self.check(stage, ctx)
        where = f"scheme 'tube' on stage {ctx.index + 1} ('{stage.name}')"
        d = self.design_for(stage.model, where)
        if ctx.is_first and isinstance(d.tube, ImplicitTube) and d.tube.enumerable() is False:
            # the initial-tube constraint needs rows, and Omega has too many: use the maximal
            # RPI set inside 1.25 x Omega's bounding box (few rows, RPI, contains the mRPI set)
            d = TubeDesign(d.D, d.K, d.tube.rpi_in_box(FIRST_STAGE_BOX)[0], d.alpha, d.s)
        self.design = d
        X_n = tighten_states(stage.state_set, d.tube, where)
        U_n = tighten_inputs(stage.input_set, d.K, d.tube, where)
        overrides: dict[str, object] = {"tube": TubeCertificate(d.D, d.K, d.tube, d.alpha, d.s)}
        if ctx.is_first:
            overrides["initial_tube"] = InitialTube(d.tube, d.K)
        return [self.tightened_segment(stage, ctx, X_n, U_n, **overrides)]

    def describe(self) -> dict[str, object]:
        """The derived numbers, for reports (``segment.report``)."""
        if self.design is None:
            return {"scheme": self.name}
        d = self.design
        return {"scheme": self.name, "D": d.D, "K": d.K, "tube": d.tube, "alpha": d.alpha,
                "s": d.s}


def tighten_states(X: TimeVaryingSet, Omega: Polytope, where: str) -> TimeVaryingSet:
    """``X ⊖ Omega`` on the base and every window (:meth:`TimeVaryingSet.tighten`).

    Parameters
    ----------
    X : TimeVaryingSet
    Omega : Polytope
    where : str
        Context for messages.

    Returns
    -------
    TimeVaryingSet

    Raises
    ------
    EmptySetError
        Naming the emptied set (and the time window when one empties).
    """
    label = X.name or "state set"
    try:
        return X.tighten(Omega)
    except EmptySetError as exc:
        raise EmptySetError(
            f"{where}: the tightened state set X ⊖ Omega ({label}) is empty: the tube Omega "
            f"(bounding box half-widths {_half_widths(Omega)}) does not fit; expected a smaller "
            f"disturbance set D or a faster gain K. ({exc})"
        ) from None


def tighten_inputs(U: Polytope, K: FloatArray, Omega: Polytope, where: str) -> Polytope:
    """``U ⊖ K Omega`` through support functions (:meth:`Polytope.tighten` with ``M = K``).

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

    Raises
    ------
    EmptySetError
        If the tightened input set is empty.
    """
    label = U.name or "input set"
    try:
        return U.tighten(Omega, K)
    except EmptySetError:
        raise EmptySetError(
            f"{where}: the tightened input set U ⊖ K Omega ({label}) is empty: the ancillary "
            f"law needs inputs up to {_half_widths(Omega, K)} around the nominal one, more than "
            f"the input set allows; expected a smaller disturbance set D, a gentler gain K "
            f"(larger R_K) or a larger input set."
        ) from None


def _half_widths(P: Polytope, M: FloatArray | None = None) -> list[float]:
    """Half-widths of the bounding box of ``M P`` (support functions only)."""
    Mm = np.eye(P.dim) if M is None else np.asarray(M, float)
    s = P.support_many(np.vstack([Mm, -Mm]))
    k = Mm.shape[0]
    return [float(f"{v:.4g}") for v in 0.5 * (s[:k] + s[k:])]
