"""Obligations on the projection: ``projection-surjective`` (Assumption 2.1) and
``constraint-projection`` (Assumption 2.3).

Both are exact for linear projections and polytopic sets: the image of a convex set under a
linear map is convex, so a convex set lies inside it exactly when its vertices do, and each
vertex is one LP (HiGHS) asking for a preimage in ``X x U``. A nonlinear projection is sampled
(:mod:`mgmpc.proofs.projection_sampled`: vertices, then hypothesis, one IPOPT NLP per transition
re-solved per pair); never "not applicable".
"""

from __future__ import annotations

import numpy as np

from mgmpc.graph import Segment
from mgmpc.projection import LinearProjection
from mgmpc.proofs._common import (
    TOL,
    CheckContext,
    Link,
    ObligationRun,
    chain_links,
    feasibility_lp,
    finite_rows,
    link_sets,
    located,
    product,
    round_list,
    signature_times,
)
from mgmpc.proofs.falsify import SearchReport, record
from mgmpc.proofs.projection_sampled import sampled_preimages
from mgmpc.proofs.verdict import Verdict
from mgmpc.sets import Polytope, TimeVaryingSet

__all__ = ["check_projection_surjective", "check_constraint_projection", "preimage"]


def preimage(P: LinearProjection, X: Polytope, U: Polytope, z: np.ndarray, v: np.ndarray
             ) -> tuple[np.ndarray | None, np.ndarray | None, float]:
    """A pair ``(x, u)`` in ``X x U`` with ``Proj(x, u) = (z, v)``, or the closest one.

    Parameters
    ----------
    P : LinearProjection
        The projection.
    X, U : Polytope
        Where ``x`` and ``u`` must lie.
    z, v : numpy.ndarray
        The coarse state and input.

    Returns
    -------
    x, u : numpy.ndarray or None
        The best pair (None when ``X x U`` is empty).
    residual : float
        ``max |Proj(x, u) - (z, v)|`` (0 when a preimage exists).
    """
    nx = X.dim
    G, g = finite_rows(product(X, U))
    y, r = feasibility_lp(nx + U.dim, P.matrix, np.concatenate([z, v]) - P.offset, hard=[(G, g)])
    if y is None:
        return None, None, r
    return y[:nx], y[nx:], r


def _worst_vertex(lk: Link, X: Polytope, U: Polytope, Z: Polytope, V: Polytope, tol: float = TOL
                  ) -> tuple[int, dict[str, object] | None]:
    """LP per vertex of ``Z x V``; the vertex with the largest preimage residual (or None)."""
    P: LinearProjection = lk.child.projection  # type: ignore[assignment]
    nz = Z.dim
    verts = product(Z, V).vertices()
    worst: dict[str, object] | None = None
    worst_r = tol
    for vert in verts:
        x, u, r = preimage(P, X, U, vert[:nz], vert[nz:])
        if r > worst_r:
            worst_r = r
            worst = {"transition": lk.index, "z": round_list(vert[:nz]),
                     "v": round_list(vert[nz:]), "residual": r}
            if x is not None and u is not None:
                zc, vc = P(x, u)
                worst.update(closest_x=round_list(x), closest_u=round_list(u),
                             closest_proj=[round_list(zc), round_list(vc)])
    return len(verts), worst


def _links(ctx: CheckContext, run: ObligationRun) -> tuple[list[Link], Verdict | None]:
    """The links, or a not-applicable verdict (a single stage: no projection)."""
    return chain_links(ctx, run, "a single stage: there is no projection.", lambda lk: None)


def _is_linear(lk: Link) -> bool:
    return isinstance(lk.child.projection, LinearProjection)


def _method(exact: str, n_lp: int, n_sampled: int, seed: int) -> str:
    """The method of a verdict over exact and sampled transitions (sampled first: the weaker)."""
    parts = []
    if n_sampled:
        parts.append(f"sampled: {n_sampled} examples, seed {seed} (IPOPT per example, nonlinear "
                     "projection)")
    if n_lp or not n_sampled:
        parts.append(f"exact: {exact} ({n_lp} LPs)")
    return "; ".join(parts)


def _sampled_violation(lk: Link, found: dict[str, object], what: str) -> str:
    P = lk.child.projection
    t = f" at t={found['t']:g} s" if "t" in found else ""
    return (f"transition {lk.index} ('{getattr(P, 'name', '?')}', nonlinear){t}: the pair "
            f"z={found['z']}, v={found['v']} of {what} has no preimage in X x U that IPOPT could "
            f"find (closest at distance {found['residual']:.3g}, at x={found['closest_x']}, "
            f"u={found['closest_u']}; the projection is nonlinear, so this may also be a local "
            "minimum). Fix: shrink the coarse sets to Proj(X x U), or correct the projection.")


