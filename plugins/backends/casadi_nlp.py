"""CasADi back end: the transcription handed once to ``nlpsol`` (IPOPT by default).

What IPOPT sees (measured on the robot, docs/benchmarks.md, "IPOPT formulation"):

- every row that bounds a single variable (state, input, terminal and obstacle boxes) is a variable
  bound ``lbx``/``ubx`` (:meth:`~mgmpc.transcription.Transcription.variable_bounds`), only the
  other rows are constraints ``g``; the transcription keeps every row, so the controller still
  verifies each answer against all of them;
- a cold solve (first step, cold retry, no multipliers) runs on a solver built without the
  warm-start options; a warm solve (previous multipliers given) on one built with them;
- ``solve_time_s`` is CasADi's own record of the solver call (``record_time``: ``t_wall_total``).
"""

from __future__ import annotations

import threading
import time
from typing import Any, ClassVar

import casadi as ca
import numpy as np

from mgmpc.backend import Backend, SolveResult
from mgmpc.backend_options import Opt, check_options, check_solver_name
from mgmpc.errors import BackendError, ConfigError
from mgmpc.features import refuse_features
from mgmpc.interrupts import interrupt_guard
from mgmpc.transcription import Transcription

__all__ = ["CasadiBackend"]

_DEFAULT_IPOPT = {
    "ipopt.print_level": 0,
    "ipopt.sb": "yes",
    "print_time": False,
    "ipopt.tol": 1e-9,
    "ipopt.acceptable_tol": 1e-7,
    "ipopt.max_iter": 500,
    # warm solves only (a cold solve runs with IPOPT's defaults): measured over 40-step closed
    # loops of the eight robot examples, these take 29-61 % fewer iterations than
    # (push 1e-9, mult push 1e-9, mu_init 1e-3), no step leaving "solved" (docs/benchmarks.md)
    "ipopt.warm_start_init_point": "yes",
    "ipopt.warm_start_bound_push": 1e-6,
    "ipopt.warm_start_mult_bound_push": 1e-4,
    "ipopt.mu_init": 1e-8,
}

#: Options that only make sense when a solve starts from a previous solution and its multipliers:
#: the cold solver is built without them (IPOPT's defaults instead).
_WARM_ONLY = ("ipopt.warm_start_init_point", "ipopt.warm_start_bound_push",
              "ipopt.warm_start_mult_bound_push", "ipopt.mu_init")

_OK = {"Solve_Succeeded", "Solved_To_Acceptable_Level"}
#: IPOPT's return statuses -> the normalised ones (:data:`mgmpc.backend.NORMALISED_STATUSES`);
#: anything else (restoration failure, evaluation errors, other solvers' statuses) is "error".
STATUS_MAP: dict[str, str] = {
    "Solve_Succeeded": "optimal", "Solved_To_Acceptable_Level": "optimal_inaccurate",
    "Feasible_Point_Found": "optimal_inaccurate",
    "Infeasible_Problem_Detected": "infeasible", "Maximum_Iterations_Exceeded": "max_iter",
    "Maximum_CpuTime_Exceeded": "time_limit", "Maximum_WallTime_Exceeded": "time_limit",
}

