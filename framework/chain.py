"""Robustness along the chain: a later stage's sets inside the projection of the previous stage's.

Assumption 2.3 asks that the sets a later stage optimises over lie inside the projection of the
sets of the stage before it *as the optimiser sees them* (tightened by a tube, by a granularity
rule, ...): ``Z_n(t) x V_n ⊆ Proj(X_n(t) x U_n)``. :meth:`mgmpc.problem.Problem.graph` calls
:func:`clip_to_projection` on every later segment whose transition is a
:class:`~mgmpc.projection.LinearProjection`, and :func:`clip_to_set` on the terminal set, so a
first-stage tube (or any tightening) reaches every later stage and the terminal set without a
number typed by hand.

The clipping is row-wise, by support functions of the image (no vertex enumeration, a
:class:`~mgmpc.sets.Box` stays a Box): each row ``g`` of a set (its own rows and the coordinate
directions) gets the bound ``h_Proj(X_n(t) x U_n)(g) = h_X_n(t)(Pzx^T g) + h_U_n(Pzu^T g) + g cz``
when that is smaller than what the set already allows. The result is exact when the image is a box
in the set's coordinates (a projection selecting coordinates of box sets, the common case);
otherwise it is the tightest set with those rows, and the checker's ``constraint-projection``
still decides ``Z_n(t) x V_n ⊆ Proj(X_n(t) x U_n)`` by LP.

Time windows: the image at time ``t`` uses the previous stage's set at ``t`` (its windows
active then), so an obstacle of the previous stage grown by a tube grows in the later stage by
the projected tube. A window row of the later stage gets the smallest bound over the patterns of
active windows inside its interval; a window of the previous stage that makes the image smaller
than the later stage's set during its interval becomes a window of the later stage (merged into a
window with the same interval). The input set ``V_n`` holds at all times, so it gets the smallest
bound over all patterns.
"""

from __future__ import annotations

from collections.abc import Callable, Sequence

import numpy as np

from mgmpc.errors import EmptySetError
from mgmpc.projection import LinearProjection
from mgmpc.sets import Box, Polytope, TimeVaryingSet, TimeWindow

__all__ = ["image_support", "clip_to_projection", "clip_to_set", "clip_rows"]

FloatArray = np.ndarray
Bound = Callable[[FloatArray], FloatArray]


def image_support(P: LinearProjection, X: Polytope, U: Polytope, G: FloatArray) -> FloatArray:
    """Support function of ``Proj(X x U)`` in the directions ``G`` (rows in ``(z, v)`` space).

    Parameters
    ----------
    P : LinearProjection
        ``(z, v) = M (x, u) + c``.
    X : Polytope
        The finer stage's state set.
    U : Polytope
        Its input set.
    G : numpy.ndarray, shape (k, nz + nv)
        Directions.

    Returns
    -------
    numpy.ndarray, shape (k,)
        ``h_X(M_x^T g) + h_U(M_u^T g) + g c`` (``+inf`` where the image is unbounded).
    """
    M, nx = P.matrix, X.dim
    D = np.asarray(G, float) @ M
    return X.support_many(D[:, :nx]) + U.support_many(D[:, nx:]) + G @ P.offset


def _eps(v: FloatArray) -> FloatArray:
    with np.errstate(invalid="ignore"):
        return np.where(np.isfinite(v), 1e-9 * (1.0 + np.abs(v)), 0.0)


