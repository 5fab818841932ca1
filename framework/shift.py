"""The shifted candidate of the proof of Proposition 3.2, built exactly as the proof does.

From the solution at time ``t`` the candidate for ``t + dt`` is, per stage (finest first):

1. reuse ``u(1 .. N)`` of the stage (the paper reuses ``u(1|0) .. u(k_s|0)``), so the stage's new
   last state is ``f(x(N), u(N))``;
2. find a new switch input through the projection: ``u`` in U with
   ``Proj(f(x(N), u(N)), u) = (z(1), v(1))`` of the next stage (the paper's new ``u(k_s+1|1)``);
3. reuse the coarse inputs ``v(1 .. N-1)`` of the last stage and close with an input that keeps
   the final state in the terminal set (the paper's new ``v(k_f|1)``, (4f)).

The construction goes from the last stage back to the first, because each stage's new switch input
must realise the next stage's *new* first node. Where a step of the argument does not go through,
:class:`ShiftedCandidate` records which step, and the numbers.
"""

from __future__ import annotations

from collections.abc import Callable, Sequence
from dataclasses import dataclass, field
from typing import Any

import casadi as ca
import numpy as np

from mgmpc import lp as _lp
from mgmpc._arrays import as_vector
from mgmpc.errors import ConfigError
from mgmpc.features import inner_input_set
from mgmpc.graph import Segment
from mgmpc.lp import LPResult
from mgmpc.memo import Memo, exact_key
from mgmpc.model import Model
from mgmpc.projection import LinearProjection, Projection
from mgmpc.sets import Polytope
from mgmpc.tolerances import TOLERANCES
from mgmpc.transcription import Transcription

# ------------------------------------------------------------------ the LPs, each solved once
#: LP outcomes by the exact bytes of the LP (the last 512): HiGHS solves a model
#: from scratch and deterministically (:func:`mgmpc.lp.solve_lp`), so an LP met again (the same
#: terminal step or subtree repair from the measured and the nominal successor, a state seen
#: twice) has the same solution, bit for bit, without solving it again
_LPS: Memo[tuple[Any, ...]] = Memo(512)


def _once(key: bytes, solve: Callable[[], tuple[Any, ...]]) -> tuple[Any, ...]:
    """``solve()``, or its outcome kept under ``key``; arrays in it are returned as copies."""
    hit = _LPS.get(key)
    if hit is None:
        hit = _LPS.put(key, tuple(a.copy() if isinstance(a, np.ndarray) else a for a in solve()))
    return tuple(a.copy() if isinstance(a, np.ndarray) else a for a in hit)


def solve_lp(c: np.ndarray, A_ub: Any = None, b_ub: Any = None, *, A_eq: Any = None,
             b_eq: Any = None, bounds: Any = None) -> LPResult:
    """:func:`mgmpc.lp.solve_lp`, each LP solved once (:data:`_LPS`).

    Parameters
    ----------
    c : numpy.ndarray
        The objective.
    A_ub : numpy.ndarray or scipy.sparse matrix, optional
        Inequality rows.
    b_ub : array_like, optional
        Their right-hand sides.
    A_eq : numpy.ndarray, optional
        Equality rows.
    b_eq : array_like, optional
        Their right-hand sides.
    bounds : sequence of (lower, upper)
        Variable bounds (as :func:`mgmpc.lp.solve_lp`).
    """
    def exact(a: Any) -> Any:
        return a if a is None or hasattr(a, "indptr") else np.asarray(a, float)

    key = exact_key("solve_lp", *(exact(a) for a in (c, A_ub, b_ub, A_eq, b_eq)), bounds)
    r = _once(key, lambda: _fields(_lp.solve_lp(c, A_ub=A_ub, b_ub=b_ub, A_eq=A_eq, b_eq=b_eq,
                                                bounds=bounds)))
    return LPResult(*r)


def _fields(r: LPResult) -> tuple[Any, ...]:
    return (r.status, r.x, r.fun, r.raw_status)


def feasibility_lp(n: int, E: np.ndarray, e: np.ndarray, soft: Sequence[Any] = (),
                   hard: Sequence[Any] = ()) -> tuple[np.ndarray | None, float]:
    """Each LP of :func:`mgmpc.lp.feasibility_lp` solved once (:data:`_LPS`).

    Parameters
    ----------
    n, E, e, soft, hard : as in mgmpc.lp.feasibility_lp
        The number of variables, the equalities, the soft and the hard rows ``(G, g)``.
    """
    arrays = [np.asarray(a, float) for a in (E, e)]
    key = exact_key("feasibility_lp", n, *arrays,
                  tuple(np.asarray(a, float) for G, g in soft for a in (G, g)), len(soft),
                  tuple(np.asarray(a, float) for G, g in hard for a in (G, g)), len(hard))
    y, s = _once(key, lambda: _lp.feasibility_lp(n, E, e, soft=soft, hard=hard))
    return y, s

__all__ = ["ShiftedCandidate", "shifted_candidate", "find_input", "lift_input", "held_disturbance",
           "realised_combination", "repair"]


@dataclass
class ShiftedCandidate:
    """The candidate decision vector for the next OCP and what the construction found."""

    w: np.ndarray
    x_next: np.ndarray  # the nominal plant successor (first stage's x(1))
    failures: list[str] = field(default_factory=list)

    @property
    def constructed(self) -> bool:
        """Every step of the proof's construction went through."""
        return not self.failures


_IPOPT_QUIET = {"ipopt.print_level": 0, "print_time": False, "ipopt.sb": "yes"}
#: the small NLPs of the shift, built once per (kind, model, projection, set shapes) and kept
#: with the objects they were built for (an ``id`` is only reused once its object is gone)
_NLPS: dict[tuple[object, ...], tuple[tuple[object, ...], tuple[ca.Function, ...]]] = {}
_NLP_CACHE_SIZE = 64


def _cached_nlp(key: tuple[object, ...], owners: tuple[object, ...],
                build: Callable[[], tuple[ca.Function, ...]]) -> tuple[ca.Function, ...]:
    """The functions ``build()`` returns, built once per ``key`` and ``owners`` (the model and
    projection whose ``id`` the key holds; the numbers of a call are the NLP's parameters)."""
    full = (*key, *(id(o) for o in owners))
    hit = _NLPS.get(full)
    if hit is not None and all(a is b for a, b in zip(hit[0], owners, strict=True)):
        return hit[1]
    if len(_NLPS) >= _NLP_CACHE_SIZE:
        _NLPS.clear()
    funs = build()
    _NLPS[full] = (owners, funs)
    return funs


def _rows_param(name: str, rows: int, cols: int) -> ca.SX:
    """A dense ``(rows, cols)`` symbolic parameter (a polytope's ``H`` or ``h``)."""
    return ca.SX.sym(name, rows, cols)


def find_input(model: Model, x: np.ndarray, input_set: Polytope, target: Polytope,
               u_ref: np.ndarray | None = None, *, offset: np.ndarray | None = None
               ) -> tuple[np.ndarray, float]:
    """An input ``u`` in ``input_set`` with ``f(x, u) + offset`` in ``target``, and the residual.

    Linear models: one LP (HiGHS) minimising the largest violation; nonlinear: an IPOPT solve.
    Returns the best input found and its violation (0 when the target is reached).

    Parameters
    ----------
    model : Model
        The model ``f``.
    x : numpy.ndarray
        The state.
    input_set : Polytope
        Where ``u`` must lie.
    target : Polytope
        Where the successor must lie.
    u_ref : numpy.ndarray, optional
        Returned when the LP fails (default zeros).
    offset : numpy.ndarray, optional
        Added to ``f(x, u)``: the held disturbance of a scenario-tree leaf (default zero).
    """
    Hu, hu = input_set.finite_rows()
    Ht, ht = target.finite_rows()
    if offset is not None:
        ht = ht - Ht @ np.asarray(offset, float)  # f + d in T  <=>  f in T - d
    nu = model.nu
    if model.is_linear:
        A, B, c = model.A, model.B, model.c  # type: ignore[attr-defined]
        # min s  s.t. Ht (A x + B u + c) - ht <= s, Hu u <= hu
        u, s = feasibility_lp(nu, np.zeros((0, nu)), np.zeros(0),
                              soft=[(Ht @ B, ht - Ht @ (A @ x + c))], hard=[(Hu, hu)])
        if u is None:
            return (np.zeros(nu) if u_ref is None else u_ref), s
        return u, s

    def build() -> tuple[ca.Function, ...]:
        u = ca.SX.sym("u", nu)
        s = ca.SX.sym("s")
        xp = ca.SX.sym("x", model.nx)
        Htp, htp = _rows_param("Ht", *Ht.shape), _rows_param("ht", Ht.shape[0], 1)
        Hup, hup = _rows_param("Hu", *Hu.shape), _rows_param("hu", Hu.shape[0], 1)
        xn = model.f(xp, u)
        g = ca.vertcat(ca.mtimes(Htp, xn) - htp - s, ca.mtimes(Hup, u) - hup)
        p = ca.vertcat(xp, ca.vec(Htp), htp, ca.vec(Hup), hup)
        return (ca.nlpsol("find_input", "ipopt", {"x": ca.vertcat(u, s), "p": p, "f": s, "g": g},
                          _IPOPT_QUIET),)

    (solver,) = _cached_nlp(("find_input", Ht.shape, Hu.shape), (model,), build)
    par = np.concatenate([np.asarray(x, float).reshape(-1), Ht.ravel(order="F"), ht,
                          Hu.ravel(order="F"), hu])
    sol = solver(x0=np.zeros(nu + 1), p=par, lbg=-np.inf, ubg=0,
                 lbx=np.r_[np.full(nu, -np.inf), 0.0])
    z = np.asarray(sol["x"], float).reshape(-1)
    return z[:nu], float(max(z[-1], 0.0))


