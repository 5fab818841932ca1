"""The PIQP adapter of the QP back end (sparse form)."""

from __future__ import annotations

from typing import Any, ClassVar

import numpy as np

from mgmpc.plugins.backends.qp_solvers.base import Answer, QPSolver
from mgmpc.qp_form import QPData

__all__ = ["PIQPSolver"]


class PIQPSolver(QPSolver):
    """PIQP (proximal interior point; sparse)."""

    name = "piqp"
    status_map: ClassVar[dict[object, str]] = {
        "PIQP_SOLVED": "optimal", "PIQP_MAX_ITER_REACHED": "max_iter",
        "PIQP_PRIMAL_INFEASIBLE": "infeasible", "PIQP_DUAL_INFEASIBLE": "error",
        "PIQP_NUMERICS": "error", "PIQP_UNSOLVED": "error", "PIQP_INVALID_SETTINGS": "error"}
    settings_default = {"eps_abs": 1e-9, "eps_rel": 1e-10, "verbose": False}

    def __init__(self, qp: QPData, settings: dict[str, Any]) -> None:
        import piqp

        super().__init__(qp, settings)
        self._piqp = piqp
        s = piqp.SparseSolver()
        for k, v in self.settings.items():
            setattr(s.settings, k, v)
        s.settings.compute_timings = True
        eq, bnd = qp.eq, qp.is_bound
        gen = ~eq & ~bnd
        self._eq, self._gen, self._bnd = eq, gen, bnd
        self._bvar = qp.bound_var[bnd]
        n = qp.P.shape[0]
        self._xl, self._xu = np.full(n, -np.inf), np.full(n, np.inf)
        self._Aeq, self._G = qp.A[eq], qp.A[gen]
        self._s = s
        self._inf_pattern: np.ndarray | None = None
        self.setups = 0

    def reset(self) -> None:
        """Set PIQP up again at the next solve (it keeps its iterates otherwise)."""
        self._inf_pattern = None

    def solve(self, q: np.ndarray, l: np.ndarray, u: np.ndarray, w0: np.ndarray | None
              ) -> Answer:
        xl, xu = self._xl, self._xu
        xl[self._bvar] = l[self._bnd]
        xu[self._bvar] = u[self._bnd]
        hl, hu = l[self._gen], u[self._gen]
        # PIQP drops rows that are infinite at setup: set up again only when that pattern changes
        pattern = np.isinf(hl) & np.isinf(hu)
        if self._inf_pattern is None or not np.array_equal(pattern, self._inf_pattern):
            self._s.setup(self.qp.P, q, self._Aeq, l[self._eq], self._G, hl, hu, xl, xu)
            self._inf_pattern = pattern
            self.setups += 1
        else:
            self._s.update(c=q, b=l[self._eq], h_l=hl, h_u=hu, x_l=xl, x_u=xu)
        st = self._s.solve()
        r = self._s.result
        info = r.info
        key = str(st).rsplit(".", 1)[-1]  # "Status.PIQP_SOLVED" -> "PIQP_SOLVED"
        return self.answer(np.asarray(r.x), key, str(st), float(info.primal_obj),
                           float(info.solve_time + info.update_time), int(info.iter))
