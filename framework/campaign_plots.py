"""Figures of a campaign: the violation histogram and the success per sweep point."""

from __future__ import annotations

import json
from pathlib import Path
from typing import Any

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402

from mgmpc.outputs import output_file, slug  # noqa: E402

__all__ = ["plot_campaign"]


def plot_campaign(rows: list[dict[str, Any]], directory: str | Path, name: str,
                  tol: float = 1e-6) -> list[Path]:
    """Write ``SLUG_violations.png`` and, with a sweep, ``SLUG_success_by_PARAM.png``.

    Parameters
    ----------
    rows : list of dict
        From :func:`mgmpc.campaign.read_rows`.
    directory : str or pathlib.Path
        An existing folder (checked by the caller).
    name : str
        The problem's name (made safe with :func:`mgmpc.outputs.slug`).
    tol : float
        The counted violation level, drawn as a line.

    Returns
    -------
    list of pathlib.Path
        The files written.
    """
    sim = [r for r in rows if r["status"] != "error"]
    stem = slug(name)
    out: list[Path] = []
    v = np.array([r["max_violation"] or 0.0 for r in sim], dtype=float)
    fig, ax = plt.subplots(figsize=(6, 3.5))
    floor = tol / 100
    ax.hist(np.log10(np.maximum(v, floor)), bins=30, color="tab:blue")
    ax.axvline(np.log10(tol), color="tab:red", ls="--", label=f"tolerance {tol:g}")
    ax.set_xlabel(f"log10 largest closed-loop violation per run (values <= {floor:g} at the left)")
    ax.set_ylabel("runs")
    ax.set_title(f"{name}: {len(sim)} runs, {int((v > tol).sum())} above the tolerance")
    ax.legend()
    fig.tight_layout()
    p = output_file(directory, f"{stem}_violations.png")
    fig.savefig(p, dpi=120)
    plt.close(fig)
    out.append(p)
    params = [json.loads(r["params"] or "{}") for r in sim]
    keys = sorted({k for p_ in params for k in p_})
    for key in keys:
        values = sorted({p_[key] for p_ in params if key in p_})
        frac = [np.mean([bool(r["target_reached"]) for r, p_ in zip(sim, params, strict=True)
                         if p_.get(key) == x]) for x in values]
        fig, ax = plt.subplots(figsize=(6, 3.5))
        ax.plot(values, frac, "o-")
        ax.set_ylim(-0.05, 1.05)
        ax.set_xlabel(key)
        ax.set_ylabel("fraction reaching the target")
        ax.set_title(f"{name}: success by {key}")
        fig.tight_layout()
        p = output_file(directory, f"{stem}_success_by_{slug(key)}.png")
        fig.savefig(p, dpi=120)
        plt.close(fig)
        out.append(p)
    return out
