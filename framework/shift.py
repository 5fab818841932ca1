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

from dataclasses import dataclass, field

import casadi as ca
import numpy as np
from scipy.optimize import linprog

from mgmpc.graph import Segment
from mgmpc.model import Model
from mgmpc.projection import LinearProjection, Projection
from mgmpc.sets import Polytope
from mgmpc.transcription import Transcription

__all__ = ["ShiftedCandidate", "shifted_candidate", "find_input", "lift_input"]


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


def find_input(model: Model, x: np.ndarray, input_set: Polytope, target: Polytope,
               u_ref: np.ndarray | None = None) -> tuple[np.ndarray, float]:
    """An input ``u`` in ``input_set`` with ``f(x, u)`` in ``target``, and the residual violation.

    Linear models: one LP (HiGHS) minimising the largest violation; nonlinear: an IPOPT solve.
    Returns the best input found and its violation (0 when the target is reached).
    """
    Hu, hu = input_set.finite_rows()
    Ht, ht = target.finite_rows()
    nu = model.nu
    if model.is_linear:
        A, B, c = model.A, model.B, model.c  # type: ignore[attr-defined]
        # variables (u, s): min s  s.t. Ht (A x + B u + c) - ht <= s, Hu u <= hu, s >= 0
        obj = np.concatenate([np.zeros(nu), [1.0]])
        A_ub = np.block([[Ht @ B, -np.ones((Ht.shape[0], 1))], [Hu, np.zeros((Hu.shape[0], 1))]])
        b_ub = np.concatenate([ht - Ht @ (A @ x + c), hu])
        res = linprog(obj, A_ub=A_ub, b_ub=b_ub, bounds=[(None, None)] * nu + [(0, None)],
                      method="highs")
        if res.status != 0:
            return (np.zeros(nu) if u_ref is None else u_ref), float("inf")
        return np.asarray(res.x[:nu]), float(max(res.x[-1], 0.0))
    u = ca.SX.sym("u", nu)
    s = ca.SX.sym("s")
    xn = model.f(ca.DM(x), u)
    g = ca.vertcat(ca.mtimes(ca.DM(Ht), xn) - ht - s, ca.mtimes(ca.DM(Hu), u) - hu)
    solver = ca.nlpsol("find_input", "ipopt", {"x": ca.vertcat(u, s), "f": s, "g": g},
                       {"ipopt.print_level": 0, "print_time": False, "ipopt.sb": "yes"})
    sol = solver(x0=np.zeros(nu + 1), lbg=-np.inf, ubg=0, lbx=np.r_[np.full(nu, -np.inf), 0.0])
    z = np.asarray(sol["x"], float).reshape(-1)
    return z[:nu], float(max(z[-1], 0.0))


def lift_input(projection: Projection, x: np.ndarray, z: np.ndarray, v: np.ndarray,
               input_set: Polytope) -> tuple[np.ndarray, float]:
    """An input ``u`` in ``input_set`` with ``Proj(x, u) = (z, v)``, and the residual (inf-norm)."""
    nu = projection.source.nu
    if isinstance(projection, LinearProjection):
        Aeq = np.vstack([projection.Pzu, projection.Pvu])
        beq = (np.concatenate([z, v]) - projection.offset
               - np.vstack([projection.Pzx, projection.Pvx]) @ x)
        Hu, hu = input_set.finite_rows()
        m = Aeq.shape[0]
        # min s  s.t. |Aeq u - beq| <= s (componentwise), Hu u <= hu
        obj = np.concatenate([np.zeros(nu), [1.0]])
        one = np.ones((m, 1))
        A_ub = np.block([[Aeq, -one], [-Aeq, -one], [Hu, np.zeros((Hu.shape[0], 1))]])
        b_ub = np.concatenate([beq, -beq, hu])
        res = linprog(obj, A_ub=A_ub, b_ub=b_ub, bounds=[(None, None)] * nu + [(0, None)],
                      method="highs")
        if res.status != 0:
            return np.zeros(nu), float("inf")
        return np.asarray(res.x[:nu]), float(max(res.x[-1], 0.0))
    u = ca.SX.sym("u", nu)
    zz, vv = projection(ca.DM(x), u)
    r = ca.vertcat(zz - z, vv - v)
    Hu, hu = input_set.finite_rows()
    solver = ca.nlpsol("lift", "ipopt", {"x": u, "f": ca.sumsqr(r), "g": ca.mtimes(ca.DM(Hu), u)},
                       {"ipopt.print_level": 0, "print_time": False, "ipopt.sb": "yes"})
    sol = solver(x0=np.zeros(nu), lbg=-np.inf, ubg=hu)
    uu = np.asarray(sol["x"], float).reshape(-1)
    zr, vr = projection(x, uu)
    return uu, float(np.max(np.abs(np.concatenate([zr - z, vr - v])), initial=0.0))