def _ball_excess(seg: Segment, z: np.ndarray) -> float:
    """Largest ``||z[index] - centre||_2 - radius`` over the segment's terminal balls."""
    return max((float(np.linalg.norm(z[list(nb.index)] - nb.centre)) - nb.radius
                for nb in seg.terminal_norms), default=0.0)


def _close_in_balls(seg: Segment, x: np.ndarray, v: np.ndarray, res: float, target: Polytope,
                    d: np.ndarray, tol: float) -> tuple[np.ndarray, float]:
    """The closing input of the shift when the last segment has terminal balls: ``v`` (the
    polytopic target's input) if its successor stays in the balls, else the first of the cost's
    input reference and the input holding ``x`` (least squares, linear models) whose successor is
    in the balls, the input set and ``target``; returns the input and its residual."""
    tries = [np.asarray(v, float), np.asarray(seg.cost.u_ref, float)]
    m = seg.model
    if m.is_linear:
        A, B, c = m.A, m.B, m.c  # type: ignore[attr-defined]
        tries.append(np.linalg.lstsq(B, x - A @ x - c - d, rcond=None)[0])
    U = inner_input_set(seg)
    best = (np.asarray(v, float), max(res, _ball_excess(seg, m.f(x, v) + d)))
    for u in tries:
        xn = np.asarray(m.f(x, u), float).reshape(-1) + d
        r = max(_ball_excess(seg, xn), target.violation(xn), U.violation(u))
        if r <= tol:
            return u, max(r, 0.0)
        if r < best[1]:
            best = (u, r)
    return best


def lift_input(projection: Projection, x: np.ndarray, z: np.ndarray, v: np.ndarray,
               input_set: Polytope) -> tuple[np.ndarray, float]:
    """An input ``u`` in ``input_set`` with ``Proj(x, u) = (z, v)``, and the residual (inf-norm)."""
    nu = projection.source.nu
    if isinstance(projection, LinearProjection):
        Aeq = np.vstack([projection.Pzu, projection.Pvu])
        beq = (np.concatenate([z, v]) - projection.offset
               - np.vstack([projection.Pzx, projection.Pvx]) @ x)
        # min s  s.t. |Aeq u - beq| <= s (componentwise), Hu u <= hu
        u, s = feasibility_lp(nu, Aeq, beq, hard=[input_set.finite_rows()])
        return (np.zeros(nu), s) if u is None else (u, s)
    Hu, hu = input_set.finite_rows()
    zt, vt = np.asarray(z, float).reshape(-1), np.asarray(v, float).reshape(-1)

    def build() -> tuple[ca.Function, ...]:
        u = ca.SX.sym("u", nu)
        xp = ca.SX.sym("x", projection.source.nx)
        zp, vp = ca.SX.sym("z", zt.size), ca.SX.sym("v", vt.size)
        Hup = _rows_param("Hu", *Hu.shape)
        zz, vv = projection(xp, u)
        r = ca.vertcat(zz - zp, vv - vp)
        nlp = {"x": u, "p": ca.vertcat(xp, zp, vp, ca.vec(Hup)), "f": ca.sumsqr(r),
               "g": ca.mtimes(Hup, u)}
        return (ca.nlpsol("lift", "ipopt", nlp, _IPOPT_QUIET),)

    (solver,) = _cached_nlp(("lift", Hu.shape, zt.size, vt.size), (projection,), build)
    par = np.concatenate([np.asarray(x, float).reshape(-1), zt, vt, Hu.ravel(order="F")])
    sol = solver(x0=np.zeros(nu), p=par, lbg=-np.inf, ubg=hu)
    uu = np.asarray(sol["x"], float).reshape(-1)
    zr, vr = projection(x, uu)
    return uu, float(np.max(np.abs(np.concatenate([zr - z, vr - v])), initial=0.0))


def _linear_pair(model: Model, projection: Projection | None) -> bool:
    return bool(model.is_linear and isinstance(projection, LinearProjection))


def _lift_exact(model: Model, P: LinearProjection, x: np.ndarray, z0: np.ndarray, v0: np.ndarray,
                z1: np.ndarray, v1: np.ndarray, input_set: Polytope, state_set: Polytope,
                d: np.ndarray) -> tuple[np.ndarray, np.ndarray, float]:
    """Switch input ``u`` and auxiliary input ``w`` (both in ``input_set``) with
    ``Proj(x, u) = (z0, v0)``, ``f(x, u) + d`` in ``state_set`` and
    ``Proj(f(x, u) + d, w) = (z1, v1)`` (``d``: the segment's held disturbance, often zero).

    One LP (HiGHS) minimising the largest residual; returns ``(u, w, residual)``.
    """
    A, B, c = model.A, model.B, model.c  # type: ignore[attr-defined]
    nu = model.nu
    Px = np.vstack([P.Pzx, P.Pvx])
    Pu = np.vstack([P.Pzu, P.Pvu])
    xa_const = A @ x + c + d  # f(x, u) + d = xa_const + B u
    # equalities in (u, w): Pu u = (z0, v0) - off - Px x,
    #                       Px B u + Pu w = (z1, v1) - off - Px xa_const
    E = np.block([[Pu, np.zeros_like(Pu)], [Px @ B, Pu]])
    e = np.concatenate([np.concatenate([z0, v0]) - P.offset - Px @ x,
                        np.concatenate([z1, v1]) - P.offset - Px @ xa_const])
    Hx, hx = state_set.finite_rows()
    Hu, hu = input_set.finite_rows()
    Z = np.zeros((Hu.shape[0], nu))
    # min s  s.t. |E (u, w) - e| <= s, Hx (xa_const + B u) - hx <= s, Hu u <= hu, Hu w <= hu
    z, s = feasibility_lp(2 * nu, E, e, soft=[(np.hstack([Hx @ B, np.zeros((Hx.shape[0], nu))]),
                                              hx - Hx @ xa_const)],
                          hard=[(np.hstack([Hu, Z]), hu), (np.hstack([Z, Hu]), hu)])
    if z is None:
        return np.zeros(nu), np.zeros(nu), s
    return z[:nu], z[nu:], s


def _lift_exact_nlp(model: Model, P: Projection, x: np.ndarray, z0: np.ndarray, v0: np.ndarray,
                    z1: np.ndarray, v1: np.ndarray, input_set: Polytope, d: np.ndarray
                    ) -> tuple[np.ndarray, np.ndarray, float]:
    """Nonlinear counterpart of :func:`_lift_exact` (least squares, IPOPT); the residual is the
    largest component of ``(Proj(x, u) - (z0, v0), Proj(f(x, u) + d, w) - (z1, v1))``."""
    nu = model.nu
    Hu, hu = input_set.finite_rows()
    tg = [np.asarray(a, float).reshape(-1) for a in (z0, v0, z1, v1)]

    def build() -> tuple[ca.Function, ...]:
        u = ca.SX.sym("u", nu)
        w = ca.SX.sym("w", nu)
        xp, dp = ca.SX.sym("x", model.nx), ca.SX.sym("d", model.nx)
        z0p, v0p, z1p, v1p = (ca.SX.sym(n, a.size) for n, a in zip(("z0", "v0", "z1", "v1"), tg,
                                                                     strict=True))
        Hup = _rows_param("Hu", *Hu.shape)
        za, va = P(xp, u)
        zb, vb = P(model.f(xp, u) + dp, w)
        r = ca.vertcat(za - z0p, va - v0p, zb - z1p, vb - v1p)
        g = ca.vertcat(ca.mtimes(Hup, u), ca.mtimes(Hup, w))
        p = ca.vertcat(xp, dp, z0p, v0p, z1p, v1p, ca.vec(Hup))
        solver = ca.nlpsol("lift_exact", "ipopt",
                           {"x": ca.vertcat(u, w), "p": p, "f": ca.sumsqr(r), "g": g},
                           _IPOPT_QUIET)
        return solver, ca.Function("r", [u, w, p], [r])

    solver, resid = _cached_nlp(("lift_exact", Hu.shape, *(a.size for a in tg)), (model, P), build)
    par = np.concatenate([np.asarray(x, float).reshape(-1), np.asarray(d, float).reshape(-1),
                          *tg, Hu.ravel(order="F")])
    sol = solver(x0=np.zeros(2 * nu), p=par, lbg=-np.inf, ubg=np.concatenate([hu, hu]))
    y = np.asarray(sol["x"], float).reshape(-1)
    res = np.asarray(resid(y[:nu], y[nu:], par), float).reshape(-1)
    return y[:nu], y[nu:], float(np.max(np.abs(res), initial=0.0))


