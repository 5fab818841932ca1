"""Obligation ``tube-feasible`` (Assumption 2.4): the constraint tightening of each robust stage.

For a segment with a tube (``segment.tube``, a :class:`~mgmpc.graph.TubeCertificate`: ``D``,
``K``, ``tube`` = Omega; ``segment.tightening``: the declared sets), whichever scheme built it:

* Omega is robust positively invariant for ``e+ = (A + B K) e + d``, ``d`` in ``D``:
  ``h_Omega((A + B K)^T f_i) + h_D(f_i) <= omega_i`` for every row ``f_i x <= omega_i`` of Omega;
* ``X_n ⊕ Omega ⊆ X`` (base and every time window) and ``U_n ⊕ K Omega ⊆ U``:
  ``h_{X_n}(a) + h_Omega(a) <= b`` for every row ``a x <= b`` of the original sets;
* ``D`` is bounded and contains the origin in its interior (the tube's assumption);
* the file's plant disturbance (``[simulation].disturbance``) lies in the first stage's ``D``
  (``{0}`` for a nominal first stage).

For any other scheme that tightens (it records ``original_state_set`` / ``original_input_set``,
like ``robot-granularity``): the tightened sets lie inside the originals at every window
pattern. All support functions are LPs (HiGHS); the certificate is exact.
"""

from __future__ import annotations

from typing import Any

import numpy as np

from mgmpc.graph import Segment
from mgmpc.proofs._common import (
    TOL,
    CheckContext,
    ObligationRun,
    argmax,
    finite_rows,
    located,
    require_linear,
    round_list,
    signature_times,
)
from mgmpc.proofs.verdict import Verdict
from mgmpc.sets import Polytope, TimeVaryingSet

__all__ = ["check_tube_feasible", "tube_counterexample", "inclusion_counterexample"]

def inclusion_counterexample(inner: Polytope, outer: Polytope, extra: Polytope | None = None,
                             M: np.ndarray | None = None, tol: float = TOL
                             ) -> dict[str, Any] | None:
    """Check ``inner ⊕ M extra ⊆ outer`` by support functions; the worst row if it fails.

    Parameters
    ----------
    inner, outer : Polytope
        Same dimension.
    extra : Polytope, optional
        A set added (Minkowski sum) after mapping by ``M`` (identity by default).
    M : numpy.ndarray, optional
        Linear map applied to ``extra``.
    tol : float
        Excess below which a row counts as satisfied (the LP tolerance of the table).

    Returns
    -------
    dict or None
        ``None`` when the inclusion holds; otherwise the violated row ``a x <= b``, the points
        ``p`` of ``inner`` and ``e`` of ``extra`` whose sum ``p + M e`` leaves ``outer``, and the
        excess.
    """
    A, b = finite_rows(outer)
    worst: dict[str, Any] | None = None
    for a, bb in zip(A, b, strict=True):
        hi, p = argmax(inner, a)
        he, e = 0.0, None
        if extra is not None:
            d = a if M is None else M.T @ a
            he, e = argmax(extra, d)
        excess = hi + he - bb
        if excess > tol and (worst is None or excess > worst["excess"]):
            pt = p + (0.0 if e is None else (e if M is None else M @ e))
            worst = {"row": round_list(a), "bound": float(bb), "excess": float(excess),
                     "point_inside": round_list(p), "sum": round_list(pt)}
            if e is not None:
                worst["tube_point"] = round_list(e)
    return worst


def tube_counterexample(A_K: np.ndarray, Omega: Polytope, D: Polytope, tol: float = TOL
                        ) -> dict[str, Any] | None:
    """Check ``A_K Omega ⊕ D ⊆ Omega`` (robust positive invariance); the worst row if not.

    Parameters
    ----------
    A_K : numpy.ndarray
        Closed-loop error dynamics ``A + B K``.
    Omega, D : Polytope
        The tube and the disturbance set.
    tol : float
        Excess below which a row counts as satisfied (the LP tolerance of the table).

    Returns
    -------
    dict or None
        ``None`` when Omega is RPI; otherwise ``e`` in Omega and ``d`` in D with
        ``A_K e + d`` outside Omega, the row and the excess.
    """
    F, w = finite_rows(Omega)
    worst: dict[str, Any] | None = None
    for f, ww in zip(F, w, strict=True):
        h1, e = argmax(Omega, A_K.T @ f)
        h2, d = argmax(D, f)
        excess = h1 + h2 - ww
        if excess > tol and (worst is None or excess > worst["excess"]):
            worst = {"row": round_list(f), "bound": float(ww), "excess": float(excess),
                     "e": round_list(e), "d": round_list(d),
                     "e_next": round_list(A_K @ e + d)}
    return worst