def clip_rows(S: Polytope, bound: Bound, *, context: Polytope | None = None,
              directions: FloatArray | None = None) -> Polytope:
    """``S`` with every row ``g`` that ``bound(g)`` cuts tightened to ``g x <= bound(g)``.

    The rows considered are ``S``'s finite rows, the coordinate directions ``±e_i`` and
    ``directions``. A row cuts when its bound is below the support of ``S ∩ context`` in its
    direction (minus ``1e-9 (1 + |support|)``), so rows that ``context`` already implies are left
    alone. ``S``'s own rows keep their place; the others are appended. A Box stays a Box when only
    coordinate directions cut.

    Parameters
    ----------
    S : Polytope
        The set to clip.
    bound : callable
        ``bound(G) -> h``: an upper bound per row of ``G`` (``+inf``: none).
    context : Polytope, optional
        Constraints that hold together with ``S`` (a window's base set); default none.
    directions : numpy.ndarray, shape (k, n), optional
        Further directions to bound.

    Returns
    -------
    Polytope
        ``S`` itself when nothing cuts.
    """
    n = S.dim
    E = np.vstack([np.eye(n), -np.eye(n)])
    box = isinstance(S, Box)  # a Box's rows are the coordinate directions
    fin = np.zeros(0, int) if box else np.flatnonzero(np.isfinite(S.h))
    parts = [S.H[fin], E] + ([] if directions is None else [np.asarray(directions, float)])
    G = np.vstack(parts)
    b = bound(G)
    T = S if context is None else context.intersect(S)
    if T.is_empty():
        return S  # nothing to clip; the caller reports the empty set
    sup = T.support_many(G)
    cut = b < sup - _eps(sup)
    if not cut.any():
        return S
    k = len(fin)
    if isinstance(S, Box) and not cut[k + 2 * n:].any():
        ub = np.where(cut[k:k + n], np.minimum(S.ub, b[k:k + n]), S.ub)
        lb = np.where(cut[k + n:k + 2 * n], np.maximum(S.lb, -b[k + n:k + 2 * n]), S.lb)
        if np.any(lb > ub):
            return Polytope(np.vstack([np.eye(n)[:1], -np.eye(n)[:1]]), [-1.0, 0.0],
                            name=S.name)  # empty: x_1 <= -1 and x_1 >= 0
        return Box(lb, ub, name=S.name)
    h = np.array(S.h, float)
    h[fin[cut[:k]]] = b[:k][cut[:k]]
    add = cut[k:]
    return Polytope(np.vstack([S.H, G[k:][add]]), np.concatenate([h, b[k:][add]]), name=S.name)


def clip_to_set(S: Polytope, bound_set: Polytope, reference: Polytope | None = None) -> Polytope:
    """``S ∩ bound_set`` with only the rows that cut (see :func:`clip_rows`).

    Parameters
    ----------
    S : Polytope
        The set to clip (the terminal set).
    bound_set : Polytope
        The set it must lie in (the last segment's state set).
    reference : Polytope, optional
        Clip only in the directions where ``bound_set`` is smaller than ``reference`` (the
        declared state set): the tightening is carried, and a mismatch with the declared set
        itself is left for the checker to report.

    Returns
    -------
    Polytope
        ``S`` itself when nothing cuts.
    """
    rows = None if isinstance(bound_set, Box) else bound_set.finite_rows()[0]  # Box: the axes

    def bound(G: FloatArray) -> FloatArray:
        h = bound_set.support_many(G)
        return h if reference is None else _tighter(h, reference.support_many(G))

    return clip_rows(S, bound, directions=rows)


def _tighter(h: FloatArray, h_ref: FloatArray) -> FloatArray:
    """``h`` where it is below ``h_ref`` (a tightening), ``+inf`` elsewhere."""
    return np.where(h < h_ref - _eps(h_ref), h, np.inf)


def _breakpoints(sets: Sequence[TimeVaryingSet]) -> list[float]:
    pts = {float(t) for S in sets for w in S.windows for t in (w.t_start, w.t_end)
           if np.isfinite(t)}
    return sorted(pts)


def _times(points: list[float], lo: float = -np.inf, hi: float = np.inf) -> list[float]:
    """One time per pattern of active windows in ``[lo, hi]`` (closed intervals, so the
    breakpoints themselves and one time between consecutive ones)."""
    inner = [p for p in points if lo <= p <= hi]
    ends = [v for v in (lo, hi) if np.isfinite(v)]
    pts = sorted(set(inner) | set(ends))
    if not pts:
        return [0.0]
    out = list(pts) + [0.5 * (a + b) for a, b in zip(pts, pts[1:], strict=False)]
    if not np.isfinite(lo):
        out.append(pts[0] - 1.0)
    if not np.isfinite(hi):
        out.append(pts[-1] + 1.0)
    return sorted(set(out))