def held_disturbance(s: Segment) -> np.ndarray:
    """The disturbance a segment adds to its last step's successor (zeros when it has none).

    Along a scenario-tree leaf the realisation is held, so the successor of its last node (the
    next OCP's new last node, and the exact-shift rows of the transcription) carries it too.

    Parameters
    ----------
    s : Segment
        The segment.
    """
    if s.disturbance is None:
        return np.zeros(s.model.nx)
    return np.asarray(s.disturbance, float).reshape(s.model.nx, -1)[:, -1].copy()


def _refine(model: Model, P: Projection, x: np.ndarray, zv: np.ndarray,
            input_set: Polytope, state_sets: list[Polytope], u_ref: np.ndarray, d: np.ndarray
            ) -> tuple[np.ndarray, np.ndarray, float]:
    """The first coarse step of an aligned multi-rate transition refined into ``r`` fine steps.

    From the finer stage's switch state ``x``: inputs ``u_0 .. u_{r-1}`` (and the new switch
    input ``u_r``) in ``input_set`` with ``x_j = f(x_{j-1}, u_{j-1}) + d`` in ``state_sets[j-1]``
    and ``Proj(x_r, u_r) = zv`` (the coarser stage's reused node). Linear: one LP (HiGHS)
    minimising the largest residual; nonlinear: least squares (IPOPT) with the sets as constraints.
    Returns ``(U (nu, r), u_r, residual)``.
    """
    r, nu = len(state_sets), model.nu
    Hu, hu = input_set.finite_rows()
    if _linear_pair(model, P):
        A, B, c = model.A, model.B, model.c  # type: ignore[attr-defined]
        Lp: LinearProjection = P  # type: ignore[assignment]
        nq = nu * (r + 1)
        # x_j = Phi_j x + Gam_j q + k_j (q = (u_0 .. u_{r-1}, u_r))
        xa, Ga = np.asarray(x, float), np.zeros((model.nx, nq))
        blocks_ub, rhs_ub = [], []
        for j in range(r):
            sel = np.zeros((nu, nq))
            sel[:, j * nu:(j + 1) * nu] = np.eye(nu)
            xa, Ga = A @ xa + c + d, A @ Ga + B @ sel
            Hx, hx = state_sets[j].finite_rows()
            blocks_ub.append(np.hstack([Hx @ Ga, -np.ones((Hx.shape[0], 1))]))
            rhs_ub.append(hx - Hx @ xa)
        Px = np.vstack([Lp.Pzx, Lp.Pvx])
        Pu = np.vstack([Lp.Pzu, Lp.Pvu])
        last = np.zeros((nu, nq))
        last[:, r * nu:] = np.eye(nu)
        E = Px @ Ga + Pu @ last
        e = zv - Lp.offset - Px @ xa
        one = np.ones((E.shape[0], 1))
        blocks_ub += [np.hstack([E, -one]), np.hstack([-E, -one])]
        rhs_ub += [e, -e]
        for j in range(r + 1):
            sel = np.zeros((Hu.shape[0], nq + 1))
            sel[:, j * nu:(j + 1) * nu] = Hu
            blocks_ub.append(sel)
            rhs_ub.append(hu)
        A_ub, b_ub = np.vstack(blocks_ub), np.concatenate(rhs_ub)
        res = solve_lp(np.r_[np.zeros(nq), 1.0], A_ub=A_ub, b_ub=b_ub,
                      bounds=[(None, None)] * nq + [(0, None)])
        if not res.success:
            return np.tile(u_ref.reshape(-1, 1), (1, r)), u_ref.copy(), float("inf")
        q, s_min = np.asarray(res.x[:nq], float), float(max(res.x[-1], 0.0))
        # among the inputs with that residual, the nearest (1-norm) to u_ref held r + 1 times
        # (for a coarse model that holds its input: the coarse input applied r times)
        ref = np.tile(u_ref, r + 1)
        eye = np.eye(nq)
        A2 = np.block([[A_ub, np.zeros((A_ub.shape[0], nq))],
                       [eye, np.zeros((nq, 1)), -eye], [-eye, np.zeros((nq, 1)), -eye]])
        b2 = np.concatenate([b_ub, ref, -ref])
        res2 = solve_lp(np.r_[np.zeros(nq + 1), np.ones(nq)], A_ub=A2, b_ub=b2,
                       bounds=[(None, None)] * nq + [(0, s_min + 1e-9)] + [(0, None)] * nq)
        if res2.success:
            q = np.asarray(res2.x[:nq], float)
        return q[:r * nu].reshape(r, nu).T, q[r * nu:], s_min
    rows = [S.finite_rows() for S in state_sets]
    zvt = np.asarray(zv, float).reshape(-1)

    def build() -> tuple[ca.Function, ...]:
        q = ca.SX.sym("q", nu * (r + 1))
        xp, dp, zvp = ca.SX.sym("x", model.nx), ca.SX.sym("d", model.nx), ca.SX.sym("zv", zvt.size)
        Hup, hup = _rows_param("Hu", *Hu.shape), _rows_param("hu", Hu.shape[0], 1)
        pars = [xp, dp, zvp, ca.vec(Hup), hup]
        xs = xp
        g = []
        for j in range(r):
            xs = model.f(xs, q[j * nu:(j + 1) * nu]) + dp
            Hxp = _rows_param(f"Hx{j}", *rows[j][0].shape)
            hxp = _rows_param(f"hx{j}", rows[j][0].shape[0], 1)
            pars += [ca.vec(Hxp), hxp]
            g.append(ca.mtimes(Hxp, xs) - hxp)
        zz, vv = P(xs, q[r * nu:])
        resid = ca.vertcat(zz, vv) - zvp
        g += [ca.mtimes(Hup, q[j * nu:(j + 1) * nu]) - hup for j in range(r + 1)]
        p = ca.vertcat(*pars)
        solver = ca.nlpsol("refine", "ipopt",
                           {"x": q, "p": p, "f": ca.sumsqr(resid), "g": ca.vertcat(*g)},
                           _IPOPT_QUIET)
        return solver, ca.Function("r", [q, p], [resid]), ca.Function("g", [q, p], [ca.vertcat(*g)])

    key = ("refine", r, Hu.shape, zvt.size, *(H.shape for H, _ in rows))
    solver, resid_f, g_f = _cached_nlp(key, (model, P), build)
    par = np.concatenate([np.asarray(x, float).reshape(-1), np.asarray(d, float).reshape(-1), zvt,
                          Hu.ravel(order="F"), hu]
                         + [a for H, h in rows for a in (H.ravel(order="F"), h)])
    sol = solver(x0=np.tile(u_ref, r + 1), p=par, lbg=-np.inf, ubg=0)
    qv = np.asarray(sol["x"], float).reshape(-1)
    rv = np.asarray(resid_f(qv, par), float).reshape(-1)
    gv = np.asarray(g_f(qv, par), float).reshape(-1)
    res_v = max(float(np.max(np.abs(rv), initial=0.0)), float(np.max(gv, initial=0.0)))
    return qv[:r * nu].reshape(r, nu).T, qv[r * nu:], res_v


