"""Hypothesis strategies for multi-granularity MPC problems.

Each function takes keyword-only arguments (after the first), each argument either a value or a
strategy, and raises :class:`hypothesis.errors.InvalidArgument` naming ``name=value (type=T)``
for a bad one, the way :mod:`hypothesis.extra.numpy` does.

>>> from hypothesis import find
>>> from mgmpc.sets import Box
>>> x = find(points_in(Box([0, 0], [1, 2])), lambda p: p[1] > 1.5)
>>> bool(Box([0, 0], [1, 2]).contains(x)) and x[1] > 1.5
True
"""

from __future__ import annotations

import weakref
from typing import Any, NamedTuple

import numpy as np
from hypothesis import strategies as st
from hypothesis.errors import InvalidArgument
from hypothesis.strategies import SearchStrategy

from mgmpc.memo import Memo
from mgmpc.sets import Polytope, TimeVaryingSet
from mgmpc.tolerances import TOLERANCES

__all__ = ["points_in", "feasible_initial_states", "disturbance_sequences", "times",
           "InitialState"]


class InitialState(NamedTuple):
    """A state and the absolute time at which the first OCP is feasible from it."""

    x0: np.ndarray
    t: float


def _bad(func: str, name: str, value: Any, expected: str) -> InvalidArgument:
    return InvalidArgument(
        f"{func}: expected {name} to be {expected}, found {name}={value!r} "
        f"(type={type(value).__name__})"
    )


def _as_strategy(value: Any) -> SearchStrategy[Any]:
    return value if isinstance(value, SearchStrategy) else st.just(value)


def _check_set(func: str, name: str, value: Any) -> None:
    if not isinstance(value, (Polytope, TimeVaryingSet)):
        raise _bad(func, name, value, "a Polytope, Box or TimeVaryingSet (or a strategy of them)")


def _check_float(func: str, name: str, value: Any) -> None:
    if isinstance(value, bool) or not isinstance(value, (int, float, np.floating, np.integer)) \
            or not np.isfinite(float(value)):
        raise _bad(func, name, value, "a finite number (or a strategy of numbers)")


#: ``_points(S, width)`` per set and width: a strategy built once per set (its bounding box,
#: vertices and the strategy objects), dropped with the set; the draws are those of a new one
_POINTS: weakref.WeakKeyDictionary[Polytope, dict[int, SearchStrategy[np.ndarray]]] = \
    weakref.WeakKeyDictionary()


def _points(S: Polytope, width: int) -> SearchStrategy[np.ndarray]:
    per = _POINTS.setdefault(S, {})
    if width not in per:
        per[width] = _new_points(S, width)
    return per[width]


def _new_points(S: Polytope, width: int) -> SearchStrategy[np.ndarray]:
    box = S.bounding_box()
    lb, ub = np.asarray(box.lb, float), np.asarray(box.ub, float)
    if not (np.all(np.isfinite(lb)) and np.all(np.isfinite(ub))):
        raise InvalidArgument(
            f"points_in: expected a bounded set, found {S!r} unbounded (bounding box {lb} .. "
            f"{ub}); intersect it with a box first"
        )
    coords = [st.floats(float(lo), float(hi), allow_nan=False, width=width)  # type: ignore[arg-type]
              for lo, hi in zip(lb, ub, strict=True)]
    verts = S.vertices() if S.dim <= 8 else np.zeros((0, S.dim))
    inner = st.tuples(*coords).map(lambda c: np.array(c, float)).filter(
        lambda x: bool(S.contains(x)))
    if verts.shape[0]:
        return st.one_of(inner, st.sampled_from(list(verts)).map(np.array))
    return inner


def points_in(set_: Any, *, t: Any = 0.0, width: int = 64) -> SearchStrategy[np.ndarray]:
    """Points of a polytope (or of a time-varying set at time ``t``).

    Draws each coordinate within the bounding box and keeps the points inside the set; the
    vertices are drawn too (hypothesis tries them early and shrinks towards them).

    Parameters
    ----------
    set_ : Polytope, TimeVaryingSet or strategy of them
        A bounded set.
    t : float or strategy of floats
        Absolute time for a TimeVaryingSet (ignored for a Polytope).
    width : int
        Float width (16, 32 or 64).

    Returns
    -------
    SearchStrategy of numpy.ndarray, shape (n,)

    Examples
    --------
    >>> from hypothesis import find
    >>> from mgmpc.sets import Box
    >>> find(points_in(Box([-1.0], [1.0])), lambda x: x[0] < -0.5)[0] < -0.5
    True
    """
    if width not in (16, 32, 64):
        raise _bad("points_in", "width", width, "16, 32 or 64")
    if not isinstance(set_, SearchStrategy):
        _check_set("points_in", "set_", set_)
    if not isinstance(t, SearchStrategy):
        _check_float("points_in", "t", t)

    def draw(pair: tuple[Any, Any]) -> SearchStrategy[np.ndarray]:
        S, tt = pair
        _check_set("points_in", "set_", S)
        _check_float("points_in", "t", tt)
        P = S.at(float(tt)) if isinstance(S, TimeVaryingSet) else S
        return _points(P, width)

    return st.tuples(_as_strategy(set_), _as_strategy(t)).flatmap(draw)


