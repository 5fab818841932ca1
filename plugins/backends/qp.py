"""QP back end: the transcription read once as a sparse QP, then only bounds updated per step.

The QP standard form is :class:`mgmpc.qp_form.QPData` (a framework module: the constant matrices
of the transcription, read once, with rows merged and the bounds affine in ``x0`` per activity
pattern of the time windows); the solvers are adapters in
:mod:`mgmpc.plugins.backends.qp_solvers`, one file each, with their status maps. A step is one
comparison (the pattern), a dictionary look-up, one small matrix-vector product in ``x0``, the
solver's in-place update and its warm-started solve.

Sparse solvers (OSQP, PIQP) see the sparse form. The dense active-set solver DAQP sees the
*condensed* form: the equality rows (dynamics, links, initial state) are eliminated once through an
orthonormal null-space basis, ``w = w_p(x0) + Z y``, which leaves a small dense strictly convex QP
in ``y``.
"""

from __future__ import annotations

from typing import Any, ClassVar

import numpy as np

from mgmpc.backend import Backend, SolveResult
from mgmpc.backend_options import Opt, check_options, check_solver_name
from mgmpc.errors import ConfigError
from mgmpc.features import refuse_features
from mgmpc.plugins.backends.qp_solvers import ADAPTERS as _ADAPTERS
from mgmpc.plugins.backends.qp_solvers import Answer, QPSolver
from mgmpc.qp_form import QPData
from mgmpc.transcription import Transcription

__all__ = ["QPBackend", "QPData", "SOLVERS", "DEFAULT_SOLVER"]

#: QP solvers this back end drives; the value says which form the solver sees.
SOLVERS: dict[str, str] = {"daqp": "condensed", "osqp": "sparse", "piqp": "sparse"}
#: OSQP (sparse, updatable, warm-started) is the default: on the robot it meets every target of the
#: benchmark issue (0.20 ms per step, 18 % overhead, multi-granularity / full 0.50). DAQP is the
#: fastest in absolute terms (0.025 ms) but, on the condensed form, no faster for the
#: multi-granularity problem than for the full one; choose it with ``solver = "daqp"``.
DEFAULT_SOLVER = "osqp"


# --------------------------------------------------------------------------- the back end
_TOL, _FLAG, _ITER = Opt("number", lo=0.0), Opt("bool"), Opt("int", lo=1)
#: Per solver, the settings a problem file may give: tolerances, iteration limits, verbosity,
#: polishing, warm starting, step parameters (none of these solvers' settings write files).
_QP_OPTIONS: dict[str, dict[str, Opt]] = {
    "osqp": {
        **dict.fromkeys(("eps_abs", "eps_rel", "eps_prim_inf", "eps_dual_inf", "time_limit",
                         "adaptive_rho_tolerance", "adaptive_rho_fraction", "delta"), _TOL),
        **dict.fromkeys(("rho", "sigma"), Opt("number", lo=1e-12)),
        "alpha": Opt("number", lo=1e-6, hi=2.0),
        **dict.fromkeys(("max_iter", "polish_refine_iter", "check_termination",
                         "adaptive_rho_interval", "scaling"), Opt("int", lo=0)),
        **dict.fromkeys(("verbose", "polishing", "warm_starting", "adaptive_rho",
                         "scaled_termination", "check_dualgap"), _FLAG),
    },
    "piqp": {
        **dict.fromkeys(("eps_abs", "eps_rel", "eps_duality_gap_abs", "eps_duality_gap_rel",
                         "eps_primal_inf", "eps_dual_inf", "rho_init", "delta_init",
                         "reg_lower_limit", "reg_finetune_lower_limit", "tau",
                         "infeasibility_threshold"), _TOL),
        **dict.fromkeys(("max_iter", "max_factor_retires", "preconditioner_iter",
                         "reg_finetune_primal_update_threshold",
                         "reg_finetune_dual_update_threshold"), Opt("int", lo=0)),
        **dict.fromkeys(("verbose", "check_duality_gap", "preconditioner_scale_cost",
                         "preconditioner_reuse_on_update", "compute_timings"), _FLAG),
    },
    "daqp": {
        **dict.fromkeys(("primal_tol", "dual_tol", "zero_tol", "pivot_tol", "progress_tol",
                         "rho_soft", "rel_subopt", "abs_subopt", "time_limit"), _TOL),
        **dict.fromkeys(("fval_bound", "eps_prox", "eta_prox"), Opt("number")),
        **dict.fromkeys(("iter_limit", "cycle_tol"), _ITER),
    },
}