def _times(ctx: CheckContext, seg: Segment, S: TimeVaryingSet, T: TimeVaryingSet) -> list[float]:
    return signature_times(ctx.segment_times(seg), [(S, 0.0), (T, 0.0)])


def _check_segment(ctx: CheckContext, seg: Segment) -> tuple[str, dict[str, Any] | None, int]:
    """(description, counterexample or None, number of LPs) for one tightened segment."""
    assert seg.tightening is not None  # the caller selects tightened segments
    Xo: TimeVaryingSet = seg.tightening.state_set
    Uo: Polytope = seg.tightening.input_set
    where = f"stage {seg.stage + 1} ('{seg.label}')"
    n_lp = 0
    if seg.tube is not None:
        D: Polytope = seg.tube.D
        K = np.asarray(seg.tube.K, float)
        Omega: Polytope = seg.tube.tube
        A, B, _ = require_linear(seg.model)
        if not D.is_bounded():
            return where, {"stage": seg.stage + 1, "step": "D compact",
                           "why": "the disturbance set D is unbounded"}, 1
        _, r = D.chebyshev_center()
        if not D.contains(np.zeros(D.dim), tol=-1e-9) or r <= 0:
            return where, {"stage": seg.stage + 1, "step": "0 in int D",
                           "why": "the disturbance set D does not contain the origin in its "
                                  "interior (an assumption of the tube)"}, 1
        ce = tube_counterexample(A + B @ K, Omega, D, tol=ctx.tol.lp)
        n_lp += 2 * finite_rows(Omega)[0].shape[0]
        if ce is not None:
            ce.update(stage=seg.stage + 1, step="tube invariance: (A+BK) Omega ⊕ D ⊆ Omega",
                      alpha=float(seg.tube.alpha), s=int(seg.tube.s))
            return where, ce, n_lp
        for t in _times(ctx, seg, seg.state_set, Xo):
            ce = inclusion_counterexample(seg.state_set.at(t), Xo.at(t), Omega, tol=ctx.tol.lp)
            n_lp += 2 * finite_rows(Xo.at(t))[0].shape[0]
            if ce is not None:
                ce.update(stage=seg.stage + 1, t=t, step="states: X_n(t) ⊕ Omega ⊆ X(t)")
                return where, ce, n_lp
        ce = inclusion_counterexample(seg.input_set, Uo, Omega, K, tol=ctx.tol.lp)
        n_lp += 2 * finite_rows(Uo)[0].shape[0]
        if ce is not None:
            ce.update(stage=seg.stage + 1, step="inputs: U_n ⊕ K Omega ⊆ U")
            return where, ce, n_lp
        return f"{where}: tube RPI and X_n ⊕ Omega ⊆ X, U_n ⊕ K Omega ⊆ U", None, n_lp
    for t in _times(ctx, seg, seg.state_set, Xo):
        ce = inclusion_counterexample(seg.state_set.at(t), Xo.at(t), tol=ctx.tol.lp)
        n_lp += finite_rows(Xo.at(t))[0].shape[0]
        if ce is not None:
            ce.update(stage=seg.stage + 1, t=t, step="states: tightened X_n(t) ⊆ X(t)")
            return where, ce, n_lp
    ce = inclusion_counterexample(seg.input_set, Uo, tol=ctx.tol.lp)
    n_lp += finite_rows(Uo)[0].shape[0]
    if ce is not None:
        ce.update(stage=seg.stage + 1, step="inputs: tightened U_n ⊆ U")
        return where, ce, n_lp
    return f"{where} ({seg.scheme}): tightened sets inside the originals", None, n_lp


def _direction(row: np.ndarray, names: tuple[str, ...]) -> str:
    """A row ``a`` of a set as a readable direction, e.g. ``+1*px - 0.5*vx``."""
    terms = [f"{'+' if a > 0 else '-'}{'' if abs(abs(a) - 1) < 1e-12 else f'{abs(a):.6g}*'}{n}"
             for a, n in zip(row, names, strict=True) if abs(a) > 1e-12]
    return " ".join(terms) or "0"


