"""The DAQP adapter of the QP back end (condensed form)."""

from __future__ import annotations

from typing import Any, ClassVar

import numpy as np

from mgmpc.errors import BackendError
from mgmpc.plugins.backends.qp_solvers.base import Answer, CondensedQPSolver
from mgmpc.qp_form import QPData

__all__ = ["DAQPSolver"]

_FLAGS = {1: "optimal", 2: "soft optimal", -1: "primal infeasible", -2: "cycling detected",
          -3: "unbounded", -4: "iteration limit", -5: "nonconvex", -6: "overdetermined initial set"}


class DAQPSolver(CondensedQPSolver):
    """DAQP (dual active set; dense, on the condensed form)."""

    name = "daqp"
    # exit flags (daqp/include/constants.h): 1 optimal, 2 soft optimal (soft constraints
    # relaxed; the QP back end gives DAQP none, so it does not occur), negative: failures
    status_map: ClassVar[dict[object, str]] = {
        1: "optimal", 2: "optimal_inaccurate", -1: "infeasible", -2: "error", -3: "error",
        -4: "max_iter", -5: "error", -6: "error"}
    settings_default = {"primal_tol": 1e-9, "dual_tol": 1e-12, "iter_limit": 2000}
    inf = 1e30  # DAQP_INF: larger bounds are infinite

    def __init__(self, qp: QPData, settings: dict[str, Any]) -> None:
        import daqp

        super().__init__(qp, settings)
        self._daqp = daqp
        self._f = np.zeros(self.H.shape[0])
        self.reset()

    def reset(self) -> None:
        """A new DAQP workspace: DAQP starts each solve from the previous active set."""
        m = self.C.shape[0]
        self._d = self._daqp.Model()
        st = self._d.settings
        for k, v in self.settings.items():
            st[k] = v
        self._d.settings = st
        # copies: H and C are the condensed form's read-only arrays, perhaps shared
        flag, _ = self._d.setup(np.array(self.H, order="C"), self._f,
                                np.array(self.C, order="C"), np.full(m, self.inf),
                                np.full(m, -self.inf), np.zeros(m, dtype=np.int32))
        if flag < 0:
            raise BackendError(f"back end 'qp', solver 'daqp': setup failed (exit flag {flag}); "
                               f"expected a strictly convex condensed QP; try solver 'osqp'.")

    def _run(self, f: np.ndarray, lo: np.ndarray, hi: np.ndarray
             ) -> tuple[np.ndarray, float, int, float, int]:
        d = self._d
        d.update(f=f, bupper=hi, blower=lo)
        y, fval, flag, info = d.solve()
        return np.asarray(y), float(fval), flag, float(info["solve_time"]), int(info["iterations"])

    def solve(self, q: np.ndarray, l: np.ndarray, u: np.ndarray, w0: np.ndarray | None
              ) -> Answer:
        f, lo, hi, beq = self.condense(q, l, u)
        self._d.update(f=f, bupper=hi, blower=lo)
        y, fval, flag, info = self._d.solve()
        w = self.expand(np.asarray(y), beq)
        obj = 0.5 * float(w @ (self.qp.P @ w)) + float(q @ w)  # fval lacks the condensed constant
        return self.answer(w, int(flag), self.status_text(flag), obj,
                           float(info["solve_time"]), int(info["iterations"]))

    def status_text(self, flag: int) -> str:
        """DAQP's name for its exit ``flag`` (the number for unknown flags)."""
        return _FLAGS.get(int(flag), f"exit flag {flag}")