def times(*, start: Any = 0.0, stop: Any = 10.0, dt: Any = 0.5) -> SearchStrategy[float]:
    """Absolute times on the grid ``start, start + dt, ..., <= stop`` (where windows matter).

    Parameters
    ----------
    start, stop : float or strategy of floats
        First and last admissible time.
    dt : float or strategy of floats
        Grid step (> 0), normally the controller's sampling time.

    Returns
    -------
    SearchStrategy of float

    Examples
    --------
    >>> from hypothesis import find
    >>> find(times(start=0.0, stop=2.0, dt=0.5), lambda t: t > 1.2)
    1.5
    """
    for nm, val in (("start", start), ("stop", stop), ("dt", dt)):
        if not isinstance(val, SearchStrategy):
            _check_float("times", nm, val)
    if not isinstance(dt, SearchStrategy) and float(dt) <= 0:
        raise _bad("times", "dt", dt, "a positive number")
    if not isinstance(start, SearchStrategy) and not isinstance(stop, SearchStrategy) \
            and float(stop) < float(start):
        raise _bad("times", "stop", stop, f"a number >= start={start!r}")

    def grid(args: tuple[Any, Any, Any]) -> SearchStrategy[float]:
        a, b, h = (float(v) for v in args)
        if h <= 0 or b < a:
            raise InvalidArgument(f"times: expected dt > 0 and stop >= start, found start={a!r}"
                                  f" (type=float), stop={b!r} (type=float), dt={h!r} "
                                  "(type=float)")
        n = int(np.floor((b - a) / h + 1e-9))
        return st.integers(0, n).map(lambda k: round(a + k * h, 12))

    return st.tuples(_as_strategy(start), _as_strategy(stop), _as_strategy(dt)).flatmap(grid)


def disturbance_sequences(D: Any, length: Any, *, width: int = 64
                          ) -> SearchStrategy[np.ndarray]:
    """Sequences of disturbances in ``D``: arrays of shape ``(length, n)``.

    Parameters
    ----------
    D : Polytope or strategy of Polytopes
        The disturbance set (bounded).
    length : int or strategy of ints
        Number of steps (>= 0).
    width : int
        Float width.

    Returns
    -------
    SearchStrategy of numpy.ndarray, shape (length, n)

    Examples
    --------
    >>> from hypothesis import find
    >>> from mgmpc.sets import Box
    >>> seq = find(disturbance_sequences(Box([-0.1], [0.1]), 3), lambda s: s.sum() > 0.15)
    >>> seq.shape
    (3, 1)
    """
    if not isinstance(D, SearchStrategy) and not isinstance(D, Polytope):
        raise _bad("disturbance_sequences", "D", D, "a Polytope (or a strategy of them)")
    if not isinstance(length, SearchStrategy) and (
            isinstance(length, bool) or not isinstance(length, (int, np.integer)) or length < 0):
        raise _bad("disturbance_sequences", "length", length,
                   "a non-negative int (or a strategy of them)")

    def draw(pair: tuple[Any, Any]) -> SearchStrategy[np.ndarray]:
        S, n = pair
        if not isinstance(S, Polytope):
            raise _bad("disturbance_sequences", "D", S, "a Polytope")
        if isinstance(n, bool) or not isinstance(n, (int, np.integer)) or n < 0:
            raise _bad("disturbance_sequences", "length", n, "a non-negative int")
        return st.lists(_points(S, width), min_size=int(n), max_size=int(n)).map(
            lambda rows: np.array(rows, float).reshape(int(n), S.dim))

    return st.tuples(_as_strategy(D), _as_strategy(length)).flatmap(draw)


def _controller(prob: Any, be: Any, opts: dict[str, Any], tol: float) -> Any:
    """One controller per (problem, back end, options, tolerance), apart from the checks' own
    (its solves do not touch their warm starts), dropped with the problem. On a stateless back
    end its cold solves are shared with the checks' controller all the same
    (:func:`mgmpc.proofs._common.cold_solve`)."""
    from mgmpc.proofs._common import shared_controller

    return shared_controller(prob, be, opts, tol, role="strategies")


def first_ocp_feasible(problem: Any, x0: np.ndarray, t: float, *, backend: Any = None,
                       backend_options: dict[str, Any] | None = None,
                       tol: float = TOLERANCES.feasibility) -> bool:
    """Whether the first OCP of ``problem`` is feasible at ``(x0, t)`` (cold-started solve).

    On a stateless back end (:attr:`~mgmpc.backend.Backend.stateless`) a linear chain's OCP
    that LP phase 1 certifies infeasible by more than ``tol`` is not solved: the answer is the
    same. (A scenario tree's dense LP costs more than the solve.)

    Parameters
    ----------
    problem : Problem or BuiltProblem
    x0 : numpy.ndarray
    t : float
    backend : type[Backend], optional
        Default: the file's back end for a BuiltProblem, ``casadi`` otherwise.
    backend_options : dict, optional
    tol : float
        Largest constraint violation accepted.

    Returns
    -------
    bool
    """
    prob, be, opts = _resolve(problem, backend, backend_options)
    ctrl = _controller(prob, be, opts, tol)
    try:
        prob.check_initial_state(np.asarray(x0, float), t)
    except ValueError:
        return False
    solver, tr = ctrl.backend_at(float(t)), ctrl.transcription_at(float(t))
    if solver.stateless and tr.graph.is_path and _lp_infeasible(tr, x0, float(t), tol):
        return False  # no point within tol exists: the solve could only fail (and changes nothing)
    from mgmpc.proofs._common import cold_solve

    res = cold_solve(ctrl, np.asarray(x0, float), float(t))  # shared with the check's solve
    if not res.success:
        return False
    return float(ctrl.transcription_at(float(t)).violation(res.w, x0, t).max(initial=0.0)) <= tol