_NUM, _POS, _FLAG, _YESNO = Opt("number"), Opt("number", lo=0.0), Opt("bool"), Opt("yesno")
_COUNT = Opt("int", lo=0)
#: nlpsol options of CasADi that every solver takes (no file, code or library among them)
_NLPSOL_OPTIONS: dict[str, Opt] = {
    **dict.fromkeys(("print_time", "record_time", "error_on_fail", "verbose", "verbose_init",
                     "warn_initial_bounds", "calc_lam_x", "calc_lam_p", "calc_f", "calc_g",
                     "calc_multipliers", "bound_consistency", "eval_errors_fatal", "print_in",
                     "print_out", "regularity_check", "inputs_check", "show_eval_warnings"), _FLAG),
    "min_lam": _POS, "max_num_dir": _COUNT,
}
#: IPOPT options a problem file may set: tolerances, limits, printing, warm start, barrier
_IPOPT_OPTIONS: dict[str, Opt] = {f"ipopt.{k}": v for k, v in {
    **dict.fromkeys(("tol", "acceptable_tol", "acceptable_constr_viol_tol",
                     "acceptable_dual_inf_tol", "acceptable_compl_inf_tol",
                     "acceptable_obj_change_tol", "dual_inf_tol", "constr_viol_tol",
                     "compl_inf_tol", "max_cpu_time", "max_wall_time", "warm_start_bound_push",
                     "warm_start_bound_frac", "warm_start_slack_bound_push",
                     "warm_start_slack_bound_frac", "warm_start_mult_bound_push",
                     "warm_start_mult_init_max", "mu_init", "mu_min", "mu_max", "mu_target",
                     "mu_linear_decrease_factor", "mu_superlinear_decrease_power", "bound_push",
                     "bound_frac", "bound_relax_factor", "nlp_scaling_max_gradient",
                     "mumps_pivtol", "tiny_step_tol", "diverging_iterates_tol"), _POS),
    **dict.fromkeys(("obj_scaling_factor", "nlp_lower_bound_inf", "nlp_upper_bound_inf"), _NUM),
    **dict.fromkeys(("max_iter", "acceptable_iter", "print_frequency_iter",
                     "limited_memory_max_history", "max_soc", "max_resto_iter",
                     "mumps_mem_percent"), _COUNT),
    "print_level": Opt("int", lo=0, hi=12), "file_print_level": Opt("int", lo=0, hi=12),
    **dict.fromkeys(("sb", "print_user_options", "print_timing_statistics", "print_info_string",
                     "timing_statistics", "warm_start_init_point", "warm_start_same_structure",
                     "warm_start_entire_iterate", "honor_original_bounds", "hessian_constant",
                     "jac_c_constant", "jac_d_constant", "recalc_y", "expect_infeasible_problem",
                     "start_with_resto", "least_square_init_primal", "least_square_init_duals",
                     "check_derivatives_for_naninf", "accept_every_trial_step",
                     "mehrotra_algorithm"), _YESNO),
    "mu_strategy": Opt("choice", choices=("monotone", "adaptive")),
    "mu_oracle": Opt("choice", choices=("probing", "loqo", "quality-function")),
    "nlp_scaling_method": Opt("choice", choices=("none", "user-scaling", "gradient-based",
                                                 "equilibration-based")),
    "hessian_approximation": Opt("choice", choices=("exact", "limited-memory")),
    "fixed_variable_treatment": Opt("choice", choices=("make_parameter", "make_parameter_nodual",
                                                       "make_constraint", "relax_bounds")),
    "linear_solver": Opt("choice", choices=("mumps", "ma27", "ma57", "ma77", "ma86", "ma97",
                                            "pardisomkl", "spral")),
}.items()}
#: sqpmethod options (CasADi's SQP); its QP solver from a fixed set of plugin names
_SQP_OPTIONS: dict[str, Opt] = {
    **dict.fromkeys(("max_iter", "max_iter_ls", "lbfgs_memory"), _COUNT),
    **dict.fromkeys(("tol_pr", "tol_du", "min_step_size", "convexify_margin", "c1", "beta"), _POS),
    **dict.fromkeys(("print_header", "print_iteration", "print_status", "elastic_mode"), _FLAG),
    "hessian_approximation": Opt("choice", choices=("exact", "limited-memory")),
    "convexify_strategy": Opt("choice", choices=("none", "regularize", "eigen-reflect",
                                                 "eigen-clip")),
    "qpsol": Opt("choice", choices=("qrqp", "qpoases", "osqp", "highs", "proxqp")),
}


