"""CasADi back end: the transcription handed once to ``nlpsol`` (IPOPT by default)."""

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
    "ipopt.warm_start_init_point": "yes",
    "ipopt.warm_start_bound_push": 1e-9,
    "ipopt.warm_start_mult_bound_push": 1e-9,
    "ipopt.mu_init": 1e-3,
}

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
        nlp = {"x": tr.w, "p": tr.p, "f": tr.f, "g": tr.g}
        try:
            self._solver = ca.nlpsol("mgmpc_ocp", solver, nlp, opts)
        except RuntimeError as exc:
            text = str(exc)
            if "Invalid options" in text or "not a valid option" in text or "Unknown option" in text:
                raise ConfigError(
                    f"back end 'casadi': {solver} rejected an option (name or value); the options "
                    f"were {options or {}}; check each against the solver's documentation "
                    f"({text.splitlines()[-1].strip()})."
                ) from None
            raise BackendError(f"back end 'casadi': could not build solver '{solver}': {exc}") from exc
        self.solver_name = solver
        self._options = opts

    def solve(self, x0: np.ndarray, t: float, w0: np.ndarray | None = None,
              lam_g0: np.ndarray | None = None) -> SolveResult:
        tr = self.transcription
        lbg, ubg = tr.bounds(t)
        args: dict[str, Any] = {
            "x0": tr.initial_guess(x0) if w0 is None else w0,
            "p": x0, "lbg": lbg, "ubg": ubg,
        }
        if lam_g0 is not None:
            args["lam_g0"] = lam_g0
        t0 = time.perf_counter()
        with interrupt_guard():  # IPOPT swallows Ctrl-C: raised again here, never a failed solve
            sol = self._solver(**args)
        wall = time.perf_counter() - t0
        stats = self._solver.stats()
        status = str(stats.get("return_status", "unknown"))
        if status == "Invalid_Option":
            raise ConfigError(
                f"back end 'casadi': {self.solver_name} rejected an option at its first solve "
                f"(status Invalid_Option); the options were {self._user_options()}; check each "
                f"name and value against the solver's documentation."
            )
        w = np.asarray(sol["x"], float).reshape(-1)
        solver_time = float(stats.get("t_wall_total", wall))
        return SolveResult(
            w=w, status=status, success=status in _OK or bool(stats.get("success", False)),
            objective=float(sol["f"]), solve_time_s=solver_time,
            iterations=int(stats.get("iter_count", -1)),
            lam_g=np.asarray(sol["lam_g"], float).reshape(-1),
        )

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
