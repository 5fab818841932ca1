"""Obligation ``terminal-invariance`` (constraint (4f)): ``Z_f`` is control invariant for the
nominal model of the last stage inside its (tightened, time-varying) state set.

Checked: ``Z_f ⊆ Z_n`` (the base set) and, at every absolute time ``tau`` the terminal node can
take (``t0 + k dt + t_offset + N dt`` for every ``k >= 0``: :meth:`CheckContext.ocp_times` covers
every window pattern), that every point ``z``
of ``Z_f ∩ Z_n(tau)`` has an input ``v`` in ``V_n`` with ``g(z, v)`` in ``Z_f ∩ Z_n(tau + dt)``.
For a linear model the set of such ``z`` is convex, so the vertices suffice (one LP each, exact);
for a nonlinear model the vertices and sampled points are tried (IPOPT), a sampled verdict.
"""

from __future__ import annotations

from typing import Any

import numpy as np

from mgmpc.features import inner_input_set
from mgmpc.proofs._common import CheckContext, ObligationRun, located, round_list, signature_times
from mgmpc.proofs.tightening import inclusion_counterexample
from mgmpc.proofs.verdict import Verdict
from mgmpc.shift import find_input

__all__ = ["check_terminal_invariance"]


def check_terminal_invariance(ctx: CheckContext) -> Verdict:
    """(4f) for every leaf segment with a terminal set.

    Parameters
    ----------
    ctx : CheckContext

    Returns
    -------
    Verdict
    """
    run = ObligationRun("terminal-invariance", "(4f)")
    g = ctx.graph
    leaves = [g.segments[i] for i in g.leaves() if g.segments[i].terminal_set is not None]
    if not leaves:
        return run.unchecked("no terminal set",
                             "the problem has no terminal set; without one the last step of the "
                             "proof of Proposition 3.2 (a new v(k_f)) has no guarantee. Fix: add "
                             "a [terminal] set that is control invariant for the last stage.")
    n_lp = 0
    notes = []
    exact = all(s.model.is_linear for s in leaves)
    for seg in leaves:
        Zf = seg.terminal_set
        if Zf is None:  # filtered above; keeps the type checker informed
            continue
        where = f"stage {seg.stage + 1} ('{seg.label}')"
        with located(f"{where}: Z_f ⊆ Z_n (terminal set and state set of the stage)"):
            ce0 = inclusion_counterexample(Zf, seg.state_set.base, tol=ctx.tol.lp)
        if ce0 is not None:
            ce0.update(stage=seg.stage + 1, step="Z_f ⊆ Z_n")
            return run.violated("exact: support functions",
                                f"{where}: the terminal set is not inside the state set Z_n: the "
                                f"point {ce0['point_inside']} of Z_f violates {ce0['row']} z "
                                f"<= {ce0['bound']:.6g} by {ce0['excess']:.3g}. Fix: intersect "
                                "Z_f with Z_n.", ce0)
        t_end = seg.t_offset + seg.dt * seg.steps
        taus = ctx.ocp_times() + t_end
        taus = np.concatenate([taus, taus + seg.dt])
        times = signature_times(taus, [(seg.state_set, 0.0), (seg.state_set, seg.dt)])
        for tau in times:
            with located(f"{where}: Z_f ∩ Z_n(t) at t={tau:g} s (terminal set, state set "
                         "and input set V_n of the stage)"):
                S = Zf.intersect(seg.state_set.at(tau))
                T = Zf.intersect(seg.state_set.at(tau + seg.dt))
                if S.is_empty():
                    ce = {"stage": seg.stage + 1, "t": float(tau), "step": "Z_f ∩ Z_n(t) empty"}
                    return run.violated("exact: LP",
                                        f"{where}: at t={tau:g} s the terminal set has no point "
                                        "inside the state set (an obstacle window covers it), so the "
                                        "OCP is infeasible whenever its terminal node falls there. "
                                        "Fix: choose Z_f inside every window that the terminal node "
                                        "can meet.", ce)
                pts = S.vertices()
                if not exact:
                    rng = np.random.default_rng(ctx.seed)
                    lam = rng.dirichlet(np.ones(pts.shape[0]), size=ctx.examples)
                    pts = np.vstack([pts, lam @ pts])
                for z in pts:
                    # inputs inside the stage's norm bounds too (their inscribed boxes)
                    v, res = find_input(seg.model, z, inner_input_set(seg), T, seg.cost.u_ref)
                    n_lp += 1
                    if res > ctx.tol.lp:
                        ce2: dict[str, Any] = {"stage": seg.stage + 1, "t": float(tau),
                                               "z": round_list(z), "closest_v": round_list(v),
                                               "successor": round_list(seg.model.f(z, v)),
                                               "violation": float(res)}
                        return run.violated(
                            "exact: LP per vertex of Z_f ∩ Z_n(t)" if exact else
                            f"sampled: vertices + {ctx.examples} points, seed {ctx.seed}",
                            f"{where}: Z_f is not control invariant at t={tau:g} s: from the "
                            f"vertex z={ce2['z']} no input in V_n keeps g(z, v) in Z_f ∩ "
                            f"Z_n(t + dt) (best v={ce2['closest_v']} gives {ce2['successor']}, "
                            f"violation {res:.3g}). Fix: choose Z_f control invariant for the "
                            "last stage's model (e.g. states at rest for a double integrator, a "
                            "box of positions for a single integrator).", ce2)
        notes.append(f"{where}: Z_f ⊆ Z_n and control invariant at {len(times)} window "
                     "patterns of the terminal node")
    method = ("exact: LP per vertex of Z_f ∩ Z_n(t)" if exact else
              f"sampled: vertices + {ctx.examples} points, seed {ctx.seed}")
    return run.holds(f"{method} ({n_lp} LPs)", "; ".join(notes) + ".")
