"""Transcribe a :class:`~mgmpc.graph.PredictionGraph` once into a parametric NLP.

The result is CasADi symbolic data ``min f(w, p) s.t. lbg(t) <= g(w, p) <= ubg(t)`` with ``p`` the
measured state. Time-varying sets (obstacle windows) enter only through ``ubg(t)``, so nothing is
rebuilt in the control loop. Both back ends read this one transcription: the CasADi back end hands
it to IPOPT, the QP back end extracts its (constant) Hessian and Jacobians.

Every constraint row carries a label (stage, step, time, constraint name) so that an infeasible OCP
can say which constraints conflict.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass
from typing import Any

import casadi as ca
import numpy as np

from mgmpc.casadi_buffer import BufferedFunction
from mgmpc.cost import NormBound, SoftPenalty
from mgmpc.graph import PredictionGraph, Segment
from mgmpc.sets import TimeVaryingSet
from mgmpc.sets.timevarying import within

__all__ = ["Transcription", "ConstraintBlock", "ConeRow", "NormTerm", "SegmentLayout",
           "TimeVaryingRows", "VariableBounds",
           "RowGroups", "row_name"]


def row_name(a: np.ndarray, bound: float, names: tuple[str, ...]) -> str:
    """Human-readable form of the row ``a . x <= bound`` (``px <= 30``, ``py >= 0.5``)."""
    nz = np.flatnonzero(np.abs(a) > 1e-12)
    if nz.size == 1:
        k = int(nz[0])
        val = bound / a[k] + 0.0  # + 0.0: no "-0" for a zero bound
        return f"{names[k]} {'<=' if a[k] > 0 else '>='} {val:.6g}"
    terms = " + ".join(f"{a[k]:.3g}*{names[k]}" for k in nz)
    return f"{terms} <= {bound:.6g}"


@dataclass
class SegmentLayout:
    """Where a segment's variables sit in the decision vector ``w``."""

    X: np.ndarray  # (nx, N+1) indices into w
    U: np.ndarray  # (nu, N or N+1) indices into w
    W: np.ndarray | None  # (nu_parent,) exact-shift auxiliary input of the parent model


@dataclass(frozen=True)
class ConeRow:
    """Row ``row`` of ``g`` is the second-order cone ``||w[cols] + m||_2 <= radius``, written in
    ``g`` as ``||w[cols] + m||^2 <= radius^2`` (smooth, so every back end can evaluate it and the
    controller verifies it like every other row); conic back ends read this record instead."""

    row: int
    cols: np.ndarray
    m: np.ndarray
    radius: float
    segment: int


@dataclass(frozen=True)
class NormTerm:
    """A cost term ``weight * ||w[cols] + m||_p`` (``p`` 1 or inf), kept out of ``f`` (not
    smooth): conic back ends add it, the others refuse a transcription that has one."""

    cols: np.ndarray
    m: np.ndarray
    p: float
    weight: float
    segment: int


@dataclass
class ConstraintBlock:
    """A group of constraint rows with what they mean."""

    start: int
    size: int
    kind: str  # initial | dynamics | state | input | terminal | link | exact-shift
    segment: int
    nodes: np.ndarray  # node index per row (-1 when not tied to a node)
    H: np.ndarray | None  # rows of the set (for labels), None for equalities
    names: tuple[str, ...]


@dataclass(frozen=True)
class TimeVaryingRows:
    """Flat description of every time-varying constraint row (built once, read by ``bounds``).

    Row ``rows[k]`` has upper bound ``h[k]`` while ``t_lo[k] <= t + offset[k] <= t_hi[k]``
    (window ends already widened by the tolerance of :meth:`TimeVaryingSet.rhs`; base rows have
    ``t_lo = -inf``, ``t_hi = inf``) and ``+inf`` otherwise.
    """

    rows: np.ndarray
    h: np.ndarray
    t_lo: np.ndarray
    t_hi: np.ndarray
    offset: np.ndarray


@dataclass(frozen=True)
class RowGroups:
    """Rows of ``g`` gathered into groups whose bounds intersect: ``lo[k] <= e_k <= hi[k]``.

    Row ``rows[i]`` is ``scale[i] * e_k`` for the group ``k = targets[j]`` that it falls in
    (``starts[j] <= i < starts[j + 1]``), so its bounds divided by ``scale[i]`` (swapped when
    negative) bound ``e_k``; :meth:`intersect` takes the tightest per group.
    """

    rows: np.ndarray
    scale: np.ndarray
    targets: np.ndarray
    starts: np.ndarray

    def intersect(self, lbg: np.ndarray, ubg: np.ndarray, n: int) -> tuple[np.ndarray, np.ndarray]:
        """``(lo, hi)`` of length ``n`` (``-inf``/``inf`` for targets without rows).

        Parameters
        ----------
        lbg, ubg : numpy.ndarray
            Bounds of every row of ``g``.
        n : int
            Number of targets.

        Returns
        -------
        tuple of numpy.ndarray
            The intersected bounds per target.
        """
        lo, hi = np.full(n, -np.inf), np.full(n, np.inf)
        if self.rows.size:
            c = self.scale
            a, b = lbg[self.rows] / c, ubg[self.rows] / c
            pos = c > 0
            lo[self.targets] = np.maximum.reduceat(np.where(pos, a, b), self.starts)
            hi[self.targets] = np.minimum.reduceat(np.where(pos, b, a), self.starts)
        return lo, hi


