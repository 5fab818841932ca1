"""Obligations on the projection: ``projection-surjective`` (Assumption 2.1) and
``constraint-projection`` (Assumption 2.3).

Both are exact for linear projections and polytopic sets: the image of a convex set under a
linear map is convex, so a convex set lies inside it exactly when its vertices do, and each
vertex is one LP (HiGHS) asking for a preimage in ``X x U``.
"""

from __future__ import annotations

import numpy as np

from mgmpc.projection import LinearProjection
from mgmpc.proofs._common import (
    TOL,
    CheckContext,
    Link,
    ObligationRun,
    chain_links,
    feasibility_lp,
    finite_rows,
    product,
    round_list,
    signature_times,
)
from mgmpc.proofs.verdict import Verdict
from mgmpc.sets import Polytope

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


def _worst_vertex(lk: Link, X: Polytope, U: Polytope, Z: Polytope, V: Polytope
                  ) -> tuple[int, dict[str, object] | None]:
    """LP per vertex of ``Z x V``; the vertex with the largest preimage residual (or None)."""
    P: LinearProjection = lk.child.projection  # type: ignore[assignment]
    nz = Z.dim
    verts = product(Z, V).vertices()
    worst: dict[str, object] | None = None
    worst_r = TOL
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


def _nonlinear_projection(lk: Link) -> str | None:
    if isinstance(lk.child.projection, LinearProjection):
        return None
    return (f"projection '{lk.child.projection.name}' is not linear; the exact check "  # type: ignore[union-attr]
            "needs a LinearProjection (sample it with mgmpc.proofs.properties and your own "
            "strategy).")


def _linear_links(ctx: CheckContext, run: ObligationRun) -> tuple[list[Link], Verdict | None]:
    """The links, or a not-applicable verdict (no projection, or a nonlinear one)."""
    return chain_links(ctx, run, "a single stage: there is no projection.", _nonlinear_projection)


def _original_sets(seg: object) -> tuple[object, Polytope]:
    meta = seg.meta  # type: ignore[attr-defined]
    return (meta.get("original_state_set", seg.state_set),  # type: ignore[attr-defined]
            meta.get("original_input_set", seg.input_set))  # type: ignore[attr-defined]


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
    lin, skip = _linear_links(ctx, run)
    if skip is not None:
        return skip
    n_lp = 0
    notes = []
    for lk in lin:
        P: LinearProjection = lk.child.projection  # type: ignore[assignment]
        M = P.matrix
        rank = int(np.linalg.matrix_rank(M, tol=1e-9))
        need = M.shape[0]
        X, U = _original_sets(lk.parent)
        Z, V = _original_sets(lk.child)
        nv, worst = _worst_vertex(lk, X.base, U, Z.base, V)  # type: ignore[attr-defined]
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
            return run.violated(f"exact: rank + LP per vertex of Z x V ({n_lp} LPs)", msg, ce)
        notes.append(f"transition {lk.index}: rank {rank} = nz + nv, {nv} vertices of Z x V "
                     "have preimages")
    return run.holds(f"exact: rank + LP per vertex of Z x V ({n_lp} LPs)",
                     "; ".join(notes) + ".")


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
    lin, skip = _linear_links(ctx, run)
    if skip is not None:
        return skip
    n_lp = 0
    notes = []
    for lk in lin:
        P: LinearProjection = lk.child.projection  # type: ignore[assignment]
        Xs, U = lk.parent.state_set, lk.parent.input_set
        Zs, V = lk.child.state_set, lk.child.input_set
        Zo, Vo = _original_sets(lk.child)
        times = signature_times(ctx.segment_times(lk.child), [(Xs, 0.0), (Zs, 0.0)])
        equal_all = True
        for t in times:
            X, Z = Xs.at(t), Zs.at(t)
            nv, worst = _worst_vertex(lk, X, U, Z, V)
            n_lp += nv
            if worst is not None:
                worst["t"] = t
                msg = (f"transition {lk.index} ('{P.name}') at t={t:g} s: the coarse sets the "
                       f"optimiser uses are not inside Proj(X(t) x U): the vertex z={worst['z']}, "
                       f"v={worst['v']} has no detailed preimage (distance "
                       f"{worst['residual']:.3g}). Fix: derive the coarse sets (and their time "
                       "windows) from the detailed ones by the projection, then tighten them "
                       "inward, never outward.")
                return run.violated(f"exact: LP per vertex of Z_n(t) x V_n ({n_lp} LPs, "
                                    f"{len(times)} window patterns)", msg, worst)
            # do the declared sets equal the image? support of the image on the rows of Zo x Vo
            ZV = product(Zo.at(t), Vo)  # type: ignore[attr-defined]
            G, g = finite_rows(ZV)
            XU = product(X, U)
            img_support = XU.support_many(G @ P.matrix) + G @ P.offset
            if np.any(img_support < g - 1e-7):
                equal_all = False
        notes.append(f"transition {lk.index}: Z_n(t) x V_n ⊆ Proj(X(t) x U) at {len(times)} "
                     "window patterns; the declared coarse sets "
                     + ("equal the image" if equal_all else "are larger than the image in some "
                        "direction, but the tightened ones lie inside it"))
    return run.holds(f"exact: LP per vertex of Z_n(t) x V_n ({n_lp} LPs)",
                     "; ".join(notes) + ".")
