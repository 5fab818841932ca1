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

import time
from typing import Any, ClassVar

import casadi as ca
import numpy as np

from mgmpc.backend import Backend, SolveResult
from mgmpc.errors import BackendError, ConfigError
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


class CasadiBackend(Backend):
    """Any model; the NLP is built once per controller.

    Parameters
    ----------
    transcription : Transcription
        The OCP.
    solver : str
        ``nlpsol`` plugin, default ``"ipopt"``.
    options : dict
        Solver options merged over the defaults (keys as CasADi expects them).
    """

    name: ClassVar[str] = "casadi"

    def __init__(self, transcription: Transcription, solver: str = "ipopt",
                 options: dict[str, Any] | None = None, **unknown: object) -> None:
        if unknown:
            raise ConfigError(
                f"back end 'casadi': unknown option(s) {sorted(unknown)}; accepted: solver, options."
            )
        super().__init__(transcription)
        tr = transcription
        opts = dict(_DEFAULT_IPOPT) if solver == "ipopt" else {}
        opts.update(options or {})
        self.solver_name = solver
        self._options = opts
        self._bounds = tr.variable_bounds()
        vb = self._bounds
        g = tr.g[vb.rest_rows.tolist()]
        if np.any(vb.rest_scale != 1.0):
            g = g / ca.DM(vb.rest_scale)
        self._nlp = {"x": tr.w, "p": tr.p, "f": tr.f, "g": g}
        # cold: the user's options over the defaults without the warm-start ones
        cold = {k: v for k, v in opts.items()
                if not (k in _WARM_ONLY and _DEFAULT_IPOPT.get(k, object()) == v)}
        if solver != "ipopt" or cold == opts:
            cold = opts
        self._row_map: tuple[np.ndarray, ...] | None = None
        self._bound_cache: dict[bytes, tuple[np.ndarray, ...]] = {}
        self._solver = self._build("mgmpc_ocp", cold)
        self._warm = self._solver if cold is opts else None

    def _build(self, name: str, opts: dict[str, Any]) -> ca.Function:
        """``nlpsol`` on the OCP (rows that bound one variable as variable bounds)."""
        solver = self.solver_name
        if "record_time" not in opts:
            opts = {**opts, "record_time": True}  # the solver's own time in stats()
        try:
            return ca.nlpsol(name, solver, self._nlp, opts)
        except RuntimeError as exc:
            text = str(exc)
            if "Invalid options" in text or "not a valid option" in text or "Unknown option" in text:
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
        args: dict[str, Any] = {
            "x0": tr.initial_guess(x0) if w0 is None else w0,
            "p": x0, "lbx": lbx, "ubx": ubx, "lbg": lbr, "ubg": ubr,
        }
        nr = vb.rest_rows.size
        solver = self._solver
        if lam_g0 is not None and lam_g0.shape == (nr + tr.nw,):
            if self._warm is None:
                self._warm = self._build("mgmpc_ocp_warm", self._options)
            solver = self._warm
            args["lam_g0"], args["lam_x0"] = lam_g0[:nr], lam_g0[nr:]
        t0 = time.perf_counter()
        with interrupt_guard():  # IPOPT swallows Ctrl-C: raised again here, never a failed solve
            sol = solver(**args)
        wall = time.perf_counter() - t0
        stats = solver.stats()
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
            objective=float(sol["f"]), solve_time_s=float(stats.get("t_wall_total", wall)),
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
