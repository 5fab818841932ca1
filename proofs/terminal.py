"""Obligation ``terminal-invariance`` (constraint (4f)): ``Z_f`` is control invariant for the
nominal model of the last stage inside its (tightened, time-varying) state set.

Checked: ``Z_f ⊆ Z_n`` (the base set) and, at every absolute time ``tau`` the terminal node can
take (``t0 + k dt + t_offset + N dt`` for every ``k >= 0``: :meth:`CheckContext.ocp_times` covers
every window pattern), that every point ``z``
of ``Z_f ∩ Z_n(tau)`` has an input ``v`` in ``V_n`` with ``g(z, v)`` in ``Z_f ∩ Z_n(tau + dt)``.
For a linear model the set of such ``z`` is convex, so the vertices suffice (one LP each, exact);
for a nonlinear model the vertices and sampled points are tried (IPOPT), a sampled verdict.

A terminal set with Euclidean balls (``terminal.norms``: ``Z_f = P ∩ E``, ``E`` one ball over
every state, ``P`` its polytopic part) is certified exactly by a linear feedback
``v = v_e + K (z - c)`` about the ball's centre ``c`` (an equilibrium ``c = A c + B v_e + c0``;
``K`` the LQR gain of the stage cost), :func:`ellipsoid_certificate`:

1. ``(A + B K) E ⊆ E`` about ``c``: ``||L^-1 (A + B K) L||_2 <= 1`` for ``E = {c + L u : ||u|| <= 1}``
   (for a ball ``||A + B K||_2 <= 1``); then the successor of every point of ``Z_f`` is in ``E``;
2. the successor stays in ``P``: per row ``a' z <= b`` of ``P``, ``max a' (c + M (z - c))`` over
   ``Z_f`` is at most ``b``;
3. the feedback's inputs are in ``V_n``: per row of ``V_n`` the same maximum, and each input norm
   bound by ``||S v_e - c_v|| + ||S K L||_2`` (the exact maximum over ``E`` when ``S v_e = c_v``);
4. ``Z_f ⊆ Z_n(t)`` at every window pattern of the terminal node (and the stage's state norm
   bounds, as in 3).

Every maximum over ``Z_f`` is the support function of ``E`` (``a' c + ||L' a||_2``, closed form)
when that is within the bound, and otherwise one SOCP over ``P ∩ E`` (cvxpy, Clarabel), which
decides it. A failing part gives the honest verdict: not certified (unchecked), with its numbers.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any

import numpy as np

from mgmpc.cost import NormBound
from mgmpc.errors import SetError
from mgmpc.features import inner_input_set
from mgmpc.graph import Segment
from mgmpc.proofs._common import CheckContext, ObligationRun, located, round_list, signature_times
from mgmpc.proofs.tightening import inclusion_counterexample
from mgmpc.proofs.verdict import Verdict
from mgmpc.sets import Ellipsoid, Polytope
from mgmpc.shift import find_input
from mgmpc.tolerances import TOLERANCES

__all__ = ["check_terminal_invariance", "ellipsoid_certificate", "EllipsoidCertificate",
           "max_over_ellipsoid"]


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
    n_lp = n_socp = 0
    notes: list[Any] = []
    exact = all(s.model.is_linear for s in leaves)
    for seg in leaves:
        Zf = seg.terminal_set
        if Zf is None:  # filtered above; keeps the type checker informed
            continue
        where = f"stage {seg.stage + 1} ('{seg.label}')"
        if seg.terminal_norms:
            bad = _ellipsoidal(run, ctx, seg, where, notes)
            if bad is not None:
                return bad
            note, k = notes.pop()
            notes.append(note)
            n_socp += k
            continue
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
    if all(s.terminal_norms for s in leaves):
        method = f"exact: ellipsoidal certificate (feedback, support functions, {n_socp} SOCPs)"
    elif any(s.terminal_norms for s in leaves):
        method += f"; ellipsoidal certificate ({n_socp} SOCPs)"
    return run.holds(f"{method} ({n_lp} LPs)" if n_lp else method, "; ".join(notes) + ".")


# --------------------------------------------------------------------------- ellipsoidal Z_f
class _SupportOver:
    """``max d' z`` over ``P ∩ E`` (``E = {c + L u : ||u|| <= 1}``): the closed form of ``E``
    when that is within a bound, else one SOCP (a DPP-parametrised cvxpy problem, built once)."""

    def __init__(self, E: Ellipsoid, P: Polytope | None) -> None:
        self.E, self.P = E, P
        self.H: np.ndarray
        self.h: np.ndarray
        self.H, self.h = (np.zeros((0, E.dim)), np.zeros(0)) if P is None else P.finite_rows()
        self._prob: Any = None
        self.socps = 0

    def _build(self) -> None:
        import cvxpy as cp

        L = np.asarray(self.E.L, float)
        self._u, self._d = cp.Variable(L.shape[1]), cp.Parameter(self.E.dim)
        z = self.E.center + L @ self._u
        cons = [cp.norm(self._u, 2) <= 1]
        if self.h.size:
            cons.append(self.H @ z <= self.h)
        self._z = z
        self._prob = cp.Problem(cp.Maximize(self._d @ z), cons)

    def socp(self, d: np.ndarray) -> tuple[float, np.ndarray]:
        """The SOCP's maximum and maximiser (raises when it does not end optimal)."""
        import cvxpy as cp

        if self._prob is None:
            self._build()
        self.socps += 1
        self._d.value = np.asarray(d, float)
        self._prob.solve(solver=cp.CLARABEL, tol_gap_abs=1e-10, tol_gap_rel=1e-10, tol_feas=1e-10)
        if str(self._prob.status) not in ("optimal", "optimal_inaccurate"):
            raise SetError(f"max d'z over the terminal set (P ∩ E, d={round_list(d)}): the SOCP "
                           f"ended '{self._prob.status}'; expected optimal. Check that the "
                           "terminal balls meet the terminal bounds.")
        return float(self._prob.value), np.asarray(self._z.value, float).reshape(-1)

    def at_most(self, d: np.ndarray, bound: float, tol: float) -> tuple[bool, float, np.ndarray]:
        """Whether ``max d' z <= bound`` (closed form first, SOCP to decide), the maximum found
        and a maximiser."""
        d = np.asarray(d, float)
        closed = self.E.support(d)
        if closed <= bound + tol:
            L = np.asarray(self.E.L, float)
            g = L.T @ d
            n = float(np.linalg.norm(g))
            return True, closed, self.E.center + (L @ g / n if n > 0 else 0.0)
        val, z = self.socp(d)
        return val <= bound + tol, val, z


