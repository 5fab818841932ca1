"""Obligations ``model-consistency`` (Assumption 2.5 as the paper words it, existential in the
detailed state) and ``uniform-consistency`` (the same for every detailed switch state, which is
what step 2 of the proof of Proposition 3.2 uses). Both are the ``D = {0}`` condition: the
detailed model realises the nominal coarse step exactly; the disturbance set of a tube does not
enter.

``model-consistency``:
For every transition and every triple ``(z, v, v')`` the nominal coarse OCP can use at a switch
(``z`` in ``Z_n(t)``, ``v`` and ``v'`` in ``V_n``, ``g(z, v)`` in ``Z_n(t + dt)``) there must be
a detailed pair ``(x, u)`` in ``X(t) x U`` with ``Proj(x, u) = (z, v)``, a successor
``x+ = f(x, u)`` in ``X(t + dt)``, and an admissible ``u'`` with ``Proj(x+, u') = (g(z, v), v')``:
the detailed model can follow one coarse step and hand over to the next coarse input. The LP
chooses ``x``; step 2 of the proof cannot (the previous solution fixed it), so this is weaker than
``uniform-consistency`` whenever the projection hides detailed states, and equivalent when
``Proj`` determines ``x`` from ``(z, v)`` (the robot). For linear models and projections the set of
such triples is a polytope and the set of consistent ones is convex, so one LP per vertex is an
exact certificate. When the stages have different sampling times only the literal statement of
Assumption 2.5 (``x+`` in ``X``) is checked. A nonlinear model or projection gets the sampled check
of :mod:`mgmpc.proofs.consistency_sampled`.

``uniform-consistency``: :func:`check_uniform_consistency` (:mod:`mgmpc.consistency`, docs/proof.md
"Uniform model consistency").
"""

from __future__ import annotations

from typing import Any

import numpy as np

from mgmpc.lp import FeasibilityLP
from mgmpc.projection import LinearProjection
from mgmpc.proofs._common import (
    CheckContext,
    Link,
    ObligationRun,
    chain_links,
    finite_rows,
    link_sets,
    located,
    require_linear,
    round_list,
    signature_times,
)
from mgmpc.proofs.verdict import Verdict
from mgmpc.sets import Polytope

__all__ = ["check_model_consistency", "check_uniform_consistency", "consistent_pair", "PairLP"]


def consistent_pair(lk: Link, t: float, z: np.ndarray, v: np.ndarray, v_next: np.ndarray | None
                    ) -> tuple[float, dict[str, Any]]:
    """The LP of one triple: residual and the closest detailed ``(x, u, u')``.

    Parameters
    ----------
    lk : Link
        The transition (parent = finer segment, child = coarser segment).
    t : float
        Absolute time of the coarse node ``z``.
    z, v : numpy.ndarray
        Coarse state and input.
    v_next : numpy.ndarray or None
        Next coarse input (None: the literal Assumption 2.5, no hand-over).

    Returns
    -------
    residual : float
        0 when a consistent detailed pair exists.
    witness : dict
        ``x``, ``u`` (and ``u_next``) of the best LP point.
    """
    return PairLP(lk, t, v_next is not None).solve(z, v, v_next)