def _original_sets(seg: Segment) -> tuple[TimeVaryingSet, Polytope]:
    """The declared sets of a segment (before any scheme's tightening)."""
    if seg.tightening is None:
        return seg.state_set, seg.input_set
    return seg.tightening.state_set, seg.tightening.input_set


def _image_relation(image_inside: bool, declared_inside: bool) -> str:
    """How the declared coarse sets relate to ``Proj(X x U)`` (both inclusions tested)."""
    if image_inside and declared_inside:
        return "equal the image"
    if image_inside:
        return "are larger than the image in some direction, but the tightened ones lie inside it"
    if declared_inside:
        return "lie inside the image, which reaches beyond them"
    return "neither contain nor lie inside the image, but the tightened ones lie inside it"


def check_projection_surjective(ctx: CheckContext) -> Verdict:
    """Assumption 2.1: ``Proj`` is surjective, and every ``(z, v)`` in ``Z x V`` has a preimage
    in ``X x U``.

    Exact for linear projections: the rank of the projection matrix (surjective onto
    ``R^nz x R^nv``) and one LP per vertex of ``Z x V`` (the time-invariant base sets; the
    windows are :func:`check_constraint_projection`'s business).

    Parameters
    ----------
    ctx : CheckContext

    Returns
    -------
    Verdict
    """
    run = ObligationRun("projection-surjective", "Assumption 2.1")
    lks, skip = _links(ctx, run)
    if skip is not None:
        return skip
    n_lp = n_sampled = 0
    reports: list[SearchReport] = []
    notes = []
    exact = "rank + LP per vertex of Z x V"
    for lk in lks:
        if not _is_linear(lk):
            X, U = _original_sets(lk.parent)
            Z, V = _original_sets(lk.child)
            n, found, rep = sampled_preimages(ctx, lk, X, U, Z, V, [None],  # type: ignore[arg-type]
                                              "projection-surjective")
            n_sampled += n
            reports.append(rep)
            record(run, reports)
            if found:
                return run.violated(_method(exact, n_lp, n_sampled, ctx.seed),
                                    _sampled_violation(lk, found, "Z x V"), found)
            notes.append(f"transition {lk.index} (nonlinear projection): no counterexample in "
                         f"{n} pairs of Z x V: {rep.summary()}")
            continue
        P: LinearProjection = lk.child.projection  # type: ignore[assignment]
        M = P.matrix
        rank = int(np.linalg.matrix_rank(M, tol=1e-9))
        need = M.shape[0]
        X, U = _original_sets(lk.parent)
        Z, V = _original_sets(lk.child)
        with located(f"transition {lk.index}: vertices of Z x V (stage {lk.child.stage + 1}'s "
                     f"state set Z and input set V) and preimages in X x U (stage "
                     f"{lk.parent.stage + 1}'s state and input sets)", link_sets(lk)):
            nv, worst = _worst_vertex(lk, X.base, U, Z.base, V, ctx.tol.lp)  # type: ignore[attr-defined]
        n_lp += nv
        if rank < need or worst is not None:
            ce: dict[str, object] = {"transition": lk.index, "projection": P.name,
                                     "rank": rank, "expected_rank": need}
            if rank < need:
                _, _, Vt = np.linalg.svd(M.T)
                null = Vt[-1]  # a direction of R^nz x R^nv that Proj never reaches
                ce["unreachable_direction"] = round_list(null)
            if worst is not None:
                ce.update(worst)
            msg = (f"transition {lk.index} ('{P.name}'): the projection matrix has rank {rank}, "
                   f"expected {need} (= nz + nv) for a surjective map" if rank < need else
                   f"transition {lk.index} ('{P.name}'): the map is surjective onto "
                   f"R^{M.shape[0]} but not from X x U onto Z x V")
            if worst is not None:
                msg += (f"; the vertex z={worst['z']}, v={worst['v']} of Z x V has no preimage "
                        f"in X x U (closest at distance {worst['residual']:.3g})")
            msg += (". Fix: map every coarse state and input from a distinct combination of "
                    "detailed states and inputs (check the projection's z/v lists), or shrink "
                    "Z x V to Proj(X x U).")
            return run.violated(_method(exact, n_lp, n_sampled, ctx.seed), msg, ce)
        notes.append(f"transition {lk.index}: rank {rank} = nz + nv, {nv} vertices of Z x V "
                     "have preimages")
    return run.holds(_method(exact, n_lp, n_sampled, ctx.seed), "; ".join(notes) + ".")