def max_over_ellipsoid(E: Ellipsoid, d: np.ndarray, P: Polytope | None = None) -> float:
    """``max d' z`` over ``E ∩ P`` by one SOCP (cvxpy); with ``P`` omitted it equals the support
    function ``E.support(d)`` (the closed form), which the tests compare.

    Parameters
    ----------
    E : Ellipsoid
        The ellipsoid.
    d : numpy.ndarray
        The direction.
    P : Polytope, optional
        A polytope intersected with ``E``.

    Returns
    -------
    float
    """
    return _SupportOver(E, P).socp(np.asarray(d, float))[0]


@dataclass
class EllipsoidCertificate:
    """The outcome of :func:`ellipsoid_certificate`: ``ok``, the failing part (``part``, with
    ``numbers``), the feedback and the contraction factor, and how many SOCPs it took."""

    ok: bool
    K: np.ndarray
    v_e: np.ndarray
    contraction: float
    part: str = ""
    numbers: dict[str, Any] = field(default_factory=dict)
    socps: int = 0


def _norm_excess(nb: NormBound, c: np.ndarray, G: np.ndarray, L: np.ndarray) -> tuple[float, float]:
    """Upper bound of ``||S (c + G L u) - centre||_2`` over ``||u|| <= 1`` (``S`` the bound's
    components): ``||S c - centre|| + ||S G L||_2``, and the bound's radius."""
    idx = list(nb.index)
    val = float(np.linalg.norm(c[idx] - nb.centre) + np.linalg.norm(G[idx] @ L, 2))
    return val, nb.radius


