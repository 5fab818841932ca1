"""Uniform model consistency between a detailed and a coarse linear model, checked and computed.

The paper's Assumption 2.5 is existential: *some* detailed state realises each coarse step. Step 2
of the proof of Proposition 3.2 needs it for the detailed state the previous solution actually
reaches at the switch, so this module works with the **uniform** statement. For a transition from a
fine model ``x+ = A x + B u + c`` (sets ``X``, ``U``) to a coarse model ``z+ = Ag z + Bg v + cg``
(sets ``Z``, ``V``) through an affine projection ``(z, v) = Proj(x, u) = Px x + Pu u + p0``, with
``dt_coarse = r dt_fine`` (``r`` a positive integer):

    for every ``y = (x, w, v')`` in ``Q``, i.e.

    * ``x`` in ``X_switch`` (the detailed states that can occur at the switch: ``X`` intersected
      with the one-step image ``A X ⊕ B U ⊕ c``, or ``X`` itself with ``reach=False``),
    * ``w`` in ``U`` with ``(z, v) = Proj(x, w)`` in ``Z x V`` (the coarse node ``x`` stands for),
    * ``g(z, v)`` in ``Z`` (the coarse OCP only uses steps that stay in its state set),
    * ``v'`` in ``V`` with ``g(g(z, v), v')`` in ``Z`` (the next coarse input, with its step),

    there are fine inputs ``u_1 .. u_r`` and ``u'`` in ``U`` with ``Proj(x, u_1) = (z, v)``, the
    fine states ``x_1 .. x_r`` of the ``r`` steps in ``X``, and ``Proj(x_r, u') = (g(z, v), v')``.

The fine steps realise the coarse step exactly and hand over to the next coarse input, from *every*
switch state, not from one. The disturbance set of a tube does not enter (the ``D = {0}``
condition). For fixed sets the set of ``y`` that admit ``(u_1 .. u_r, u')`` is the projection of a
polyhedron, hence convex, so :func:`check_uniform` (one LP per vertex of ``Q``) is exact.
:func:`affine_residual` certifies the statement with one LP through LP duality, for inputs chosen
as an affine function of ``y`` (sufficient; exact whenever the realising inputs are affine in ``y``,
as for integrators and for the hidden-state thermal model). :func:`consistent_input_set` computes
the largest scaling ``V_n = c + lam (V - c)`` of a declared coarse input set about a centre ``c``
for which the certificate holds (bisection on ``lam``), and reports the ranges of the hidden
detailed states (those ``Proj`` does not determine) over ``X_switch``.
"""

from __future__ import annotations

import time
from collections.abc import Sequence
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from mgmpc.errors import ModelError, SetError
from mgmpc.lp import solve_lp
from mgmpc.memo import Memo, exact_key
from mgmpc.sets import Box, Polytope, TimeVaryingSet
from mgmpc.sets.polytope import product

__all__ = ["LinearTransition", "TransitionSets", "UniformResult", "ConsistencyResult",
           "switch_states", "hidden_components", "projection_hidden_states", "hidden_bounds",
           "outer_set", "check_uniform", "affine_residual", "consistent_input_set", "rate_ratio",
           "representable_states"]

#: Largest certificate excess the computation accepts (stricter than the checker's 1e-7).
LP_TOL = 1e-9


def rate_ratio(dt_fine: float, dt_coarse: float, where: str = "the transition") -> int:
    """The integer ``r`` with ``dt_coarse = r dt_fine``.

    Parameters
    ----------
    dt_fine, dt_coarse : float
        Sampling times of the finer and the coarser model.
    where : str
        Names the transition in the error message.

    Returns
    -------
    int
        ``r >= 1``.

    Raises
    ------
    ModelError
        When ``dt_coarse / dt_fine`` is not a positive integer.
    """
    q = float(dt_coarse) / float(dt_fine)
    r = int(round(q))
    if r < 1 or abs(q - r) > 1e-9 * max(1.0, q):
        raise ModelError(
            f"{where}: uniform consistency needs one sampling time or an integer multiple "
            f"(dt_coarse = r dt_fine), found dt_fine = {dt_fine:g} s and dt_coarse = "
            f"{dt_coarse:g} s (ratio {q:g}); choose sampling times whose ratio is an integer.")
    return r