def _plant_disturbance(ctx: CheckContext) -> tuple[str, dict[str, Any] | None, str]:
    """Compare the file's plant disturbance with the first stage's ``D``.

    Returns
    -------
    note : str
        What was compared (empty without a declared plant disturbance).
    counterexample : dict or None
        The offending direction when the plant disturbance leaves ``D``.
    unchecked : str
        Why no comparison was possible (empty otherwise).
    """
    W = ctx.disturbance_set
    if W is None:
        return "", None, ""
    root = ctx.graph.root
    names = root.model.states
    half = W.support_many(np.eye(W.dim))
    where = f"stage {root.stage + 1} ('{root.label}')"
    if not ctx.graph.is_path:
        return "", None, (f"{where}: the plant disturbance of [simulation].disturbance is not "
                          "compared with a scenario tree's realisations")
    if root.tube is None:
        if np.all(half <= ctx.tol.equality):
            return f"{where}: the declared plant disturbance is zero", None, ""
        j = int(np.argmax(half))
        return where, {"stage": root.stage + 1, "step": "plant disturbance ⊆ D",
                       "why": f"the first stage is nominal (D = {{0}}) but the plant disturbance "
                              f"of [simulation].disturbance reaches ±{half[j]:.6g} in direction "
                              f"{names[j]}",
                       "direction": names[j], "d": round_list(np.where(np.arange(W.dim) == j,
                                                                        half, 0.0)),
                       "plant_half_widths": round_list(half)}, ""
    D: Polytope = root.tube.D
    with located(f"{where}: plant disturbance ⊆ D (the box of [simulation].disturbance and the "
                 "tube's disturbance set D)"):
        F, f = finite_rows(D)
        hW = W.support_many(F)
    excess = hW - f
    j = int(np.argmax(excess)) if excess.size else -1
    if j >= 0 and excess[j] > ctx.tol.lp:
        d = np.sign(F[j]) * half
        return where, {"stage": root.stage + 1, "step": "plant disturbance ⊆ D",
                       "why": f"the plant disturbance d={round_list(d)} of "
                              "[simulation].disturbance leaves the tube's D in direction "
                              f"{_direction(F[j], names)} (<= {f[j]:.6g}) by {excess[j]:.3g}",
                       "direction": _direction(F[j], names), "row": round_list(F[j]),
                       "bound": float(f[j]), "excess": float(excess[j]), "d": round_list(d),
                       "plant_half_widths": round_list(half)}, ""
    return (f"{where}: the plant disturbance of [simulation].disturbance lies in D "
            f"({F.shape[0]} rows)"), None, ""


def check_tube_feasible(ctx: CheckContext) -> Verdict:
    """Assumption 2.4: every robust stage's tube and tightened sets, and the plant's disturbance.

    When ``[simulation].disturbance`` is declared, its box must lie inside the first stage's
    ``D`` (``{0}`` for a nominal first stage): a plant disturbance outside ``D`` is violated, with
    the offending direction.

    Parameters
    ----------
    ctx : CheckContext

    Returns
    -------
    Verdict
    """
    run = ObligationRun("tube-feasible", "Assumption 2.4")
    segs = [s for s in ctx.graph.segments if s.tightening is not None]
    if not segs and ctx.disturbance_set is None:
        return run.not_applicable("no tube", "no stage tightens its sets (all nominal) and no "
                                  "plant disturbance is declared: D = {0}, nothing to check.")
    notes, n_lp = [], 0
    for seg in segs:
        with located(f"stage {seg.stage + 1} ('{seg.label}'): tightened state and input sets, "
                     "original sets, tube Omega and D"):
            desc, ce, n = _check_segment(ctx, seg)
        n_lp += n
        if ce is not None:
            step = ce.get("step", "")
            fix = ("compute the tube for the declared D (or declare the D the tube was computed "
                   "for), and tighten by the tube" if "tube" in str(step) or "Omega" in str(step)
                   else "tighten inward: the optimiser's sets must lie inside the originals "
                        "(a positive obstacle margin, a smaller input bound)")
            msg = (f"{desc}: {step} fails"
                   + (f" at t={ce['t']:g} s" if "t" in ce else "")
                   + (f" on the row {ce['row']} x <= {ce['bound']:.6g} by {ce['excess']:.3g}"
                      if "row" in ce else f": {ce.get('why', '')}")
                   + f". Fix: {fix}.")
            return run.violated(f"exact: LP/support functions ({n_lp} LPs)", msg, ce)
        notes.append(desc)
    note, ce, why = _plant_disturbance(ctx)
    if ce is not None:
        return run.violated(
            f"exact: LP/support functions ({n_lp + 1} LPs)",
            f"{note}: {ce['step']} fails: {ce['why']}. The tube (and the proof of Proposition "
            "3.2) covers only disturbances in D. Fix: compute the first stage's tube for a D that "
            "contains the plant disturbance (scheme 'tube', its disturbance parameter), or "
            "declare the plant disturbance the tube was computed for.", ce)
    if note:
        notes.append(note)
    if why:
        return run.unchecked("plant disturbance not compared",
                             "; ".join(notes + [why]) + ". Fix: declare no plant disturbance, or "
                             "use a tube on the first stage.")
    if not note and not any(s.tube is not None for s in segs):
        return run.not_applicable(
            "no tube", "; ".join(notes) + ": no stage has a tube, so Assumption 2.4 is void "
            "(D = {0}); the tightened sets were checked to lie inside the originals.",
            method=f"exact: LP/support functions ({n_lp} LPs)")
    return run.holds(f"exact: LP/support functions ({n_lp} LPs)", "; ".join(notes) + ".")