class CasadiBackend(Backend):
    """Any model; the NLP is built once per controller.

    Parameters
    ----------
    transcription : Transcription
        The OCP.
    solver : str
        ``nlpsol`` plugin, default ``"ipopt"``.
    options : dict
        Solver options merged over the defaults (keys as CasADi expects them, ``"ipopt.tol"``, or
        grouped, ``{"ipopt": {"tol": 1e-8}}``); checked against :attr:`allowed_options`.
    allow_unsafe : bool
        Accept options outside the allow-list and any solver name (trusted files only).

    Raises
    ------
    ConfigError
        Unknown or unsafe option, unknown solver, or a value of the wrong kind.
    """

    name: ClassVar[str] = "casadi"
    stateless: ClassVar[bool] = True  # each nlpsol call starts from its arguments only
    solvers: ClassVar[tuple[str, ...]] = (
        "ipopt", "sqpmethod", "feasiblesqpmethod", "blocksqp", "bonmin", "knitro", "snopt",
        "worhp", "fatrop", "madnlp")
    allowed_options: ClassVar[dict[str, dict[str, Opt]]] = {
        "ipopt": {**_NLPSOL_OPTIONS, **_IPOPT_OPTIONS},
        "sqpmethod": {**_NLPSOL_OPTIONS, **_SQP_OPTIONS},
    }
    unsafe_options: ClassVar[dict[str, str]] = {
        "ipopt.output_file": "writes IPOPT's log to a file of the problem file's choosing",
        "ipopt.option_file_name": "reads an IPOPT options file",
        "ipopt.hsllib": "loads the HSL linear-solver library from a path",
        "ipopt.pardisolib": "loads the Pardiso linear-solver library from a path",
        "compiler": "chooses the program that compiles generated code (it runs as a shell command)",
        "jit_options": "configures the compilation of generated code (e.g. the compiler command)",
    }

    def __init__(self, transcription: Transcription, solver: str = "ipopt",
                 options: dict[str, Any] | None = None, *, allow_unsafe: bool = False,
                 **unknown: object) -> None:
        if unknown:
            raise ConfigError(
                f"back end 'casadi': unknown option(s) {sorted(unknown)}; accepted: solver, options."
            )
        solver = check_solver_name(solver, self.solvers, who="back end 'casadi'",
                                   allow_unsafe=allow_unsafe)
        checked = check_options(
            options, self.allowed_options.get(solver, _NLPSOL_OPTIONS), self.unsafe_options,
            who=f"back end 'casadi', solver '{solver}'", nested=(solver,),
            allow_unsafe=allow_unsafe)
        super().__init__(transcription, allow_unsafe=allow_unsafe)
        refuse_features(transcription, "casadi", ("soft", "norm-bound"))
        tr = transcription
        opts = dict(_DEFAULT_IPOPT) if solver == "ipopt" else {}
        opts.update(checked)
        self.solver_name = solver
        self._options = opts
        self._bounds = tr.variable_bounds()
        # cold: the user's options over the defaults without the warm-start ones
        cold = {k: v for k, v in opts.items()
                if not (k in _WARM_ONLY and _DEFAULT_IPOPT.get(k, object()) == v)}
        if solver != "ipopt" or cold == opts:
            cold = opts
        self._row_map: tuple[np.ndarray, ...] | None = None
        self._bound_cache: dict[bytes, tuple[np.ndarray, ...]] = {}
        self._solver = self._build("mgmpc_ocp", cold)
        self._warm = self._solver if cold is opts else None
        #: the solver's ``stats()`` after the last solve (``t_wall_total``, ``t_proc_total``,
        #: ``iter_count``, ...): empty before the first
        self.last_stats: dict[str, Any] = {}

    @property
    def _nlp(self) -> dict[str, ca.SX]:
        """The NLP handed to ``nlpsol``: rows that bound one variable as variable bounds, the
        other rows scaled, and a parameter for the reference cost (built once per transcription)."""
        tr, vb = self.transcription, self._bounds
        cache = tr.derived()
        if "casadi nlp" not in cache:
            g = tr.g[vb.rest_rows.tolist()]
            if np.any(vb.rest_scale != 1.0):
                g = g / ca.DM(vb.rest_scale)
            f, p = tr.f, tr.p
            if tr.has_references:  # references by time: a linear term c(t)'w, c a parameter
                cref = ca.SX.sym("reference_cost", tr.nw)
                f, p = f + ca.dot(cref, tr.w), ca.vertcat(p, cref)
            cache["casadi nlp"] = {"x": tr.w, "p": p, "f": f, "g": g}
        return cache["casadi nlp"]  # type: ignore[no-any-return]

    def _build(self, name: str, opts: dict[str, Any],
               derivatives: ca.Function | None = None) -> ca.Function:
        """``nlpsol`` on the OCP (:attr:`_nlp`), built once per transcription, solver, options
        and thread (kept in ``transcription.derived()``): a built solver is a pure function of
        the NLP and its options (each call starts from the arguments it is given), so every back
        end on the same transcription shares it, and a new controller of the same problem builds
        nothing. Per thread, because ``stats()`` is read after the call.

        ``derivatives``: an IPOPT solver of the same NLP whose options differ only in the
        warm-start ones (the cold solver, for the warm one): its gradient, constraint Jacobian
        and Lagrangian Hessian Functions are handed to the new one instead of being derived
        again (the same expressions, so the same numbers; a quarter of the build time)."""
        solver = self.solver_name
        if "record_time" not in opts:
            opts = {**opts, "record_time": True}  # the solver's own time in stats()
        key = (name, solver, repr(sorted(opts.items())), threading.get_ident())
        built: dict[tuple[Any, ...], ca.Function] = self.transcription.derived().setdefault(
            "casadi solvers", {})
        if key not in built:
            if derivatives is not None and solver == "ipopt":
                opts = {**opts, **{opt: derivatives.get_function(fn) for opt, fn in
                                   (("grad_f", "nlp_grad_f"), ("jac_g", "nlp_jac_g"),
                                    ("hess_lag", "nlp_hess_l")) if derivatives.has_function(fn)}}
            built[key] = self._nlpsol(name, opts)
        return built[key]

    def _nlpsol(self, name: str, opts: dict[str, Any]) -> ca.Function:
        """``nlpsol`` itself; an option the solver refuses is a :class:`ConfigError`."""
        solver = self.solver_name
        try:
            return ca.nlpsol(name, solver, self._nlp, opts)
        except RuntimeError as exc:
            text = str(exc)
            if any(k in text for k in ("Invalid options", "not a valid option", "Unknown option",
                                       "No such IPOPT option", "No such option")):
                raise ConfigError(
                    f"back end 'casadi': {solver} rejected an option (name or value); the options "
                    f"were {self._user_options()}; check each against the solver's documentation "
                    f"({text.splitlines()[-1].strip()})."
                ) from None
            raise BackendError(f"back end 'casadi': could not build solver '{solver}': {exc}") from exc

    def solve(self, x0: np.ndarray, t: float, w0: np.ndarray | None = None,
              lam_g0: np.ndarray | None = None) -> SolveResult:
        """Solve at ``x0`` and ``t``; warm (previous multipliers) or cold (none given).

        ``lam_g0`` is what an earlier result's ``lam_g`` held: this back end's own layout, the
        multipliers of its constraint rows followed by those of its variable bounds."""
        tr, vb = self.transcription, self._bounds
        key = tr.pattern(t)
        cached = self._bound_cache.get(key)
        if cached is None:  # the bounds depend on t only through the windows' pattern
            if len(self._bound_cache) >= 4096:
                self._bound_cache.clear()
            cached = self._bound_cache[key] = tr.box_bounds(*tr.bounds(t))
        lbx, ubx, lbr, ubr = cached
        if np.any(lbx > ubx) or np.any(lbr > ubr):
            # windows that contradict each other (or a bound): CasADi would raise "ill-posed";
            # it is an infeasible OCP, and the controller's phase 1 names the rows
            return SolveResult(w=tr.initial_guess(x0), success=False, objective=float("nan"),
                               status="Infeasible_Problem_Detected (lower bound above upper "
                                      "bound)", solve_time_s=0.0, iterations=0,
                               normalised="infeasible")
        args: dict[str, Any] = {
            "x0": tr.initial_guess(x0) if w0 is None else w0,
            "p": x0, "lbx": lbx, "ubx": ubx, "lbg": lbr, "ubg": ubr,
        }
        k_ref = 0.0
        if tr.has_references:
            c_ref, k_ref = tr.reference_terms(t)
            args["p"] = np.concatenate([x0, c_ref])
        nr = vb.rest_rows.size
        solver = self._solver
        if lam_g0 is not None and lam_g0.shape == (nr + tr.nw,):
            if self._warm is None:
                self._warm = self._build("mgmpc_ocp_warm", self._options, derivatives=solver)
            solver = self._warm
            args["lam_g0"], args["lam_x0"] = lam_g0[:nr], lam_g0[nr:]
        t0 = time.perf_counter()
        with interrupt_guard():  # IPOPT swallows Ctrl-C: raised again here, never a failed solve
            sol = solver(**args)
        wall = time.perf_counter() - t0
        stats = self.last_stats = solver.stats()
        status = str(stats.get("return_status", "unknown"))
        if status == "Invalid_Option":
            raise ConfigError(
                f"back end 'casadi': {self.solver_name} rejected an option at its first solve "
                f"(status Invalid_Option); the options were {self._user_options()}; check each "
                f"name and value against the solver's documentation."
            )
        w = np.asarray(sol["x"], float).reshape(-1)
        g_solver = np.asarray(sol["g"], float).reshape(-1)
        return SolveResult(
            g=self._rows(w, g_solver),
            w=w, status=status, success=status in _OK or bool(stats.get("success", False)),
            normalised=STATUS_MAP.get(status, "optimal" if stats.get("success") else "error"),
            objective=float(sol["f"]) + k_ref, solve_time_s=float(stats.get("t_wall_total", wall)),
            iterations=int(stats.get("iter_count", -1)),
            lam_g=np.concatenate([np.asarray(sol["lam_g"], float).reshape(-1),
                                  np.asarray(sol["lam_x"], float).reshape(-1)]),
        )

    def _rows(self, w: np.ndarray, g_solver: np.ndarray) -> np.ndarray:
        """Every row of the transcription at ``w`` from the solver's own rows (each row is a
        constant multiple of a variable or of one of them, :class:`VariableBounds`), so that the
        controller verifies without evaluating ``g`` again; a non-finite ``w`` gives NaN rows."""
        if self._row_map is None:
            vb = self._bounds
            b, r = vb.bounds, vb.rest
            self._row_map = (b.rows, b.scale, np.repeat(b.targets, np.diff(np.r_[b.starts, b.rows.size])),
                             r.rows, r.scale, np.repeat(r.targets, np.diff(np.r_[r.starts, r.rows.size])))
        br, bs, bv, rr, rs, rt = self._row_map
        g = np.empty(self.transcription.ng)
        g[br] = bs * w[bv]
        g[rr] = rs * g_solver[rt]
        return g

    def _user_options(self) -> dict[str, Any]:
        """The options that differ from mgmpc's defaults (what the user set)."""
        return {k: v for k, v in self._options.items() if _DEFAULT_IPOPT.get(k, object()) != v}

    def limit_hint(self, kind: str) -> str:
        """Which IPOPT option to raise for an iteration or time limit."""
        if self.solver_name != "ipopt":
            return ""
        key = {"iteration-limit": "ipopt.max_iter", "time-limit": "ipopt.max_wall_time"}.get(kind)
        if key is None:
            return ""
        now = self._options.get(key)
        return f"raise backend option '{key}'" + (f" (now {now})" if now is not None else "")
