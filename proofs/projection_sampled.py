"""Sampled ``projection-surjective`` (Assumption 2.1) and ``constraint-projection`` (2.3) for a
nonlinear projection.

For one transition, two CasADi/IPOPT NLPs are built once and re-solved with parameters: given a
coarse pair ``(z, v)`` (and the right-hand sides of the detailed state set at a time), the depth
NLP finds the preimage ``Proj(x, u) = (z, v)`` deepest inside ``X x U`` (the pair's margin); when
it finds none inside, the residual NLP finds ``(x, u)`` in ``X x U`` minimising the largest
mismatch ``s``. The vertices of ``Z x V`` are tried first, then
:func:`mgmpc.proofs.falsify.search` looks for a failing pair of ``Z x V`` (at one time per pattern
of active windows for constraint-projection): hypothesis with ``target()`` on the margin, then a
local search from the best pairs. The residual is solved from up to three starting points (the
projection's right inverse when it has one, the origin, the centre of ``X x U``) to keep local
minima from reading as counterexamples. A pass is "no counterexample in N examples (seed S),
smallest margin m"; a violation is a pair for which no start reached ``s = 0`` — with a
nonlinear projection that can also be a local minimum, which the message says.
"""

from __future__ import annotations

from collections.abc import Callable, Sequence
from typing import Any

import casadi as ca
import numpy as np

from mgmpc.errors import MgmpcError
from mgmpc.proofs._common import (
    CheckContext,
    Link,
    finite_rows,
    link_sets,
    located,
    product,
    round_list,
)
from mgmpc.proofs.falsify import DepthNLP, Evaluation, SearchReport, draws, search
from mgmpc.sets import Polytope, TimeVaryingSet

__all__ = ["PreimageNLP", "sampled_preimages"]

#: At most this many vertices of ``Z x V`` are tried before sampling.
_MAX_VERTICES = 256


def _rows(S: TimeVaryingSet | Polytope) -> tuple[np.ndarray, Callable[[float | None], np.ndarray]]:
    """All rows of a (time-varying) set and their right-hand sides at a time (None: base only)."""
    if isinstance(S, TimeVaryingSet):
        H, h, owner = S.stacked()

        def rhs(t: float | None) -> np.ndarray:
            if t is None:
                return np.where(owner < 0, h, np.inf)
            return S.rhs(np.array([t]))[0]

        return np.asarray(H, float), rhs
    H, h = finite_rows(S)
    return H, lambda t: h


class PreimageNLP:
    """``min s`` s.t. ``|Proj(x, u) - (z, v)| <= s``, ``x`` in ``X``, ``u`` in ``U``; built once.

    Parameters
    ----------
    lk : Link
        The transition (parent = finer segment, child = coarser segment).
    X : TimeVaryingSet or Polytope
        Where ``x`` must lie (its right-hand sides are parameters of the solve).
    U : Polytope
        Where ``u`` must lie.
    """

    def __init__(self, lk: Link, X: TimeVaryingSet | Polytope, U: Polytope) -> None:
        m, P = lk.parent.model, lk.child.projection
        self.lk, self.nx, self.nu = lk, m.nx, m.nu
        nz, nv = lk.child.model.nx, lk.child.model.nu
        x, u, s = ca.SX.sym("x", m.nx), ca.SX.sym("u", m.nu), ca.SX.sym("s")
        par = ca.SX.sym("p", nz + nv)
        pz, pv = P(x, u)  # type: ignore[misc]
        eq = ca.vertcat(pz, pv) - par
        self.HX, self.rhs = _rows(X)
        HU, self.hU = finite_rows(U)
        g = ca.vertcat(eq - s, -eq - s, ca.mtimes(ca.DM(self.HX), x), ca.mtimes(ca.DM(HU), u))
        self.n_eq = int(eq.shape[0])
        self.solver = ca.nlpsol("mgmpc_preimage", "ipopt",
                                {"x": ca.vertcat(x, u, s), "p": par, "f": s, "g": g},
                                {"ipopt.print_level": 0, "ipopt.sb": "yes", "print_time": False,
                                 "ipopt.tol": 1e-10})
        norms = np.r_[np.linalg.norm(self.HX, axis=1), np.linalg.norm(HU, axis=1)]
        self.depth_nlp = DepthNLP("mgmpc_preimage_depth", ca.vertcat(x, u), par, eq,
                                  ca.vertcat(ca.mtimes(ca.DM(self.HX), x),
                                             ca.mtimes(ca.DM(HU), u)), norms, 1e-9)
        XU = product(X.base if isinstance(X, TimeVaryingSet) else X, U)
        try:
            c, _ = XU.chebyshev_center()
            centre = np.asarray(c, float)
        except MgmpcError:  # an empty or unbounded X x U: the origin is still a start
            centre = np.zeros(m.nx + m.nu)
        self.starts = [np.zeros(m.nx + m.nu), centre]

    def depth(self, z: np.ndarray, v: np.ndarray, t: float | None = None) -> float | None:
        """The depth of the deepest preimage of ``(z, v)`` inside ``X(t) x U`` (the margin).

        Parameters
        ----------
        z : numpy.ndarray
            The coarse state.
        v : numpy.ndarray
            The coarse input.
        t : float or None
            When ``X`` is taken (None: its time-invariant base).

        Returns
        -------
        float or None
            Positive inside, zero on the boundary, negative outside; None when IPOPT found no
            point with ``Proj(x, u) = (z, v)``.
        """
        P = self.lk.child.projection
        if P is not None and P.has_lift:
            xl, ul = P.lift(z, v)
            y0 = np.concatenate([xl, ul])
        else:
            y0 = self.starts[1]
        return self.depth_nlp.depth(y0, np.concatenate([z, v]),
                                    np.concatenate([self.rhs(t), self.hU]))

    def residual(self, z: np.ndarray, v: np.ndarray, t: float | None = None
                 ) -> tuple[float, dict[str, Any]]:
        """Smallest mismatch found for ``(z, v)`` (``X`` at time ``t``; None: its base), and the
        closest pair.

        Parameters
        ----------
        z, v : numpy.ndarray
            The coarse state and input.
        t : float, optional
            Absolute time of the detailed state set (None: the time-invariant base).

        Returns
        -------
        residual : float
            ``max |Proj(x, u) - (z, v)|`` at the best point (``inf`` when no start converged).
        witness : dict
            ``x``, ``u`` of the best point and whether the solver reported success.
        """
        ubg = np.concatenate([np.zeros(2 * self.n_eq), self.rhs(t), self.hU])
        starts = list(self.starts)
        P = self.lk.child.projection
        if P is not None and P.has_lift:
            xl, ul = P.lift(z, v)
            starts.insert(0, np.concatenate([xl, ul]))
        best: tuple[float, np.ndarray, bool] = (float("inf"), starts[0], False)
        lbx = np.r_[np.full(self.nx + self.nu, -np.inf), 0.0]
        for y0 in starts:
            sol = self.solver(x0=np.r_[y0, 1.0], p=np.concatenate([z, v]), lbg=-np.inf,
                              ubg=ubg, lbx=lbx)
            ok = bool(self.solver.stats().get("success", False))
            y = np.asarray(sol["x"], float).reshape(-1)
            r = float(y[-1]) if ok else float("inf")
            if r < best[0] or not np.isfinite(best[0]):
                best = (r, y[:-1], ok)
            if r <= 1e-9:
                break
        r, y, ok = best
        return r, {"closest_x": round_list(y[:self.nx]), "closest_u": round_list(y[self.nx:]),
                   "solver_ok": ok}