def clip_to_projection(P: LinearProjection, X: TimeVaryingSet, U: Polytope, Z: TimeVaryingSet,
                       V: Polytope, where: str,
                       declared: tuple[TimeVaryingSet, Polytope] | None = None
                       ) -> tuple[TimeVaryingSet, Polytope]:
    """Clip a later stage's ``(Z, V)`` to ``Proj(X(t) x U)`` (Assumption 2.3), row-wise.

    Parameters
    ----------
    P : LinearProjection
        The transition's projection (finer -> coarser).
    X : TimeVaryingSet
        The finer stage's state set as expanded (tightened).
    U : Polytope
        Its input set as expanded.
    Z : TimeVaryingSet
        The later stage's state set (as its scheme left it).
    V : Polytope
        Its input set.
    where : str
        The stage, for messages.
    declared : (TimeVaryingSet, Polytope), optional
        The finer stage's declared sets. When given, only what the finer stage's tightening
        removed from the image is carried: a direction is clipped only where
        ``Proj(X(t) x U)`` is smaller than ``Proj(X_declared(t) x U_declared)``, so a later
        stage that does not fit the declared image (a wrong projection, a loosening scheme) is
        left as it is, for the checker's ``constraint-projection`` to explain.

    Returns
    -------
    (TimeVaryingSet, Polytope)
        The clipped sets; the same objects when nothing cuts.

    Raises
    ------
    EmptySetError
        If a clipped set (or a window of it) is empty: the later stage's sets do not meet the
        projection of the previous stage's.
    """
    nz, nv = Z.dim, V.dim
    pts = _breakpoints([X, Z] + ([] if declared is None else [declared[0]]))

    def smallest(times: list[float] | None, Gf: FloatArray) -> FloatArray:
        # at each pattern (None: the base sets), the image support, or with ``declared`` only
        # where it is below the declared image's; a pattern where the previous stage admits no
        # state at all (contradicting windows) bounds nothing: the checker names it
        out = np.full(len(Gf), np.inf)
        for t in [None] if times is None else times:
            try:
                h = image_support(P, X.base if t is None else X.at(t), U, Gf)
                if declared is not None:
                    Xd = declared[0].base if t is None else declared[0].at(t)
                    h = _tighter(h, image_support(P, Xd, declared[1], Gf))
            except EmptySetError:
                continue
            out = np.minimum(out, h)
        return out

    def bound_z(times: list[float] | None) -> Bound:
        def f(G: FloatArray) -> FloatArray:
            return smallest(times, np.hstack([G, np.zeros((len(G), nv))]))
        return f

    def bound_v(G: FloatArray) -> FloatArray:
        return smallest(_times(pts), np.hstack([np.zeros((len(G), nz)), G]))

    Vn = clip_rows(V, bound_v)
    base = clip_rows(Z.base, bound_z(None))
    if Vn.is_empty() or base.is_empty():
        what = "input set" if Vn.is_empty() else "state set"
        raise EmptySetError(
            f"{where}: its {what} does not meet the projection of the previous stage's "
            f"(tightened) sets, so no point satisfies Assumption 2.3; the previous stage's "
            f"tightening (its tube or scheme) leaves nothing of this stage's declared {what}. "
            f"Enlarge this stage's sets, or shrink the previous stage's disturbance set.")
    wins: list[TimeWindow] = []
    for w in Z.windows:
        Wn = clip_rows(w.set, bound_z(_times(pts, w.t_start, w.t_end)), context=base)
        wins.append(TimeWindow(w.t_start, w.t_end, Wn))
    rows = np.vstack([Z.base.finite_rows()[0]] + [w.set.finite_rows()[0] for w in Z.windows])
    for w in X.windows:
        covering = [u.set for u in wins if u.t_start <= w.t_start and u.t_end >= w.t_end]
        ctx = base
        for c in covering:
            ctx = ctx.intersect(c)
        free = Polytope(np.zeros((0, nz)), np.zeros(0))
        new = clip_rows(free, bound_z(_times(pts, w.t_start, w.t_end)), context=ctx,
                        directions=rows)
        if new is free:
            continue
        same = [j for j, u in enumerate(wins) if (u.t_start, u.t_end) == (w.t_start, w.t_end)]
        if same:
            j = same[0]
            wins[j] = TimeWindow(w.t_start, w.t_end, wins[j].set.intersect(new))
        else:
            wins.append(TimeWindow(w.t_start, w.t_end, new))
    for u in wins:
        if base.intersect(u.set).is_empty():
            raise EmptySetError(
                f"{where}: during the time window [{u.t_start:g}, {u.t_end:g}] s its state set "
                f"does not meet the projection of the previous stage's (tightened) sets "
                f"(Assumption 2.3): no state is admissible then. Relax this stage's window or "
                f"shrink the previous stage's disturbance set.")
    changed = base is not Z.base or len(wins) != len(Z.windows) or any(
        u.set is not w.set for u, w in zip(wins, Z.windows, strict=False))
    Zn = TimeVaryingSet(base, wins, name=Z.name) if changed else Z
    return Zn, Vn