def ellipsoid_certificate(A: np.ndarray, B: np.ndarray, c0: np.ndarray, E: Ellipsoid,
                          P: Polytope | None, K: np.ndarray, V: Polytope,
                          state_sets: list[tuple[str, Polytope]],
                          input_norms: tuple[NormBound, ...] = (),
                          state_norms: tuple[NormBound, ...] = (), tol: float = TOLERANCES.lp
                          ) -> EllipsoidCertificate:
    """Certify that ``Z_f = P ∩ E`` is invariant under ``z+ = A z + B v + c0`` with
    ``v = v_e + K (z - c)`` about the centre ``c`` of ``E`` (the module docstring's parts 1-4).

    Parameters
    ----------
    A, B : numpy.ndarray
        The linear model, ``(nx, nx)`` and ``(nx, nu)``.
    c0 : numpy.ndarray
        Its affine term ``(nx,)``.
    E : Ellipsoid
        The ellipsoid, full-dimensional, in all ``nx`` states.
    P : Polytope or None
        The terminal set's polytopic part.
    K : numpy.ndarray
        The feedback gain ``(nu, nx)``.
    V : Polytope
        The input set ``V_n``.
    state_sets : list of (str, Polytope)
        ``Z_n(t)`` per window pattern, labelled.
    input_norms, state_norms : tuple of NormBound
        The stage's Euclidean bounds on inputs and on states.
    tol : float
        Tolerance of every comparison.

    Returns
    -------
    EllipsoidCertificate
    """
    c = np.asarray(E.center, float)
    L = np.asarray(E.L, float)
    K = np.asarray(K, float)
    v_e, *_ = np.linalg.lstsq(B, c - A @ c - c0, rcond=None)
    M = A + B @ K
    sup = _SupportOver(E, P)

    def cert(ok: bool, rho: float, part: str = "", **numbers: Any) -> EllipsoidCertificate:
        return EllipsoidCertificate(ok, K, v_e, rho, part, numbers, sup.socps)

    resid = float(np.linalg.norm(A @ c + B @ v_e + c0 - c))
    if resid > tol:
        return cert(False, float("nan"), "equilibrium", centre=round_list(c), residual=resid)
    if np.linalg.matrix_rank(L) < E.dim:
        return cert(False, float("nan"), "flat ellipsoid", rank=int(np.linalg.matrix_rank(L)))
    rho = float(np.linalg.norm(np.linalg.solve(L, M @ L), 2))
    if rho > 1.0 + tol:
        return cert(False, rho, "(A + B K) E ⊆ E", contraction=rho)
    # 2. the successor c + M (z - c) stays in P: direction M' a, offset a' (c - M c)
    for a, b in zip(sup.H, sup.h, strict=True):
        ok, val, z = sup.at_most(M.T @ a, b - a @ (c - M @ c), tol)
        if not ok:
            return cert(False, rho, "successor in P", row=round_list(a), bound=float(b),
                        max=float(val + a @ (c - M @ c)), z=round_list(z))
    # 3. inputs v_e + K (z - c) in V_n
    Hv, hv = V.finite_rows()
    for a, b in zip(Hv, hv, strict=True):
        ok, val, z = sup.at_most(K.T @ a, b - a @ (v_e - K @ c), tol)
        if not ok:
            return cert(False, rho, "K Z_f + v_e ⊆ V_n", row=round_list(a), bound=float(b),
                        max=float(val + a @ (v_e - K @ c)), z=round_list(z))
    for nb in input_norms:
        val, r = _norm_excess(nb, v_e, K, L)
        if val > r + tol:
            return cert(False, rho, "K E + v_e in the input norm bound", bound=nb.describe(),
                        max=val, radius=r)
    # 4. Z_f ⊆ Z_n(t) at every window pattern, and the stage's state norm bounds
    for label, S in state_sets:
        Hs, hs = S.finite_rows()
        for a, b in zip(Hs, hs, strict=True):
            ok, val, z = sup.at_most(a, b, tol)
            if not ok:
                return cert(False, rho, f"Z_f ⊆ Z_n ({label})", row=round_list(a), bound=float(b),
                            max=float(val), z=round_list(z))
    for nb in state_norms:
        val, r = _norm_excess(nb, c, np.eye(E.dim), L)
        if val > r + tol:
            return cert(False, rho, "Z_f in the state norm bound", bound=nb.describe(), max=val,
                        radius=r)
    return cert(True, rho)


