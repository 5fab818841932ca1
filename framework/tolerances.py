"""The one tolerance table of mgmpc: the controller's verification, the sets and the checker read it.

============  =======  ==========================================================================
field         default  meaning
============  =======  ==========================================================================
feasibility   1e-6     largest constraint violation of an OCP point (a solver's answer the
                       controller applies, the proof's shifted candidate, a re-solve) that still
                       counts as feasible; rows are also judged scaled by ``max(1, |bound|)``
equality      1e-9     largest mismatch of something that holds by construction: membership of a
                       point in a set, an equality of sampling times, a window's activity at its
                       ends, a measured state inside the first stage's set
lp            1e-7     largest residual (or excess of a support function) of an LP certificate
                       that still counts as exact; every "exact" verdict holds up to this amount
============  =======  ==========================================================================

Pass another :class:`Tolerances` to :func:`mgmpc.proofs.runner.check_problem` (``tol=``) or a number
to the ``tol`` / ``feas_tol`` parameters of the functions that take one; the defaults come from
:data:`TOLERANCES`.
"""

from __future__ import annotations

from dataclasses import dataclass

__all__ = ["Tolerances", "TOLERANCES"]


@dataclass(frozen=True)
class Tolerances:
    """The tolerance table (see the module docstring).

    Parameters
    ----------
    feasibility : float
        Largest constraint violation of an OCP point that still counts as feasible.
    equality : float
        Largest mismatch of an equality or membership that holds by construction.
    lp : float
        Largest residual of an LP certificate that still counts as exact.
    """

    feasibility: float = 1e-6
    equality: float = 1e-9
    lp: float = 1e-7


#: The default tolerance table.
TOLERANCES = Tolerances()
