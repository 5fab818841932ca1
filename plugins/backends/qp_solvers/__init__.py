"""QP solver adapters of the ``qp`` back end: one file per solver, each with its status map.

==========  ===========  ==============================================================
name        form         adapter
==========  ===========  ==============================================================
``osqp``    sparse       :class:`~.osqp.OSQPSolver`
``piqp``    sparse       :class:`~.piqp.PIQPSolver`
``daqp``    condensed    :class:`~.daqp.DAQPSolver`
==========  ===========  ==============================================================

Each maps its solver's statuses to the normalised ones of :data:`mgmpc.backend.NORMALISED_STATUSES`
(``optimal``, ``optimal_inaccurate``, ``infeasible``, ``max_iter``, ``time_limit``, ``error``) and
keeps the raw status beside them (:class:`~.base.Answer`). The solver packages are imported when an
adapter is built, not here.
"""

from __future__ import annotations

from mgmpc.plugins.backends.qp_solvers.base import Answer, CondensedQPSolver, QPSolver
from mgmpc.plugins.backends.qp_solvers.daqp import DAQPSolver
from mgmpc.plugins.backends.qp_solvers.osqp import OSQPSolver
from mgmpc.plugins.backends.qp_solvers.piqp import PIQPSolver

__all__ = ["ADAPTERS", "Answer", "QPSolver", "CondensedQPSolver", "OSQPSolver", "PIQPSolver",
           "DAQPSolver"]

#: The adapters by solver name.
ADAPTERS: dict[str, type[QPSolver]] = {"osqp": OSQPSolver, "piqp": PIQPSolver, "daqp": DAQPSolver}