@dataclass(frozen=True)
class LinearTransition:
    """The linear data of one transition (fine model, coarse model, affine projection).

    Parameters
    ----------
    A, B, c : numpy.ndarray
        Fine model ``x+ = A x + B u + c``.
    Ag, Bg, cg : numpy.ndarray
        Coarse model ``z+ = Ag z + Bg v + cg``.
    Px, Pu, p0 : numpy.ndarray
        Projection ``(z, v) = Px x + Pu u + p0`` (``z`` rows first, then ``v`` rows).
    r : int
        Fine steps per coarse step (``dt_coarse = r dt_fine``).
    """

    A: np.ndarray
    B: np.ndarray
    c: np.ndarray
    Ag: np.ndarray
    Bg: np.ndarray
    cg: np.ndarray
    Px: np.ndarray
    Pu: np.ndarray
    p0: np.ndarray
    r: int = 1

    @classmethod
    def from_models(cls, fine: object, coarse: object, projection: object,
                    where: str = "the transition") -> LinearTransition:
        """Build from a fine and a coarse :class:`~mgmpc.model.LinearModel` and a linear projection.

        Parameters
        ----------
        fine, coarse : LinearModel
            Models exposing ``A``, ``B``, ``c`` and ``dt``.
        projection : LinearProjection
            Exposes ``Pzx``, ``Pzu``, ``Pvx``, ``Pvu`` and ``offset``.
        where : str
            Names the transition in error messages.

        Returns
        -------
        LinearTransition

        Raises
        ------
        ModelError
            When a model is not linear, the projection not affine, or the sampling times are not
            integer multiples.
        """
        for role, m in (("fine", fine), ("coarse", coarse)):
            if not getattr(m, "is_linear", False):
                raise ModelError(
                    f"{where}: the {role} model '{getattr(m, 'name', m)}' is not linear; the "
                    "uniform consistency computation needs linear models (A, B, c). Use a linear "
                    "model, or give the coarse sets explicitly and let the checker sample them.")
        if not all(hasattr(projection, k) for k in ("Pzx", "Pzu", "Pvx", "Pvu", "offset")):
            raise ModelError(
                f"{where}: the projection '{getattr(projection, 'name', projection)}' is not "
                "affine (no Pzx, Pzu, Pvx, Pvu matrices); the uniform consistency computation "
                "needs an affine projection.")
        P = projection
        r = rate_ratio(fine.dt, coarse.dt, where)  # type: ignore[attr-defined]
        return cls(np.asarray(fine.A, float), np.asarray(fine.B, float),  # type: ignore[attr-defined]
                   np.asarray(fine.c, float), np.asarray(coarse.A, float),  # type: ignore[attr-defined]
                   np.asarray(coarse.B, float), np.asarray(coarse.c, float),  # type: ignore[attr-defined]
                   np.vstack([P.Pzx, P.Pvx]), np.vstack([P.Pzu, P.Pvu]),  # type: ignore[attr-defined]
                   np.asarray(P.offset, float), r)  # type: ignore[attr-defined]

    @property
    def nx(self) -> int:
        """Fine state dimension."""
        return self.A.shape[0]

    @property
    def nu(self) -> int:
        """Fine input dimension."""
        return self.B.shape[1]

    @property
    def nz(self) -> int:
        """Coarse state dimension."""
        return self.Ag.shape[0]

    @property
    def nv(self) -> int:
        """Coarse input dimension."""
        return self.Bg.shape[1]

    @property
    def uses_switch_input(self) -> bool:
        """Whether the projection reads the fine input (``Pu != 0``): then ``w`` is part of ``y``."""
        return bool(np.any(np.abs(self.Pu) > 0.0))


@dataclass(frozen=True)
class TransitionSets:
    """The sets of one transition at one time (one activity pattern of the windows).

    Parameters
    ----------
    X : sequence of Polytope
        Fine state sets at the switch and after each of the ``r`` fine steps (``r + 1`` sets).
    U : Polytope
        Fine input set (the finer stage's set as the optimiser sees it).
    Z : sequence of Polytope
        Coarse state sets at the switch, one and two coarse steps later (the last may be None:
        no constraint on ``g(g(z, v), v')``).
    V : Polytope
        Coarse input set.
    X_before : Polytope or None
        Fine state set one fine step before the switch (for ``X_switch``); None: ``X_switch = X``.
    X_switch : Polytope or None
        The switch states when already computed (then ``X_before`` is not used).
    """

    X: Sequence[Polytope]
    U: Polytope
    Z: Sequence[Polytope | None]
    V: Polytope
    X_before: Polytope | None = None
    X_switch: Polytope | None = None

    def switch_set(self, tr: LinearTransition) -> Polytope:
        """``X_switch`` (:func:`switch_states`), or the precomputed one.

        Parameters
        ----------
        tr : LinearTransition
            The transition.

        Returns
        -------
        Polytope
        """
        if self.X_switch is not None:
            return self.X_switch
        return switch_states(tr, self.X[0], self.U, self.X_before)

    @classmethod
    def at(cls, tr: LinearTransition, fine_states: TimeVaryingSet, fine_inputs: Polytope,
           coarse_states: TimeVaryingSet, coarse_inputs: Polytope, t: float, dt_fine: float,
           reach: bool = True, lookahead: bool = True) -> TransitionSets:
        """The sets at the switch time ``t`` (windows evaluated at the node times).

        Parameters
        ----------
        tr : LinearTransition
            The transition (for ``r``).
        fine_states, coarse_states : TimeVaryingSet
            State sets of the two stages.
        fine_inputs, coarse_inputs : Polytope
            Input sets of the two stages.
        t : float
            Absolute time of the switch node.
        dt_fine : float
            Fine sampling time.
        reach : bool
            Intersect the switch states with the one-step image of ``X(t - dt_fine)``.
        lookahead : bool
            Constrain ``g(g(z, v), v')`` to ``Z(t + 2 dt_coarse)`` (the coarse stage has a node
            there inside its state set).

        Returns
        -------
        TransitionSets
        """
        dtc = tr.r * dt_fine
        return cls(X=[fine_states.at(t + k * dt_fine) for k in range(tr.r + 1)], U=fine_inputs,
                   Z=[coarse_states.at(t), coarse_states.at(t + dtc),
                      coarse_states.at(t + 2 * dtc) if lookahead else None],
                   V=coarse_inputs, X_before=fine_states.at(t - dt_fine) if reach else None)