def sampled_preimages(ctx: CheckContext, lk: Link, X: TimeVaryingSet | Polytope, U: Polytope,
                      Z: TimeVaryingSet | Polytope, V: Polytope, times: Sequence[float | None],
                      name: str) -> tuple[int, dict[str, Any], SearchReport]:
    """Vertices, then a search for failures (:func:`mgmpc.proofs.falsify.search`) over
    ``(z, v)`` in ``Z(t) x V``, each asking for a preimage in ``X(t) x U``.

    The margin of a pair is the depth of its deepest preimage inside ``X(t) x U``
    (:meth:`PreimageNLP.depth`), or minus the residual when there is none.

    Parameters
    ----------
    ctx : CheckContext
    lk : Link
        The transition.
    X : TimeVaryingSet or Polytope
        The detailed state set.
    U : Polytope
        The detailed input set.
    Z : TimeVaryingSet or Polytope
        The coarse state set.
    V : Polytope
        The coarse input set.
    times : sequence of float or None
        One absolute time per pattern of active windows (None: the time-invariant base sets).
    name : str
        The obligation (progress reports, target() label).

    Returns
    -------
    examples : int
        Pairs solved (vertices and local search included).
    counterexample : dict
        Empty when every pair has a preimage; else the pair, its time, the residual and the
        closest detailed pair.
    report : SearchReport
        What the search ran and the smallest margin found.
    """
    where = (f"transition {lk.index}: stage {lk.parent.stage + 1}'s state set X and input set U, "
             f"stage {lk.child.stage + 1}'s state set Z and input set V")
    with located(f"{where} (building the preimage NLP of projection "
                 f"'{getattr(lk.child.projection, 'name', '?')}')", link_sets(lk)):
        nlp = PreimageNLP(lk, X, U)
    nz = lk.child.model.nx

    def at(S: TimeVaryingSet | Polytope, t: float | None) -> Polytope:
        if isinstance(S, TimeVaryingSet):
            return S.base if t is None else S.at(t)
        return S

    def evaluate(t: float | None, parts: tuple[np.ndarray, ...]) -> Evaluation:
        z, v = parts
        d = nlp.depth(z, v, t)
        if d is not None and d >= -ctx.tol.lp:
            return d, False, {"z": round_list(z), "v": round_list(v), "depth": d}
        r, wit = nlp.residual(z, v, t)
        info: dict[str, Any] = {"transition": lk.index, "z": round_list(z), "v": round_list(v),
                                "residual": r, **wit}
        if t is not None:
            info["t"] = float(t)
        # no preimage: minus the mismatch; a preimage the depth solve missed: on the boundary
        return (-r, True, info) if r > ctx.tol.lp else (0.0, False, info)

    with located(f"{where} (vertices of Z x V)", link_sets(lk)):
        verts = [(t, (vert[:nz], vert[nz:])) for t in times
                 for vert in product(at(Z, t), V).vertices()[:_MAX_VERTICES]]
    with located(f"{where} (sampled pairs of Z x V)", link_sets(lk)):
        rep = search(ctx, name, draws(times, lambda t: [at(Z, t), V]),
                     lambda t: [at(Z, t), V], evaluate, explicit=verts)
    found = dict(rep.found.info) if rep.found is not None else {}
    return rep.examples, found, rep
