"""The OSQP adapter of the QP back end (sparse form)."""

from __future__ import annotations

from typing import Any, ClassVar

import numpy as np

from mgmpc.plugins.backends.qp_solvers.base import Answer, QPSolver
from mgmpc.qp_form import QPData

__all__ = ["OSQPSolver"]


class OSQPSolver(QPSolver):
    """OSQP (operator splitting; sparse, warm-started from the controller's shifted solution)."""

    name = "osqp"
    status_map: ClassVar[dict[object, str]] = {
        "OSQP_SOLVED": "optimal", "OSQP_SOLVED_INACCURATE": "optimal_inaccurate",
        "OSQP_PRIMAL_INFEASIBLE": "infeasible", "OSQP_PRIMAL_INFEASIBLE_INACCURATE": "infeasible",
        "OSQP_DUAL_INFEASIBLE": "error", "OSQP_DUAL_INFEASIBLE_INACCURATE": "error",
        "OSQP_MAX_ITER_REACHED": "max_iter", "OSQP_TIME_LIMIT_REACHED": "time_limit",
        "OSQP_NON_CVX": "error", "OSQP_SIGINT": "error", "OSQP_UNSOLVED": "error"}
    self_warm_start = False  # warm-started from the controller's shifted solution
    settings_default = {"eps_abs": 1e-7, "eps_rel": 1e-7, "polishing": True, "verbose": False,
                        "max_iter": 4000, "warm_starting": True}

    def __init__(self, qp: QPData, settings: dict[str, Any]) -> None:
        import osqp
        import scipy.sparse as sp  # local: not at plugin load (mgmpc start-up)

        super().__init__(qp, settings)
        self._osqp = osqp
        self._P = sp.triu(qp.P, format="csc")
        self.reset()

    def reset(self) -> None:
        """A new OSQP workspace: OSQP keeps its iterates and its adapted rho between solves."""
        qp = self.qp
        self._s = self._osqp.OSQP()
        l0, u0 = np.full(qp.m, -np.inf), np.full(qp.m, np.inf)
        self._s.setup(self._P, qp.q0, qp.A, l0, u0, **self.settings)

    def solve(self, q: np.ndarray, l: np.ndarray, u: np.ndarray, w0: np.ndarray | None
              ) -> Answer:
        s = self._s
        if self.qp.q_depends_on_p:
            s.update(q=q, l=l, u=u)
        else:
            s.update(l=l, u=u)
        if w0 is not None:
            s.warm_start(x=w0)
        r = s.solve(raise_error=False)
        info = r.info
        return self.answer(r.x, self._osqp.SolverStatus(info.status_val).name, str(info.status),
                           float(info.obj_val), float(info.solve_time + info.polish_time),
                           int(info.iter))