def _linear_pair(model: Model, projection: Projection | None) -> bool:
    return bool(model.is_linear and isinstance(projection, LinearProjection))


def _lift_exact(model: Model, P: LinearProjection, x: np.ndarray, z0: np.ndarray, v0: np.ndarray,
                z1: np.ndarray, v1: np.ndarray, input_set: Polytope, state_set: Polytope
                ) -> tuple[np.ndarray, np.ndarray, float]:
    """Switch input ``u`` and auxiliary input ``w`` (both in ``input_set``) with
    ``Proj(x, u) = (z0, v0)``, ``f(x, u)`` in ``state_set`` and ``Proj(f(x, u), w) = (z1, v1)``.

    One LP (HiGHS) minimising the largest residual; returns ``(u, w, residual)``.
    """
    A, B, c = model.A, model.B, model.c  # type: ignore[attr-defined]
    nu = model.nu
    Px = np.vstack([P.Pzx, P.Pvx])
    Pu = np.vstack([P.Pzu, P.Pvu])
    xa_const = A @ x + c  # f(x, u) = xa_const + B u
    # equalities in (u, w): Pu u = (z0, v0) - off - Px x,
    #                       Px B u + Pu w = (z1, v1) - off - Px xa_const
    E = np.block([[Pu, np.zeros_like(Pu)], [Px @ B, Pu]])
    e = np.concatenate([np.concatenate([z0, v0]) - P.offset - Px @ x,
                        np.concatenate([z1, v1]) - P.offset - Px @ xa_const])
    Hx, hx = state_set.finite_rows()
    Hu, hu = input_set.finite_rows()
    m = E.shape[0]
    one = np.ones((m, 1))
    A_ub = np.block([
        [E, -one], [-E, -one],
        [Hx @ B, np.zeros((Hx.shape[0], nu)), -np.ones((Hx.shape[0], 1))],
        [Hu, np.zeros((Hu.shape[0], nu)), np.zeros((Hu.shape[0], 1))],
        [np.zeros((Hu.shape[0], nu)), Hu, np.zeros((Hu.shape[0], 1))],
    ])
    b_ub = np.concatenate([e, -e, hx - Hx @ xa_const, hu, hu])
    obj = np.zeros(2 * nu + 1)
    obj[-1] = 1.0
    res = linprog(obj, A_ub=A_ub, b_ub=b_ub, bounds=[(None, None)] * (2 * nu) + [(0, None)],
                  method="highs")
    if res.status != 0:
        return np.zeros(nu), np.zeros(nu), float("inf")
    z = np.asarray(res.x, float)
    return z[:nu], z[nu:2 * nu], float(max(z[-1], 0.0))


def _lift_exact_nlp(model: Model, P: Projection, x: np.ndarray, z0: np.ndarray, v0: np.ndarray,
                    z1: np.ndarray, v1: np.ndarray, input_set: Polytope
                    ) -> tuple[np.ndarray, np.ndarray, float]:
    """Nonlinear counterpart of :func:`_lift_exact` (least squares, IPOPT); the residual is the
    largest component of ``(Proj(x, u) - (z0, v0), Proj(f(x, u), w) - (z1, v1))``."""
    nu = model.nu
    u = ca.SX.sym("u", nu)
    w = ca.SX.sym("w", nu)
    za, va = P(ca.DM(x), u)
    zb, vb = P(model.f(ca.DM(x), u), w)
    r = ca.vertcat(za - z0, va - v0, zb - z1, vb - v1)
    Hu, hu = input_set.finite_rows()
    g = ca.vertcat(ca.mtimes(ca.DM(Hu), u), ca.mtimes(ca.DM(Hu), w))
    solver = ca.nlpsol("lift_exact", "ipopt", {"x": ca.vertcat(u, w), "f": ca.sumsqr(r), "g": g},
                       {"ipopt.print_level": 0, "print_time": False, "ipopt.sb": "yes"})
    sol = solver(x0=np.zeros(2 * nu), lbg=-np.inf, ubg=np.concatenate([hu, hu]))
    y = np.asarray(sol["x"], float).reshape(-1)
    res = np.asarray(ca.Function("r", [u, w], [r])(y[:nu], y[nu:]), float).reshape(-1)
    return y[:nu], y[nu:], float(np.max(np.abs(res), initial=0.0))