class PairLP:
    """The LPs of :func:`consistent_pair` at one transition and time, for any triple: the rows
    (the detailed sets, the model and the projection) are built once, each triple only changes
    the right-hand sides of the projection's equalities (:class:`mgmpc.lp.FeasibilityLP`).

    Parameters
    ----------
    lk : Link
        The transition.
    t : float
        Absolute time of the coarse node.
    with_next : bool
        With the hand-over to a next coarse input ``v'``.
    """

    def __init__(self, lk: Link, t: float, with_next: bool) -> None:
        fine, coarse = lk.parent, lk.child
        P: LinearProjection = coarse.projection  # type: ignore[assignment]
        self.A, self.B, self.c = A, B, c = require_linear(fine.model)
        self.g = require_linear(coarse.model)
        self.nx, self.nu = nx, nu = fine.model.nx, fine.model.nu
        self.P, self.with_next = P, with_next
        Px, Pu = np.vstack([P.Pzx, P.Pvx]), np.vstack([P.Pzu, P.Pvu])
        self.Px = Px
        HX, hX = finite_rows(fine.state_set.at(t))
        HX1, hX1 = finite_rows(fine.state_set.at(t + fine.dt))
        HU, hU = finite_rows(fine.input_set)
        # variables y = (x, u, u')
        E = np.hstack([Px, Pu, np.zeros((Pu.shape[0], nu))])
        soft = [(np.hstack([HX, np.zeros((HX.shape[0], 2 * nu))]), hX),
                (np.hstack([HX1 @ A, HX1 @ B, np.zeros((HX1.shape[0], nu))]), hX1 - HX1 @ c)]
        hard = [(np.hstack([np.zeros((HU.shape[0], nx)), HU, np.zeros((HU.shape[0], nu))]), hU)]
        if with_next:
            # Proj(A x + B u + c, u') = (z1, v_next)
            E = np.vstack([E, np.hstack([Px @ A, Px @ B, Pu])])
            hard.append((np.hstack([np.zeros((HU.shape[0], nx + nu)), HU]), hU))
        self.lp = FeasibilityLP(nx + 2 * nu, E, soft=soft, hard=hard)

    def solve(self, z: np.ndarray, v: np.ndarray, v_next: np.ndarray | None,
              warm: bool = False) -> tuple[float, dict[str, Any]]:
        """Residual and witness of one triple (see :func:`consistent_pair`).

        Parameters
        ----------
        z, v : numpy.ndarray
            Coarse state and input.
        v_next : numpy.ndarray or None
            Next coarse input (given exactly when ``with_next``).
        warm : bool
            Warm-start from the previous triple's LP (:meth:`mgmpc.lp.FeasibilityLP.solve`):
            the same residual, the witness possibly another closest pair.
        """
        A, B, c, P, nx, nu = self.A, self.B, self.c, self.P, self.nx, self.nu
        e = np.concatenate([z, v]) - P.offset
        if v_next is not None:
            Ag, Bg, cg = self.g
            z1 = Ag @ z + Bg @ v + cg
            e = np.concatenate([e, np.concatenate([z1, v_next]) - P.offset - self.Px @ c])
        y, r = self.lp.solve(e, warm)
        wit: dict[str, Any] = {}
        if y is not None:
            wit = {"x": round_list(y[:nx]), "u": round_list(y[nx:nx + nu])}
            if v_next is not None:
                wit["u_next"] = round_list(y[nx + nu:])
                wit["x_next"] = round_list(A @ y[:nx] + B @ y[nx:nx + nu] + c)
        return r, wit


def _triples(lk: Link, t: float, with_next: bool) -> np.ndarray:
    """Vertices of {(z, v, v')}: z in Z_n(t), v, v' in V_n, g(z, v) in Z_n(t + dt)."""
    seg = lk.child
    Ag, Bg, cg = require_linear(seg.model)
    nz, nv = seg.model.nx, seg.model.nu
    HZ, hZ = finite_rows(seg.state_set.at(t))
    HZ1, hZ1 = finite_rows(seg.state_set.at(t + seg.dt))
    HV, hV = finite_rows(seg.input_set)
    k = 2 if with_next else 1
    n = nz + k * nv
    rows = [np.hstack([HZ, np.zeros((HZ.shape[0], k * nv))]),
            np.hstack([HZ1 @ Ag, HZ1 @ Bg, np.zeros((HZ1.shape[0], (k - 1) * nv))]),
            np.hstack([np.zeros((HV.shape[0], nz)), HV, np.zeros((HV.shape[0], (k - 1) * nv))])]
    rhs = [hZ, hZ1 - HZ1 @ cg, hV]
    if with_next:
        rows.append(np.hstack([np.zeros((HV.shape[0], nz + nv)), HV]))
        rhs.append(hV)
    S = Polytope(np.vstack(rows), np.concatenate(rhs))
    if S.is_empty():
        return np.zeros((0, n))
    return S.vertices()


def _nonlinear_link(lk: Link) -> str | None:
    if (lk.parent.model.is_linear and lk.child.model.is_linear
            and isinstance(lk.child.projection, LinearProjection)):
        return None
    return (f"transition {lk.index} has a nonlinear model or projection; the exact check needs "
            "linear ones.")