def _reuse_whole(X: np.ndarray, U: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Case (a) of the multi-rate table (docs/proof.md, "Multi-rate chains"): the segment's start
    stays, so every node and input is reused as it is.

    Parameters
    ----------
    X, U : numpy.ndarray
        The segment's states ``(nx, N + 1)`` and inputs ``(nu, N + 1)`` at ``t``.
    """
    return X.copy(), U.copy()


def _drop_first_node(X: np.ndarray, U: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Case (b) of the multi-rate table: the start moves while the coarser, aligned stage after it
    stays, so node 0 is dropped and the switch input kept.

    Parameters
    ----------
    X, U : numpy.ndarray
        The segment's states and inputs at ``t``.
    """
    return X[:, 1:].copy(), U[:, 1:].copy()


def _terminal_step(s: Segment, X: np.ndarray, U: np.ndarray, t_end: float, tol: float,
                   failures: list[str]) -> tuple[np.ndarray, np.ndarray]:
    """The terminal step of the proof (docs/proof.md step 4, the failure text's "step 3";
    multi-rate case (e)): the last segment reuses ``v(1 .. N)`` and closes with an input that
    keeps the new last state in the terminal set ((4f)).

    Parameters
    ----------
    s : Segment
        The last segment of the chain.
    X, U : numpy.ndarray
        Its states and inputs at ``t``.
    t_end : float
        Absolute time of its new last node in the next OCP.
    tol : float
        Residual below which the step counts as exact.
    failures : list of str
        Where a step that does not go through is recorded.
    """
    N = s.steps
    d = held_disturbance(s)
    target = s.state_set.at(t_end)
    if s.terminal_set is not None:
        target = target.intersect(s.terminal_set)
    # inside the stage's input norm bounds too (their inscribed boxes: a polytope)
    v_new, res = find_input(s.model, X[:, N], inner_input_set(s), target, s.cost.u_ref, offset=d)
    if s.terminal_norms:  # terminal balls: an input keeping the successor inside them
        v_new, res = _close_in_balls(s, X[:, N], v_new, res, target, d, tol)
    if res > tol:
        failures.append(
            f"step 3 (terminal set, (4f)) of stage {s.stage + 1} ('{s.label}'): no input in "
            f"the input set keeps z(N)={np.round(X[:, N], 6).tolist()} in the terminal set "
            f"at the next time; smallest violation {res:.3g}"
        )
    Xn = np.column_stack([X[:, 1:], s.model.f(X[:, N], v_new) + d])
    Un = np.column_stack([U[:, 1:], v_new]) if N > 0 else v_new.reshape(-1, 1)
    return Xn, Un


def _refined_switch_step(s: Segment, child: Segment, X: np.ndarray, U: np.ndarray,
                         zc: np.ndarray, vc: np.ndarray, r: int, t_sw: float, tol: float,
                         failures: list[str]) -> tuple[np.ndarray, np.ndarray]:
    """Case (d) of the multi-rate table (aligned multi-rate): nodes ``1 .. N`` are reused and the
    coarser child's first step is refined into ``r`` fine steps from the switch state ``x(N)``
    (:func:`_refine`, the r-step consistency condition).

    Parameters
    ----------
    s, child : Segment
        The finer segment and the coarser one after it.
    X, U : numpy.ndarray
        The finer segment's states and inputs at ``t``.
    zc, vc : numpy.ndarray
        The child's new first node (its reused node 1).
    r : int
        Ratio of the sampling times.
    t_sw : float
        Absolute time of the switch state in the next OCP.
    tol : float
        Residual below which the step counts as exact.
    failures : list of str
        Where a step that does not go through is recorded.
    """
    N = s.steps
    d = held_disturbance(s)
    sets = [s.state_set.at(t_sw + s.dt * j) for j in range(1, r + 1)]
    Uf, u_sw, res = _refine(s.model, child.projection, X[:, N],  # type: ignore[arg-type]
                            np.concatenate([zc, vc]), s.input_set, sets, U[:, N], d)
    if res > tol:
        failures.append(
            f"step 2 (the first coarse step refined into r = {r} fine steps, aligned "
            f"multi-rate) between stage {s.stage + 1} ('{s.label}') and stage "
            f"{child.stage + 1} ('{child.label}'): from the switch state x(N)="
            f"{np.round(X[:, N], 6).tolist()} no admissible inputs reach, through "
            f"{r} steps inside the state sets, a state that projects onto the reused "
            f"coarse node (z(1), v(1)) = ({np.round(zc, 6).tolist()}, "
            f"{np.round(vc, 6).tolist()}); residual {res:.3g} (the r-step consistency "
            f"condition)"
        )
    Xf = np.zeros((s.model.nx, r))
    xj = X[:, N]
    for j in range(r):
        xj = s.model.f(xj, Uf[:, j]) + d
        Xf[:, j] = np.asarray(xj, float).reshape(-1)
    return np.column_stack([X[:, 1:], Xf]), np.column_stack([U[:, 1:N], Uf, u_sw])


def _exact_switch_input(s: Segment, child: Segment, xN1: np.ndarray, zc: np.ndarray,
                        vc: np.ndarray, Xc: np.ndarray, Uc: np.ndarray, t_after: float,
                        tol: float, failures: list[str]
                        ) -> tuple[np.ndarray, np.ndarray, float]:
    """Step 2b with ``exact_shift``: the new switch input projects onto the child's new first node
    and, through the finer model, its auxiliary input onto the child's new node 1 (the next OCP's
    exact-shift rows; one joint LP, or least squares for nonlinear pairs).

    Returns ``(u_sw, aux, residual)``; a residual above ``tol`` is recorded here and returned as
    0, so the plain lift's failure is not reported as well.

    Parameters
    ----------
    s, child : Segment
        The finer segment and the one after it (with ``exact_shift``).
    xN1 : numpy.ndarray
        The fixed switch state ``x(N + 1)`` (step 2a).
    zc, vc : numpy.ndarray
        The child's new first node.
    Xc, Uc : numpy.ndarray
        The child's new states and inputs (their node 1 is the target of the auxiliary input).
    t_after : float
        Absolute time of the state after the switch in the next OCP (its state set bounds
        ``f(x(N + 1), u_sw)``).
    tol : float
        Residual below which the step counts as exact.
    failures : list of str
        Where a step that does not go through is recorded.
    """
    d = held_disturbance(s)
    if _linear_pair(s.model, child.projection):
        u_sw, aux, res = _lift_exact(s.model, child.projection,  # type: ignore[arg-type]
                                     xN1, zc, vc, Xc[:, 1], Uc[:, 1], s.input_set,
                                     s.state_set.at(t_after), d)
    else:
        u_sw, aux, res = _lift_exact_nlp(s.model, child.projection,  # type: ignore[arg-type]
                                         xN1, zc, vc, Xc[:, 1], Uc[:, 1], s.input_set, d)
    if res > tol:
        failures.append(
            f"step 2 (new detailed piece at the switch, exact shift) between stage "
            f"{s.stage + 1} ('{s.label}') and stage {child.stage + 1} "
            f"('{child.label}'): no admissible switch input u at x(N+1)="
            f"{np.round(xN1, 6).tolist()} projects onto (z(1), v(1)) = ({np.round(zc, 6).tolist()}, "
            f"{np.round(vc, 6).tolist()}) while f(x(N+1), u) projects onto the next "
            f"coarse node ({np.round(Xc[:, 1], 6).tolist()}, "
            f"{np.round(Uc[:, 1], 6).tolist()}); residual {res:.3g} (Assumption 2.5)"
        )
        res = 0.0  # reported; do not report the plain lift below as well
    return u_sw, aux, res


def _switch_step(s: Segment, child: Segment, X: np.ndarray, U: np.ndarray, zc: np.ndarray,
                 vc: np.ndarray, new_child: tuple[np.ndarray, np.ndarray], t_after: float,
                 tol: float, failures: list[str]
                 ) -> tuple[np.ndarray, np.ndarray, np.ndarray | None]:
    """Steps 1 and 2 of the proof at a switch (multi-rate case (c)): shift the detailed part by
    reusing ``u(1 .. N)`` (step 1, which fixes the switch state ``x(N + 1)``, step 2a), then
    project/lift at the switch: a new switch input with ``Proj(x(N + 1), u) = (z(1), v(1))`` of
    the child (step 2b; :func:`lift_input`, or :func:`_exact_switch_input` with ``exact_shift``).

    Returns the new ``(X, U)`` and the child's auxiliary input (None without ``exact_shift``).

    Parameters
    ----------
    s, child : Segment
        The segment and the one after it.
    X, U : numpy.ndarray
        The segment's states and inputs at ``t``.
    zc, vc : numpy.ndarray
        The child's new first node.
    new_child : tuple of numpy.ndarray
        The child's new states and inputs.
    t_after : float
        Absolute time of the state after the switch in the next OCP.
    tol : float
        Residual below which the step counts as exact.
    failures : list of str
        Where a step that does not go through is recorded.
    """
    N = s.steps
    xN1 = s.model.f(X[:, N], U[:, N]) + held_disturbance(s)  # step 1: reuse u(1..N)
    aux = None
    if child.projection is None:  # 'continue' link: a tree inside a later stage
        u_sw, res = U[:, N].copy(), 0.0
        failures.append(f"segment '{child.label}' branches inside a later stage: its "
                        f"switch input is reused without a check")
    elif child.exact_shift and child.steps >= 2:
        u_sw, aux, res = _exact_switch_input(s, child, xN1, zc, vc, *new_child, t_after, tol,
                                             failures)
    else:
        u_sw, res = lift_input(child.projection, xN1, zc, vc, s.input_set)
    if res > tol:
        zp, vp = child.projection(xN1, u_sw)  # type: ignore[misc]
        failures.append(
            f"step 2 (new detailed piece at the switch) between stage {s.stage + 1} "
            f"('{s.label}') and stage {child.stage + 1} ('{child.label}'): reusing "
            f"u(N)={np.round(U[:, N], 6).tolist()} gives x(N+1)="
            f"{np.round(xN1, 6).tolist()}, and no admissible input makes Proj(x(N+1), u) "
            f"equal (z(1), v(1)) = ({np.round(zc, 6).tolist()}, {np.round(vc, 6).tolist()}); "
            f"closest Proj = ({np.round(zp, 6).tolist()}, {np.round(vp, 6).tolist()}), "
            f"residual {res:.3g}. The transition option exact_shift = true makes this step exact."
        )
    return np.column_stack([X[:, 1:], xN1]), np.column_stack([U[:, 1:], u_sw]), aux


def _shift_path(tr: Transcription, trajs: list[tuple[np.ndarray, np.ndarray]], path: list[int],
                t1: float, tol: float, failures: list[str], *,
                tr_next: Transcription | None = None, moves: list[int] | None = None,
                aux_old: list[np.ndarray | None] | None = None
                ) -> tuple[dict[int, tuple[np.ndarray, np.ndarray]], dict[int, np.ndarray]]:
    """Steps 1-3 of the proof along a chain of segments ``path`` (each linked to the previous),
    from the last segment back to the first: each segment is one case of the multi-rate table
    (docs/proof.md), built by :func:`_reuse_whole` (a), :func:`_drop_first_node` (b),
    :func:`_switch_step` (c), :func:`_refined_switch_step` (d) or :func:`_terminal_step` (e).

    ``moves[i]`` (:func:`mgmpc.multirate.stage_moves`; default 1 everywhere) says whether segment
    ``i``'s start moves by one of its steps (1) or stays (0) from the OCP at ``t`` (``tr``) to the
    one at ``t1`` (``tr_next``, default ``tr``).

    Returns the new ``(X, U)`` per segment of the path and the exact-shift auxiliary inputs;
    appends to ``failures`` every step that does not go through.
    """
    segs = tr.graph.segments
    segs1 = (tr if tr_next is None else tr_next).graph.segments
    new: dict[int, tuple[np.ndarray, np.ndarray]] = {}
    aux: dict[int, np.ndarray] = {}

    def keep_aux(j: int) -> None:  # a stage that stays keeps its auxiliary input
        if aux_old is not None and aux_old[j] is not None:
            aux[j] = aux_old[j]  # type: ignore[assignment]

    for pos in range(len(path) - 1, -1, -1):
        i = path[pos]
        s: Segment = segs[i]
        X, U = trajs[i]
        n1 = segs1[i]
        if moves is not None and moves[i] == 0:
            new[i] = _reuse_whole(X, U)
            if pos + 1 < len(path):
                keep_aux(path[pos + 1])
            continue
        if pos == len(path) - 1:
            new[i] = _terminal_step(s, X, U, t1 + n1.t_offset + s.dt * n1.steps, tol, failures)
            continue
        child_i = path[pos + 1]
        child = segs[child_i]
        if moves is not None and moves[child_i] == 0:
            new[i] = _drop_first_node(X, U)
            keep_aux(child_i)
            continue
        r = int(round(child.dt / s.dt))
        zc, vc = new[child_i][0][:, 0], new[child_i][1][:, 0]
        if moves is not None and r > 1 and child.projection is not None:
            new[i] = _refined_switch_step(s, child, X, U, zc, vc, r,
                                          t1 + n1.t_offset + s.dt * (n1.steps - r), tol, failures)
            continue
        Xn, Un, a = _switch_step(s, child, X, U, zc, vc, new[child_i],
                                 t1 + n1.t_offset + s.dt * (n1.steps + 1), tol, failures)
        if a is not None:
            aux[child_i] = a
        new[i] = (Xn, Un)
    return new, aux


def _chain_below(tr: Transcription, i: int) -> list[int]:
    """Segment ``i`` and the chain of later-stage segments below it (first child each time)."""
    path = [i]
    while kids := tr.graph.children(path[-1]):
        path.append(kids[0])
    return path


def _branch(seg: Segment) -> tuple[int, ...]:
    """The branch of a scenario-tree segment (``()`` outside a tree)."""
    return () if seg.tree is None else seg.tree.branch


def _tree_supported(tr: Transcription) -> str | None:
    """None when the candidate for trees applies, else why not."""
    g = tr.graph
    segs = g.segments
    root = segs[0]
    if root.tree is None:
        return "the tree does not start at the first stage"
    for i, s in enumerate(segs):
        if s.stage == root.stage:
            if s.tree is None:
                return f"segment '{s.label}' of the tree stage is not a scenario-tree node"
            if not g.children(i) and tr.layouts[i].U.shape[1] == 0:
                return (f"the tree's leaf '{s.label}' has no input (robust_horizon equals the "
                        f"stage's steps and nothing follows it)")
        elif len(g.children(i)) > 1:
            return f"segment '{s.label}' of a later stage branches (a second tree)"
    return None


def _mix(parts: list[tuple[float, np.ndarray]]) -> np.ndarray:
    """``sum_k lam_k A_k``."""
    out = np.zeros_like(parts[0][1], dtype=float)
    for lam, a in parts:
        out = out + lam * a
    return out


def realised_combination(model: Model, realisations: np.ndarray, d: np.ndarray
                         ) -> tuple[np.ndarray, float]:
    """Weights ``lam`` (``lam >= 0``, sum 1) with ``sum_j lam_j d_j`` closest to ``d``, and the
    distance (inf-norm).

    For a linear model, any convex combination (one LP, HiGHS): the affine dynamics carry the
    combination of the branches' subtrees over exactly. For a nonlinear model only a single
    realisation can be reused: the nearest one.

    Parameters
    ----------
    model : Model
        The tree stage's model.
    realisations : numpy.ndarray, shape (r, nx)
        The realisations ``d_j``.
    d : numpy.ndarray
        The realised disturbance ``x(1) - f(x(0), u(0))``.
    """
    Dm = np.asarray(realisations, float)
    r = Dm.shape[0]
    gaps = np.max(np.abs(Dm - d), axis=1)
    j = int(np.argmin(gaps))
    lam = np.zeros(r)
    lam[j] = 1.0
    if not model.is_linear or r == 1 or gaps[j] == 0.0:
        return lam, float(gaps[j])
    # variables (lam, s): min s  s.t. |D^T lam - d| <= s, sum lam = 1, lam >= 0
    nx = Dm.shape[1]
    one = np.ones((nx, 1))
    A_ub = np.block([[Dm.T, -one], [-Dm.T, -one]])
    b_ub = np.concatenate([d, -d])
    res = solve_lp(np.r_[np.zeros(r), 1.0], A_ub=A_ub, b_ub=b_ub,
                  A_eq=np.r_[np.ones(r), 0.0].reshape(1, -1), b_eq=[1.0],
                  bounds=[(0, None)] * (r + 1))
    if not res.success or res.x[-1] >= gaps[j]:
        return lam, float(gaps[j])
    lam = np.clip(np.asarray(res.x[:r], float), 0.0, None)
    return lam / lam.sum(), float(np.max(np.abs(Dm.T @ (lam / lam.sum()) - d)))


_JACOBIANS: dict[int, tuple[Transcription, Callable[[np.ndarray, np.ndarray], Any] | None]] = {}


def _jacobian(tr: Transcription) -> Callable[[np.ndarray, np.ndarray], Any] | None:
    """``(w, x0) -> dg/dw`` (scipy CSC, structural zeros kept) when the constraints are affine in
    ``w``, else None (once per transcription). A Jacobian that depends on neither ``w`` nor the
    parameter is evaluated once and the same matrix returned (read it, never change it)."""
    hit = _JACOBIANS.get(id(tr))
    if hit is not None and hit[0] is tr:
        return hit[1]
    from scipy import sparse  # local: only the tree fallback needs it

    fun: Callable[[np.ndarray, np.ndarray], Any] | None = None
    if ca.is_linear(tr.g, tr.w):
        J = ca.jacobian(tr.g, tr.w)
        f = ca.Function("mgmpc_jac_g", [tr.w, tr.p], [J])
        if ca.depends_on(J, tr.w) or ca.depends_on(J, tr.p):
            def fun(w: np.ndarray, x0: np.ndarray) -> Any:
                return sparse.csc_matrix(f(w, x0).sparse())
        else:
            const = sparse.csc_matrix(f(np.zeros(tr.nw), np.zeros(tr.nx0)).sparse())

            def fun(w: np.ndarray, x0: np.ndarray) -> Any:
                return const
    _JACOBIANS.clear()  # one transcription at a time is enough (the controller's)
    _JACOBIANS[id(tr)] = (tr, fun)
    return fun


def _repair_rows(J: Any, columns: np.ndarray, lo: np.ndarray, hi: np.ndarray
                 ) -> tuple[np.ndarray, Any, Any, np.ndarray, np.ndarray]:
    """The rows of :func:`repair`'s LPs, assembled from the stored entries of ``J``.

    Returns ``rows`` (those with a nonzero entry in ``columns``), ``Gr`` (``J[rows][:, columns]``
    as CSR), ``A`` (``[Gr[up]; -Gr[dn]]`` with ``up``/``dn`` the rows with a finite upper/lower
    bound) as CSC, and ``up``, ``dn``: the matrices scipy's slicing and stacking give (every
    stored entry, zeros included, in the same order), built directly from the coordinates.

    Parameters
    ----------
    J : scipy.sparse.csc_matrix
        The constraint Jacobian.
    columns : numpy.ndarray
        The columns that may change.
    lo, hi : numpy.ndarray
        The bounds of every constraint row.
    """
    from scipy import sparse

    starts, ends = J.indptr[columns], J.indptr[columns + 1]
    counts = ends - starts
    take = np.repeat(starts - np.cumsum(counts) + counts, counts) + np.arange(counts.sum())
    r_all = J.indices[take]
    v_all = J.data[take]
    c_all = np.repeat(np.arange(columns.size), counts)
    rows = np.unique(r_all[v_all != 0])
    pos = np.full(J.shape[0], -1)
    pos[rows] = np.arange(rows.size)
    keep = pos[r_all] >= 0
    p, c, v = pos[r_all[keep]], c_all[keep], v_all[keep]
    n, m = columns.size, rows.size
    order = np.lexsort((c, p))  # by row, then column: CSR
    Gr = sparse.csr_matrix((v[order], c[order], np.searchsorted(p[order], np.arange(m + 1))),
                           shape=(m, n))
    up, dn = np.isfinite(hi[rows]), np.isfinite(lo[rows])
    rank_up = np.cumsum(up) - 1
    rank_dn = np.sum(up) + np.cumsum(dn) - 1
    iu, idn = up[p], dn[p]
    ra = np.concatenate([rank_up[p[iu]], rank_dn[p[idn]]])
    ca_ = np.concatenate([c[iu], c[idn]])
    va = np.concatenate([v[iu], -v[idn]])
    order = np.lexsort((ra, ca_))  # by column, then row: CSC
    A = sparse.csc_matrix((va[order], ra[order], np.searchsorted(ca_[order], np.arange(n + 1))),
                          shape=(int(up.sum() + dn.sum()), n))
    return rows, Gr, A, up, dn


def repair(tr: Transcription, wc: np.ndarray, x0: np.ndarray, t: float, columns: np.ndarray
           ) -> tuple[np.ndarray, float]:
    """Change only ``wc[columns]`` so that the rows they enter hold at time ``t``.

    Affine constraints only (linear models and projections): one LP (HiGHS) minimising the
    largest violation ``s`` of those rows, then, if ``s`` is 0 up to 1e-9, one LP for the
    smallest change (1-norm) with those rows satisfied. Returns the repaired vector and the
    largest violation of those rows after the change (``inf``, and ``wc`` unchanged, when the
    constraints are not affine or the LP fails).

    Parameters
    ----------
    tr : Transcription
        The OCP.
    wc : numpy.ndarray
        The vector to repair (the other entries are kept).
    x0 : numpy.ndarray
        The measured state (the parameter of the OCP).
    t : float
        Absolute time of the OCP.
    columns : numpy.ndarray
        Indices of ``w`` that may change.
    """
    jac = _jacobian(tr)
    if jac is None:
        return wc, float("inf")
    from scipy import sparse  # local: only the tree fallback needs it

    lbg, ubg = tr.bounds(t)
    rows, Gr, A, up, dn = _repair_rows(jac(wc, x0), np.asarray(columns, int), lbg, ubg)
    g0 = tr.constraints(wc, x0)[rows]
    lo, hi = lbg[rows], ubg[rows]
    n, m = columns.size, A.shape[0]
    # G d - s <= hi - g0 (finite hi), -G d - s <= g0 - lo (finite lo)
    b = np.concatenate([hi[up] - g0[up], g0[dn] - lo[dn]])
    A1 = sparse.csc_matrix((np.r_[A.data, np.full(m, -1.0)], np.r_[A.indices, np.arange(m)],
                            np.r_[A.indptr, A.indptr[-1] + m]), shape=(m, n + 1))
    res = solve_lp(np.r_[np.zeros(n), 1.0], A_ub=A1, b_ub=b,
                  bounds=[(None, None)] * n + [(0, None)])
    if not res.success:
        return wc, float("inf")
    s = float(max(res.x[-1], 0.0))
    step = np.asarray(res.x[:n], float)
    if s <= 1e-9:
        # smallest change: variables (d, a) with |d| <= a, min sum a; column j of d holds A's
        # entries, then +1 (row m + j) and -1 (row m + n + j); column j of a: -1 and -1
        k = np.diff(A.indptr)
        j = np.arange(n)
        ind = np.empty(A.indices.size + 4 * n, A.indices.dtype)
        val = np.empty(ind.size)
        ptr = np.r_[0, np.cumsum(np.r_[k + 2, np.full(n, 2)])]
        at = ptr[:n, None] + np.arange(k.max(initial=0))[None, :]
        mask = np.arange(k.max(initial=0))[None, :] < k[:, None]
        ind[at[mask]], val[at[mask]] = A.indices, A.data
        ind[ptr[:n] + k], val[ptr[:n] + k] = m + j, 1.0
        ind[ptr[:n] + k + 1], val[ptr[:n] + k + 1] = m + n + j, -1.0
        ind[ptr[n:-1]], val[ptr[n:-1]] = m + j, -1.0
        ind[ptr[n:-1] + 1], val[ptr[n:-1] + 1] = m + n + j, -1.0
        A2 = sparse.csc_matrix((val, ind, ptr), shape=(m + 2 * n, 2 * n))
        b2 = np.concatenate([b, np.zeros(2 * n)])
        res2 = solve_lp(np.r_[np.zeros(n), np.ones(n)], A_ub=A2, b_ub=b2,
                       bounds=[(None, None)] * n + [(0, None)] * n)
        if res2.success:
            step = np.asarray(res2.x[:n], float)
    out = wc.copy()
    out[columns] += step
    viol = np.maximum(np.maximum(lo - (g0 + Gr @ step), (g0 + Gr @ step) - hi), 0.0)
    return out, float(viol.max(initial=0.0))


def _rows_of(tr: Transcription, segments: list[int]) -> np.ndarray:
    """Indices of the constraint rows owned by the given segments."""
    keep = set(segments)
    parts = [np.arange(b.start, b.start + b.size) for b in tr.blocks if b.segment in keep]
    return np.concatenate(parts).astype(int) if parts else np.zeros(0, int)


def _reroll(tr: Transcription, wc: np.ndarray, paths: list[list[int]]) -> np.ndarray:
    """Recompute the states of each chain in ``paths`` from its parent with the inputs in ``wc``
    (links and dynamics with their disturbances; exact-shift auxiliary inputs are kept)."""
    segs = tr.graph.segments
    trajs = [(X.copy(), U.copy()) for X, U in tr.unpack(wc)]
    for path in paths:
        for i in path:
            s = segs[i]
            X, U = trajs[i]
            Xp, Up = trajs[s.parent]  # type: ignore[index]
            if s.link == "project":
                z, v = s.projection(Xp[:, -1], Up[:, -1])  # type: ignore[misc]
                X[:, 0] = np.asarray(z, float).reshape(-1)
                U[:, 0] = np.asarray(v, float).reshape(-1)
            else:
                X[:, 0] = segs[s.parent].model.f(Xp[:, -1], Up[:, -1]) + held_disturbance(s)  # type: ignore[index]
            d = held_disturbance(s)
            for k in range(s.steps):
                X[:, k + 1] = s.model.f(X[:, k], U[:, k]) + d
    return tr.pack(trajs, [wc[L.W] if L.W is not None else None for L in tr.layouts])


def _segment_columns(tr: Transcription, path: list[int]) -> np.ndarray:
    cols = []
    for i in path:
        L = tr.layouts[i]
        cols += [L.X.ravel(), L.U.ravel()] + ([] if L.W is None else [L.W.ravel()])
    return np.concatenate(cols).astype(int)


def _realised_weights(m: Model, Dm: np.ndarray, X0: np.ndarray, U0: np.ndarray,
                      x_meas: np.ndarray | None, tol: float, failures: list[str]
                      ) -> tuple[np.ndarray, list[int]]:
    """Step 1 of the tree variant (docs/proof.md, "Scenario trees"): the realised disturbance
    ``x_meas - f(x(0), u(0))`` as a convex combination ``lam`` of the realisations (linear
    models; the nearest one otherwise). Returns ``lam`` and the realisations it uses.

    Parameters
    ----------
    m : Model
        The tree stage's model.
    Dm : numpy.ndarray, shape (r, nx)
        The realisations.
    X0, U0 : numpy.ndarray
        The root's state and input at ``t``.
    x_meas : numpy.ndarray or None
        The measured state at ``t + dt`` (None: the nominal successor).
    tol : float
        Distance below which the realised disturbance counts as covered.
    failures : list of str
        Where a step that does not go through is recorded.
    """
    x_nom = m.f(X0[:, 0], U0[:, 0])
    d_real = np.zeros(m.nx) if x_meas is None else np.asarray(x_meas, float) - x_nom
    lam, gap = realised_combination(m, Dm, d_real)
    active = [j for j in range(Dm.shape[0]) if lam[j] > 1e-12]
    how = ("is no convex combination of the realisations" if m.is_linear else
           "is none of the realisations (for a nonlinear model only one realisation's subtree "
           "carries over)")
    if gap > tol:
        failures.append(
            f"scenario tree: the realised disturbance x(1) - f(x(0), u(0)) = "
            f"{np.round(d_real, 6).tolist()} {how} {np.round(Dm, 6).tolist()} (distance "
            f"{gap:.3g}); the candidate's root state is the closest one, not the measured state, "
            f"so no subtree of the solution covers it"
        )
    return lam, active


def _mixed_levels(by_branch: dict[tuple[int, ...], int], R: int, lam: np.ndarray,
                  active: list[int], trajs: list[tuple[np.ndarray, np.ndarray]]
                  ) -> dict[int, tuple[np.ndarray, np.ndarray]]:
    """Step 2 of the tree variant: levels ``0 .. R-1`` of the new tree are the ``lam``-combination
    of the old subtrees below the level-1 nodes (exact for affine dynamics and convex sets).

    Parameters
    ----------
    by_branch : dict
        The tree stage's segment per branch.
    R : int
        The robust horizon.
    lam : numpy.ndarray
        The weights of the realisations (:func:`_realised_weights`).
    active : list of int
        The realisations with a positive weight.
    trajs : list of tuple of numpy.ndarray
        Every segment's states and inputs at ``t``.
    """
    new: dict[int, tuple[np.ndarray, np.ndarray]] = {}
    for b, i in by_branch.items():
        if len(b) < R:  # steps-0 node: one state, one input
            src = [(float(lam[j]), trajs[by_branch[(j, *b)]]) for j in active]
            new[i] = (_mix([(la, X[:, :1]) for la, (X, _) in src]),
                      _mix([(la, U[:, :1]) for la, (_, U) in src]))
    return new


def _mixed_leaves(tr: Transcription, trajs: list[tuple[np.ndarray, np.ndarray]],
                  by_branch: dict[tuple[int, ...], int], R: int, lam: np.ndarray,
                  active: list[int], t1: float, tol: float, new: dict[int, tuple[np.ndarray, np.ndarray]],
                  aux: list[np.ndarray | None], failures: list[str]) -> dict[int, list[int]]:
    """Step 3 of the tree variant: each new leaf and the later stages below it are the
    ``lam``-combination of the old leaves' chains shifted by steps 1-3 of the proof
    (:func:`_shift_path`); fills ``new`` and ``aux`` and returns the *re-branched* leaves (the
    new tree branches where the old one held its realisation) per level-(R-1) node.

    Parameters
    ----------
    tr : Transcription
        The OCP at ``t``.
    trajs : list of tuple of numpy.ndarray
        Every segment's states and inputs at ``t``.
    by_branch : dict
        The tree stage's segment per branch.
    R : int
        The robust horizon.
    lam : numpy.ndarray
        The weights of the realisations.
    active : list of int
        The realisations with a positive weight.
    t1 : float
        Absolute time of the next OCP.
    tol : float
        Residual below which a step counts as exact.
    new : dict
        The new ``(X, U)`` per segment (filled here).
    aux : list
        The new auxiliary inputs per segment (filled here).
    failures : list of str
        Where a step that does not go through is recorded (the exact leaves' own).
    """
    segs = tr.graph.segments
    shifted: dict[int, tuple[list[int], dict[int, tuple[np.ndarray, np.ndarray]],
                             dict[int, np.ndarray], list[str]]] = {}
    for b, i in by_branch.items():
        if len(b) == R and b[0] in active:
            path = _chain_below(tr, i)
            local: list[str] = []
            nd, ax = _shift_path(tr, trajs, path, t1, tol, local)
            shifted[i] = (path, nd, ax, local)
    rebranched: dict[int, list[int]] = {}  # new level-(R-1) node -> its re-branched leaves
    for b, i in by_branch.items():
        if len(b) != R:
            continue
        path = _chain_below(tr, i)
        olds = [by_branch[(j, *b[:-1])] for j in active]
        for k, seg_i in enumerate(path):
            parts = [(float(lam[j]), shifted[o][1][shifted[o][0][k]])
                     for j, o in zip(active, olds, strict=True)]
            new[seg_i] = (_mix([(la, XU[0]) for la, XU in parts]),
                          _mix([(la, XU[1]) for la, XU in parts]))
            axs = [(float(lam[j]), shifted[o][2].get(shifted[o][0][k]))
                   for j, o in zip(active, olds, strict=True)]
            if all(a is not None for _, a in axs):
                aux[seg_i] = _mix([(la, a) for la, a in axs if a is not None])
        held = {_branch(segs[o])[-1] for o in olds}
        if held == {b[-1]}:
            for o in olds:
                failures.extend(shifted[o][3])
        else:
            rebranched.setdefault(by_branch[b[:-1]], []).append(i)
    return rebranched


def _repair_rebranched(tr: Transcription, wc: np.ndarray, x0: np.ndarray, t1: float, tol: float,
                       rebranched: dict[int, list[int]], failures: list[str]) -> np.ndarray:
    """The repair of the tree variant: each re-branched leaf and the stages below it re-rolled
    with the reused inputs (:func:`_reroll`), then (affine constraints) repaired by
    :func:`repair` on those leaves alone, keeping everything the proof's construction reused;
    if that is not enough, also the node's input and all its subtrees.

    Parameters
    ----------
    tr : Transcription
        The OCP (the tree's).
    wc : numpy.ndarray
        The candidate vector so far.
    x0 : numpy.ndarray
        The state the next OCP starts from.
    t1 : float
        Absolute time of the next OCP.
    tol : float
        Violation below which a repaired leaf counts as feasible.
    rebranched : dict
        The re-branched leaves per level-(R-1) node (:func:`_mixed_leaves`).
    failures : list of str
        Where a leaf that cannot be repaired is recorded.
    """
    g = tr.graph
    segs = g.segments
    for node, leaves in rebranched.items():
        wc = _reroll(tr, wc, [_chain_below(tr, leaf) for leaf in leaves])
        rows = _rows_of(tr, [k for leaf in leaves for k in _chain_below(tr, leaf)])
        viol = float(tr.violation(wc, x0, t1)[rows].max(initial=0.0))
        wc_try = wc
        if viol > tol:
            viols = []
            for leaf in leaves:
                wc_try, v = repair(tr, wc_try, x0, t1, _segment_columns(tr, _chain_below(tr, leaf)))
                viols.append(v)
            viol = max(viols)
        if viol > tol and np.isfinite(viol):
            cols = np.concatenate([tr.layouts[node].U.ravel()]
                                  + [_segment_columns(tr, _chain_below(tr, c))
                                     for c in g.children(node)])
            wc_try, viol = repair(tr, wc, x0, t1, cols)
        wc = wc_try
        if viol > tol:
            names = ", ".join(f"'{segs[leaf].label}'" for leaf in leaves)
            if not np.isfinite(viol):
                viol = float(tr.violation(wc, x0, t1)[rows].max(initial=0.0))
                worst = rows[int(np.argmax(tr.violation(wc, x0, t1)[rows]))]
                why = (f"re-rolled with the reused inputs they violate their rows by {viol:.3g} "
                       f"({tr.label(int(worst), t1)}), and the constraints are not affine "
                       f"(nonlinear model or projection), so there is no repair LP")
            else:
                why = (
                       f"no change of those leaves, of the input of the node '{segs[node].label}' "
                       f"they hang from and of the stages below satisfies their rows; smallest "
                       f"violation {viol:.3g}")
            failures.append(
                f"scenario tree, re-branched leaves {names}: the new tree branches at its last "
                f"level where the old one held a single realisation, so the reused subtree is not "
                f"robust there; {why}"
            )
    return wc


def _tree_candidate(tr: Transcription, trajs: list[tuple[np.ndarray, np.ndarray]], t1: float,
                    tol: float, x_meas: np.ndarray | None, failures: list[str]
                    ) -> tuple[list[tuple[np.ndarray, np.ndarray]], list[np.ndarray | None]]:
    """The candidate for a scenario tree on the first stage (see docs/proof.md, "Scenario trees").

    1. the realised disturbance as a convex combination of the realisations
       (:func:`_realised_weights`);
    2. levels ``0 .. R-1`` of the new tree: the combination of the old subtrees
       (:func:`_mixed_levels`);
    3. each new leaf and the later stages below it: the combination of the old leaves' chains
       shifted by steps 1-3 of the proof (:func:`_mixed_leaves`), exact where the new leaf holds
       the realisation its old leaf held; a *re-branched* leaf is repaired
       (:func:`_repair_rebranched`).
    """
    segs = tr.graph.segments
    root = segs[0]
    assert root.tree is not None  # _tree_supported checked it
    R = root.tree.robust_horizon
    by_branch = {s.tree.branch: i for i, s in enumerate(segs)
                 if s.stage == root.stage and s.tree is not None}
    X0, U0 = trajs[0]
    lam, active = _realised_weights(root.model, np.asarray(root.tree.realisations, float), X0, U0,
                                    x_meas, tol, failures)
    new = _mixed_levels(by_branch, R, lam, active, trajs)
    aux: list[np.ndarray | None] = [None] * len(segs)
    rebranched = _mixed_leaves(tr, trajs, by_branch, R, lam, active, t1, tol, new, aux, failures)
    full = [new.get(i, trajs[i]) for i in range(len(segs))]
    wc = tr.pack(full, aux)
    x0 = full[0][0][:, 0] if x_meas is None else np.asarray(x_meas, float)
    wc = _repair_rebranched(tr, wc, x0, t1, tol, rebranched, failures)
    return tr.unpack(wc), [wc[L.W] if L.W is not None else None for L in tr.layouts]


def _measured_state(m0: Model, x_meas: np.ndarray | None) -> np.ndarray | None:
    """The measured state at ``t + dt`` as a finite vector of the first model's length.

    Parameters
    ----------
    m0 : Model
        The first stage's model.
    x_meas : numpy.ndarray or None
        What the caller passed (None: a nominal plant).
    """
    if x_meas is None:
        return None
    x_meas = as_vector(x_meas, m0.nx, f"shifted_candidate: x_meas (the measured state "
                                      f"{list(m0.states)} at t + dt)")
    if not np.all(np.isfinite(x_meas)):
        raise ConfigError(
            f"shifted_candidate: x_meas must be finite, found {x_meas.tolist()}; pass the "
            f"measured state {list(m0.states)} at t + dt, or None for a nominal plant."
        )
    return x_meas


def _chain_candidate(tr: Transcription, nxt: Transcription, w: np.ndarray,
                     trajs: list[tuple[np.ndarray, np.ndarray]], t1: float, tol: float,
                     moves: list[int] | None, why_not: str | None, failures: list[str]
                     ) -> tuple[list[tuple[np.ndarray, np.ndarray]], list[np.ndarray | None]]:
    """The chain variant: steps 1-3 of the proof along the first path of the graph
    (:func:`_shift_path`), with the multi-rate moves of an aligned chain; a branching graph the
    tree variant does not cover keeps its other branches as they are (recorded as a failure).

    Parameters
    ----------
    tr, nxt : Transcription
        The OCPs at ``t`` and ``t + dt``.
    w : numpy.ndarray
        Solution at ``t``.
    trajs : list of tuple of numpy.ndarray
        Every segment's states and inputs at ``t``.
    t1 : float
        Absolute time of the next OCP.
    tol : float
        Residual below which a step counts as exact.
    moves : list of int or None
        Per segment, whether its start moves (aligned multi-rate phases), or None (every start
        moves by one step).
    why_not : str or None
        Why the tree variant does not apply to a branching graph.
    failures : list of str
        Where a step that does not go through is recorded.
    """
    g = tr.graph
    if why_not is not None:
        failures.append(f"the prediction graph branches and the candidate for scenario trees "
                        f"does not apply ({why_not}); the candidate reuses the first branch only")
    elif not g.is_path:
        failures.append("the prediction graph branches and the candidate for scenario trees "
                        "does not cover aligned multi-rate phases; the candidate reuses the "
                        "first branch only")
    aux_old = [None if L.W is None else w[L.W] for L in tr.layouts]
    new, aux_d = _shift_path(tr, trajs, g.path_to_leaf(), t1, tol, failures, tr_next=nxt,
                             moves=moves, aux_old=aux_old)
    n = len(g.segments)
    return [new.get(i, trajs[i]) for i in range(n)], [aux_d.get(i) for i in range(n)]


def _nominal_successor(seg0: Segment, trajs: list[tuple[np.ndarray, np.ndarray]]) -> np.ndarray:
    """The nominal plant successor: ``x(1)`` of the first segment, or ``f(x(0), u(0))`` when the
    first segment is a scenario tree's root (no steps of its own).

    Parameters
    ----------
    seg0 : Segment
        The first segment.
    trajs : list of tuple of numpy.ndarray
        Every segment's states and inputs at ``t``.
    """
    X0, U0 = trajs[0]
    x_next = X0[:, 1].copy() if X0.shape[1] > 1 else seg0.model.f(X0[:, 0], U0[:, 0])
    return np.asarray(x_next, float)


def shifted_candidate(tr: Transcription, w: np.ndarray, t: float, tol: float = TOLERANCES.lp, *,
                      x_meas: np.ndarray | None = None,
                      tr_next: Transcription | None = None) -> ShiftedCandidate:
    """Build the candidate for the OCP at ``t + dt`` from the solution ``w`` at ``t``.

    The chain variant (:func:`_chain_candidate`: shift the detailed part, project/lift at each
    switch, reuse the coarse part, the terminal step; with the multi-rate cases of an aligned
    chain) or, for a scenario tree on the first stage, the tree variant
    (:func:`_tree_candidate`).

    Parameters
    ----------
    tr : Transcription
        The OCP at ``t`` (the same one is used at every time unless the chain is aligned
        multi-rate).
    w : numpy.ndarray
        Solution at time ``t``.
    t : float
        Absolute time of that solution.
    tol : float
        Residual below which a lift or terminal step counts as exact.
    x_meas : numpy.ndarray, optional
        The measured state at ``t + dt``. A scenario tree on the first stage uses it to select
        (or, for linear models, combine) the realised branch; without it the plant is assumed
        nominal (``x_meas = f(x(0), u(0))``). Chains do not need it.
    tr_next : Transcription, optional
        The OCP at ``t + dt`` when it differs from ``tr``: the next phase of an aligned
        multi-rate chain (:mod:`mgmpc.multirate`); the candidate is a decision vector of it.
    """
    from mgmpc.multirate import stage_moves

    g = tr.graph
    segs = g.segments
    nxt = tr if tr_next is None else tr_next
    x_meas = _measured_state(segs[0].model, x_meas)
    trajs = tr.unpack(w)
    failures: list[str] = []
    dt0 = segs[0].dt
    t1 = t + dt0
    moves = stage_moves(tr, nxt, dt0)
    if any(mv < 0 for mv in moves):
        failures.append("stages have different sampling times: shifting by one step of stage 1 is "
                        "not one step of the later stages, so the candidate is only approximate "
                        "(aligned = true on the transitions pins the coarser nodes so that it is)")
    why_not = None if g.is_path else _tree_supported(tr)
    if g.is_path or why_not is not None or nxt is not tr:
        aligned = tr_next is not None and all(mv >= 0 for mv in moves)
        full, aux = _chain_candidate(tr, nxt, w, trajs, t1, tol, moves if aligned else None,
                                     why_not, failures)
    else:
        full, aux = _tree_candidate(tr, trajs, t1, tol, x_meas, failures)
    wc = nxt.pack(full, aux)
    x_next = _nominal_successor(segs[0], trajs)
    if tr.soft_rows:  # soft rows are not hard: their slacks take whatever excess the shift leaves
        wc = tr.fill_slack(wc, x_next if x_meas is None else x_meas, t1)
    return ShiftedCandidate(w=wc, x_next=x_next, failures=failures)