@dataclass
class UniformResult:
    """The outcome of :func:`check_uniform`.

    Parameters
    ----------
    residual : float
        Largest LP residual over the vertices of ``Q`` (0: uniform consistency holds).
    worst : dict
        The worst vertex (``x``, ``w``, ``v_next``, ``z``, ``v``), the closest fine inputs inside
        ``U``, and, when some inputs realise it exactly inside ``X``, ``input_excess`` (how far
        outside ``U`` the nearest of them is) with those ``realising_inputs``.
    n_lp : int
        Number of LPs solved.
    hidden : dict
        Range ``[lo, hi]`` over ``X_switch`` of every hidden fine state, by index.
    """

    residual: float
    worst: dict[str, list[float]] = field(default_factory=dict)
    n_lp: int = 0
    hidden: dict[int, tuple[float, float]] = field(default_factory=dict)


@dataclass
class ConsistencyResult:
    """The outcome of :func:`consistent_input_set`.

    Parameters
    ----------
    input_set : Polytope
        The computed coarse input set ``V_n = c + scale (V - c)``.
    scale : float
        The factor ``lam`` in ``[0, 1]`` (1: the declared set is already consistent).
    centre : numpy.ndarray
        The centre ``c`` of the scaling.
    hidden : dict
        Range ``[lo, hi]`` over ``X_switch`` of every hidden fine state, by index.
    residual : float
        The certificate's residual at ``scale`` (at most the tolerance).
    n_lp : int
        Number of LPs solved.
    time_s : float
        Wall-clock time of the computation.
    method : str
        How the set is certified.
    state_set : Polytope or None
        ``Z ∩ Proj_z(X x U)`` when the declared coarse state set is not inside the states the
        fine stage can stand for (the computation used it; the coarse stage needs it); None when
        ``Z`` is inside.
    """

    input_set: Polytope
    scale: float
    centre: np.ndarray
    hidden: dict[int, tuple[float, float]]
    residual: float
    n_lp: int
    time_s: float
    method: str = "affine selection certified by LP duality"
    state_set: Polytope | None = None


def _rows(P: Polytope) -> tuple[np.ndarray, np.ndarray]:
    return P.finite_rows()



def _product(X: Polytope, U: Polytope) -> Polytope:
    """``X x U``; a :class:`~mgmpc.sets.Box` when both are, so that its linear images are
    zonotopes with analytic facets (no vertex enumeration, no convex hull)."""
    if isinstance(X, Box) and isinstance(U, Box):
        return Box(np.concatenate([X.lb, U.lb]), np.concatenate([X.ub, U.ub]))
    return product(X, U)


def switch_states(tr: LinearTransition, X: Polytope, U: Polytope,
                  X_before: Polytope | None) -> Polytope:
    """``X_switch = X ∩ (A X_before ⊕ B U ⊕ c)`` (``X`` when ``X_before`` is None).

    Parameters
    ----------
    tr : LinearTransition
        The transition.
    X : Polytope
        Fine state set at the switch.
    U : Polytope
        Fine input set.
    X_before : Polytope or None
        Fine state set one fine step earlier.

    Returns
    -------
    Polytope
        The detailed states that can occur at the switch node.
    """
    if X_before is None:
        return X
    img = _product(X_before, U).linear_image(np.hstack([tr.A, tr.B]), tr.c)
    return X.intersect(img)


