"""Multi-rate chains whose coarser nodes are pinned to multiples of their own sampling time.

A transition with ``aligned = true`` from a stage of sampling time ``dt_f`` to a coarser one of
``dt_c = r dt_f`` (``r`` an integer) places every node of the coarser stage on an absolute-time
multiple of ``dt_c``. The finer stage's length then depends on the *phase* of the OCP's time,
``p = floor(t / h + 1/2) mod P`` (``h`` the first stage's sampling time, one controller step;
``P`` the least common multiple of the aligned ratios ``dt_c / h``): it ends at the last multiple of
``dt_c`` not after where the file's ``steps`` would end it, so it has between ``steps - r + 1`` and
``steps`` steps. One step of the controller then moves every stage's start either by nothing or
by one step of that stage, which is what the shift of the proof needs (docs/proof.md, "Multi-rate
chains"). There is one OCP per phase, built once; the controller picks it by the phase of ``t``.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, replace

import numpy as np

from mgmpc.errors import ConfigError
from mgmpc.problem import Problem
from mgmpc.transcription import Transcription

__all__ = ["PhasePlan", "phase_plan", "phase_problem", "phase_of", "stage_moves",
           "warm_start_index"]


@dataclass(frozen=True)
class PhasePlan:
    """The phases of an aligned multi-rate chain.

    Attributes
    ----------
    h : float
        The first stage's sampling time (one controller step).
    period : int
        Number of phases ``P``.
    steps : tuple of tuple of int
        ``steps[p][i]``: the steps of stage ``i`` in phase ``p``.
    """

    h: float
    period: int
    steps: tuple[tuple[int, ...], ...]

    def phase(self, t: float) -> int:
        """The phase of the OCP solved at absolute time ``t``.

        Parameters
        ----------
        t : float
            Absolute time.
        """
        return phase_of(t, self.h, self.period)


def phase_of(t: float, h: float, period: int) -> int:
    """``floor(t / h + 1/2) mod period``: the phase of ``t`` (0 when ``period`` is 1).

    Parameters
    ----------
    t : float
        Absolute time.
    h : float
        One controller step.
    period : int
        Number of phases.
    """
    if period <= 1:
        return 0
    return int(math.floor(t / h + 0.5)) % period


def _ratio(a: float, b: float) -> int | None:
    """``a / b`` when it is an integer (up to 1e-9 relative), else None."""
    q = a / b
    k = round(q)
    return int(k) if k >= 1 and abs(q - k) <= 1e-9 * max(1.0, q) else None


def phase_plan(problem: Problem) -> PhasePlan | None:
    """The phases of ``problem`` (None when no transition is ``aligned``).

    Parameters
    ----------
    problem : Problem
        The N-stage OCP.

    Returns
    -------
    PhasePlan or None

    Raises
    ------
    ConfigError
        An aligned transition whose ratio of sampling times is not an integer >= 1, with
        ``exact_shift``, whose finer stage has fewer steps than the ratio, or whose finer stage's
        nodes are not on multiples of its own sampling time.
    """
    trs = problem.transitions
    if not any(t.aligned for t in trs):
        return None
    st = problem.stages
    h = problem.dt
    m: list[int] = []
    for i, s in enumerate(st):
        k = _ratio(s.model.dt, h)
        if k is None:
            raise ConfigError(
                f"stages[{i}] ('{s.name}'): with an aligned transition every stage's sampling time "
                f"must be an integer multiple of the first stage's dt = {h:g} s, found dt = "
                f"{s.model.dt:g} s (ratio {s.model.dt / h:.6g}); change the stage's dt, or drop "
                f"'aligned' from the transitions."
            )
        m.append(k)
    for i, t in enumerate(trs):
        if not t.aligned:
            continue
        where = (f"transitions[{i}] (stage {i + 1} '{st[i].name}', dt = {st[i].model.dt:g} s -> "
                 f"stage {i + 2} '{st[i + 1].name}', dt = {st[i + 1].model.dt:g} s)")
        r = st[i + 1].model.dt / st[i].model.dt
        if _ratio(st[i + 1].model.dt, st[i].model.dt) is None:
            raise ConfigError(
                f"{where}: aligned = true needs the coarser sampling time to be an integer multiple "
                f"r >= 1 of the finer one, found r = dt_coarse / dt_fine = {r:.6g}; choose "
                f"sampling times with an integer ratio (e.g. 0.5 -> 1.0), or set aligned = false "
                f"(then recursive feasibility is not certified)."
            )
        if t.exact_shift and r > 1.5:
            raise ConfigError(
                f"{where}: exact_shift = true relates one step of the finer model to one step of "
                f"the coarser one, but here one coarse step is r = {round(r)} fine steps; an "
                f"aligned transition refines the coarse step over r fine steps instead: set "
                f"exact_shift = false on this transition."
            )
        if st[i].steps < round(r):
            raise ConfigError(
                f"{where}: aligned = true shortens stage {i + 1} by up to r - 1 = {round(r) - 1} "
                f"steps, so it needs steps >= r = {round(r)}, found {st[i].steps}; give it more "
                f"steps."
            )
    period = math.lcm(*(m[i + 1] for i, t in enumerate(trs) if t.aligned))
    steps: list[tuple[int, ...]] = []
    for p in range(period):
        s0, row = p, []
        for i, s in enumerate(st):
            end = s0 + m[i] * s.steps
            if i < len(trs) and trs[i].aligned:
                end = (end // m[i + 1]) * m[i + 1]
            n, rem = divmod(end - s0, m[i])
            if rem or n < 1:
                raise ConfigError(
                    f"transitions[{i}]: stage {i + 1} ('{s.name}') does not start on a multiple "
                    f"of its own dt = {s.model.dt:g} s in phase {p}, so the aligned transition "
                    f"after it cannot end it on a multiple of dt = {st[i + 1].model.dt:g} s; set "
                    f"aligned = true on the transition into stage {i + 1} as well."
                )
            row.append(n)
            s0 = end
        steps.append(tuple(row))
    for p, lengths in enumerate(steps):
        for i, t in enumerate(trs):
            if t.exact_shift and lengths[i + 1] < 2:
                raise ConfigError(
                    f"transitions[{i}]: exact_shift needs stage {i + 2} ('{st[i + 1].name}') to "
                    f"have at least 2 steps, but in phase {p} the aligned transition after it "
                    f"shortens it to {lengths[i + 1]}; give it more steps."
                )
    return PhasePlan(h, period, tuple(steps))


def phase_problem(problem: Problem, plan: PhasePlan, p: int) -> Problem:
    """The OCP of phase ``p``: ``problem`` with the stage lengths of that phase.

    Built once per problem and phase (kept in ``problem.derived()``), so that its prediction
    graph is built once however many controllers the problem gets.

    Parameters
    ----------
    problem : Problem
        The N-stage OCP (its ``steps`` are the longest lengths).
    plan : PhasePlan
        Its phases.
    p : int
        The phase.

    Returns
    -------
    Problem
    """
    cache: dict[tuple[int, ...], Problem] = problem.derived().setdefault("phase problems", {})
    lengths = (p, plan.period, *plan.steps[p])
    hit = cache.get(lengths)
    if hit is None:
        stages = [replace(s, steps=n) for s, n in zip(problem.stages, plan.steps[p], strict=True)]
        hit = cache[lengths] = Problem(
            stages, problem.transitions, problem.terminal_set,
            terminal_norms=problem.terminal_norms,
            name=f"{problem.name}" if plan.period == 1 else f"{problem.name} (phase {p})")
        if plan.steps[p] == tuple(s.steps for s in problem.stages) and problem._graph is not None:
            hit._graph = problem._graph  # the same stages: the graph already built is this one's
    return hit


def stage_moves(tr: Transcription, tr_next: Transcription, h: float) -> list[int]:
    """Per segment, by how many of its own steps its start moves from the OCP at ``t`` (``tr``) to
    the one at ``t + h`` (``tr_next``): 0 or 1 for an aligned chain, -1 when it is neither (a
    multi-rate chain without ``aligned``: the shift by one step of stage 1 is not a step there).

    Parameters
    ----------
    tr, tr_next : Transcription
        The OCPs at ``t`` and ``t + h`` (the same graph shape).
    h : float
        One controller step.
    """
    out = []
    for a, b in zip(tr.graph.segments, tr_next.graph.segments, strict=True):
        k = (h + b.t_offset - a.t_offset) / a.dt
        kr = round(k)
        out.append(int(kr) if abs(k - kr) <= 1e-9 and kr in (0, 1) else -1)
    return out


def warm_start_index(tr: Transcription, tr_next: Transcription, h: float) -> np.ndarray:
    """Index ``idx`` with ``w_next_warm = w[idx]``: each variable of the OCP at ``t + h`` takes
    the value of the node of the OCP at ``t`` at the same absolute time (the segment's last node
    beyond its end); auxiliary inputs are kept.

    Parameters
    ----------
    tr, tr_next : Transcription
        The OCPs at ``t`` and ``t + h``.
    h : float
        One controller step.

    Returns
    -------
    numpy.ndarray
        Indices into the decision vector of ``tr``, of the length of ``tr_next``'s.
    """
    idx = np.zeros(tr_next.nw, int)
    pairs = zip(tr.graph.segments, tr_next.graph.segments, tr.layouts, tr_next.layouts, strict=True)
    for a, b, La, Lb in pairs:
        shift = int(round((h + b.t_offset - a.t_offset) / a.dt))
        for Ma, Mb in ((La.X, Lb.X), (La.U, Lb.U)):
            if Mb.shape[1] == 0:
                continue
            src = np.clip(np.arange(Mb.shape[1]) + shift, 0, Ma.shape[1] - 1)
            idx[Mb] = Ma[:, src]
        if Lb.W is not None and La.W is not None:
            idx[Lb.W] = La.W
    return idx