def check_model_consistency(ctx: CheckContext) -> Verdict:
    """Assumption 2.5 at every transition, at one time per pattern of active windows.

    Parameters
    ----------
    ctx : CheckContext

    Returns
    -------
    Verdict
    """
    run = ObligationRun("model-consistency", "Assumption 2.5")
    lks, skip = chain_links(ctx, run, "a single stage: no coarse model to check.", lambda lk: None)
    if skip is not None:
        return skip

    def times_of(lk: Link) -> np.ndarray:
        Xs, Zs = lk.parent.state_set, lk.child.state_set
        return signature_times(ctx.segment_times(lk.child), [(Xs, 0.0), (Xs, lk.parent.dt),
                                                              (Zs, 0.0), (Zs, lk.child.dt)])

    if any(_nonlinear_link(lk) is not None for lk in lks):
        from mgmpc.proofs.consistency_sampled import check_sampled

        return check_sampled(ctx, run, lks, times_of)
    n_lp = 0
    notes = []
    for lk in lks:
        with_next = abs(lk.parent.dt - lk.child.dt) < 1e-12
        times = times_of(lk)
        nz, nv = lk.child.model.nx, lk.child.model.nu
        count = 0
        for t in times:
            with located(f"transition {lk.index} at t={t:g} s: vertices of the coarse triples "
                         f"(z, v, v') of stage {lk.child.stage + 1}'s state set Z_n and input set "
                         f"V_n", link_sets(lk)):
                verts = _triples(lk, t, with_next)
            pair: PairLP | None = None  # the LPs' rows, built at the first vertex
            for vert in verts:
                z, v = vert[:nz], vert[nz:nz + nv]
                vn = vert[nz + nv:] if with_next else None
                with located(f"transition {lk.index} at t={t:g} s: the consistency LP of one "
                             f"triple (stage {lk.parent.stage + 1}'s model, state set X and input "
                             "set U)", link_sets(lk)):
                    pair = PairLP(lk, t, with_next) if pair is None else pair
                    r, wit = pair.solve(z, v, vn, warm=True)
                    if r > ctx.tol.lp:  # the reported residual and witness: from a new LP
                        r, wit = pair.solve(z, v, vn)
                n_lp += 1
                count += 1
                if r > ctx.tol.lp:
                    ce: dict[str, Any] = {"transition": lk.index, "t": t, "z": round_list(z),
                                          "v": round_list(v), "residual": r}
                    if vn is not None:
                        ce["v_next"] = round_list(vn)
                        ce["coarse_successor"] = round_list(
                            lk.child.model.f(z, v))  # g(z, v)
                    ce["closest"] = wit
                    msg = (f"transition {lk.index} at t={t:g} s: the coarse pair z={ce['z']}, "
                           f"v={ce['v']}" + (f" followed by v'={ce['v_next']}" if vn is not None
                                             else "")
                           + " cannot be realised by the detailed model: no (x, u) in X x U "
                           "projects onto it with a successor in X"
                           + (" that projects onto (g(z, v), v')" if vn is not None else "")
                           + f" (smallest residual {r:.3g}). Fix: tighten the coarse input set "
                           "V_n to what the detailed inputs can realise in one step, e.g. "
                           "computed with scheme 'consistency'.")
                    return run.violated(f"exact: LP per vertex ({n_lp} LPs)", msg, ce)
        notes.append(f"transition {lk.index}: {count} vertices of (Z_n x V_n) x V_n at "
                     f"{len(times)} window patterns are realised by the detailed model"
                     + ("" if with_next else " (different sampling times: literal 2.5 only)")
                     + _existential_note(lk))
    return run.holds(f"exact: LP per vertex ({n_lp} LPs)", "; ".join(notes) + ".")


def _existential_note(lk: Link) -> str:
    """Why a pass of the existential check says little when the projection hides states."""
    from mgmpc.consistency import projection_hidden_states

    P: LinearProjection = lk.child.projection  # type: ignore[assignment]
    hidden = [lk.parent.model.states[i] for i in projection_hidden_states(
        np.vstack([P.Pzx, P.Pvx]), np.vstack([P.Pzu, P.Pvu]))]
    if not hidden:
        return ""
    return (f" by some detailed state (existential; {', '.join(hidden)} hidden by the projection: "
            "uniform-consistency checks every switch state)")


def _switch_times(ctx: CheckContext, lk: Link, r: int) -> list[float]:
    """One switch time per pattern of the windows the uniform condition meets."""
    Xs, Zs = lk.parent.state_set, lk.child.state_set
    dtf, dtc = lk.parent.dt, lk.child.dt
    cands = np.concatenate([ctx.ocp_times() + lk.child.t_offset + k * dtf for k in range(r)])
    probes = ([(Xs, k * dtf) for k in range(-1, r + 1)]
              + [(Zs, 0.0), (Zs, dtc), (Zs, 2 * dtc)])
    return signature_times(cands, probes)


def _hidden_text(lk: Link, hidden: dict[int, tuple[float, float]]) -> str:
    names = lk.parent.model.states
    if not hidden:
        return "no hidden detailed state (the projection determines x from (z, v))"
    return "hidden detailed states " + ", ".join(
        f"{names[i]} in [{lo:.6g}, {hi:.6g}]" for i, (lo, hi) in sorted(hidden.items()))