@dataclass(frozen=True)
class VariableBounds:
    """The OCP as a solver with variable bounds sees it (:meth:`Transcription.variable_bounds`).

    - Every row ``c * w[k]`` (``c`` constant, no ``p``, no constant term) is a bound on ``w[k]``
      (``bounds``; targets are variable indices).
    - The other rows are gathered into ``rest``: linear inequality rows that are multiples of one
      another (``x <= 3``, ``-x <= 3``, an obstacle window on the same ``x``) become one two-sided
      row, placed where the first of them was; every other row stays as it is.

    The transcription keeps every row, so verification, labels, the QP back end and the checker see
    the OCP unchanged; only what a solver is handed changes.

    Attributes
    ----------
    bounds : RowGroups
        Rows that bound one variable, grouped by variable.
    rest : RowGroups
        The remaining rows, grouped into the solver's constraint rows (targets ``0..n_rest-1``).
    rest_rows : numpy.ndarray
        The row of ``g`` that stands for each solver row (the first of its group).
    rest_scale : numpy.ndarray
        Its scale: solver row ``k`` is ``g[rest_rows[k]] / rest_scale[k]``.
    """

    bounds: RowGroups
    rest: RowGroups
    rest_rows: np.ndarray
    rest_scale: np.ndarray


def _groups(rows: np.ndarray, keys: np.ndarray, scale: np.ndarray) -> RowGroups:
    """Rows sorted by group key (stable), with where each group starts."""
    order = np.argsort(keys, kind="stable")
    rows, keys, scale = rows[order], keys[order], scale[order]
    starts = np.flatnonzero(np.r_[True, keys[1:] != keys[:-1]]) if keys.size else keys
    return RowGroups(rows, scale, keys[starts], starts)