def representable_states(tr: LinearTransition, X: Polytope, U: Polytope, Z: Polytope,
                         tol: float = 1e-9) -> Polytope | None:
    """``Z ∩ Proj_z(X x U)`` when ``Z`` is not inside that image, else None.

    A coarse node outside the image stands for no fine state, and a coarse step into it cannot be
    realised by any: uniform consistency then holds only for ``V_n = {c}``.

    Parameters
    ----------
    tr : LinearTransition
        The transition.
    X, U : Polytope
        Fine state and input sets.
    Z : Polytope
        Coarse state set.
    tol : float
        Containment tolerance.

    Returns
    -------
    Polytope or None
    """
    nz = tr.nz
    img = _product(X, U).linear_image(np.hstack([tr.Px[:nz], tr.Pu[:nz]]), tr.p0[:nz])
    if img.contains_set(Z, tol):
        return None
    return Z.intersect(img)


def hidden_components(tr: LinearTransition, tol: float = 1e-9) -> list[int]:
    """Indices of the fine states that ``Proj`` does not determine from ``(z, v)``.

    State ``i`` is determined when ``(e_i, 0)`` lies in the row space of ``[Px Pu]``.

    Parameters
    ----------
    tr : LinearTransition
        The transition.
    tol : float
        Tolerance of the least-squares test.

    Returns
    -------
    list of int
    """
    return projection_hidden_states(tr.Px, tr.Pu, tol)


def projection_hidden_states(Px: np.ndarray, Pu: np.ndarray, tol: float = 1e-9) -> list[int]:
    """Indices of the states ``x_i`` that ``(z, v) = Px x + Pu u + p0`` does not determine.

    Parameters
    ----------
    Px, Pu : numpy.ndarray
        The projection's state and input matrices (``z`` rows, then ``v`` rows).
    tol : float
        Tolerance of the least-squares test.

    Returns
    -------
    list of int
    """
    Px, Pu = np.atleast_2d(np.asarray(Px, float)), np.atleast_2d(np.asarray(Pu, float))
    nx, nu = Px.shape[1], Pu.shape[1]
    M = np.hstack([Px, Pu])
    out = []
    for i in range(nx):
        e = np.zeros(nx + nu)
        e[i] = 1.0
        coef = np.linalg.lstsq(M.T, e, rcond=None)[0]
        if np.linalg.norm(M.T @ coef - e) > tol:
            out.append(i)
    return out


def hidden_bounds(tr: LinearTransition, Xs: Polytope) -> dict[int, tuple[float, float]]:
    """Range of each hidden fine state over ``X_switch`` (two LPs each).

    Parameters
    ----------
    tr : LinearTransition
        The transition.
    Xs : Polytope
        The switch states (:func:`switch_states`).

    Returns
    -------
    dict
        ``{index: (lo, hi)}``.
    """
    out = {}
    for i in hidden_components(tr):
        e = np.zeros(tr.nx)
        e[i] = 1.0
        out[i] = (float(-Xs.support(-e)), float(Xs.support(e)))
    return out


def _y_dim(tr: LinearTransition) -> int:
    return tr.nx + (tr.nu if tr.uses_switch_input else 0) + tr.nv


def _maps(tr: LinearTransition) -> tuple[np.ndarray, ...]:
    """Affine maps of ``y = (x, [w], v')``: x, w, v', (z, v) and g(z, v) as ``M y + m``."""
    nx, nu, nv, nz = tr.nx, tr.nu, tr.nv, tr.nz
    ny = _y_dim(tr)
    Sx = np.zeros((nx, ny))
    Sx[:, :nx] = np.eye(nx)
    Sw = np.zeros((nu, ny))
    if tr.uses_switch_input:
        Sw[:, nx:nx + nu] = np.eye(nu)
    Sv1 = np.zeros((nv, ny))
    Sv1[:, ny - nv:] = np.eye(nv)
    Mzv = tr.Px @ Sx + tr.Pu @ Sw  # (z, v) = Mzv y + p0
    Mz, Mv = Mzv[:nz], Mzv[nz:]
    mz, mv = tr.p0[:nz], tr.p0[nz:]
    Mg = tr.Ag @ Mz + tr.Bg @ Mv
    mg = tr.Ag @ mz + tr.Bg @ mv + tr.cg
    return Sx, Sw, Sv1, Mz, mz, Mv, mv, Mg, mg


def outer_set(tr: LinearTransition, S: TransitionSets) -> Polytope:
    """The polytope ``Q`` of ``y = (x, w, v')`` (``w`` only when ``Pu != 0``).

    Parameters
    ----------
    tr : LinearTransition
        The transition.
    S : TransitionSets
        The sets at one time.

    Returns
    -------
    Polytope
        In ``R^(nx [+ nu] + nv)``.
    """
    Sx, Sw, Sv1, Mz, mz, Mv, mv, Mg, mg = _maps(tr)
    Xs = S.switch_set(tr)
    parts = [(Xs, Sx, np.zeros(tr.nx)), (S.Z[0], Mz, mz), (S.V, Mv, mv), (S.Z[1], Mg, mg),
             (S.V, Sv1, np.zeros(tr.nv))]
    if tr.uses_switch_input:
        parts.append((S.U, Sw, np.zeros(tr.nu)))
    if S.Z[2] is not None:
        parts.append((S.Z[2], tr.Ag @ Mg + tr.Bg @ Sv1, tr.Ag @ mg + tr.cg))
    H, h = [], []
    for P, M, m in parts:
        Hp, hp = _rows(P)
        H.append(Hp @ M)
        h.append(hp - Hp @ m)
    return Polytope(np.vstack(H), np.concatenate(h))


