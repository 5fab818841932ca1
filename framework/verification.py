"""Verification of a solution before the controller applies it.

A solver's "optimal" is a claim; this module checks it against the OCP's own rows. For a decision
vector ``w`` at measured state ``x0`` and time ``t`` every row ``lbg(t) <= g(w, x0) <= ubg(t)`` of
the :class:`~mgmpc.transcription.Transcription` is evaluated, and its violation is reported in two
forms:

- **unscaled**: ``max(lbg - g, g - ubg, 0)`` in the row's own units;
- **scaled**: the same divided by ``max(1, |bound|)``, the bound being the one violated, so a row
  ``T <= 300`` and a row ``x <= 0.5`` are judged at the same relative precision.

A solution is accepted when every value is finite and the largest scaled violation is within the
tolerance. NaN anywhere is a violation of ``inf``, never of 0.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from mgmpc.transcription import Transcription

__all__ = ["SolutionCheck", "check_solution", "row_violations"]


@dataclass(frozen=True)
class SolutionCheck:
    """What :func:`check_solution` found.

    Attributes
    ----------
    ok : bool
        Finite, and the largest scaled violation is within the tolerance.
    max_violation : float
        Largest unscaled violation (``inf`` for non-finite values).
    max_scaled : float
        Largest scaled violation; on an accepted solution, the scaled violation of the row with
        the largest unscaled one (every scaled violation is then at most ``max_violation``, which
        is within the tolerance, so the hot path need not scale every row).
    worst_row : int
        Index of the row with the largest scaled violation (-1 when there are no rows).
    reason : str
        Empty when ``ok``; otherwise what failed, with the row's label and the numbers.
    """

    ok: bool
    max_violation: float
    max_scaled: float
    worst_row: int
    reason: str = ""

    def summary(self) -> str:
        """``"max violation 4.7 (scaled 1.6)"``: the figures for a status line."""
        return f"max violation {self.max_violation:.3g} (scaled {self.max_scaled:.3g})"


def row_violations(g: np.ndarray, lbg: np.ndarray, ubg: np.ndarray
                   ) -> tuple[np.ndarray, np.ndarray]:
    """Unscaled and scaled violation of every row ``lbg <= g <= ubg``; NaN in ``g`` gives ``inf``.

    Parameters
    ----------
    g : numpy.ndarray
        Row values.
    lbg, ubg : numpy.ndarray
        Bounds (infinite where absent).

    Returns
    -------
    tuple of numpy.ndarray
        ``(violation, scaled violation)``, both ``>= 0``.
    """
    if not np.isfinite(g).all():  # slow path: NaN rows are violated by inf
        with np.errstate(invalid="ignore"):
            viol = np.maximum(np.maximum(lbg - g, g - ubg), 0.0)
        viol = np.where(np.isnan(g), np.inf, np.nan_to_num(viol, nan=0.0))
    else:
        viol = np.maximum(lbg - g, g - ubg)  # finite g: no inf - inf
        np.maximum(viol, 0.0, out=viol)
    scaled = viol.copy()
    pos = np.flatnonzero(viol > 0.0)
    if pos.size:  # scale by the violated bound (few rows: the hot path stays cheap)
        gp = g[pos]
        bound = np.where(gp > ubg[pos], ubg[pos], lbg[pos])
        bound = np.where(np.isfinite(bound), np.abs(bound), 0.0)
        scaled[pos] = viol[pos] / np.maximum(1.0, bound)
    return viol, scaled


def check_solution(tr: Transcription, w: np.ndarray, x0: np.ndarray, t: float, tol: float,
                   g: np.ndarray | None = None, objective: float | None = None) -> SolutionCheck:
    """Check ``w`` against every row of the OCP at state ``x0`` and time ``t``.

    Parameters
    ----------
    tr : Transcription
        The OCP whose rows are checked.
    w : numpy.ndarray
        Decision vector to check.
    x0 : numpy.ndarray
        Measured state the OCP was solved at.
    t : float
        Absolute time the OCP was solved at.
    tol : float
        Largest scaled violation accepted.
    g : numpy.ndarray, optional
        ``g(w, x0)`` when the caller has it (a back end with the rows in matrix form);
        evaluated from the transcription otherwise.
    objective : float, optional
        The solver's objective value: a non-finite one fails the check.

    Returns
    -------
    SolutionCheck
        The verdict and its figures.
    """
    w = np.asarray(w, float)
    if w.shape != (tr.nw,) or not np.all(np.isfinite(w)):
        bad = "wrong shape" if w.shape != (tr.nw,) else \
            f"{int(np.sum(~np.isfinite(w)))} non-finite value(s)"
        return SolutionCheck(False, np.inf, np.inf, -1, f"the solution has {bad}")
    if objective is not None and not np.isfinite(objective):
        return SolutionCheck(False, np.inf, np.inf, -1, f"the objective is {objective}")
    if tr.ng == 0:
        return SolutionCheck(True, 0.0, 0.0, -1)
    lbg, ubg = tr.bounds(t)
    gv = tr.constraints(w, x0) if g is None else g
    if np.isfinite(gv).all():  # hot path: no row violated beyond the tolerance even unscaled
        raw = np.maximum(lbg - gv, gv - ubg)
        k = int(np.argmax(raw))
        m = float(raw[k])
        if m <= tol:  # scaled <= unscaled: accepted; the scaled figure of the worst row
            m = max(m, 0.0)
            b = ubg[k] if gv[k] - ubg[k] >= lbg[k] - gv[k] else lbg[k]
            return SolutionCheck(True, m, m / max(1.0, abs(b) if np.isfinite(b) else 1.0),
                                 k if m > 0 else -1)
    viol, scaled = row_violations(gv, lbg, ubg)
    k = int(np.argmax(scaled))
    ok = bool(scaled[k] <= tol)
    reason = "" if ok else (
        f"{tr.label(k, t, ubg)} violated by {viol[k]:.3g} (scaled {scaled[k]:.3g}, "
        f"tolerance {tol:g})")
    return SolutionCheck(ok, float(viol.max()), float(scaled[k]), k, reason)
