"""Back ends (a plugin kind): solve the transcribed OCP, built once, many times.

A back end declares its capabilities as class attributes; :meth:`Backend.check` refuses a
problem outside them with a sentence saying which requirement failed (the CVXPY way).
"""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass, field
from typing import ClassVar

import numpy as np

from mgmpc.backend_options import Opt
from mgmpc.errors import UnsupportedProblemError
from mgmpc.transcription import Transcription

__all__ = ["Backend", "SolveResult", "classify_status", "parse_backend", "STATUS_KINDS",
           "NORMALISED_STATUSES"]

#: The statuses a solver adapter maps its own to (the raw one is kept in ``SolveResult.status``).
NORMALISED_STATUSES = ("optimal", "optimal_inaccurate", "infeasible", "max_iter", "time_limit",
                       "error")
#: The kind of each normalised status (:data:`STATUS_KINDS`).
_KIND_OF = {"optimal": "optimal", "optimal_inaccurate": "numerical", "infeasible": "infeasible",
            "max_iter": "iteration-limit", "time_limit": "time-limit", "error": "numerical"}

#: Normalised kinds of a solver's answer (:func:`classify_status`).
STATUS_KINDS = ("optimal", "iteration-limit", "time-limit", "infeasible", "invalid-option",
                "numerical")


def parse_backend(spec: str) -> tuple[str, dict[str, object]]:
    """``"qp:osqp"`` -> ``("qp", {"solver": "osqp"})``; ``"casadi"`` -> ``("casadi", {})``.

    The ``--backend NAME[:SOLVER]`` syntax of every command.

    Parameters
    ----------
    spec : str
        A back-end name, optionally followed by ``:solver``.

    Returns
    -------
    tuple
        Registry name and back-end options.
    """
    from mgmpc.errors import ConfigError

    name, _, solver = spec.partition(":")
    if not name:
        raise ConfigError(f"back end {spec!r} has no name; write NAME or NAME:SOLVER, "
                          f"e.g. 'qp:osqp'.")
    return name, ({"solver": solver} if solver else {})


def classify_status(status: str, success: bool, normalised: str = "") -> str:
    """The normalised kind of a solver status (one of :data:`STATUS_KINDS`).

    Parameters
    ----------
    status : str
        The solver's own status (``"Maximum_Iterations_Exceeded"``, ``"osqp: maximum iterations
        reached"``, ``"daqp: iteration limit"``, ...).
    success : bool
        Whether the solver claims success.
    normalised : str
        The adapter's normalised status (:data:`NORMALISED_STATUSES`), when it has a status map;
        it decides the kind, and the status text is read only without it.

    Returns
    -------
    str
        ``"optimal"`` for a claimed success; otherwise what the status says the solver hit.
    """
    if success:
        return "optimal"
    if normalised in _KIND_OF:
        return _KIND_OF[normalised]
    s = status.lower()
    if "iter" in s:
        return "iteration-limit"
    if "time" in s or "cpu" in s:
        return "time-limit"
    if "infeasib" in s:
        return "infeasible"
    if "invalid_option" in s or "invalid option" in s:
        return "invalid-option"
    return "numerical"


@dataclass
class SolveResult:
    """What one solve returned."""

    w: np.ndarray
    status: str
    success: bool
    objective: float
    solve_time_s: float  # the solver's own time
    iterations: int
    lam_g: np.ndarray | None = None
    extra: dict[str, object] = field(default_factory=dict)
    #: ``g(w, x0)`` when the back end has it cheaply (the controller verifies with it).
    g: np.ndarray | None = None
    #: The adapter's normalised status (:data:`NORMALISED_STATUSES`); ``status`` is the raw one.
    normalised: str = ""

    @property
    def kind(self) -> str:
        """Normalised kind of the status (:func:`classify_status`)."""
        return classify_status(self.status, self.success, self.normalised)