#: LP phase 1 certifies "no point violates every row by at most tol" when its smallest uniform
#: slack exceeds ``_LP_MARGIN * (tol + TOLERANCES.feasibility)`` (far above HiGHS's tolerances).
#: An integer, as are the other literals here: hypothesis draws floats partly from the float
#: literals of the modules loaded (its "local constants"), so a new one would change the draws.
_LP_MARGIN = 10


def _lp_infeasible(tr: Any, x0: np.ndarray, t: float, tol: float) -> bool:
    """Whether LP phase 1 (:func:`mgmpc.proofs.feasibility.lp_phase1`) certifies that no point
    of the OCP ``tr`` at ``(x0, t)`` has a largest violation within ``tol``: then the filter's
    solve cannot pass, whatever the solver returns. False for a nonlinear OCP (no LP) and when
    in doubt."""
    from mgmpc.proofs.feasibility import lp_phase1

    p1 = lp_phase1(tr, np.asarray(x0, float), t)
    return p1 is not None and p1[0] > _LP_MARGIN * (tol + TOLERANCES.feasibility)


def _resolve(problem: Any, backend: Any, options: dict[str, Any] | None
             ) -> tuple[Any, Any, dict[str, Any]]:
    from mgmpc.build import BuiltProblem
    from mgmpc.problem import Problem

    if isinstance(problem, BuiltProblem):
        return (problem.problem, backend or problem.backend,
                dict(problem.backend_options) if options is None else options)
    if isinstance(problem, Problem):
        if backend is None:
            from mgmpc.registry import registry

            backend = registry.get("backend", "casadi")
        return problem, backend, dict(options or {})
    raise _bad("feasible_initial_states", "problem", problem, "a Problem or a BuiltProblem")


def feasible_initial_states(problem: Any, *, t: Any = 0.0, backend: Any = None,
                            backend_options: dict[str, Any] | None = None,
                            within: Any = None) -> SearchStrategy[InitialState]:
    """Initial states in the first stage's state set from which the first OCP is feasible.

    Each draw solves the first OCP (cold start) and keeps the state only if it is feasible, so
    expect a solve per draw; pass ``within`` to draw from a smaller region.

    Parameters
    ----------
    problem : Problem or BuiltProblem
        The OCP.
    t : float or strategy of floats
        Absolute time of the OCP (e.g. :func:`times`).
    backend : type[Backend], optional
        Default: the file's back end, or ``casadi``.
    backend_options : dict, optional
    within : Polytope or strategy of Polytopes, optional
        Draw from ``within ∩ X(t)`` instead of ``X(t)``.

    Returns
    -------
    SearchStrategy of InitialState
        ``(x0, t)`` pairs.

    Examples
    --------
    >>> from hypothesis import find
    >>> import mgmpc
    >>> built = mgmpc.load("examples/robot.toml")  # doctest: +SKIP
    >>> s = find(feasible_initial_states(built), lambda s: s.x0[1] > 1.0)  # doctest: +SKIP
    """
    prob, be, opts = _resolve(problem, backend, backend_options)
    if not isinstance(t, SearchStrategy):
        _check_float("feasible_initial_states", "t", t)
    if within is not None and not isinstance(within, (SearchStrategy, Polytope)):
        raise _bad("feasible_initial_states", "within", within, "a Polytope or None")
    X = prob.stages[0].state_set
    # the strategy of one (t, within) pair, built once: (within, strategy) by (t, id(within)),
    # the recent ones (a strategy of ``within`` sets gives many)
    built: Memo[tuple[Any, SearchStrategy[InitialState]]] = Memo(64)

    def draw(pair: tuple[Any, Any]) -> SearchStrategy[InitialState]:
        tt, W = pair
        _check_float("feasible_initial_states", "t", tt)
        key = (float(tt), id(W))
        hit = built.get(key)
        if hit is not None and hit[0] is W:
            return hit[1]
        S = X.at(float(tt))
        if W is not None:
            S = S.intersect(W)
        out = _points(S, 64).filter(
            lambda x: first_ocp_feasible(prob, x, float(tt), backend=be, backend_options=opts)
        ).map(lambda x: InitialState(x, float(tt)))
        return built.put(key, (W, out))[1]

    return st.tuples(_as_strategy(t), _as_strategy(within)).flatmap(draw)
