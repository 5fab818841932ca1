"""Figures like the paper's Fig. 3 (open-loop predictions) and Fig. 4 (closed loop)."""

from __future__ import annotations

from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402

from mgmpc.outputs import output_file, slug  # noqa: E402
from mgmpc.sets import TimeVaryingSet  # noqa: E402
from mgmpc.simulation import Result  # noqa: E402

__all__ = ["plot_predictions", "plot_closed_loop", "figure_paths"]


def _window_bands(ax: plt.Axes, S: TimeVaryingSet, state: int, t_lo: float, t_hi: float,
                  *, dashed: bool = False, color: str = "0.3") -> None:
    """Draw the window constraints on ``state`` as forbidden bands (solid) or dashed bounds."""
    base_lo = -S.base.support(-np.eye(S.dim)[state])
    base_hi = S.base.support(np.eye(S.dim)[state])
    for w in S.windows:
        if w.t_end < t_lo or w.t_start > t_hi:
            continue
        e = np.eye(S.dim)[state]
        w_lo, w_hi = -w.set.support(-e), w.set.support(e)
        if not (np.isfinite(w_lo) or np.isfinite(w_hi)):
            continue  # this window does not constrain this state
        lo, hi = max(w_lo, base_lo), min(w_hi, base_hi)
        if dashed:
            for y in (lo, hi):
                if np.isfinite(y):
                    ax.hlines(y, w.t_start, w.t_end, colors="k", linestyles="--", lw=1.5)
        else:
            if np.isfinite(base_lo) and lo > base_lo:
                ax.fill_between([w.t_start, w.t_end], base_lo, lo, color=color, alpha=0.35)
            if np.isfinite(base_hi) and hi < base_hi:
                ax.fill_between([w.t_start, w.t_end], hi, base_hi, color=color, alpha=0.35)


def figure_paths(directory: Path | str, problem_name: str) -> tuple[Path, Path]:
    """The two figure files of a run inside ``directory``, named from the problem's name.

    The name comes from the problem file, so it goes through :func:`mgmpc.outputs.slug`:
    ``"../x"`` or ``"/abs/x"`` still give files inside ``directory``.

    Parameters
    ----------
    directory : pathlib.Path or str
        The folder the user named (``--plot``).
    problem_name : str
        The problem's ``name``.

    Returns
    -------
    tuple of pathlib.Path
        ``(<slug>_predictions.png, <slug>_closed_loop.png)``.
    """
    stem = slug(problem_name)
    return (output_file(directory, f"{stem}_predictions.png"),
            output_file(directory, f"{stem}_closed_loop.png"))


def plot_predictions(result: Result, path: Path | str, t: float = 1.5) -> Path:
    """Predictions of every stage at the step nearest to ``t`` (the paper's Fig. 3).

    One column per stage; one row per state (so that the time-window bands are readable),
    the last row the inputs; the original time windows as grey bands, the stage's own
    (tightened) window and input bounds dashed.
    """
    k = int(np.argmin(np.abs(result.time[: len(result.predictions)] - t)))
    pred = result.predictions[k]
    t0 = float(result.time[k])
    graph = result.controller.graph_at(t0)  # the OCP of t0's phase (aligned multi-rate chains)
    first = result.controller.problem.stages[0].state_set
    # one column per stage; the branches of a scenario tree are drawn over each other
    stages = sorted({seg.stage for seg in graph.segments})
    ncol = len(stages)
    nrow = max(s.model.nx for s in graph.segments) + 1
    fig, axes = plt.subplots(nrow, ncol, figsize=(5.2 * ncol, 2.1 * nrow), squeeze=False)
    for c, stage in enumerate(stages):
        members = [(seg, XU) for seg, XU in zip(graph.segments, pred, strict=True)
                   if seg.stage == stage]
        alpha = 1.0 if len(members) == 1 else 0.5
        span = np.concatenate([t0 + seg.node_times() for seg, _ in members])
        t_lo, t_hi = float(span.min()), float(span.max())
        for b, (seg, (X, U)) in enumerate(members):
            times = t0 + seg.node_times()
            tightened = seg.tightening is not None
            mark = "." if (alpha == 1 or X.shape[1] == 1) else None
            for r in range(nrow - 1):
                ax = axes[r, c]
                if r >= seg.model.nx:
                    ax.axis("off")
                    continue
                n = seg.model.states[r]
                ax.plot(times, X[r], marker=mark, color=f"C{r}", alpha=alpha)
                if b == 0 and n in result.state_names:
                    _window_bands(ax, first, result.state_names.index(n), t_lo, t_hi)
                    if tightened:
                        _window_bands(ax, seg.state_set, r, t_lo, t_hi, dashed=True)
                ax.set_ylabel(n)
                ax.grid(alpha=0.3)
                if r == 0 and b == 0:
                    extra = f", {len(members)} branches" if len(members) > 1 else ""
                    ax.set_title(f"stage {seg.stage + 1} ({seg.label}, {seg.model.name}{extra}) "
                                 f"at t = {t0:g} s")
            ax = axes[nrow - 1, c]
            tu = times[: U.shape[1]]
            for i, n in enumerate(seg.model.inputs):
                ax.step(tu, U[i], where="post", color=f"C{i}", alpha=alpha,
                        label=n if b == 0 else None)
            if b == 0:
                bb = seg.input_set.bounding_box()
                for lo, hi in zip(bb.lb, bb.ub, strict=True):
                    for y in (lo, hi):
                        if np.isfinite(y):
                            ax.axhline(y, color="k", ls="--" if tightened else ":", lw=1)
                ax.set_ylabel("inputs")
                ax.set_xlabel("t [s]")
                ax.legend(loc="best", fontsize=8)
                ax.grid(alpha=0.3)
    fig.suptitle(f"{result.controller.problem.name}: open-loop predictions (grey: excluded "
                 f"while a time window is active; dashed: the stage's tightened constraints)")
    fig.tight_layout()
    out = Path(path)
    fig.savefig(out, dpi=110)
    plt.close(fig)
    return out