def check_constraint_projection(ctx: CheckContext) -> Verdict:
    """Assumption 2.3: the coarse sets are ``Proj(X, U)``, or, once tightened, lie inside it.

    At one absolute time per pattern of active windows (the obstacles of both stages), every
    vertex of the coarse stage's sets as the optimiser sees them (``Z_n(t) x V_n``) must have a
    preimage in ``X(t) x U``; one LP per vertex. The message also says whether the declared
    (untightened) coarse sets equal ``Proj(X(t) x U)`` (support functions).

    Parameters
    ----------
    ctx : CheckContext

    Returns
    -------
    Verdict
    """
    run = ObligationRun("constraint-projection", "Assumption 2.3")
    lks, skip = _links(ctx, run)
    if skip is not None:
        return skip
    n_lp = n_sampled = 0
    reports: list[SearchReport] = []
    notes = []
    exact = "LP per vertex of Z_n(t) x V_n"
    for lk in lks:
        Xs, U = lk.parent.state_set, lk.parent.input_set
        Zs, V = lk.child.state_set, lk.child.input_set
        times = signature_times(ctx.segment_times(lk.child), [(Xs, 0.0), (Zs, 0.0)])
        if not _is_linear(lk):
            n, found, rep = sampled_preimages(ctx, lk, Xs, U, Zs, V, times,
                                              "constraint-projection")
            n_sampled += n
            reports.append(rep)
            record(run, reports)
            if found:
                return run.violated(_method(exact, n_lp, n_sampled, ctx.seed),
                                    _sampled_violation(lk, found, "Z_n(t) x V_n"), found)
            notes.append(f"transition {lk.index} (nonlinear projection): no counterexample in "
                         f"{n} pairs of Z_n(t) x V_n at {len(times)} window patterns: "
                         f"{rep.summary()}")
            continue
        P: LinearProjection = lk.child.projection  # type: ignore[assignment]
        Zo, Vo = _original_sets(lk.child)
        image_inside = declared_inside = True
        for t in times:
            with located(f"transition {lk.index} at t={t:g} s: vertices of Z_n(t) x V_n "
                         f"(stage {lk.child.stage + 1}'s state and input sets) and preimages in "
                         f"X(t) x U (stage {lk.parent.stage + 1}'s state and input sets)",
                         link_sets(lk)):
                X, Z = Xs.at(t), Zs.at(t)
                nv, worst = _worst_vertex(lk, X, U, Z, V, ctx.tol.lp)
                n_lp += nv
                if worst is not None:
                    worst["t"] = t
                    msg = (f"transition {lk.index} ('{P.name}') at t={t:g} s: the coarse sets the "
                           f"optimiser uses are not inside Proj(X(t) x U): the vertex z={worst['z']}, "
                           f"v={worst['v']} has no detailed preimage (distance "
                           f"{worst['residual']:.3g}). Fix: derive the coarse sets (and their time "
                           "windows) from the detailed ones by the projection, then tighten them "
                           "inward, never outward.")
                    return run.violated(_method(exact, n_lp, n_sampled, ctx.seed), msg, worst)
                # do the declared sets equal the image? both inclusions: the image inside them
                # (support of the image on their rows) and their vertices inside the image (LPs)
                ZV = product(Zo.at(t), Vo)  # type: ignore[attr-defined]
                G, g = finite_rows(ZV)
                XU = product(X, U)
                img_support = XU.support_many(G @ P.matrix) + G @ P.offset
                if np.any(img_support > g + ctx.tol.lp):
                    image_inside = False
                nvd, worst_d = _worst_vertex(lk, X, U, Zo.at(t), Vo, ctx.tol.lp)  # type: ignore[attr-defined]
                n_lp += nvd
                if worst_d is not None:
                    declared_inside = False
        notes.append(f"transition {lk.index}: Z_n(t) x V_n ⊆ Proj(X(t) x U) at {len(times)} "
                     "window patterns; the declared coarse sets "
                     + _image_relation(image_inside, declared_inside))
    return run.holds(_method(exact, n_lp, n_sampled, ctx.seed), "; ".join(notes) + ".")