def shifted_candidate(tr: Transcription, w: np.ndarray, t: float, tol: float = 1e-7
                      ) -> ShiftedCandidate:
    """Build the candidate for the OCP at ``t + dt`` from the solution ``w`` at ``t``.

    Parameters
    ----------
    tr : Transcription
        The OCP (the same one is used at every time).
    w : numpy.ndarray
        Solution at time ``t``.
    t : float
        Absolute time of that solution.
    tol : float
        Residual below which a lift or terminal step counts as exact.
    """
    g = tr.graph
    segs = g.segments
    trajs = tr.unpack(w)
    failures: list[str] = []
    if not g.is_path:
        failures.append("the prediction graph branches (scenario tree): the shift of Prop. 3.2 is "
                        "defined for chains; the candidate reuses the first branch only")
    dt0 = segs[0].dt
    if any(abs(s.dt - dt0) > 1e-12 for s in segs):
        failures.append("stages have different sampling times: shifting by one step of stage 1 is "
                        "not one step of the later stages, so the candidate is only approximate")
    path = g.path_to_leaf()
    new: dict[int, tuple[np.ndarray, np.ndarray]] = {}
    aux: list[np.ndarray | None] = [None] * len(segs)
    t1 = t + dt0
    for pos in range(len(path) - 1, -1, -1):
        i = path[pos]
        s: Segment = segs[i]
        X, U = trajs[i]
        N = s.steps
        if pos == len(path) - 1:
            # step 3: reuse v(1..N-1), close with an input keeping the final state in Z_f
            target = s.state_set.at(t1 + s.t_offset + s.dt * N)
            if s.terminal_set is not None:
                target = target.intersect(s.terminal_set)
            v_new, res = find_input(s.model, X[:, N], s.input_set, target, s.cost.u_ref)
            if res > tol:
                failures.append(
                    f"step 3 (terminal set, (4f)) of stage {s.stage + 1} ('{s.label}'): no input in "
                    f"the input set keeps z(N)={np.round(X[:, N], 6).tolist()} in the terminal set "
                    f"at the next time; smallest violation {res:.3g}"
                )
            Xn = np.column_stack([X[:, 1:], s.model.f(X[:, N], v_new)])
            Un = np.column_stack([U[:, 1:], v_new]) if N > 0 else v_new.reshape(-1, 1)
        else:
            child_i = path[pos + 1]
            child = segs[child_i]
            xN1 = s.model.f(X[:, N], U[:, N])  # step 1: reuse u(1..N)
            zc, vc = new[child_i][0][:, 0], new[child_i][1][:, 0]
            exact = child.exact_shift and child.steps >= 2
            w_aux: np.ndarray | None = None
            if child.projection is None:  # 'continue' link of a scenario tree (reported above)
                u_sw, res = U[:, N].copy(), 0.0
            elif exact:
                # with exact_shift the new switch input must also realise the child's new node 1
                # through the finer model (the next OCP's exact-shift rows): one joint LP
                Xc, Uc = new[child_i]
                if _linear_pair(s.model, child.projection):
                    X_after = s.state_set.at(t1 + s.t_offset + s.dt * (N + 1))
                    u_sw, w_aux, res = _lift_exact(s.model, child.projection, xN1, zc, vc,  # type: ignore[arg-type]
                                                   Xc[:, 1], Uc[:, 1], s.input_set, X_after)
                else:
                    u_sw, w_aux, res = _lift_exact_nlp(s.model, child.projection, xN1, zc, vc,
                                                       Xc[:, 1], Uc[:, 1], s.input_set)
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
            else:
                u_sw, res = lift_input(child.projection, xN1, zc, vc, s.input_set)  # type: ignore[arg-type]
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
            Xn = np.column_stack([X[:, 1:], xN1])
            Un = np.column_stack([U[:, 1:], u_sw])
            if exact and child.projection is not None:
                aux[child_i] = w_aux
        new[i] = (Xn, Un)
    full = [new.get(i, trajs[i]) for i in range(len(segs))]
    wc = tr.pack(full, aux)
    X0, U0 = trajs[0]
    # nominal plant successor: x(1) of the first segment, or f(x(0), u(0)) when the first segment
    # is a scenario tree's root (no steps of its own)
    x_next = X0[:, 1].copy() if X0.shape[1] > 1 else segs[0].model.f(X0[:, 0], U0[:, 0])
    return ShiftedCandidate(w=wc, x_next=np.asarray(x_next, float), failures=failures)