def _inner(tr: LinearTransition, S: TransitionSets) -> tuple[np.ndarray, ...]:
    """Rows in ``q = (u_1 .. u_r, u')``: ``G q <= g0 + Gy y`` and ``E q = e0 + Ey y``.

    The first ``n_hard`` rows of ``G`` are the input sets (the last item returned)."""
    Sx, Sw, Sv1, Mz, mz, Mv, mv, Mg, mg = _maps(tr)
    nx, nu, r = tr.nx, tr.nu, tr.r
    nq = (r + 1) * nu
    ny = _y_dim(tr)
    G, Gy, g0 = [], [], []
    HU, hU = _rows(S.U)
    for k in range(r + 1):  # every input in U
        sel = np.zeros((nu, nq))
        sel[:, k * nu:(k + 1) * nu] = np.eye(nu)
        G.append(HU @ sel)
        Gy.append(np.zeros((HU.shape[0], ny)))
        g0.append(hU)
    # x_k = A^k x + sum_j A^(k-1-j) B u_(j+1) + sum_j A^j c  =  Xq_k q + Xy_k y + xc_k
    Xq, Xy, xc = np.zeros((nx, nq)), Sx.copy(), np.zeros(nx)
    for k in range(1, r + 1):
        Xq = tr.A @ Xq
        Xq[:, (k - 1) * nu:k * nu] += tr.B
        Xy = tr.A @ Xy
        xc = tr.A @ xc + tr.c
        HX, hX = _rows(S.X[k])
        G.append(HX @ Xq)
        Gy.append(-HX @ Xy)
        g0.append(hX - HX @ xc)
    # Proj(x, u_1) = Proj(x, w):  Pu u_1 = Pu w
    E, Ey, e0 = [], [], []
    if tr.uses_switch_input:
        sel = np.zeros((nu, nq))
        sel[:, :nu] = np.eye(nu)
        E.append(tr.Pu @ sel)
        Ey.append(tr.Pu @ Sw)
        e0.append(np.zeros(tr.Pu.shape[0]))
    # Proj(x_r, u') = (g(z, v), v')
    sel = np.zeros((nu, nq))
    sel[:, r * nu:] = np.eye(nu)
    target_y = np.vstack([Mg, Sv1])
    target_m = np.concatenate([mg, np.zeros(tr.nv)])
    E.append(tr.Px @ Xq + tr.Pu @ sel)
    Ey.append(target_y - tr.Px @ Xy)
    e0.append(target_m - tr.p0 - tr.Px @ xc)
    Em, Eym = np.vstack(E), np.vstack(Ey)
    keep = np.any(np.abs(np.hstack([Em, Eym])) > 0.0, axis=1) | (np.abs(np.concatenate(e0)) > 0)
    return (np.vstack(G), np.vstack(Gy), np.concatenate(g0), Em[keep], Eym[keep],
            np.concatenate(e0)[keep], (r + 1) * HU.shape[0])


def _residuals(inner: tuple[np.ndarray, ...], Y: np.ndarray, chunk: int = 256,
               soft_inputs: bool = False) -> tuple[np.ndarray, np.ndarray]:
    """Per row ``y`` of ``Y``: the smallest ``s >= 0`` with the inputs in ``U`` and the state rows
    and equalities met up to ``s`` (the residual is in the units of the states and the
    projection), and the inputs attaining it. With ``soft_inputs``: the smallest excess of the
    input rows with every state row and equality met (``inf`` when none meets them).

    The LPs of ``chunk`` points are solved as one block-diagonal LP (HiGHS) minimising the sum of
    their residuals; the blocks share no variable, so each block's part is its own optimum.
    """
    import scipy.sparse as sp  # local: importing the consistency scheme does not load scipy

    G, Gy, g0, E, Ey, e0, n_hard = inner
    nq = G.shape[1]
    slack = np.zeros((G.shape[0], 1)) if soft_inputs else np.ones((G.shape[0], 1))
    slack[:int(n_hard)] = 1.0 if soft_inputs else 0.0
    onee = (np.zeros if soft_inputs else np.ones)((E.shape[0], 1))
    blk = sp.csr_matrix(np.vstack([np.hstack([G, -slack]), np.hstack([E, -onee]),
                                   np.hstack([-E, -onee])]))
    res_r = np.full(len(Y), np.inf)
    res_q = np.full((len(Y), nq), np.nan)
    for a in range(0, len(Y), chunk):
        Yc = Y[a:a + chunk]
        k = len(Yc)
        g = g0[None, :] + Yc @ Gy.T
        e = e0[None, :] + Yc @ Ey.T
        b_ub = np.hstack([g, e, -e]).reshape(-1)
        cost = np.tile(np.r_[np.zeros(nq), 1.0], k)
        bounds = [(None, None)] * nq + [(0, None)]
        res = solve_lp(cost, A_ub=sp.kron(sp.identity(k), blk, format="csr"), b_ub=b_ub,
                      bounds=bounds * k)
        if res.success:
            sol = np.asarray(res.x, float).reshape(k, nq + 1)
            res_r[a:a + k] = np.maximum(sol[:, -1], 0.0)
            res_q[a:a + k] = sol[:, :nq]
        else:  # an infeasible block (empty U): solve one by one to find which
            for i in range(k):
                r1 = solve_lp(np.r_[np.zeros(nq), 1.0], A_ub=blk,
                             b_ub=np.concatenate([g[i], e[i], -e[i]]), bounds=bounds)
                if r1.success:
                    res_r[a + i] = max(float(r1.x[-1]), 0.0)
                    res_q[a + i] = r1.x[:nq]
    return res_r, res_q