def check_uniform_consistency(ctx: CheckContext) -> Verdict:
    """Uniform model consistency at every transition, at one time per window pattern.

    For every detailed state ``x`` that can occur at the switch (``X(t)`` intersected with the
    one-step image of ``X(t - dt) x U``), every switch input ``w`` with ``(z, v) = Proj(x, w)``
    in ``Z_n(t) x V_n`` and ``g(z, v)`` in ``Z_n``, and every next coarse input ``v'`` in ``V_n``
    (with its coarse successor in ``Z_n``), there must be detailed inputs realising the coarse
    step inside ``X`` (over ``r`` fine steps when ``dt_coarse = r dt_fine``) and handing over to
    ``v'`` (:mod:`mgmpc.consistency`). Exact for linear models (one LP per vertex of the set of
    such ``(x, w, v')``); sampled otherwise (:func:`~mgmpc.proofs.consistency_sampled.check_uniform_sampled`).
    This is what step 2 of the proof of Proposition 3.2 uses; ``model-consistency`` is the
    paper's existential wording (``x`` chosen freely), which is weaker when the projection hides
    detailed states.

    Parameters
    ----------
    ctx : CheckContext

    Returns
    -------
    Verdict
    """
    from mgmpc.consistency import LinearTransition, TransitionSets, check_uniform, rate_ratio

    run = ObligationRun("uniform-consistency", "Assumption 2.5 (uniform)")
    lks, skip = chain_links(ctx, run, "a single stage: no coarse model to check.", lambda lk: None)
    if skip is not None:
        return skip
    if any(_nonlinear_link(lk) is not None for lk in lks):
        from mgmpc.proofs.consistency_sampled import check_uniform_sampled

        return check_uniform_sampled(ctx, run, lks, lambda lk: _switch_times(ctx, lk, 1))
    n_lp = 0
    notes = []
    for lk in lks:
        where = f"transition {lk.index}"
        r = rate_ratio(lk.parent.dt, lk.child.dt, where)
        tr = LinearTransition.from_models(lk.parent.model, lk.child.model, lk.child.projection,
                                          where)
        times = _switch_times(ctx, lk, r)
        hidden: dict[int, tuple[float, float]] = {}
        count = 0
        for t in times:
            with located(f"transition {lk.index} at t={t:g} s: the uniform consistency LPs over "
                         f"the switch states of stage {lk.parent.stage + 1} (state set X, input "
                         f"set U) and stage {lk.child.stage + 1}'s Z_n and V_n", link_sets(lk)):
                S = TransitionSets.at(tr, lk.parent.state_set, lk.parent.input_set,
                                      lk.child.state_set, lk.child.input_set, t, lk.parent.dt,
                                      reach=True, lookahead=lk.child.steps >= 2)
                res = check_uniform(tr, S)
            n_lp += res.n_lp
            count += res.n_lp
            for i, (lo, hi) in res.hidden.items():
                a, b = hidden.get(i, (lo, hi))
                hidden[i] = (min(a, lo), max(b, hi))
            if res.residual > ctx.tol.lp:
                w = res.worst
                ce: dict[str, Any] = {"transition": lk.index, "t": t, "residual": res.residual,
                                      **{k: round_list(np.asarray(v)) for k, v in w.items()},
                                      "fine_steps": r,
                                      "hidden_state_bounds": {
                                          lk.parent.model.states[i]: [lo, hi]
                                          for i, (lo, hi) in res.hidden.items()}}
                msg = (f"transition {lk.index} at t={t:g} s: from the detailed switch state "
                       f"x={ce['x']} (coarse node z={ce['z']}, v={ce['v']}), followed by "
                       f"v'={ce['v_next']}, no detailed inputs in U realise the coarse step "
                       f"inside X{'' if r == 1 else f' over {r} fine steps'} and hand over to "
                       f"v' (smallest residual {res.residual:.3g}"
                       + (f"; inputs that realise it exactly leave U by {w['input_excess'][0]:.3g}"
                          if "input_excess" in w else "")
                       + f"); {_hidden_text(lk, res.hidden)} "
                       "over the switch states. The paper's existential Assumption 2.5 may still "
                       "hold (some other x), but the proof's shift starts from this x. Fix: "
                       "compute the coarse input set with scheme 'consistency' "
                       "(mgmpc.consistency.consistent_input_set), or tighten V_n.")
                return run.violated(f"exact: LP per vertex ({n_lp} LPs)", msg, ce)
        notes.append(f"transition {lk.index}: {count} vertices of (switch state, switch input, "
                     f"next coarse input) at {len(times)} window patterns are realised"
                     + ("" if r == 1 else f" over r = {r} fine steps")
                     + f"; {_hidden_text(lk, hidden)}")
    return run.holds(f"exact: LP per vertex ({n_lp} LPs)",
                     "for every switch state and every t >= 0: " + "; ".join(notes) + ".")