class Transcription:
    """The NLP of a prediction graph, built once.

    Parameters
    ----------
    graph : PredictionGraph
        What to transcribe.

    Attributes
    ----------
    w, p : casadi.SX
        Decision vector and parameter (the measured state of the first stage).
    f, g : casadi.SX
        Objective and constraint expressions.
    lbg, ubg : numpy.ndarray
        Time-invariant bounds; :meth:`bounds` adds the time-varying ones.
    """

    def __init__(self, graph: PredictionGraph) -> None:
        self.graph = graph
        segs = graph.segments
        self.nx0 = segs[0].model.nx
        self.p = ca.SX.sym("x0", self.nx0)
        self._layout()
        self._start_rows()
        self.weights = self._effective_weights(segs)
        cost = ca.SX(0)
        for i, s in enumerate(segs):
            self._add_link_rows(i, s)
            self._add_dynamics(i, s)
            first = self._first_constrained_node(s)
            self._add_state_rows(i, s, first)
            self._add_input_rows(i, s)
            self._conic(i, s, first)
            self._add_terminal(i, s)
            cost += self.weights[i] * self._segment_cost(i, s)
        self._finish(cost)

    # ------------------------------------------------------------------ the decision vector
    def _layout(self) -> None:
        """Place every segment's states, inputs and exact-shift auxiliary input in ``w``."""
        segs = self.graph.segments
        self.layouts: list[SegmentLayout] = []
        n = 0
        for i, s in enumerate(segs):
            nxs, nus = s.model.nx, s.model.nu
            nU = s.steps + (1 if self.graph.has_switch_input(i) else 0)
            X = np.arange(n, n + nxs * (s.steps + 1)).reshape(s.steps + 1, nxs).T
            n += X.size
            U = np.arange(n, n + nus * nU).reshape(nU, nus).T
            n += U.size
            W = None
            if s.link == "project" and s.exact_shift:
                pm = segs[s.parent].model  # type: ignore[index]
                W = np.arange(n, n + pm.nu)
                n += pm.nu
            self.layouts.append(SegmentLayout(X, U, W))
        self.nw = n
        self.w = ca.SX.sym("w", n)
        self._X = [self._mat(L.X) for L in self.layouts]
        self._U = [self._mat(L.U) for L in self.layouts]

    def _start_rows(self) -> None:
        """Empty row groups: constraints, soft rows (slacks appended to ``w`` at the end), cones
        and norm terms."""
        self.blocks: list[ConstraintBlock] = []
        self._g: list[ca.SX] = []
        self._lb: list[np.ndarray] = []
        self._ub: list[np.ndarray] = []
        self._tv: list[tuple[np.ndarray, TimeVaryingSet, np.ndarray, np.ndarray]] = []
        self._nrows = 0
        self._slacks: list[ca.SX] = []
        self._soft_cost = ca.SX(0)
        self.soft_rows: list[int] = []
        self.cones: list[ConeRow] = []
        self.norm_terms: list[NormTerm] = []

    # ------------------------------------------------------------------ rows per constraint kind
    def _add_link_rows(self, i: int, s: Segment) -> None:
        """The initial condition of the root, or the link to the parent (project (4d) with its
        exact-shift rows, or continue along a scenario-tree branch)."""
        X, names_x, names_u = self._X[i], s.model.states, s.model.inputs
        if s.link == "initial":
            self._add_initial(i, s)
            return
        p_seg = self.graph.segments[s.parent]  # type: ignore[index]
        Xp, Up = self._X[s.parent], self._U[s.parent]  # type: ignore[index]
        if s.link == "project":
            z, v = s.projection(Xp[:, -1], Up[:, -1])  # type: ignore[misc]
            self._eq(ca.vertcat(X[:, 0] - z, self._U[i][:, 0] - v), "link", i, 0,
                     names_x + names_u)
            if s.exact_shift:
                self._add_exact_shift(i, s)
        else:  # continue (scenario tree branch)
            d = self._dist(s, 0)
            self._eq(X[:, 0] - p_seg.model.f(Xp[:, -1], Up[:, -1]) - d, "link", i, 0, names_x)

    def _add_initial(self, i: int, s: Segment) -> None:
        """``x(0) = x0``, or ``x0 - x(0)`` in the initial tube."""
        X = self._X[i]
        if s.initial_tube is None:
            self._eq(X[:, 0] - self.p, "initial", i, 0, s.model.states)
        else:
            T = s.initial_tube.set
            self._ineq(ca.mtimes(ca.DM(T.H), self.p - X[:, 0]), T.h, "initial", i,
                       np.zeros(T.n_constraints, int), T.H, s.model.states)

    def _add_exact_shift(self, i: int, s: Segment) -> None:
        """The exact-shift rows of a project link: the finer model's successor of the switch
        state under the auxiliary input projects onto node 1, inside the parent's sets."""
        parent = s.parent
        p_seg = self.graph.segments[parent]  # type: ignore[index]
        Xp, Up = self._X[parent], self._U[parent]  # type: ignore[index]
        Wv = self.w[self.layouts[i].W]  # type: ignore[index]
        # the finer model's successor of the switch state: along a scenario-tree
        # leaf the realisation is held, so it carries the leaf's disturbance like
        # every other step of the leaf (zero for an undisturbed parent)
        xs = p_seg.model.f(Xp[:, -1], Up[:, -1]) + self._dist(p_seg, p_seg.steps)
        z1, v1 = s.projection(xs, Wv)  # type: ignore[misc]
        self._eq(ca.vertcat(self._X[i][:, 1] - z1, self._U[i][:, 1] - v1), "exact-shift", i, 1,
                 s.model.states + s.model.inputs)
        # rows on the finer model's successor: they belong to the parent's node N+1
        # (labels and diagnostics must give that stage, step and time)
        self._state_rows(xs, p_seg.state_set, parent, np.array([p_seg.steps + 1]),
                         p_seg, p_seg.model.states, kind="exact-shift")
        Up_set = p_seg.input_set
        self._ineq(ca.mtimes(ca.DM(Up_set.H), Wv), Up_set.h, "exact-shift", parent,
                   np.full(Up_set.n_constraints, p_seg.steps + 1), Up_set.H,
                   p_seg.model.inputs)

    def _add_dynamics(self, i: int, s: Segment) -> None:
        """``x(j+1) = f(x(j), u(j)) + d`` for every step, through ``casadi_function().map(N)``."""
        X, U, m, N = self._X[i], self._U[i], s.model, s.steps
        if N == 0:
            return
        F = m.casadi_function().map(N)
        D = ca.DM(np.zeros((m.nx, N)) if s.disturbance is None else
                  np.broadcast_to(np.asarray(s.disturbance, float).reshape(m.nx, -1),
                                  (m.nx, N)))
        self._eq(ca.vec(X[:, 1:] - F(X[:, :N], U[:, :N]) - D), "dynamics", i,
                 np.repeat(np.arange(1, N + 1), m.nx), m.states * N)

    @staticmethod
    def _first_constrained_node(s: Segment) -> int:
        """Node 0 of the root is the measurement (not constrained) unless there is a tube."""
        return 1 if (s.link == "initial" and s.initial_tube is None) else 0

    def _add_state_rows(self, i: int, s: Segment, first: int) -> None:
        """The (time-varying) state set on every node from ``first`` on."""
        nodes = np.arange(first, s.steps + 1)
        if nodes.size:
            self._state_rows(self._X[i][:, first:], s.state_set, i, nodes, s, s.model.states,
                             kind="state")

    def _add_input_rows(self, i: int, s: Segment) -> None:
        """The input set on every input of the segment (the switch input included)."""
        U, Uset = self._U[i], s.input_set
        if Uset.n_constraints and U.shape[1]:
            Hu, hu = Uset.finite_rows()
            self._ineq(ca.vec(ca.mtimes(ca.DM(Hu), U)), np.tile(hu, U.shape[1]),
                       "input", i, np.repeat(np.arange(U.shape[1]), Hu.shape[0]),
                       np.tile(Hu, (U.shape[1], 1)), s.model.inputs)

    def _add_terminal(self, i: int, s: Segment) -> None:
        """On a leaf: the terminal set on the last node, then the terminal balls (cones)."""
        if self.graph.children(i):
            return
        N = s.steps
        if s.terminal_set is not None:
            Hf, hf = s.terminal_set.finite_rows()
            self._ineq(ca.mtimes(ca.DM(Hf), self._X[i][:, -1]), hf, "terminal", i,
                       np.full(hf.size, N), Hf, s.model.states)
        for nb in s.terminal_norms:
            cols = self.layouts[i].X[np.asarray(nb.index, int), -1:]
            self._cone_rows(i, nb, cols, np.array([N]), f"terminal {nb.describe()}")

    def _segment_cost(self, i: int, s: Segment) -> ca.SX:
        """Stage costs of the segment plus, at its last node, the stage cost when it continues
        into scenario-tree branches, otherwise the terminal cost (before the tree weight)."""
        X, U, c, N = self._X[i], self._U[i], s.cost, s.steps
        seg_cost = ca.SX(0)
        for j in range(N):
            seg_cost += c.stage(X[:, j], U[:, j])
        kids = self.graph.children(i)
        if kids and all(self.graph.segments[k].link == "continue" for k in kids):
            seg_cost += c.stage(X[:, N], U[:, N])
        else:
            seg_cost += c.terminal(X[:, N])
        return seg_cost

    def _finish(self, cost: ca.SX) -> None:
        """Append the slacks to ``w``, assemble ``f``, ``g`` and the bounds, flatten the
        time-varying rows, and build the window-activity pattern and the evaluators."""
        if self._slacks:
            self.slack_index = np.arange(self.nw, self.nw + sum(v.shape[0] for v in self._slacks))
            self.w = ca.vertcat(self.w, *self._slacks)
            self.nw = self.w.shape[0]
        else:
            self.slack_index = np.zeros(0, int)
        self.f = cost + self._soft_cost
        self._soft_set = frozenset(self.soft_rows)
        self._refs = self._reference_layout()
        self.g = ca.vertcat(*self._g) if self._g else ca.SX(0, 1)
        self.lbg = np.concatenate(self._lb) if self._lb else np.zeros(0)
        self.ubg = np.concatenate(self._ub) if self._ub else np.zeros(0)
        self.ng = self.g.shape[0]
        self.tv = self._flatten_tv()
        # activity pattern of the windows: t + offset >= t_lo and -(t + offset) >= -t_hi, as
        # one comparison over the distinct (offset, t_lo, t_hi) of the window rows
        tv = self.tv
        win = np.isfinite(tv.t_lo) | np.isfinite(tv.t_hi)
        trip = np.unique(np.c_[tv.offset[win], tv.t_lo[win], tv.t_hi[win]], axis=0)
        k = trip.shape[0]
        self._pat_sign = np.r_[np.ones(k), -np.ones(k)]
        self._pat_off = np.r_[trip[:, 0], -trip[:, 0]]
        self._pat_bnd = np.r_[trip[:, 1], -trip[:, 2]]
        # constraints(): into preallocated buffers (0.065 -> 0.01 ms for the vehicle's 517 rows)
        self._g_buf = BufferedFunction(ca.Function("g_dense", [self.w, self.p],
                                                   [ca.densify(self.g)]))
        self._eval_f = ca.Function("f", [self.w, self.p], [self.f])
        self._vb: VariableBounds | None = None
        self._derived: dict[str, Any] = {}

    # ------------------------------------------------------------------ building helpers
    @staticmethod
    def _effective_weights(segs: list[Segment]) -> np.ndarray:
        """Weight of each segment's cost: its own ``weight`` (relative to its stage's root) times
        the weight of the segment its stage hangs from (a later stage replicated below a
        scenario-tree leaf inherits the leaf's probability). All ones for a chain."""
        factor = np.ones(len(segs))
        eff = np.ones(len(segs))
        for i, s in enumerate(segs):
            if s.parent is not None:
                factor[i] = eff[s.parent] if s.link == "project" else factor[s.parent]
            eff[i] = s.weight * factor[i]
        return eff

    def _mat(self, idx: np.ndarray) -> ca.SX:
        if idx.size == 0:
            return ca.SX(idx.shape[0], 0)
        # one indexing call, then column-major reshape: the same symbols as element by element
        return ca.reshape(self.w[idx.ravel(order="F").tolist()], idx.shape[0], idx.shape[1])

    @staticmethod
    def _dist(s: Segment, j: int) -> ca.DM:
        if s.disturbance is None:
            return ca.DM.zeros(s.model.nx)
        d = np.asarray(s.disturbance, float).reshape(s.model.nx, -1)
        return ca.DM(d[:, min(j, d.shape[1] - 1)])

    def _push(self, expr: ca.SX, lb: np.ndarray, ub: np.ndarray, kind: str, seg: int,
              nodes: np.ndarray | int, H: np.ndarray | None, names: tuple[str, ...]) -> int:
        size = expr.shape[0]
        nodes_arr = np.broadcast_to(np.asarray(nodes, int), (size,)).copy()
        self.blocks.append(ConstraintBlock(self._nrows, size, kind, seg, nodes_arr, H, names))
        self._g.append(expr)
        self._lb.append(np.asarray(lb, float).reshape(size))
        self._ub.append(np.asarray(ub, float).reshape(size))
        start = self._nrows
        self._nrows += size
        return start

    def _eq(self, expr: ca.SX, kind: str, seg: int, nodes: np.ndarray | int,
            names: tuple[str, ...]) -> None:
        z = np.zeros(expr.shape[0])
        self._push(expr, z, z, kind, seg, nodes, None, names)

    def _ineq(self, expr: ca.SX, ub: np.ndarray, kind: str, seg: int, nodes: np.ndarray,
              H: np.ndarray, names: tuple[str, ...]) -> None:
        self._push(expr, np.full(expr.shape[0], -np.inf), ub, kind, seg, nodes, H, names)

    def _state_rows(self, Xn: ca.SX, S: TimeVaryingSet, seg: int, nodes: np.ndarray,
                    owner: Segment, names: tuple[str, ...], *, kind: str) -> None:
        H_all, h_all, _ = S.stacked()
        keep = np.isfinite(h_all)  # a row with h = +inf never constrains (e.g. px <= inf in a window)
        if not keep.any():
            return
        H = H_all[keep]
        M = H.shape[0]
        expr = ca.vec(ca.mtimes(ca.DM(H), Xn))
        offsets = owner.t_offset + owner.dt * nodes.astype(float)
        ub = S.rhs(offsets)[:, keep].ravel()  # placeholder for t = 0, replaced in bounds()
        pens = self._penalties(S, keep, owner, names)
        soft = np.tile([p is not None for p in pens], nodes.size)
        if soft.any():
            expr = self._soften(expr, soft, np.tile(np.array(pens, dtype=object), nodes.size), seg,
                                np.repeat(nodes, M))
        start = self._push(expr, np.full(expr.shape[0], -np.inf), ub, kind, seg,
                           np.repeat(nodes, M), np.tile(H, (nodes.size, 1)), names)
        self.soft_rows.extend((start + np.flatnonzero(soft)).tolist())
        self._tv.append((np.arange(start, start + expr.shape[0]), S, offsets, keep))

    # ------------------------------------------------------------------ soft rows, cones, norms
    @staticmethod
    def _penalties(S: TimeVaryingSet, keep: np.ndarray, owner: Segment, names: tuple[str, ...]
                   ) -> list[SoftPenalty | None]:
        """Per kept row of ``S`` the penalty that makes it soft (None: hard), from the owner's
        cost: ``soft_states`` for base rows (only rows on ``soft_state_names`` when given),
        ``soft_windows[j]`` for the rows of window ``j``."""
        c = owner.cost
        H_all, _, own = S.stacked()
        sel = np.array([not c.soft_state_names or n in c.soft_state_names for n in names])
        out: list[SoftPenalty | None] = []
        for k in np.flatnonzero(keep):
            j = int(own[k])
            if j < 0:
                on_sel = not np.any(np.abs(H_all[k][~sel]) > 0)
                out.append(c.soft_states if on_sel else None)
            else:
                out.append(c.soft_windows[j] if j < len(c.soft_windows) else None)
        return out

    def _soften(self, expr: ca.SX, soft: np.ndarray, pens: np.ndarray, seg: int,
                nodes: np.ndarray) -> ca.SX:
        """``expr - s`` on the soft rows with new slacks ``s >= 0`` (rows of kind ``slack``, at
        the nodes of the rows they relax) and their penalties (times the segment's weight) added
        to the cost."""
        k = int(soft.sum())
        sl = ca.SX.sym(f"slack{len(self._slacks)}", k)
        self._slacks.append(sl)
        where = np.flatnonzero(soft)
        E = np.zeros((expr.shape[0], k))
        E[where, np.arange(k)] = 1.0
        for pen in {id(p): p for p in pens[where]}.values():  # one term per distinct penalty
            mine = [j for j, r in enumerate(where) if pens[r] is pen]
            self._soft_cost += self.weights[seg] * pen.penalty(sl[mine])
        names = tuple(f"slack[{len(self.soft_rows) + j}]" for j in range(k))
        self._push(-sl, np.full(k, -np.inf), np.zeros(k), "slack", seg, nodes[where], -np.eye(k),
                   names)
        return expr - ca.mtimes(ca.DM(E), sl)

    def _conic(self, i: int, s: Segment, first: int) -> None:
        """Rows of the segment's norm bounds (one per node) and its norm cost terms."""
        L, c = self.layouts[i], s.cost
        for nb in c.norm_bounds:
            idx = np.asarray(nb.index, int)
            cols_all = (L.X[:, first:] if nb.on == "states" else L.U)[idx]
            nodes = np.arange(first, s.steps + 1) if nb.on == "states" else np.arange(L.U.shape[1])
            self._cone_rows(i, nb, cols_all, nodes, nb.describe())
        for nc in c.norm_costs:
            idx = np.asarray(nc.index, int)
            ref = np.asarray(nc.ref, float) if nc.ref else np.zeros(idx.size)
            M = L.X if nc.on == "states" else L.U
            for j in range(s.steps):
                self.norm_terms.append(NormTerm(M[idx, j].copy(), -ref, float(nc.p),
                                                self.weights[i] * nc.weight, i))

    def _cone_rows(self, i: int, nb: NormBound, cols_all: np.ndarray, nodes: np.ndarray,
                   label: str) -> None:
        """One row ``||w[cols_all[:, j]] - centre||^2 <= radius^2`` per column (node), recorded
        as a :class:`ConeRow`."""
        m = -nb.centre
        exprs = [ca.sumsqr(self.w[[int(q) for q in cols_all[:, j]]] + ca.DM(m))
                 for j in range(cols_all.shape[1])]
        if not exprs:
            return
        start = self._push(ca.vertcat(*exprs), np.full(len(exprs), -np.inf),
                           np.full(len(exprs), nb.radius ** 2), "norm-bound", i, nodes, None,
                           (label,))
        self.cones.extend(ConeRow(start + j, cols_all[:, j].copy(), m, nb.radius, i)
                          for j in range(len(exprs)))

    def slack(self, wv: np.ndarray) -> np.ndarray:
        """The slacks of the soft rows in ``wv`` (empty without soft constraints).

        Parameters
        ----------
        wv : numpy.ndarray
            Decision vector.

        Returns
        -------
        numpy.ndarray
        """
        return np.asarray(wv, float)[self.slack_index]

    # ------------------------------------------------------------------ references by time
    def _reference_layout(self) -> list[tuple[np.ndarray, np.ndarray, np.ndarray, float,
                                              np.ndarray, Callable[[np.ndarray], np.ndarray]]]:
        """Per segment with a time-varying reference: (state columns (N+1, nx), node offsets,
        weights (N+1, nx, nx), segment weight, the constant x_ref, the reference function)."""
        out = []
        g = self.graph
        for i, s in enumerate(g.segments):
            c = s.cost
            if c.x_ref_t is None:
                continue
            N = s.steps
            kids = g.children(i)
            last = c.Q if kids and all(g.segments[k].link == "continue" for k in kids) else c.P
            W = np.stack([c.Q] * N + [last])
            out.append((self.layouts[i].X.T, s.node_times(), W, float(self.weights[i]),
                        np.asarray(c.x_ref, float), c.x_ref_t))
        return out

    @property
    def has_references(self) -> bool:
        """Some stage tracks a reference that changes with time (:meth:`reference_terms`)."""
        return bool(self._refs)

    def reference_terms(self, t: float) -> tuple[np.ndarray, float]:
        """``(c, k)``: at time ``t`` the objective is ``f(w, x0) + c'w + k``.

        A time-varying reference ``r = x_ref + delta`` turns each term ``(x - r)'W(x - r)`` into
        the constant-reference one (in ``f``) minus ``2 delta'W x`` plus
        ``2 delta'W x_ref + delta'W delta``; so every back end that takes a linear cost term
        tracks it, and nothing is rebuilt.

        Parameters
        ----------
        t : float
            Absolute time of the OCP.

        Returns
        -------
        tuple
            ``c`` of length ``nw`` and the constant ``k``.
        """
        c = np.zeros(self.nw)
        k = 0.0
        for cols, offsets, W, weight, x_ref, fn in self._refs:
            delta = np.asarray(fn(t + offsets), dtype=float) - x_ref
            Wd = np.einsum("jab,jb->ja", W, delta)
            c[cols] += -2.0 * weight * Wd
            k += weight * float(np.sum(Wd * (2.0 * x_ref + delta)))
        return c, k

    def objective_at(self, wv: np.ndarray, x0: np.ndarray, t: float) -> float:
        """The objective at time ``t``: :meth:`objective` plus the reference terms.

        Parameters
        ----------
        wv : numpy.ndarray
            Decision vector.
        x0 : numpy.ndarray
            Measured state.
        t : float
            Absolute time.

        Returns
        -------
        float
        """
        f = self.objective(wv, x0)
        if not self._refs:
            return f
        c, k = self.reference_terms(t)
        return f + float(c @ np.asarray(wv, float)) + k

    def fill_slack(self, wv: np.ndarray, x0: np.ndarray, t: float) -> np.ndarray:
        """``wv`` with each soft row's slack set to the excess of the row without it (0 when it
        holds): the smallest slacks that make every soft row hold.

        Parameters
        ----------
        wv : numpy.ndarray
            Decision vector (its slacks are replaced).
        x0 : numpy.ndarray
            Measured state.
        t : float
            Absolute time of the OCP.

        Returns
        -------
        numpy.ndarray
            A copy.
        """
        out = np.array(wv, dtype=float)
        out[self.slack_index] = 0.0
        g = self.constraints(out, x0)[self.soft_rows]
        ub = self.bounds(t)[1][self.soft_rows]
        out[self.slack_index] = np.maximum(g - ub, 0.0)
        return out

    def features(self) -> dict[str, list[str]]:
        """What the OCP uses beyond a QP with hard polytopic rows, with where (for refusals):
        ``{"norm-bound": ["stage 2 ('coarse')"], "norm-cost": [...], "soft": [...]}``.

        Returns
        -------
        dict of str to list of str
        """
        def where(i: int) -> str:
            seg = self.graph.segments[i]
            return f"stage {seg.stage + 1} ('{seg.label}')"

        out: dict[str, list[str]] = {}
        for key, items in (("norm-bound", [c.segment for c in self.cones]),
                           ("norm-cost", [n.segment for n in self.norm_terms])):
            if items:
                out[key] = list(dict.fromkeys(where(i) for i in items))
        if self.soft_rows:
            out["soft"] = list(dict.fromkeys(where(b.segment) for b in self.blocks
                                             if b.kind == "slack"))
        return out

    def _flatten_tv(self) -> TimeVaryingRows:
        """Concatenate the time-varying blocks into flat arrays; each row's interval of activity
        is the set's own (:meth:`~mgmpc.sets.TimeVaryingSet.row_intervals`, the rule of
        ``S.rhs``)."""
        parts: list[tuple[np.ndarray, ...]] = []
        for rows, S, offsets, keep in self._tv:
            _, h_all, _ = S.stacked()
            lo, hi = S.row_intervals()
            h_all, lo, hi = h_all[keep], lo[keep], hi[keep]
            T = offsets.size
            parts.append((rows, np.tile(h_all, T), np.tile(lo, T), np.tile(hi, T),
                          np.repeat(offsets, h_all.size)))
        if not parts:
            e = np.zeros(0)
            return TimeVaryingRows(np.zeros(0, int), e, e, e, e)
        cols = [np.concatenate(c) for c in zip(*parts, strict=True)]
        return TimeVaryingRows(cols[0].astype(int), *cols[1:])

    # ------------------------------------------------------------------ run-time API
    def pattern(self, t: float) -> bytes:
        """Which time windows are active at time ``t``, as a dictionary key: the bounds
        (:meth:`bounds`) depend on ``t`` only through it, so a back end may cache per pattern."""
        return (self._pat_sign * t + self._pat_off >= self._pat_bnd).tobytes()

    def bounds(self, t: float) -> tuple[np.ndarray, np.ndarray]:
        """``(lbg, ubg)`` for the OCP solved at absolute time ``t`` (one vectorised update)."""
        tv = self.tv
        ubg = self.ubg.copy()
        tt = t + tv.offset
        ubg[tv.rows] = np.where(within(tt, tv.t_lo, tv.t_hi), tv.h, np.inf)
        return self.lbg, ubg

    def derived(self) -> dict[str, Any]:
        """The cache of objects built from this transcription alone, by name (a back end's
        solvers, which are pure functions of the NLP and their options): it lives and dies with
        the transcription, and the same dict is returned on every call.

        Returns
        -------
        dict
            Empty at first; callers keep their entries under their own keys.
        """
        return self._derived

    def variable_bounds(self) -> VariableBounds:
        """The OCP with variable bounds (:class:`VariableBounds`), found once from the
        Jacobian's structure and cached."""
        if self._vb is not None:
            return self._vb
        wp = ca.vertcat(self.w, self.p)
        J = ca.jacobian(self.g, wp)
        g0, Jn = ca.Function("mgmpc_rows_at_zero", [self.w, self.p], [self.g, J])(
            np.zeros(self.nw), np.zeros(self.nx0))
        g0, Jn = np.asarray(g0, float).reshape(-1), ca.DM(Jn)
        rr, cc = (np.asarray(a, int) for a in J.sparsity().get_triplet())
        if Jn.sparsity() == J.sparsity():  # outputs keep the expression's sparsity
            vals = np.asarray(Jn.nonzeros(), float)
        else:
            vals = np.asarray([float(Jn[int(r), int(c)]) for r, c in zip(rr, cc, strict=True)])
        # a nonzero of J that itself depends on (w, p) makes its row nonlinear
        nonconst = np.zeros(rr.size, bool)
        if J.nnz() and ca.depends_on(J, wp):
            dep = ca.jacobian_sparsity(J.nz[:], wp).get_triplet()[0]  # the pattern only
            nonconst[np.unique(np.asarray(dep, int))] = True
        ng = self.ng
        linear = np.bincount(rr[nonconst], minlength=ng) == 0
        nnz = np.bincount(rr, minlength=ng)
        on_p = np.bincount(rr[cc >= self.nw], minlength=ng) > 0
        first = np.full(ng, -1)
        first[rr[::-1]] = np.arange(rr.size)[::-1]
        lead = np.where(first >= 0, vals[np.maximum(first, 0)], 0.0)
        single = (nnz == 1) & linear & ~on_p & (g0 == 0.0) & (lead != 0.0)
        b_rows = np.flatnonzero(single)
        bounds = _groups(b_rows, cc[first[b_rows]], lead[b_rows])
        # the rest: linear inequality rows with proportional coefficients (and offsets) merged
        rest = np.flatnonzero(~single)
        ineq = self.lbg != self.ubg
        ineq[self.tv.rows] = True
        key = np.arange(ng)
        scale = np.ones(ng)
        seen: dict[tuple[bytes, bytes], int] = {}
        rows_of = np.split(np.arange(rr.size), np.cumsum(nnz)[:-1]) if ng else []
        csr = np.argsort(rr, kind="stable")  # nonzeros row by row
        for i in rest:  # build time only
            if not (ineq[i] and linear[i] and nnz[i]):
                continue
            nz = csr[rows_of[i]]
            c = vals[nz]
            lead_c = c[np.argmax(np.abs(c) > 1e-15 * np.abs(c).max())]
            k = (cc[nz].tobytes(), np.round(np.r_[c, g0[i]] / lead_c, 12).tobytes())
            j = seen.setdefault(k, int(i))
            key[i], scale[i] = j, lead_c
        reps, pos, size = np.unique(key[rest], return_inverse=True, return_counts=True)
        pos = pos.reshape(-1)
        alone = rest[size[pos] == 1]
        scale[alone] = 1.0  # a row without partners is handed over as it is
        # g[i] = scale[i] * e with e = g[rep] / scale[rep], the solver's row
        self._vb = VariableBounds(bounds, _groups(rest, pos, scale[rest]), reps, scale[reps])
        return self._vb

    def box_bounds(self, lbg: np.ndarray, ubg: np.ndarray
                   ) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
        """``(lbw, ubw, lb_rest, ub_rest)``: the bounds a solver with variable bounds gets.

        Parameters
        ----------
        lbg, ubg : numpy.ndarray
            Row bounds, e.g. from :meth:`bounds` (infinite where absent).

        Returns
        -------
        tuple of numpy.ndarray
            Variable bounds (length ``nw``) and the bounds of the solver's rows
            (:attr:`VariableBounds.rest_rows`), each the tightest of the rows it stands for.
        """
        vb = self.variable_bounds()
        lbw, ubw = vb.bounds.intersect(lbg, ubg, self.nw)
        lbr, ubr = vb.rest.intersect(lbg, ubg, vb.rest_rows.size)
        return lbw, ubw, lbr, ubr

    def constraints(self, wv: np.ndarray, x0: np.ndarray) -> np.ndarray:
        """``g(w, x0)`` as numbers."""
        return self._g_buf(wv, x0)[0]

    def objective(self, wv: np.ndarray, x0: np.ndarray) -> float:
        """``f(w, x0)`` as a number."""
        return float(self._eval_f(wv, x0))

    def violation(self, wv: np.ndarray, x0: np.ndarray, t: float) -> np.ndarray:
        """Per-row violation ``max(lbg - g, g - ubg, 0)`` at time ``t``; a NaN row value is a
        violation of ``inf`` (never of 0)."""
        from mgmpc.verification import row_violations

        lbg, ubg = self.bounds(t)
        return row_violations(self.constraints(wv, x0), lbg, ubg)[0]

    def label(self, row: int, t: float, ubg: np.ndarray | None = None) -> str:
        """Describe constraint row ``row`` (stage, step, time, name)."""
        for b in self.blocks:
            if b.start <= row < b.start + b.size:
                k = row - b.start
                s = self.graph.segments[b.segment]
                node = int(b.nodes[k])
                tt = t + s.t_offset + s.dt * node
                where = f"stage {s.stage + 1} ('{s.label}'), step {node}, t={tt:g} s"
                if b.kind == "norm-bound":
                    return f"{where}: norm bound {b.names[0]}"
                if b.H is None:
                    nm = b.names[k % len(b.names)] if b.names else f"row {k}"
                    return f"{where}: {b.kind} equality on {nm}"
                bound = (ubg if ubg is not None else self.bounds(t)[1])[row]
                soft = " (soft: with its slack)" if row in self._soft_set else ""
                return f"{where}: {b.kind} constraint {row_name(b.H[k], bound, b.names)}{soft}"
        return f"row {row}"

    def unpack(self, wv: np.ndarray) -> list[tuple[np.ndarray, np.ndarray]]:
        """Per segment ``(X (nx, N+1), U (nu, N or N+1))``."""
        wv = np.asarray(wv, float)
        return [(wv[L.X], wv[L.U]) for L in self.layouts]

    def pack(self, trajs: list[tuple[np.ndarray, np.ndarray]],
             aux: list[np.ndarray | None] | None = None) -> np.ndarray:
        """Inverse of :meth:`unpack` (auxiliary inputs default to zero)."""
        wv = np.zeros(self.nw)
        for k, (L, (X, U)) in enumerate(zip(self.layouts, trajs, strict=True)):
            wv[L.X] = X
            wv[L.U] = U
            if L.W is not None and aux is not None and aux[k] is not None:
                wv[L.W] = aux[k]
        return wv

    def initial_guess(self, x0: np.ndarray) -> np.ndarray:
        """Roll the chain out with zero inputs from ``x0`` (used before any warm start)."""
        segs = self.graph.segments
        trajs: list[tuple[np.ndarray, np.ndarray]] = []
        for i, s in enumerate(segs):
            L, m = self.layouts[i], s.model
            U = np.zeros(L.U.shape)
            X = np.zeros(L.X.shape)
            if s.link == "initial":
                X[:, 0] = x0
            elif s.link == "project":
                Xp, Up = trajs[s.parent]  # type: ignore[index]
                z, v = s.projection(Xp[:, -1], Up[:, -1])  # type: ignore[misc]
                X[:, 0], U[:, 0] = z, v
            else:
                Xp, Up = trajs[s.parent]  # type: ignore[index]
                X[:, 0] = segs[s.parent].model.f(Xp[:, -1], Up[:, -1])  # type: ignore[index]
            for j in range(s.steps):
                X[:, j + 1] = m.f(X[:, j], U[:, j])
            trajs.append((X, U))
        return self.pack(trajs)

    def sizes(self) -> dict[str, int]:
        """Numbers of variables, equality and inequality rows."""
        n_eq = int(np.sum(self.lbg == self.ubg))
        return {"variables": self.nw, "constraints": self.ng, "equalities": n_eq,
                "inequalities": self.ng - n_eq}