def _split(tr: LinearTransition, y: np.ndarray) -> dict[str, list[float]]:
    nx, nu = tr.nx, tr.nu
    out = {"x": [float(a) for a in y[:nx]]}
    if tr.uses_switch_input:
        out["w"] = [float(a) for a in y[nx:nx + nu]]
    out["v_next"] = [float(a) for a in y[len(y) - tr.nv:]]
    zv = tr.Px @ y[:nx] + tr.p0 + (tr.Pu @ y[nx:nx + nu] if tr.uses_switch_input else 0.0)
    out["z"] = [float(a) for a in zv[:tr.nz]]
    out["v"] = [float(a) for a in zv[tr.nz:]]
    return out


def check_uniform(tr: LinearTransition, S: TransitionSets) -> UniformResult:
    """Exact check of uniform consistency: one LP per vertex of ``Q``.

    Parameters
    ----------
    tr : LinearTransition
        The transition.
    S : TransitionSets
        The sets at one time.

    Returns
    -------
    UniformResult
        Residual 0 (up to the LP tolerance) when it holds; otherwise the worst vertex.

    Raises
    ------
    UnboundedSetError
        When ``Q`` is unbounded (a set without bounds).
    """
    Xs = S.switch_set(tr)
    hidden = hidden_bounds(tr, Xs) if not Xs.is_empty() else {}
    Q = outer_set(tr, S)
    if Q.is_empty():
        return UniformResult(0.0, {}, 0, hidden)
    if not Q.is_bounded():
        raise SetError(
            "uniform consistency: the set Q of switch states, coarse inputs and next coarse "
            "inputs is unbounded; expected bounded fine state set X, input set U and coarse "
            "input set V. Bound them.")
    verts = Q.vertices()
    r, q = _residuals(_inner(tr, S), verts)
    i = int(np.argmax(r))
    if not r[i] > 0.0:
        return UniformResult(0.0, {}, len(verts), hidden)
    worst = _split(tr, verts[i])
    if np.all(np.isfinite(q[i])):
        worst["closest_inputs"] = [float(a) for a in q[i]]
    r_in, q_in = _residuals(_inner(tr, S), verts[i:i + 1], soft_inputs=True)
    if np.isfinite(r_in[0]):  # how far outside U the inputs that realise it exactly would be
        worst["input_excess"] = [float(r_in[0])]
        worst["realising_inputs"] = [float(a) for a in q_in[0]]
    return UniformResult(float(r[i]), worst, len(verts), hidden)


#: :func:`affine_residual` builds its LP as dense arrays up to this many matrix entries (no
#: scipy import for the small LPs of a problem file's load), as scipy.sparse matrices above.
_DENSE_LP_ENTRIES = 2_000_000


class _Blocks:
    """Block-matrix building in numpy (``dense``) or scipy.sparse (CSR), one interface."""

    def __init__(self, dense: bool) -> None:
        self.dense = dense
        if not dense:
            import scipy.sparse as sp  # local: only large LPs need it

            self.sp = sp

    def eye(self, n: int) -> Any:
        return np.eye(n) if self.dense else self.sp.identity(n, format="csr")

    def zeros(self, r: int, c: int) -> Any:
        return np.zeros((r, c)) if self.dense else self.sp.csr_matrix((r, c))

    def kron(self, a: Any, b: Any) -> Any:
        return np.kron(a, b) if self.dense else self.sp.kron(a, b, format="csr")

    def hstack(self, blocks: list[Any]) -> Any:
        return np.hstack(blocks) if self.dense else self.sp.hstack(
            [self.sp.csr_matrix(b) for b in blocks], format="csr")

    def vstack(self, blocks: list[Any]) -> Any:
        return np.vstack(blocks) if self.dense else self.sp.vstack(blocks, format="csr")