def _windowed_states(S: TimeVaryingSet) -> list[int]:
    """Indices of the states that some time window constrains more than the base set does."""
    out = []
    for i in range(S.dim):
        e = np.eye(S.dim)[i]
        base = (-S.base.support(-e), S.base.support(e))
        if any(-w.set.support(-e) > base[0] or w.set.support(e) < base[1] for w in S.windows):
            out.append(i)
    return out


def plot_closed_loop(result: Result, path: Path | str) -> Path:
    """Closed-loop states and inputs with the time windows (the paper's Fig. 4).

    Top left: the states that time windows constrain (grey: excluded while a window is active),
    or the first state when there are none; top right: the trajectory in the plane of the first
    other state and the first windowed state (the paper's path around the obstacles); bottom: the
    remaining states and the inputs. Titles and labels are the problem's own names.

    Parameters
    ----------
    result : Result
        A closed-loop run.
    path : pathlib.Path or str
        The PNG file to write.

    Returns
    -------
    pathlib.Path
        ``path``.
    """
    names = result.state_names
    S = result.controller.problem.stages[0].state_set
    T = result.time
    fig, axes = plt.subplots(2, 2, figsize=(12, 8))
    windowed = _windowed_states(S)
    top = windowed or [0]
    others = [i for i in range(len(names)) if i not in top]
    plane = (others[0], top[0]) if others else ((0, 1) if len(names) > 1 else None)
    ax = axes[0, 0]
    for i in top:
        ax.plot(T, result.states[i], marker=".", label=names[i])
        _window_bands(ax, S, i, T[0], T[-1])
    ax.set_title("closed loop: " + (", ".join(names[i] for i in top))
                 + (" (grey: excluded while a time window is active)" if windowed else ""))
    ax.set_xlabel("t [s]")
    ax.legend()
    ax.grid(alpha=0.3)
    ax = axes[0, 1]
    if plane is not None:
        a, b = plane
        ax.plot(result.states[a], result.states[b], marker=".", label="trajectory")
        for w in S.windows:
            active = w.active(T)
            if not active.any():
                continue
            xs = result.states[a, active]
            e = np.eye(S.dim)[b]
            lo, hi = -w.set.support(-e), w.set.support(e)
            blo, bhi = -S.base.support(-e), S.base.support(e)
            span = 0.05 * (np.ptp(result.states[a]) or 1.0)
            x_lo, x_hi = xs.min() - span, xs.max() + span
            if np.isfinite(blo) and lo > blo:
                ax.fill_between([x_lo, x_hi], blo, lo, color="0.3", alpha=0.35)
            if np.isfinite(bhi) and hi < bhi:
                ax.fill_between([x_lo, x_hi], hi, bhi, color="0.3", alpha=0.35)
        ax.set_xlabel(names[a])
        ax.set_ylabel(names[b])
        ax.set_title(f"trajectory in the ({names[a]}, {names[b]}) plane"
                     + (" (grey: excluded during each window)" if windowed else ""))
        ax.grid(alpha=0.3)
    vel = others
    ax = axes[1, 0]
    for i in vel:
        ax.plot(T, result.states[i], marker=".", label=names[i])
    ax.set_title("closed loop: " + (", ".join(names[i] for i in vel) or "no other states"))
    ax.set_xlabel("t [s]")
    ax.legend()
    ax.grid(alpha=0.3)
    ax = axes[1, 1]
    for i, n in enumerate(result.input_names):
        ax.step(T[:-1], result.inputs[i], where="post", label=n)
    ax.set_title("closed loop: inputs")
    ax.set_xlabel("t [s]")
    ax.legend()
    ax.grid(alpha=0.3)
    fig.suptitle(f"{result.controller.problem.name}: closed loop")
    fig.tight_layout()
    out = Path(path)
    fig.savefig(out, dpi=110)
    plt.close(fig)
    return out