class QPBackend(Backend):
    """Linear stages, polytopic sets, quadratic costs: a QP built once, updated per step.

    Parameters
    ----------
    transcription : Transcription
        The OCP (checked to be a QP).
    solver : str
        One of :data:`SOLVERS` (``"daqp"``, ``"osqp"``, ``"piqp"``); default
        :data:`DEFAULT_SOLVER` (OSQP; DAQP is the fastest, see docs/benchmarks.md).
    options : dict, optional
        Settings handed to the solver (its own names, e.g. ``{"eps_abs": 1e-8}`` for OSQP),
        merged over mgmpc's defaults.
    fallback : str or None
        A second solver (default ``"daqp"`` when the main one is not DAQP) tried when the main
        one fails, e.g. OSQP at its iteration limit on a degenerate QP; built on first use; the
        step's status says which solver answered. ``None``: no fallback.
    allow_unsafe : bool
        Hand settings outside :attr:`allowed_options` to the solver unchecked.

    Raises
    ------
    ConfigError
        Unknown option, unknown solver or a setting the solver rejects.
    UnsupportedProblemError
        Nonlinear model or projection, non-quadratic cost, or a branching prediction graph.
    """

    name: ClassVar[str] = "qp"
    linear_only: ClassVar[bool] = True
    supports_trees: ClassVar[bool] = True
    solvers: ClassVar[tuple[str, ...]] = tuple(sorted(SOLVERS))
    allowed_options: ClassVar[dict[str, dict[str, Opt]]] = _QP_OPTIONS

    def __init__(self, transcription: Transcription, solver: str = DEFAULT_SOLVER,
                 options: dict[str, Any] | None = None, fallback: str | None = "daqp",
                 *, allow_unsafe: bool = False, **unknown: object) -> None:
        if unknown:
            raise ConfigError(
                f"back end 'qp': unknown option(s) {sorted(unknown)}; accepted: solver, options, "
                f"fallback."
            )
        if fallback is not None and fallback not in _ADAPTERS:
            raise ConfigError(
                f"back end 'qp': unknown fallback solver {fallback!r}; expected one of "
                f"{sorted(_ADAPTERS)} or none."
            )
        solver = check_solver_name(solver, self.solvers, who="back end 'qp'")
        checked = check_options(options, self.allowed_options[solver], self.unsafe_options,
                                who=f"back end 'qp', solver '{solver}'",
                                allow_unsafe=allow_unsafe)
        super().__init__(transcription, allow_unsafe=allow_unsafe)
        refuse_features(transcription, "qp", ("soft",))
        self.qp = QPData(transcription)
        self.solver_name = solver
        self.self_warm_start = _ADAPTERS[solver].self_warm_start
        try:
            self._solver = _ADAPTERS[solver](self.qp, checked)
        except (AttributeError, TypeError, KeyError, ValueError) as exc:
            raise ConfigError(
                f"back end 'qp', solver '{solver}': the settings {dict(options or {})} were "
                f"rejected ({exc}); use the solver's own setting names."
            ) from exc
        self.fallback_name = None if fallback == solver else fallback
        self._fallback: QPSolver | None = None

    def _result(self, answer: Answer, x0: np.ndarray, k_ref: float = 0.0) -> SolveResult:
        w = np.array(answer.w, dtype=float)  # a copy: PIQP returns a view its next solve overwrites
        ok = answer.success
        # the rows only for an answer the controller will verify (it skips a claimed failure)
        g = self.qp.rows(w, x0) if ok and w.shape == (self.transcription.nw,) else None
        return SolveResult(w=w, status=answer.raw_status, success=ok,
                           objective=answer.objective + self.qp.constant(x0) + k_ref,
                           solve_time_s=answer.solve_time, iterations=answer.iterations, g=g,
                           normalised=answer.status)

    def solve(self, x0: np.ndarray, t: float, w0: np.ndarray | None = None,
              lam_g0: np.ndarray | None = None) -> SolveResult:
        dq, k = self._reference(t)
        return self._result(self._solver.solve_at(x0, t, w0, dq), x0, k)

    def _reference(self, t: float) -> tuple[np.ndarray | None, float]:
        """The linear cost term and constant of references by time (None, 0 without)."""
        tr = self.transcription
        return tr.reference_terms(t) if tr.has_references else (None, 0.0)

    def fallback_solve(self, x0: np.ndarray, t: float) -> SolveResult | None:
        """The fallback solver's answer (built on first use), or None without one."""
        if self.fallback_name is None:
            return None
        if self._fallback is None:
            self._fallback = _ADAPTERS[self.fallback_name](self.qp, {})
        dq, k = self._reference(t)
        return self._result(self._fallback.solve_at(x0, t, None, dq), x0, k)

    def reset(self) -> None:
        """Reset the main and the fallback solver's own warm starts."""
        self._solver.reset()
        if self._fallback is not None:
            self._fallback.reset()

    def limit_hint(self, kind: str) -> str:
        """Which setting of the main solver to raise for an iteration limit."""
        key = {"osqp": "max_iter", "piqp": "max_iter", "daqp": "iter_limit"}[self.solver_name]
        if kind != "iteration-limit":
            return "raise the solver's time limit" if kind == "time-limit" else ""
        now = self._solver.settings.get(key)
        return f"raise backend option 'options.{key}'" + (f" (now {now})" if now is not None else "")