class Backend:
    """Base class of back ends.

    Class attributes
    ----------------
    name : str
        Registry name.
    linear_only : bool
        Requires linear models and projections, polytopic sets and quadratic costs.
    supports_trees : bool
        Accepts prediction graphs that branch (scenario trees).
    self_warm_start : bool
        The back end warm-starts itself from its previous solve, so the controller passes
        ``w0=None`` instead of building the shifted previous solution (a back end may set it per
        instance, e.g. per solver).
    stateless : bool
        A solve's result depends on its arguments only (nothing is kept from one solve to the
        next), so a caller may skip a solve, or reuse the result of an equal back end's solve at
        the same arguments, without changing any later result. False by default (e.g. OSQP
        starts from its own previous solution).
    solvers : tuple of str
        The solver names the back end accepts (a plain registered name only; the name decides
        which library is loaded).
    allowed_options : mapping of str to mapping of str to Opt
        Per solver, the solver options a problem file may set (see
        :mod:`mgmpc.backend_options`); anything else is refused unless ``allow_unsafe=True``.
    unsafe_options : mapping of str to str
        Options known to write files, compile or load code, with the reason given in the refusal.

    Parameters
    ----------
    transcription : Transcription
        The OCP.
    allow_unsafe : bool
        Accept options outside the allow-list (the escape hatch for trusted files).
    **options
        Back-end specific.
    """

    name: ClassVar[str] = "backend"
    linear_only: ClassVar[bool] = False
    supports_trees: ClassVar[bool] = True
    solvers: ClassVar[tuple[str, ...]] = ()
    allowed_options: ClassVar[Mapping[str, Mapping[str, Opt]]] = {}
    unsafe_options: ClassVar[Mapping[str, str]] = {}
    self_warm_start: bool = False
    stateless: ClassVar[bool] = False

    def __init__(self, transcription: Transcription, *, allow_unsafe: bool = False,
                 **options: object) -> None:
        self.transcription = transcription
        self.allow_unsafe = allow_unsafe
        self.check(transcription)

    @classmethod
    def check(cls, tr: Transcription) -> None:
        """Raise :class:`UnsupportedProblemError` when ``tr`` is outside the capabilities."""
        if not cls.supports_trees and not tr.graph.is_path:
            raise UnsupportedProblemError(
                f"back end '{cls.name}' handles chains of stages only, but the prediction graph "
                f"branches (scenario tree); use back end 'casadi'."
            )
        if cls.linear_only:
            for s in tr.graph.segments:
                if not s.model.is_linear:
                    raise UnsupportedProblemError(
                        f"back end '{cls.name}' needs linear models, but stage {s.stage + 1} uses "
                        f"'{s.model.name}', which is nonlinear; use back end 'casadi' (IPOPT)."
                    )
                if s.projection is not None and not s.projection.is_linear:
                    raise UnsupportedProblemError(
                        f"back end '{cls.name}' needs linear projections, but projection "
                        f"'{s.projection.name}' into stage {s.stage + 1} is nonlinear; use back "
                        f"end 'casadi'."
                    )

    def solve(self, x0: np.ndarray, t: float, w0: np.ndarray | None = None,
              lam_g0: np.ndarray | None = None) -> SolveResult:
        """Solve the OCP at measured state ``x0`` and absolute time ``t``.

        Parameters
        ----------
        x0 : numpy.ndarray
            Measured state (finite; the controller validates it).
        t : float
            Absolute time.
        w0 : numpy.ndarray, optional
            Primal warm start (the shifted previous solution), None for a cold start.
        lam_g0 : numpy.ndarray, optional
            Multipliers of the previous solve, for back ends that use them.

        Returns
        -------
        SolveResult
            The solver's answer, *unverified*: the controller checks it against the OCP's rows
            (:func:`mgmpc.verification.check_solution`) before using it.
        """
        raise NotImplementedError

    def fallback_solve(self, x0: np.ndarray, t: float) -> SolveResult | None:
        """A second opinion from another solver, tried when :meth:`solve`'s answer fails
        (by status or by verification); None when the back end has none.

        Parameters
        ----------
        x0 : numpy.ndarray
            Measured state.
        t : float
            Absolute time.

        Returns
        -------
        SolveResult or None
            The other solver's answer, unverified.
        """
        return None

    def reset(self) -> None:
        """Forget every warm start the back end keeps itself, so that the next solve behaves as
        on a freshly built back end (:meth:`mgmpc.controller.Controller.reset` calls it)."""

    def limit_hint(self, kind: str) -> str:
        """How to raise the limit a failed solve hit (``kind`` from :func:`classify_status`),
        e.g. ``"raise backend option 'ipopt.max_iter' (now 500)"``; empty when unknown.

        Parameters
        ----------
        kind : str
            ``"iteration-limit"`` or ``"time-limit"``.

        Returns
        -------
        str
            The advice, or ``""``.
        """
        return ""
