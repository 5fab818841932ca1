"""Exact recursive feasibility (Proposition 3.2) for linear chains: one LP per row of the next OCP.

For linear models, linear projections and polytopic sets the OCP at time ``t`` is
``lbg <= G w + P x0 + g0 <= ubg(t)``: its feasible pairs ``(x0, w)`` form a polytope ``P(t)``.
A candidate family whose choices are *fixed affine maps* makes the shifted candidate an affine map
``w' = M y + m`` of ``y = (x0, w, d)`` (``d``: the plant's disturbance), and so is the plant's
successor ``x0' = S y + s``. Each row ``a w' + p x0' + g0 <= ubg(t + dt)`` of the next OCP then
holds for every feasible state iff

    max { a (M y + m) + p (S y + s) + g0 : (x0, w) in P(t), d in D } <= ubg(t + dt),

one LP (HiGHS), both ways for equality rows. The maximiser is the worst-case counterexample.
``t`` enters only through the windows active at the nodes of the two OCPs, so one ``t`` per
distinct activity pattern of ``(t, t + dt)`` covers every real ``t >= 0``
(:func:`pattern_times`; docs/proof.md, "Exact recursive feasibility").

Only the bounds of ``P(t)`` change with ``t``, so the row multipliers of a row's LP at one
pattern are dual feasible at every other, and weak duality bounds that row's maximum there by a
dot product (:class:`mgmpc.lp.DualBounds`, with an allowance for the dual residual). The pattern
after every window has ended is solved in full; at the other patterns a row whose certificate
bounds its excess by the tolerance holds without an LP (``rows_dual``, named in the verdict
beside the LPs). A pattern where a row fails is solved again row by row as without
certificates, so every number the verdict reports is that of the full sequence of LPs.

Candidate families (docs/proof.md says where each is the proof's construction):

``proof``
    :func:`mgmpc.shift.shifted_candidate` with its two LP-based choices replaced by fixed affine
    ones: the new switch input (and, with ``exact_shift``, the auxiliary input) is the
    minimum-norm deviation from the cost's ``u_ref`` that solves the projection's equalities
    (a fixed linear right inverse, ``pinv``); the last stage's new input holds the last state in
    place (``g(z, v) = z`` in least squares, nearest ``u_ref``).
``re-chosen switch input``
    as ``proof``, but the last reused input of each finer stage (the paper's ``u(k_s|0)``, now at
    node ``k_s - 1``) is re-chosen too, nearest its old value, so that the new switch state
    projects onto the reused coarse node: the repair of the math review (section 3.5).
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass, field, replace
from typing import Any

import numpy as np

from mgmpc.graph import Segment
from mgmpc.lp import DualBounds, FixedLP, LPResult, compressed_columns, implied_box, solve_lp
from mgmpc.multirate import stage_moves
from mgmpc.projection import LinearProjection
from mgmpc.shift import held_disturbance
from mgmpc.transcription import Transcription

__all__ = ["FAMILIES", "KEEP", "AffineCandidate", "affine_candidate", "pattern_times",
           "merge_results",
           "distinct_patterns",
           "exact_unsupported", "RowCheck", "ExactResult", "FamilyLPs", "check_family", "split", "rechoose_at",
           "describe"]

#: The candidate families, tried in this order.
FAMILIES = ("proof", "re-chosen switch input")


# --------------------------------------------------------------------------- applicability
def exact_unsupported(tr: Transcription, affine: bool,
                      tr_next: Transcription | None = None) -> str | None:
    """Why the exact check does not apply to ``tr`` (None when it does).

    Parameters
    ----------
    tr : Transcription
        The OCP.
    affine : bool
        Whether its constraints are affine in ``(w, x0)``.
    tr_next : Transcription, optional
        The OCP one step later when it differs (the next phase of an aligned multi-rate chain).
    """
    g = tr.graph
    if not g.is_path:
        return "the prediction graph branches (scenario tree)"
    segs = g.segments
    if any(mv < 0 for mv in stage_moves(tr, tr if tr_next is None else tr_next, segs[0].dt)):
        return ("stages have different sampling times and no aligned transition pins the coarser "
                "nodes to multiples of their dt (aligned = true; docs/proof.md, \"Multi-rate "
                "chains\")")
    for s in segs:
        if not s.model.is_linear:
            return f"the model '{s.model.name}' of stage {s.stage + 1} is nonlinear"
        if s.link == "project" and not isinstance(s.projection, LinearProjection):
            return f"the projection into stage {s.stage + 1} ('{s.label}') is nonlinear"
    if not affine:
        return "some constraint of the OCP is not affine"
    has_cones = bool(getattr(tr, "cones", ())) or bool(getattr(tr_next, "cones", ()))
    if tr_next is not None and tr_next is not tr and has_cones:
        return ("norm bounds (second-order cones) in an aligned multi-rate chain: the exact check "
                "decides cone rows for one OCP shape only")
    return None


# --------------------------------------------------------------------------- the affine candidate
def _right_inverse(E: np.ndarray, e: np.ndarray, ref: np.ndarray) -> np.ndarray:
    """``q`` nearest ``ref`` (2-norm) with ``E q = e`` in least squares: a fixed linear right
    inverse, so ``q`` is affine in ``(e, ref)``."""
    if E.shape[0] == 0:
        return ref
    return ref + np.linalg.pinv(E) @ (e - E @ ref)


def _proj_mats(P: LinearProjection) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    return np.vstack([P.Pzx, P.Pvx]), np.vstack([P.Pzu, P.Pvu]), np.asarray(P.offset, float)


def _hold_input(s: Segment, z: np.ndarray, d: np.ndarray) -> np.ndarray:
    """The last stage's new input: ``A z + B v + c + d = z`` in least squares, nearest ``u_ref``."""
    m = s.model
    A, B, c = m.A, m.B, m.c  # type: ignore[attr-defined]
    return _right_inverse(B, z - A @ z - c - d, np.asarray(s.cost.u_ref, float))