def affine_residual(tr: LinearTransition, S: TransitionSets) -> float:
    """Certificate of uniform consistency with inputs ``q = K y + k`` (one LP, LP duality).

    For every inequality row ``G_i q <= g0_i + Gy_i y`` the multipliers ``l_i >= 0`` give
    ``max over Q of (G_i K - Gy_i) y <= l_i^T hQ`` with ``l_i^T HQ = G_i K - Gy_i``; the
    equalities ``E K = Ey``, ``E k = e0`` hold identically. The LP minimises the largest excess.

    Parameters
    ----------
    tr : LinearTransition
        The transition.
    S : TransitionSets
        The sets at one time.

    Returns
    -------
    float
        The smallest excess (``<= 0`` up to the tolerance: certified; ``inf``: no affine
        selection meets the equalities).
    """
    Q = outer_set(tr, S)
    HQ, hQ = _rows(Q)
    G, Gy, g0, E, Ey, e0, _ = _inner(tr, S)
    nq, ny = G.shape[1], HQ.shape[1]
    mi, mq, me = G.shape[0], HQ.shape[0], E.shape[0]
    nK = nq * ny
    n = nK + nq + mi * mq + 1  # vec(K) row-major, k, multipliers, s
    is_ = nK + nq + mi * mq
    m = _Blocks((mi * ny + me * ny + me + mi) * n <= _DENSE_LP_ENTRIES)
    # sum_a G_ia K_ab - sum_j L_ij HQ_jb = Gy_ib
    eq_rows, eq_rhs = [], []
    GK = m.kron(G, m.eye(ny))  # (mi*ny, nq*ny)
    LH = m.kron(m.eye(mi), HQ.T)  # (mi*ny, mi*mq)
    eq_rows.append(m.hstack([GK, m.zeros(mi * ny, nq), -LH, m.zeros(mi * ny, 1)]))
    eq_rhs.append(Gy.reshape(-1))
    if me:
        EK = m.kron(E, m.eye(ny))
        eq_rows.append(m.hstack([EK, m.zeros(me * ny, nq + mi * mq + 1)]))
        eq_rhs.append(Ey.reshape(-1))
        eq_rows.append(m.hstack([m.zeros(me, nK), E, m.zeros(me, mi * mq + 1)]))
        eq_rhs.append(e0)
    # l_i^T hQ + G_i k - s <= g0_i
    ub = m.hstack([m.zeros(mi, nK), G, m.kron(m.eye(mi), hQ[None, :]), -np.ones((mi, 1))])
    cost = np.zeros(n)
    cost[is_] = 1.0
    bounds = ([(None, None)] * (nK + nq) + [(0, None)] * (mi * mq) + [(-1.0, None)])
    res = solve_lp(cost, A_ub=ub, b_ub=g0, A_eq=m.vstack(eq_rows),
                  b_eq=np.concatenate(eq_rhs), bounds=bounds)
    if not res.success:
        return float("inf")
    return float(res.x[is_])


def _scaled(V: Polytope, c: np.ndarray, lam: float) -> Polytope:
    H, h = _rows(V)
    return Polytope(H, H @ c + lam * (h - H @ c))


def consistent_input_set(tr: LinearTransition, X: TimeVaryingSet | Polytope, U: Polytope,
                         Z: TimeVaryingSet | Polytope, V: Polytope, *, reach: bool = True,
                         lookahead: bool = True, centre: np.ndarray | None = None,
                         tol: float = LP_TOL, where: str = "the transition",
                         states: bool = True) -> ConsistencyResult:
    """The largest ``V_n = c + lam (V - c)``, ``lam`` in ``[0, 1]``, with uniform consistency.

    The sets are taken without their time windows (the base sets); the checker's
    ``uniform-consistency`` obligation verifies the result at every window pattern.

    Parameters
    ----------
    tr : LinearTransition
        The transition.
    X, Z : TimeVaryingSet or Polytope
        Fine and coarse state sets.
    U : Polytope
        Fine input set (as the finer stage's optimiser sees it, e.g. tube-tightened).
    V : Polytope
        Declared coarse input set.
    reach : bool
        Restrict the switch states to the one-step image of ``X`` (:func:`switch_states`).
    lookahead : bool
        Constrain ``g(g(z, v), v')`` to ``Z`` (the coarse stage has at least two steps).
    centre : numpy.ndarray, optional
        The centre ``c`` of the scaling (default: the Chebyshev centre of ``V``).
    tol : float
        Largest certificate excess that counts as consistent.
    where : str
        Names the transition in error messages.
    states : bool
        Intersect ``Z`` with the coarse states the fine stage can stand for when it is not
        inside them (:func:`representable_states`; returned as ``state_set``).

    Returns
    -------
    ConsistencyResult

    Raises
    ------
    SetError
        When ``V`` is unbounded, ``centre`` lies outside ``V``, or not even ``V_n = {c}`` is
        consistent.
    """
    t0 = time.perf_counter()
    Xb = X.base if isinstance(X, TimeVaryingSet) else X
    Zb = Z.base if isinstance(Z, TimeVaryingSet) else Z
    key = _key(tr, Xb, U, Zb, V, reach, lookahead, centre, tol, states)
    hit = _CACHE.get(key)  # the same problem built again (a file loaded twice, a sweep's repeats)
    if hit is not None:
        return hit
    return _CACHE.put(key, _compute(tr, Xb, U, Zb, V, reach, lookahead, centre, tol, where,
                                    states, t0))