def _ellipsoidal(run: ObligationRun, ctx: CheckContext, seg: Segment, where: str,
                 notes: list[Any]) -> Verdict | None:
    """Certify one leaf's ellipsoidal terminal set; a verdict when it is not certified, else
    None (with ``(note, socps)`` appended to ``notes``)."""
    from mgmpc.gains import lqr_gain

    m = seg.model
    balls = seg.terminal_norms
    full = [nb for nb in balls if sorted(nb.index) == list(range(m.nx))]
    if not m.is_linear or len(balls) != 1 or not full:
        why = ("the last stage's model is nonlinear" if not m.is_linear else
               "the certificate takes one ball over every state of the last stage; found "
               + ", ".join(nb.describe() for nb in balls))
        return run.unchecked("not certified: ellipsoidal terminal set",
                             f"{where}: the ellipsoidal terminal set is not certified: {why}. Fix: "
                             "give terminal.norms one ball over all the last stage's states "
                             "(a linear model), or type a polytopic terminal set.")
    nb = full[0]
    c = np.zeros(m.nx)
    c[list(nb.index)] = nb.centre
    E = Ellipsoid.ball(c, nb.radius, name=f"terminal {nb.describe()}")
    A, B, c0 = m.A, m.B, m.c  # type: ignore[attr-defined]
    with located(f"{where}: LQR gain of the stage cost (terminal feedback)"):
        K = lqr_gain(A, B, seg.cost.Q + 1e-9 * np.eye(m.nx), seg.cost.R)
    t_end = seg.t_offset + seg.dt * seg.steps
    taus = ctx.ocp_times() + t_end
    taus = np.concatenate([taus, taus + seg.dt])
    times = signature_times(taus, [(seg.state_set, 0.0)])
    sets = [(f"t={tau:g} s", seg.state_set.at(tau)) for tau in times]
    norms = seg.cost.norm_bounds
    with located(f"{where}: ellipsoidal certificate of Z_f (SOCPs over P ∩ E)"):
        res = ellipsoid_certificate(
            A, B, c0, E, seg.terminal_set, K, seg.input_set, sets,
            tuple(b for b in norms if b.on == "inputs"), tuple(b for b in norms if b.on == "states"),
            tol=ctx.tol.lp)
    if not res.ok:
        ce: dict[str, Any] = {"stage": seg.stage + 1, "step": res.part, "K": round_list(res.K),
                              "v_e": round_list(res.v_e), "contraction": res.contraction,
                              **res.numbers}
        nums = ", ".join(f"{k}={v:.6g}" if isinstance(v, float) else f"{k}={v}"
                         for k, v in res.numbers.items())
        v = run.unchecked(
            f"not certified: {res.part}",
            f"{where}: the ellipsoidal terminal set {nb.describe()} is not certified by the "
            f"feedback v = v_e + K (z - c) (K the LQR gain of the stage cost, "
            f"||A + B K||_2 = {res.contraction:.6g} in the ball's metric): the part '{res.part}' "
            f"fails ({nums}). Fix: shrink or move the ball (inside Z_n(t) at every window, "
            "centred on an equilibrium), or loosen the input set.")
        v.counterexample = ce
        return v
    notes.append((f"{where}: Z_f (the ball {nb.describe()} ∩ its polytopic part) is invariant "
                  f"under v = v_e + K (z - c) about the centre (LQR gain of the stage cost; "
                  f"||A + B K||_2 = {res.contraction:.6g} <= 1 in the ball's metric), those inputs "
                  f"are in V_n, and Z_f ⊆ Z_n(t) at {len(times)} window pattern(s) of the "
                  "terminal node", res.socps))
    return None