def _refined(m: Any, P: LinearProjection, x: np.ndarray, zv: np.ndarray, u_old: np.ndarray,
             u_ref: np.ndarray, r: int, dh: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """The first coarse step refined into ``r`` fine steps from ``x`` as a fixed affine choice:
    inputs ``(u_0 .. u_{r-1}, u_r)`` nearest ``(u_old, .., u_old, u_ref)`` with
    ``Proj(x_r, u_r) = zv`` (least squares); returns ``(U (nu, r), X (nx, r), u_r)``."""
    A, B, c = m.A, m.B, m.c
    Px, Pu, off = _proj_mats(P)
    nu = m.nu
    nq = nu * (r + 1)
    xa, Ga = np.asarray(x, float), np.zeros((m.nx, nq))
    for j in range(r):
        sel = np.zeros((nu, nq))
        sel[:, j * nu:(j + 1) * nu] = np.eye(nu)
        xa, Ga = A @ xa + c + dh, A @ Ga + B @ sel
    last = np.zeros((nu, nq))
    last[:, r * nu:] = np.eye(nu)
    q = _right_inverse(Px @ Ga + Pu @ last, zv - off - Px @ xa,
                       np.concatenate([np.tile(u_old, r), u_ref]))
    Uf = q[:r * nu].reshape(r, nu).T
    Xf = np.zeros((m.nx, r))
    xj = np.asarray(x, float)
    for j in range(r):
        xj = A @ xj + B @ Uf[:, j] + c + dh
        Xf[:, j] = xj
    return Uf, Xf, q[r * nu:]


def _candidate(tr: Transcription, x0: np.ndarray, w: np.ndarray, d: np.ndarray, family: str,
               tr_next: Transcription | None = None) -> tuple[np.ndarray, np.ndarray]:
    """``(w', x0')``: the candidate of ``family`` and the plant's successor (affine in the data);
    ``w'`` is a decision vector of ``tr_next`` (default ``tr``), the next phase of an aligned
    multi-rate chain."""
    segs = tr.graph.segments
    path = tr.graph.path_to_leaf()
    trajs = tr.unpack(w)
    nxt = tr if tr_next is None else tr_next
    moves = stage_moves(tr, nxt, segs[0].dt)
    new: dict[int, tuple[np.ndarray, np.ndarray]] = {}
    aux: list[np.ndarray | None] = [None] * len(segs)
    for pos in range(len(path) - 1, -1, -1):
        i = path[pos]
        s = segs[i]
        X, U = trajs[i]
        N = s.steps
        dh = held_disturbance(s)
        m = s.model
        A, B, c = m.A, m.B, m.c  # type: ignore[attr-defined]
        ci = path[pos + 1] if pos + 1 < len(path) else None
        W_old = None if ci is None or tr.layouts[ci].W is None else w[tr.layouts[ci].W]
        if moves[i] == 0 or (ci is not None and moves[ci] == 0):
            # the stage stays whole, or drops its first node while the (coarser) next one stays
            new[i] = (X.copy(), U.copy()) if moves[i] == 0 else (X[:, 1:].copy(), U[:, 1:].copy())
            if ci is not None:
                aux[ci] = W_old
            continue
        if ci is None:
            v = _hold_input(s, X[:, N], dh)
            Xn = np.column_stack([X[:, 1:], A @ X[:, N] + B @ v + c + dh])
            Un = np.column_stack([U[:, 1:], v]) if N > 0 else v.reshape(-1, 1)
            new[i] = (Xn, Un)
            continue
        child = segs[ci]
        Px, Pu, off = _proj_mats(child.projection)  # type: ignore[arg-type]
        Xc, Uc = new[ci]
        zv0 = np.concatenate([Xc[:, 0], Uc[:, 0]])
        u_ref = np.asarray(s.cost.u_ref, float)
        r = int(round(child.dt / s.dt))
        if r > 1:
            Uf, Xf, u_sw = _refined(m, child.projection, X[:, N], zv0,  # type: ignore[arg-type]
                                    U[:, N], u_ref, r, dh)
            new[i] = (np.column_stack([X[:, 1:], Xf]), np.column_stack([U[:, 1:N], Uf, u_sw]))
            continue
        exact = child.exact_shift and tr.layouts[ci].W is not None
        nu = m.nu
        Un = U[:, 1:].copy()
        Xn = X[:, 1:].copy()
        rechoose = family == "re-chosen switch input" and N >= 1
        xb = A @ X[:, N] + c + dh  # the switch state without the last reused input's B u
        if rechoose:
            # unknowns (u_last, u_sw[, aux]); x(N+1) = xb + B u_last
            zero = np.zeros_like(Pu)
            rows = [np.hstack([Px @ B, Pu] + ([zero] if exact else []))]
            rhs = [zv0 - off - Px @ xb]
            refs = [U[:, N], u_ref] + ([u_ref] if exact else [])
            if exact:
                # Proj(A (xb + B u_last) + B u_sw + c + dh, aux) = child's new node 1
                rows.append(np.hstack([Px @ A @ B, Px @ B, Pu]))
                rhs.append(np.concatenate([Xc[:, 1], Uc[:, 1]]) - off - Px @ (A @ xb + c + dh))
            q = _right_inverse(np.vstack(rows), np.concatenate(rhs), np.concatenate(refs))
            u_last, u_sw = q[:nu], q[nu:2 * nu]
            if exact:
                aux[ci] = q[2 * nu:]
            Un[:, N - 1] = u_last
            xN1 = xb + B @ u_last
        else:
            xN1 = xb + B @ U[:, N]
            rows = [np.hstack([Pu] + ([np.zeros_like(Pu)] if exact else []))]
            rhs = [zv0 - off - Px @ xN1]
            refs = [u_ref] + ([u_ref] if exact else [])
            if exact:
                rows.append(np.hstack([Px @ B, Pu]))
                rhs.append(np.concatenate([Xc[:, 1], Uc[:, 1]]) - off - Px @ (A @ xN1 + c + dh))
            q = _right_inverse(np.vstack(rows), np.concatenate(rhs), np.concatenate(refs))
            u_sw = q[:nu]
            if exact:
                aux[ci] = q[nu:]
        new[i] = (np.column_stack([Xn, xN1]), np.column_stack([Un, u_sw]))
    full = [new.get(i, trajs[i]) for i in range(len(segs))]
    wc = nxt.pack(full, aux)
    root = segs[0]
    u_app = trajs[0][1][:, 0]
    if root.initial_tube is not None:
        u_app = u_app + np.asarray(root.initial_tube.K, float) @ (x0 - trajs[0][0][:, 0])
    mr = root.model
    x_next = mr.A @ x0 + mr.B @ u_app + mr.c + d  # type: ignore[attr-defined]
    return wc, x_next


@dataclass
class AffineCandidate:
    """``w' = M y + m`` and ``x0' = S y + s`` for ``y = (x0, w, d)``, and the chosen columns."""

    family: str
    M: np.ndarray
    m: np.ndarray
    S: np.ndarray
    s: np.ndarray
    chosen: np.ndarray  # columns of w' the family chose (not reused): the per-state LP frees them

    def __call__(self, y: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """``(w', x0')`` at ``y``."""
        return self.M @ y + self.m, self.S @ y + self.s


def affine_candidate(tr: Transcription, family: str,
                     tr_next: Transcription | None = None) -> AffineCandidate:
    """The candidate of ``family`` as an affine map, from its values on a basis of ``y``.

    Parameters
    ----------
    tr : Transcription
        A linear chain (:func:`exact_unsupported` is None).
    family : str
        One of :data:`FAMILIES`.
    tr_next : Transcription, optional
        The OCP one step later when it differs from ``tr`` (the next phase of an aligned
        multi-rate chain): ``w'`` is its decision vector.

    Returns
    -------
    AffineCandidate
    """
    nx0, nw = tr.nx0, tr.nw
    ny = nx0 + nw + nx0
    nxt = tr if tr_next is None else tr_next

    def at(y: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        return _candidate(tr, y[:nx0], y[nx0:nx0 + nw], y[nx0 + nw:], family, nxt)

    w0, s0 = at(np.zeros(ny))
    M = np.empty((nxt.nw, ny))
    S = np.empty((nx0, ny))
    for k in range(ny):
        e = np.zeros(ny)
        e[k] = 1.0
        wk, sk = at(e)
        M[:, k], S[:, k] = wk - w0, sk - s0
    # the family is affine by construction: verify on a random point (a bug here must not pass)
    rng = np.random.default_rng(0)
    y = rng.standard_normal(ny)
    wy, sy = at(y)
    err = max(np.max(np.abs(M @ y + w0 - wy), initial=0.0), np.max(np.abs(S @ y + s0 - sy),
                                                                   initial=0.0))
    if err > 1e-8 * (1.0 + np.max(np.abs(wy), initial=0.0)):
        raise ArithmeticError(f"candidate family '{family}' is not affine (mismatch {err:.3g})")
    return AffineCandidate(family, M, w0, S, s0, _chosen_columns(tr, family, nxt))


def _chosen_columns(tr: Transcription, family: str, tr_next: Transcription) -> np.ndarray:
    """Columns of ``tr_next`` the family chooses: each moving stage's new last input (the switch
    input, or the last stage's closing input) and the exact-shift auxiliary inputs; the last
    stage's new last state (it follows its new input); with ``re-chosen switch input`` also each
    finer stage's last reused input and the state it reaches; for an aligned multi-rate refinement
    the ``r`` new inputs and states and the new switch input. A stage that stays, or that only
    drops its first node, chooses nothing."""
    path = tr.graph.path_to_leaf()
    moves = stage_moves(tr, tr_next, tr.graph.segments[0].dt)
    segs = tr.graph.segments
    cols: list[np.ndarray] = [np.zeros(0, int)]
    for pos, i in enumerate(path):
        L = tr_next.layouts[i]
        ci = path[pos + 1] if pos + 1 < len(path) else None
        if moves[i] == 0 or (ci is not None and moves[ci] == 0):
            continue
        r = 1 if ci is None else int(round(segs[ci].dt / segs[i].dt))
        if r > 1:
            cols += [L.U[:, -(r + 1):].ravel(), L.X[:, -r:].ravel()]
            continue
        cols.append(L.U[:, -1])
        if pos == len(path) - 1:
            cols.append(L.X[:, -1])
        elif family == "re-chosen switch input" and L.U.shape[1] >= 2:
            cols += [L.U[:, -2], L.X[:, -1]]
        if L.W is not None:
            cols.append(L.W)
    return np.unique(np.concatenate(cols)).astype(int)


# --------------------------------------------------------------------------- times
def pattern_times(tr: Transcription, dt: float, start: float = 0.0,
                  tr_next: Transcription | None = None, phases: tuple[int, int] | None = None
                  ) -> list[float]:
    """One time ``t >= start`` per distinct activity pattern of the windows at ``(t, t + dt)``.

    A window row is active at ``t`` iff ``t_lo <= t + offset <= t_hi``
    (:meth:`Transcription.bounds`), so the pattern of ``(t, t + dt)`` is constant between the
    breakpoints ``t_lo - offset``, ``t_hi - offset`` of the OCP at ``t`` and the same minus ``dt``
    for the OCP at ``t + dt``. The breakpoints, the midpoints between consecutive ones and one
    time past the last give every pattern of every real ``t >= start``; the last one is the
    pattern after every window has ended.

    Parameters
    ----------
    tr : Transcription
        The OCP.
    dt : float
        The sampling time (the shift).
    start : float
        The smallest time considered.
    tr_next : Transcription, optional
        The OCP at ``t + dt`` when it differs (default ``tr``).
    phases : (p, P), optional
        Only times of phase ``p`` of ``P`` (:func:`mgmpc.multirate.phase_of`): the phase
        boundaries ``(k + 1/2) dt`` are breakpoints too, up to ``P`` steps past the last window.

    Returns
    -------
    list of float
        Increasing times, one per pattern.
    """
    from mgmpc.multirate import phase_of

    nxt = tr if tr_next is None else tr_next
    br = _breakpoints(tr, dt, nxt)
    br = br[br >= start]
    if phases is not None:
        p, period = phases
        top = max(float(br.max(initial=start)), start)
        ks = np.arange(np.floor(start / dt) - 1, np.ceil(top / dt) + period + 2)
        br = np.concatenate([br, (ks + 0.5) * dt])
        br = br[br >= start]
    pts = np.unique(np.concatenate([[start], br]))
    cand = np.concatenate([pts, (pts[:-1] + pts[1:]) / 2.0, [pts[-1] + 1.0]])
    if phases is not None:
        cand = np.array([t for t in cand if phase_of(float(t), dt, phases[1]) == phases[0]])
    return distinct_patterns(tr, dt, cand, nxt)


def _breakpoints(tr: Transcription, dt: float, nxt: Transcription) -> np.ndarray:
    """The times where a window of the OCP at ``t`` or of ``nxt`` at ``t + dt`` starts or ends
    (sorted, distinct)."""

    def ends(tv: Any, lag: float) -> np.ndarray:
        lo, hi = np.isfinite(tv.t_lo), np.isfinite(tv.t_hi)
        return np.concatenate([tv.t_lo[lo] - tv.offset[lo], tv.t_hi[hi] - tv.offset[hi]]) - lag

    return np.unique(np.concatenate([ends(tr.tv, 0.0), ends(nxt.tv, dt)]))


def distinct_patterns(tr: Transcription, dt: float, candidates: Any,
                      tr_next: Transcription | None = None) -> list[float]:
    """The first of ``candidates`` (in increasing order) of each distinct activity pattern of
    ``(t, t + dt)``.

    Parameters
    ----------
    tr : Transcription
        The OCP.
    dt : float
        The shift.
    candidates : array_like of float
        Candidate times.
    tr_next : Transcription, optional
        The OCP at ``t + dt`` when it differs (default ``tr``).

    Returns
    -------
    list of float
        Increasing times, one per pattern met.
    """
    nxt = tr if tr_next is None else tr_next
    rows, rows1 = tr.tv.rows, nxt.tv.rows
    seen: dict[bytes, float] = {}
    for t in np.sort(np.asarray(candidates, float)):
        key = np.concatenate([tr.bounds(float(t))[1][rows],
                              nxt.bounds(float(t) + dt)[1][rows1]]).tobytes()
        seen.setdefault(key, float(t))
    return sorted(seen.values())


# --------------------------------------------------------------------------- LPs
class _SOCP:
    """``max c y`` over ``{lo <= A y <= hi}`` intersected with the OCP's norm-bound cones, one
    DPP-parametrised cvxpy problem (the objective a Parameter), solved with Clarabel."""

    def __init__(self, A: np.ndarray, lo: np.ndarray, hi: np.ndarray, cones: list[Any],
                 offset: int) -> None:
        import cvxpy as cp

        n = A.shape[1]
        self.y, self.c = cp.Variable(n), cp.Parameter(n)
        eq = lo == hi
        up, dn = ~eq & np.isfinite(hi), ~eq & np.isfinite(lo)
        cons: list[Any] = []
        for mask, make in ((eq, lambda M, b: M @ self.y == b), (up, lambda M, b: M @ self.y <= b)):
            if mask.any():
                cons.append(make(A[mask], (lo if mask is eq else hi)[mask]))
        if dn.any():
            cons.append(A[dn] @ self.y >= lo[dn])
        cons += [cp.SOC(cp.Constant(c.radius), self.y[offset + c.cols] + c.m) for c in cones]
        self.prob = cp.Problem(cp.Maximize(self.c @ self.y), cons)
        self.solves = 0

    def maximise(self, c: np.ndarray) -> LPResult:
        """The maximum and maximiser, as the LPs' :class:`mgmpc.lp.LPResult` (cvxpy's status
        in ``raw_status``)."""
        import cvxpy as cp

        self.solves += 1
        self.c.value = np.asarray(c, float)
        try:
            self.prob.solve(solver=cp.CLARABEL, tol_gap_abs=1e-10, tol_gap_rel=1e-10,
                            tol_feas=1e-10)
        except cp.error.SolverError as exc:
            return LPResult("error", None, float("nan"), f"solver error ({exc})")
        st = str(self.prob.status)
        if st in ("optimal", "optimal_inaccurate"):
            return LPResult("optimal", np.asarray(self.y.value, float), float(self.prob.value), st)
        if st.startswith("unbounded"):
            return LPResult("unbounded", None, float("inf"), st)
        if st.startswith("infeasible"):
            return LPResult("infeasible", None, float("-inf"), st)
        return LPResult("error", None, float("nan"), st)


def _cone_excess(cone: Any, cand: AffineCandidate, cones: list[Any], soc: _SOCP, offset: int,
                 ny: int) -> tuple[float, np.ndarray | None]:
    """``max ||z(y)||_2 - radius`` of one norm-bound row of the next OCP (``z`` the candidate's
    argument), decided as the module docstring says; raises when it cannot be decided."""
    Cz = cand.M[cone.cols]
    kz = cand.m[cone.cols] + cone.m
    if np.max(np.abs(Cz), initial=0.0) <= 1e-12:
        return float(np.linalg.norm(kz) - cone.radius), None
    for old in cones:  # the argument of a row of P(t): its radius bounds it
        if old.cols.size != cone.cols.size or old.radius > cone.radius:
            continue
        E = np.zeros((old.cols.size, ny))
        E[np.arange(old.cols.size), offset + old.cols] = 1.0
        if np.allclose(Cz, E, atol=1e-12) and np.allclose(kz, old.m, atol=1e-12):
            return float(old.radius - cone.radius), None
    bound = np.zeros(cone.cols.size)
    for j in range(cone.cols.size):
        hi = soc.maximise(Cz[j])
        lo = soc.maximise(-Cz[j])
        if hi.status != "optimal" or lo.status != "optimal":
            raise ArithmeticError(f"SOCP over P(t) ended '{hi.raw_status}'/'{lo.raw_status}' for "
                                  f"norm-bound row {cone.row}")
        bound[j] = max(abs(hi.fun + kz[j]), abs(-lo.fun + kz[j]))
    ex = float(np.linalg.norm(bound) - cone.radius)
    if ex > 0:
        raise ArithmeticError(
            f"norm-bound row {cone.row}: the candidate's argument is neither a constant nor a "
            f"reused norm-bound argument, and its per-component bounds over P(t) reach "
            f"{np.linalg.norm(bound):.6g} > {cone.radius:g}; the exact check cannot decide it "
            f"(the maximum of a norm over a convex set is not a convex problem)")
    return ex, None


# --------------------------------------------------------------------------- the check
@dataclass
class RowCheck:
    """The worst case of one side of one row of the next OCP."""

    row: int
    side: str  # "upper" | "lower"
    t: float
    excess: float  # max of the row minus its bound (upper), or bound minus min (lower)
    y: np.ndarray | None  # the maximiser (x0, w, d)


@dataclass
class ExactResult:
    """What :func:`check_family` found for one candidate family over every pattern."""

    family: str
    times: list[float]
    lps: int = 0
    rows_implied: int = 0
    rows_dual: int = 0  # rows bounded by a dual certificate (:class:`FamilyLPs`), no LP
    worst: RowCheck | None = None  # the largest excess over all rows and patterns
    violations: list[RowCheck] = field(default_factory=list)  # per pattern the KEEP largest > tol
    empty: list[float] = field(default_factory=list)  # pattern times with P(t) empty
    socps: int = 0  # SOCPs over the exact P(t) (norm-bound rows only)
    soft_skipped: int = 0  # soft rows of the next OCP: not hard, no obligation

    def holds(self, tol: float) -> bool:
        """Every row holds at every pattern (up to ``tol``)."""
        return self.worst is None or self.worst.excess <= tol


def _normalise(R: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Each row divided by its largest absolute entry (0 rows kept); returns (rows, scales)."""
    sc = np.max(np.abs(R), axis=1)
    sc = np.where(sc > 0, sc, 1.0)
    return R / sc[:, None], sc


class FamilyLPs:
    """The LPs of one candidate family over one OCP, set up once for any number of pattern times.

    Everything that does not depend on the time is computed here: the next OCP's rows as affine
    functions of ``y`` (``r(y) = C y + k``), the rows of ``P(t) x D`` in ``y``, which rows are
    constant and which are positive multiples of a row of ``P(t)`` (implied when that row's bound
    implies them). :meth:`run` then solves the LPs of the given times; the parameters are those
    of :func:`check_family`.

    Parameters
    ----------
    tr : Transcription
        The OCP.
    rows : tuple
        ``(G, P, g0)`` of :func:`mgmpc.proofs.feasibility.affine_rows`.
    cand : AffineCandidate
        The candidate family.
    D : (H, h) or None
        The plant's disturbance set ``H d <= h`` (None: ``d = 0``).
    nxt : (Transcription, rows), optional
        The OCP at ``t + dt`` and its affine rows when it differs from ``tr``.
    """

    def __init__(self, tr: Transcription, rows: tuple[np.ndarray, np.ndarray, np.ndarray],
                 cand: AffineCandidate, D: tuple[np.ndarray, np.ndarray] | None,
                 nxt: tuple[Transcription, tuple[np.ndarray, np.ndarray, np.ndarray]] | None = None
                 ) -> None:
        G, Pm, g0 = rows
        tr1, (G1, Pm1, g01) = (tr, rows) if nxt is None else nxt
        nx0, nw = tr.nx0, tr.nw
        self.tr, self.tr1, self.cand, self.g0 = tr, tr1, cand, g0
        self.ny = nx0 + nw + nx0
        # next-OCP rows as affine functions of y: r(y) = C y + k
        self.C = C = G1 @ cand.M + Pm1 @ cand.S
        self.k = G1 @ cand.m + Pm1 @ cand.s + g01
        # P(t) rows in y: lbg - g0 <= [P G 0] y <= ubg(t) - g0
        Ay = np.hstack([Pm, G, np.zeros((G.shape[0], nx0))])
        if D is None:
            Ay = np.vstack([Ay, np.hstack([np.zeros((nx0, nx0 + nw)), np.eye(nx0)])])
            self.d_lo = self.d_hi = np.zeros(nx0)
        else:
            HD, hD = D
            Ay = np.vstack([Ay, np.hstack([np.zeros((HD.shape[0], nx0 + nw)), HD])])
            self.d_lo, self.d_hi = np.full(HD.shape[0], -np.inf), np.asarray(hD, float)
        self.Ay = Ay
        # implied rows: C_i = beta * Ay_j (same direction), keyed on the normalised coefficients
        An, a_sc = _normalise(Ay[:G.shape[0]])
        Cn, c_sc = _normalise(C)
        index: dict[bytes, list[int]] = {}
        for j in range(An.shape[0]):
            if a_sc[j] > 0 and np.any(An[j]):
                index.setdefault(np.round(An[j], 10).tobytes(), []).append(j)
        pairs = [(i, j) for i in range(C.shape[0])
                 for j in index.get(np.round(Cn[i], 10).tobytes(), [])]
        self._pi = np.array([p[0] for p in pairs], int)  # (row i, row j of P(t)) candidates
        self._pj = np.array([p[1] for p in pairs], int)
        self._ratio = c_sc[self._pi] / a_sc[self._pj]
        self.const = np.max(np.abs(C), axis=1) <= 1e-12
        # cones of the OCP at t bound P(t) exactly (SOCPs); a norm-bound row of the next OCP is
        # decided by _cone_excess (the same cones: cone rows with multi-rate phases are refused
        # in exact_unsupported), its soft rows are no obligation
        self.cones = list(getattr(tr, "cones", ()))
        self.soft = set(getattr(tr1, "soft_rows", ()))
        self.skip = np.zeros(C.shape[0], bool)
        self.skip[sorted(self.soft | {c.row for c in getattr(tr1, "cones", ())})] = True
        self._memo: dict[tuple[bytes, bytes, float, float], _Pattern] = {}
        self._lo = np.concatenate([tr.lbg - g0, self.d_lo])
        self._refs: dict[tuple[float, float], _Duals | None] = {}  # by (dt, tol)
        self._qbox: tuple[np.ndarray, np.ndarray] | None = None
        self._cols = compressed_columns(self.Ay)  # every P(t) has these rows

    def _implied(self, sgn: float, bound: np.ndarray, lo: np.ndarray, hi: np.ndarray
                 ) -> np.ndarray:
        """Per row: ``sgn * C_i = beta * Ay_j`` with the bound of row ``j`` implying
        ``sgn * r_i <= sgn * bound_i`` (``sgn * r <= beta * b_j + sgn * k_i``)."""
        out = np.zeros(self.C.shape[0], bool)
        if self._pi.size:
            i, j = self._pi, self._pj
            beta = sgn * self._ratio
            b_j = np.where(beta > 0, hi[j], lo[j])
            with np.errstate(invalid="ignore"):
                ok = np.isfinite(b_j) & (beta * b_j + sgn * self.k[i] - sgn * bound[i] <= 0.0)
            out[i[ok]] = True
        return out

    def run(self, dt: float, times: list[float], tol: float,
            tick: Callable[[int, int], None] | None = None) -> ExactResult:
        """Every row of the next OCP against the candidate at each of ``times``.

        The LPs of one pattern time are independent of the other times (a new model ``P(t)``
        each, warm-started from row to row within it; the dual certificates from a reference
        that does not depend on ``times``), so their answers are kept per pattern: a time whose
        bounds were already checked (with the same ``dt`` and ``tol``, e.g. a time of the grid
        ``t0 + k dt`` after the patterns of every real ``t``) is not solved again, its LPs are
        counted again, and the result is the one a single loop over ``times`` gives.

        Parameters
        ----------
        dt : float
            The shift.
        times : list of float
            One time per pattern (:func:`pattern_times`).
        tol : float
            LP tolerance: an excess above it is a violation.
        tick : callable, optional
            ``tick(done, total)`` per pattern.

        Returns
        -------
        ExactResult
        """
        out = ExactResult(self.cand.family, list(times))
        out.soft_skipped = len(self.soft) * len(times)
        for n_t, t in enumerate(times):
            pat = self._pattern(t, dt, tol)
            if pat.empty:
                out.empty.append(t)  # no feasible state at this pattern: nothing to carry over
                continue
            out.lps += pat.lps
            out.rows_implied += pat.rows_implied
            out.rows_dual += pat.rows_dual
            out.socps += pat.socps
            local: list[RowCheck] = []
            for rc in pat.records:
                _record(out, rc, tol, local)
            local.sort(key=lambda r: -r.excess)
            out.violations += local[:KEEP]
            if tick is not None:
                tick(n_t + 1, len(times))
        out.violations.sort(key=lambda r: -r.excess)
        return out

    def _bounds_at(self, t: float, dt: float) -> tuple[np.ndarray, np.ndarray]:
        """``hi`` of ``P(t) x D`` (its ``lo`` is fixed) and ``ubg`` of the OCP at ``t + dt``."""
        _, ub0 = self.tr.bounds(t)
        _, ub1 = self.tr1.bounds(t + dt)
        return np.concatenate([ub0 - self.g0, self.d_hi]), ub1

    def _q_hi(self) -> np.ndarray:
        """``hi`` of the polytope ``Q`` whose window rows are dropped unless always active:
        ``P(t) x D`` is inside it at every ``t``."""
        tr, tv = self.tr, self.tr.tv
        ub = np.array(tr.ubg, float)
        always = (tv.t_lo == -np.inf) & (tv.t_hi == np.inf)
        ub[tv.rows] = np.where(always, tv.h, np.inf)  # as Transcription.bounds assigns
        return np.concatenate([ub - self.g0, self.d_hi])

    def _box(self) -> tuple[np.ndarray, np.ndarray]:
        """A box containing ``P(t) x D`` at every ``t``: :func:`mgmpc.lp.implied_box` of ``Q``
        (:meth:`_q_hi`), and what :meth:`_box_by_lps` added."""
        if self._qbox is None:
            self._qbox = implied_box(self.Ay, self._lo, self._q_hi())
        return self._qbox

    def _box_by_lps(self, need: np.ndarray) -> int:
        """Bound the variables ``need`` that :meth:`_box` leaves unbounded by two LPs each over
        ``Q`` (a variable that only a polytope of several of them bounds, e.g. a tube's initial
        set), then propagate again; returns the number of LPs."""
        ylo, yhi = self._box()
        todo = np.nonzero(need & ~(np.isfinite(ylo) & np.isfinite(yhi)))[0]
        if todo.size == 0:
            return 0
        q_hi = self._q_hi()
        lp = FixedLP(self.Ay, self._lo, q_hi)
        ylo, yhi = ylo.copy(), yhi.copy()
        for j in todo:
            e = np.zeros(self.ny)
            e[j] = 1.0
            up, dn = lp.maximise(e), lp.maximise(-e)
            if up.status == "optimal":
                yhi[j] = min(yhi[j], up.fun)
            if dn.status == "optimal":
                ylo[j] = max(ylo[j], -dn.fun)
        self._qbox = implied_box(self.Ay, self._lo, q_hi, start=(ylo, yhi))
        return 2 * int(todo.size)

    def _reference(self, dt: float, tol: float) -> _Duals | None:
        """The dual certificates (:class:`mgmpc.lp.DualBounds`) for the other patterns, from the
        pattern after every window has ended, solved in full (every row an LP; its answers kept
        in :attr:`_memo`); None when that pattern needed no LP.

        The reference depends on the OCPs and ``dt`` only, never on the times of a run: each
        pattern's LPs are the same in one loop, in chunks, or one time at a time. Its LPs, and
        those that bound the box of the certificates (:meth:`_box_by_lps`, when a residual
        meets a variable that no row bounds), are counted as those of the last pattern of
        :func:`pattern_times` (that pattern is this one, see :meth:`_pattern`)."""
        key = (float(dt), float(tol))
        if key not in self._refs:
            t_ref = max(float(_breakpoints(self.tr, dt, self.tr1).max(initial=0.0)), 0.0) + 1.0
            hi, ub1 = self._bounds_at(t_ref, dt)
            got: list[tuple[int, int, np.ndarray]] = []
            pat = self._solve(t_ref, hi, ub1, tol, None, got)
            duals = None
            if got:
                rows = np.array([g[0] for g in got], int)
                sides = np.array([g[1] for g in got], int)
                sgn = np.where(sides == 0, 1.0, -1.0)
                bad = sorted((rc for rc in pat.records if rc.excess > tol),
                             key=lambda rc: -rc.excess)
                Cs, L = sgn[:, None] * self.C[rows], np.vstack([g[2] for g in got])
                db = DualBounds(self.Ay, Cs, L, self._box())
                if not np.all(np.isfinite(db.allow)):  # a residual on an unbounded variable
                    # (the box's LPs are counted with the reference pattern's)
                    pat.lps += self._box_by_lps(np.any(db.residual[~np.isfinite(db.allow)] > 0,
                                                       axis=0))
                    db = DualBounds(self.Ay, Cs, L, self._box())
                duals = _Duals(db, rows, sides,
                               [(rc.row, 0 if rc.side == "upper" else 1) for rc in bad])
            self._refs[key] = duals
            self._memo[_pattern_key(hi, ub1, dt, tol)] = pat
        return self._refs[key]

    def _pattern(self, t: float, dt: float, tol: float) -> _Pattern:
        """The LPs of one pattern time: those kept for its bounds (the reference pattern's,
        :meth:`_reference`, among them), else :meth:`_solve` with the reference's dual
        certificates; the records stamped with ``t``."""
        duals = self._reference(dt, tol)
        hi, ub1 = self._bounds_at(t, dt)
        key = _pattern_key(hi, ub1, dt, tol)
        p = self._memo.get(key)
        if p is None:
            p = self._memo[key] = self._solve(t, hi, ub1, tol, duals)
        # the same LPs in the same order give the same answers: only the time differs
        return replace(p, records=[replace(rc, t=t) for rc in p.records])

    def _solve(self, t: float, hi: np.ndarray, ub1: np.ndarray, tol: float,
               duals: _Duals | None, got: list[tuple[int, int, np.ndarray]] | None = None,
               lp: FixedLP | None = None, replay: bool = False) -> _Pattern:
        """Every row's worst case over ``P(t)``, in the order rows, then upper before lower:
        constant rows recorded, implied ones counted, rows whose dual certificate (``duals``)
        bounds their excess by ``tol`` counted (``rows_dual``), the others one LP each (their
        row multipliers appended to ``got`` when given). A row decided without an LP has no
        record: its excess is at most ``tol`` (it holds), so it is neither a violation nor the
        worst case of a family that fails.

        A pattern where some row fails is solved again (``replay``, on the same ``lp``) as
        without certificates: one LP for every row in order, warm-started from row to row, so
        the worst-case points that the verdict reports are those of that sequence; only the
        certified rows after the last uncertified one are left out (they change no earlier
        LP), and, once :data:`KEEP` failing rows are found, the rows after the point from which
        every certificate bounds its row below the KEEP-th largest excess (none of them can be
        a kept violation or the worst case; counted in ``rows_dual``). Without ``replay`` the
        rows go in any order (those failing at the reference first) and the first failure stops
        them."""
        tr1, cand, C, k = self.tr1, self.cand, self.C, self.k
        ny, nx0 = self.ny, self.tr.nx0
        lbg1 = tr1.lbg
        cones, const = self.cones, self.const
        lo = self._lo
        probe = duals is not None and not replay
        if lp is None:
            lp = FixedLP(self.Ay, lo, hi, self._cols)
        else:
            lp.restart()
        if not probe and lp.maximise(np.zeros(ny)).status == "infeasible":
            return _Pattern(empty=True)
        pat = _Pattern(empty=False)
        soc = _SOCP(self.Ay, lo, hi, cones, nx0) if cones else None
        todo = np.column_stack([~self.skip & np.isfinite(ub1), ~self.skip & np.isfinite(lbg1)])
        implied = np.column_stack([self._implied(1.0, ub1, lo, hi),
                                   self._implied(-1.0, lbg1, lo, hi)])
        implied &= todo & ~const[:, None]
        pat.rows_implied = int(implied.sum())
        by_dual = np.zeros_like(todo)
        cert = np.full(todo.shape, np.inf)  # per row and side: an upper bound of its excess
        if duals is not None:
            di, ds = duals.rows, duals.sides
            dsgn = np.where(ds == 0, 1.0, -1.0)
            dbound = np.where(ds == 0, ub1[di], lbg1[di])
            box = None
            if not np.all(np.isfinite(duals.bounds.allow)):  # a residual meets a variable
                box = implied_box(self.Ay, lo, hi, start=self._box())  # unbounded in the box
            with np.errstate(invalid="ignore"):
                ub = duals.bounds.upper(lo, hi, box) + dsgn * k[di] - dsgn * dbound
            np.minimum.at(cert, (di, ds), np.where(np.isnan(ub), np.inf, ub))
            by_dual = (cert <= tol) & todo & ~implied & ~const[:, None]
            cert[const] = np.column_stack([k - ub1, lbg1 - k])[const]  # exact, no LP
        rows = todo & ~implied
        order = [(int(i), int(s)) for i, s in zip(*np.nonzero(rows), strict=True)]
        tail = np.zeros(len(order) + 1)  # the largest certificate bound from each position on
        if replay:
            last = max((n for n, o in enumerate(order) if not by_dual[o]), default=-1)
            order = order[:last + 1]  # the certified rows after it need no LP
            pat.rows_dual = int(by_dual.sum()) - sum(int(by_dual[o]) for o in order)
            tail = np.maximum.accumulate(
                np.array([cert[o] for o in order] + [-np.inf])[::-1])[::-1]
        elif probe:
            order = [o for o in order if not by_dual[o]]
            pat.rows_dual = int(by_dual.sum())
            left = set(order)
            first = [f for f in duals.first if f in left]  # type: ignore[union-attr]
            order = first + [o for o in order if o not in set(first)]
        top: list[float] = []  # the KEEP largest excesses above tol so far (replay)
        for n, (i, s) in enumerate(order):
            if replay and len(top) == KEEP and tail[n] < top[-1] - 1e-6 * (1.0 + abs(top[-1])):
                # no row from here on can be among the pattern's KEEP largest excesses (its
                # certificate bounds it below the KEEP-th found), nor the worst: they need no LP
                pat.rows_dual += sum(1 for o in order[n:] if not const[o[0]])
                break
            side, bound, sgn = ("upper", ub1[i], 1.0) if s == 0 else ("lower", lbg1[i], -1.0)
            if const[i]:
                ex = sgn * (k[i] - bound)
                if probe and ex > tol:
                    return self._solve(t, hi, ub1, tol, duals, got, lp, replay=True)
                pat.records.append(RowCheck(i, side, t, float(ex), None))
                continue
            r = lp.maximise(sgn * C[i])
            pat.lps += 1
            if probe and r.status not in ("optimal", "unbounded"):  # e.g. P(t) is empty
                return self._solve(t, hi, ub1, tol, duals, got, lp, replay=True)
            if r.status not in ("optimal", "unbounded"):
                raise ArithmeticError(f"LP over P(t={t:g}) ended '{r.status}' for row {i}")
            if got is not None and r.status == "optimal":
                got.append((i, s, lp.row_duals()))
            ex = r.fun + sgn * k[i] - sgn * bound if r.status == "optimal" else float("inf")
            if soc is not None and ex > tol:  # the LP relaxes the cones: decide exactly
                r = soc.maximise(sgn * C[i])
                if r.status not in ("optimal", "unbounded"):
                    raise ArithmeticError(f"SOCP over P(t={t:g}) ended '{r.raw_status}' for "
                                          f"row {i}")
                ex = r.fun + sgn * k[i] - sgn * bound if r.status == "optimal" else float("inf")
            if probe and ex > tol:  # a violation: its point from the sequence of every row
                return self._solve(t, hi, ub1, tol, duals, got, lp, replay=True)
            if replay and ex > tol and r.x is not None:
                top = sorted(top + [float(ex)], reverse=True)[:KEEP]
            pat.records.append(RowCheck(i, side, t, float(ex), r.x))
        if probe:
            if pat.lps == 0 and lp.maximise(np.zeros(ny)).status == "infeasible":
                return _Pattern(empty=True)  # no LP told whether P(t) has a point
            pat.records.sort(key=lambda rc: (rc.row, rc.side != "upper"))  # in row order
        if soc is not None:
            for cone in cones:
                ex, y = _cone_excess(cone, cand, cones, soc, nx0, ny)
                pat.records.append(RowCheck(cone.row, "upper", t, ex, y))
            pat.socps = soc.solves
        return pat


@dataclass
class _Pattern:
    """What the LPs of one pattern time found (:meth:`FamilyLPs.run` keeps it)."""

    empty: bool  # P(t) has no point
    records: list[RowCheck] = field(default_factory=list)  # every row's worst case, in order
    lps: int = 0
    rows_implied: int = 0
    rows_dual: int = 0
    socps: int = 0


@dataclass
class _Duals:
    """Dual certificates of the reference pattern's LPs: row ``rows[j]``, side ``sides[j]``
    (0 upper, 1 lower) is bounded by ``bounds.upper(lo, hi)[j]``."""

    bounds: DualBounds
    rows: np.ndarray
    sides: np.ndarray
    first: list[tuple[int, int]]  # (row, side) failing at the reference, worst first


def _pattern_key(hi: np.ndarray, ub1: np.ndarray, dt: float, tol: float
                 ) -> tuple[bytes, bytes, float, float]:
    """:attr:`FamilyLPs._memo`'s key: a pattern's bounds, the shift and the tolerance."""
    return hi.tobytes(), ub1.tobytes(), float(dt), float(tol)


def check_family(tr: Transcription, rows: tuple[np.ndarray, np.ndarray, np.ndarray],
                 cand: AffineCandidate, dt: float, times: list[float],
                 D: tuple[np.ndarray, np.ndarray] | None, tol: float,
                 tick: Callable[[int, int], None] | None = None,
                 nxt: tuple[Transcription, tuple[np.ndarray, np.ndarray, np.ndarray]] | None = None
                 ) -> ExactResult:
    """Every row of the next OCP against the candidate, at every pattern time: LPs over P(t) x D.

    Rows whose candidate value is a constant, or a positive multiple of a row of P(t) whose bound
    already implies them, need no LP (that bound is a valid upper bound of the maximum).
    :class:`FamilyLPs` set up once and run at ``times``; to check the same family at several sets
    of times, keep the :class:`FamilyLPs`.

    Parameters
    ----------
    tr, rows, cand, D, nxt : see :class:`FamilyLPs`
        The OCP, its affine rows, the candidate family, the plant's disturbance set and the OCP at
        ``t + dt`` with its rows when it differs from ``tr``.
    dt, times, tol, tick : see :meth:`FamilyLPs.run`
        The shift, one time per pattern, the LP tolerance and the progress callback.

    Returns
    -------
    ExactResult
    """
    return FamilyLPs(tr, rows, cand, D, nxt).run(dt, times, tol, tick)


def merge_results(parts: list[ExactResult]) -> ExactResult:
    """One :class:`ExactResult` from those of consecutive chunks of pattern times, identical to
    a single :func:`check_family` over all of them (each pattern's LPs are independent; ties keep
    the first chunk's worst case, as the sequential loop does).

    Parameters
    ----------
    parts : list of ExactResult
        Results of one family, in the order of their times.

    Returns
    -------
    ExactResult
        The merged result.
    """
    out = ExactResult(parts[0].family, [t for p in parts for t in p.times])
    for p in parts:
        out.lps += p.lps
        out.socps += p.socps
        out.soft_skipped += p.soft_skipped
        out.rows_implied += p.rows_implied
        out.rows_dual += p.rows_dual
        if p.worst is not None and (out.worst is None or p.worst.excess > out.worst.excess):
            out.worst = p.worst
        out.violations += p.violations
        out.empty += p.empty
    out.violations.sort(key=lambda r: -r.excess)
    return out


#: Violating worst cases kept per pattern (the largest excesses), for the per-state search.
KEEP = 3


def _record(out: ExactResult, rc: RowCheck, tol: float, local: list[RowCheck]) -> None:
    if out.worst is None or rc.excess > out.worst.excess:
        out.worst = rc
    if rc.excess > tol and rc.y is not None:
        local.append(rc)


# --------------------------------------------------------------------------- worst cases
def split(tr: Transcription, y: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """``(x0, w, d)`` of ``y``.

    Parameters
    ----------
    tr : Transcription
        The OCP.
    y : numpy.ndarray
        A point of ``P(t) x D``.
    """
    nx0, nw = tr.nx0, tr.nw
    return y[:nx0], y[nx0:nx0 + nw], y[nx0 + nw:]


def rechoose_at(tr: Transcription, rows: tuple[np.ndarray, np.ndarray, np.ndarray],
                cand: AffineCandidate, y: np.ndarray, t1: float) -> tuple[np.ndarray, float]:
    """The per-state family at one point: re-choose the family's chosen columns by one LP (HiGHS)
    keeping every reused value, the equality rows exact and every input inside its input set,
    with the smallest largest excess of the state rows; returns ``(x0', excess)`` (``inf`` when
    the equalities and input sets cannot hold together).

    Parameters
    ----------
    tr : Transcription
        The OCP.
    rows : tuple
        ``(G, P, g0)`` of the OCP's affine rows.
    cand : AffineCandidate
        The family whose reused values are kept.
    y : numpy.ndarray
        The state ``(x0, w, d)``.
    t1 : float
        The next OCP's time.
    """

    if getattr(tr, "cones", ()):
        raise ArithmeticError("the per-state re-choice (one LP) does not take norm-bound rows "
                              "(second-order cones)")
    G, Pm, g0 = rows
    wc, xn = cand(y)
    r = G @ wc + Pm @ xn + g0
    lbg, ubg = tr.bounds(t1)
    cols = cand.chosen
    Gc = G[:, cols]
    touched = np.any(np.abs(Gc) > 0, axis=1)
    rest = ~touched
    excess_rest = float(np.max(np.maximum(lbg[rest] - r[rest], r[rest] - ubg[rest]), initial=0.0))
    is_input = np.zeros(tr.nw, bool)
    for L in tr.layouts:
        is_input[L.U.ravel()] = True
        if L.W is not None:
            is_input[L.W] = True
    hard = (lbg == ubg) | (~np.any(np.abs(G[:, ~is_input]) > 0, axis=1)
                           & ~np.any(np.abs(Pm) > 0, axis=1))
    eq = touched & (lbg == ubg)
    up = touched & ~eq & np.isfinite(ubg)
    dn = touched & ~eq & np.isfinite(lbg)
    n = cols.size
    one_u = -(~hard[up]).astype(float).reshape(-1, 1)  # input rows hard: no slack
    one_d = -(~hard[dn]).astype(float).reshape(-1, 1)
    A_ub = np.vstack([np.hstack([Gc[up], one_u]), np.hstack([-Gc[dn], one_d])])
    b_ub = np.concatenate([ubg[up] - r[up], r[dn] - lbg[dn]])
    A_eq = np.hstack([Gc[eq], np.zeros((int(eq.sum()), 1))])
    res = solve_lp(np.r_[np.zeros(n), 1.0], A_ub=A_ub if A_ub.shape[0] else None,
                  b_ub=b_ub if A_ub.shape[0] else None, A_eq=A_eq if A_eq.shape[0] else None,
                  b_eq=(lbg[eq] - r[eq]) if A_eq.shape[0] else None,
                  bounds=[(None, None)] * n + [(0, None)])
    if not res.success:
        return xn, float("inf")
    return xn, max(float(res.x[-1]), excess_rest)


def describe(tr: Transcription, rc: RowCheck, dt: float,
             tr_next: Transcription | None = None) -> dict[str, Any]:
    """Plain numbers of a worst case (for the counterexample).

    Parameters
    ----------
    tr : Transcription
        The OCP.
    rc : RowCheck
        The worst case.
    dt : float
        The shift.
    tr_next : Transcription, optional
        The OCP at ``t + dt`` whose row ``rc.row`` is (default ``tr``).
    """
    from mgmpc.proofs._common import round_list

    nxt = tr if tr_next is None else tr_next
    out: dict[str, Any] = {"t": rc.t, "row": nxt.label(rc.row, rc.t + dt), "side": rc.side,
                           "excess": float(rc.excess)}
    if rc.y is not None:
        x0, w, d = split(tr, rc.y)
        out.update(x0=round_list(x0), d=round_list(d), w=round_list(w))
    return out