_CACHE: Memo[ConsistencyResult] = Memo(64)


def _key(tr: LinearTransition, *args: object) -> bytes:
    """Everything :func:`consistent_input_set` depends on, as exact bytes."""
    mats = [np.asarray(m, float) for m in (tr.A, tr.B, tr.c, tr.Ag, tr.Bg, tr.cg, tr.Px, tr.Pu,
                                           tr.p0, tr.r)]
    return exact_key(*mats, *((a.H, a.h) if isinstance(a, Polytope) else a for a in args))


def _compute(tr: LinearTransition, Xb: Polytope, U: Polytope, Zb: Polytope, V: Polytope,
             reach: bool, lookahead: bool, centre: np.ndarray | None, tol: float, where: str,
             states: bool, t0: float) -> ConsistencyResult:
    """The body of :func:`consistent_input_set` (uncached)."""
    Zr = representable_states(tr, Xb, U, Zb) if states else None
    if Zr is not None:
        Zb = Zr
    if not V.is_bounded():
        raise SetError(f"{where}: the coarse input set V is unbounded; expected a bounded set to "
                       "scale. Bound every coarse input.")
    c = V.chebyshev_center()[0] if centre is None else np.asarray(centre, float)
    if not V.contains(c):
        raise SetError(f"{where}: the centre {np.round(c, 6).tolist()} of the scaling lies "
                       "outside the coarse input set V; give a centre inside V.")
    Xs = switch_states(tr, Xb, U, Xb if reach else None)
    n_lp = 0

    def excess(lam: float) -> float:
        nonlocal n_lp
        n_lp += 1
        S = TransitionSets([Xb] * (tr.r + 1), U, [Zb, Zb, Zb if lookahead else None],
                           _scaled(V, c, lam), X_switch=Xs)
        return affine_residual(tr, S)

    lo, hi = 0.0, 1.0
    e_hi = excess(1.0)
    if e_hi <= tol:
        lo, e_lo = 1.0, e_hi
    else:
        e_lo = excess(0.0)
        if e_lo > tol:
            raise SetError(
                f"{where}: no scaling of the coarse input set about {np.round(c, 6).tolist()} is "
                f"uniformly consistent (even V_n = {{c}} leaves an excess of {e_lo:.3g}); the "
                "fine model cannot hold the coarse model's steady state inside its sets. Give a "
                "centre the fine model can hold, or widen the fine sets.")
        # the excess is 0 on the consistent side and grows (piecewise linearly) beyond it: a
        # secant through the two nearest inconsistent points, bisection as the safeguard, and a
        # probe 1e-6 above each consistent point; usually a handful of LPs
        bad = [(1.0, e_hi)]
        for _ in range(60):
            if hi - lo <= 1e-6:
                break
            lam = 0.5 * (lo + hi)
            if len(bad) >= 2:
                (l1, e1), (l2, e2) = sorted(bad)[:2]
                if e2 != e1:
                    sec = l1 - e1 * (l2 - l1) / (e2 - e1)
                    if lo < sec < hi:
                        lam = sec
            e = excess(lam)
            if e > tol:
                hi = lam
                bad.append((lam, e))
                continue
            lo = lam
            probe = min(hi, lo + 1e-6)
            e_p = excess(probe)
            if e_p > tol:
                hi = probe
                bad.append((probe, e_p))
                break
            lo = probe
        snap = round(lo, 9)  # a round number when the exact one is (1.5 m/s, not 1.4999999)
        if hi > snap > lo:
            e_s = excess(snap)
            if e_s <= tol:
                lo = snap
        e_lo = excess(lo)
    hidden = hidden_bounds(tr, Xs)
    return ConsistencyResult(_scaled(V, c, lo), lo, c, hidden, max(e_lo, 0.0), n_lp,
                             time.perf_counter() - t0, state_set=Zr)
