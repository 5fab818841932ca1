"""Fingerprints of every example's prediction graphs and transcriptions (before/after checks).

``python tests/framework/compile_fingerprint.py OUT.json [--exact]`` writes them; the test
``test_compile_fingerprint.py`` compares today's against ``tests/fixtures/compile_fingerprints.json``.
Numbers are hashed rounded to ``DIGITS`` significant digits (``--exact``: their raw bytes), so a
restructuring of the graph builder or the transcription that changes no row shows no difference.
"""

from __future__ import annotations

import hashlib
import json
import sys
from collections.abc import Callable
from pathlib import Path
from typing import Any

import numpy as np
from shift_fingerprint import phase_transcriptions

from mgmpc.build import load
from mgmpc.graph import PredictionGraph
from mgmpc.sets import Polytope, TimeVaryingSet
from mgmpc.transcription import Transcription

ROOT = Path(__file__).resolve().parents[2]
EXAMPLES = sorted(p for p in (ROOT / "examples").glob("*.toml"))
DIGITS = 9
TIMES = (0.0, 0.35, 1.0, 2.5, 4.0, 7.5)


def _digest(*arrays: Any, exact: bool = False) -> str:
    h = hashlib.sha256()
    for a in arrays:
        a = np.asarray(a, float)
        h.update(str(a.shape).encode())
        if not exact:
            a = np.array([float(f"{v:.{DIGITS}g}") for v in a.ravel()]) + 0.0
        h.update(np.ascontiguousarray(a).tobytes())
    return h.hexdigest()[:16]


def _poly(P: Polytope | None, exact: bool) -> str | None:
    return None if P is None else _digest(P.H, P.h, exact=exact)


def _tv(S: TimeVaryingSet, exact: bool) -> dict[str, Any]:
    H, h, owner = S.stacked()
    return {"stacked": _digest(H, h, owner, exact=exact),
            "windows": [[w.t_start, w.t_end] for w in S.windows]}


def graph_fingerprint(g: PredictionGraph, exact: bool = False) -> dict[str, Any]:
    """Segment count, parents, links, sets' ``H``/``h``, terminal sets and norms per segment."""
    return {
        "n": len(g.segments),
        "segments": [{
            "stage": s.stage, "parent": s.parent, "link": s.link, "steps": s.steps,
            "exact_shift": s.exact_shift, "t_offset": s.t_offset, "weight": s.weight,
            "label": s.label, "scheme": s.scheme,
            "state_set": _tv(s.state_set, exact), "input_set": _poly(s.input_set, exact),
            "terminal_set": _poly(s.terminal_set, exact),
            "terminal_norms": [nb.describe() for nb in s.terminal_norms],
            "tightening": None if s.tightening is None else [
                _tv(s.tightening.state_set, exact), _poly(s.tightening.input_set, exact)],
            "disturbance": None if s.disturbance is None else _digest(s.disturbance, exact=exact),
        } for s in g.segments],
    }


def transcription_fingerprint(tr: Transcription, exact: bool = False) -> dict[str, Any]:
    """Sizes, bounds at a few times, blocks (kind, segment, size, labels), g and f at a point."""
    rng = np.random.default_rng(0)
    wv = rng.standard_normal(tr.nw)
    x0 = rng.standard_normal(tr.nx0)
    bounds = {f"{t:g}": _digest(*tr.bounds(t), exact=exact) for t in TIMES}
    ubg = tr.bounds(0.35)[1]  # what label(r, 0.35) looks up row by row, computed once
    return {
        "sizes": tr.sizes(),
        "slacks": int(tr.slack_index.size),
        "bounds": bounds,
        "blocks": [[b.kind, b.segment, b.start, b.size] for b in tr.blocks],
        "labels": hashlib.sha256("\n".join(tr.label(r, 0.35, ubg) for r in range(tr.ng)).encode())
        .hexdigest()[:16],
        "soft_rows": tr.soft_rows,
        "cones": [[c.row, c.segment, c.radius] for c in tr.cones],
        "norm_terms": [[n.segment, n.p, n.weight, n.cols.tolist()] for n in tr.norm_terms],
        "tv": _digest(tr.tv.rows, tr.tv.h, tr.tv.t_lo, tr.tv.t_hi, tr.tv.offset, exact=exact),
        "weights": _digest(tr.weights, exact=exact),
        "g": _digest(tr.constraints(wv, x0), exact=exact),
        "f": _digest([tr.objective(wv, x0)], exact=exact),
        "pattern": [tr.pattern(t).hex() for t in TIMES],
    }


def fingerprints(exact: bool = False,
                 transcriptions: Callable[[str], list[Transcription]] | None = None
                 ) -> dict[str, Any]:
    """Per example, per phase: its graph's and its transcription's fingerprint.

    ``transcriptions(name)``: the example's OCPs, one per phase (the tests pass the ones built
    once per worker and shared); by default each file is loaded and its OCPs built here.
    """
    out: dict[str, Any] = {}
    for path in EXAMPLES:
        trs = (transcriptions(path.name) if transcriptions is not None
               else phase_transcriptions(load(path).problem))
        out[path.name] = [{"graph": graph_fingerprint(tr.graph, exact),
                           "transcription": transcription_fingerprint(tr, exact)} for tr in trs]
    return out


if __name__ == "__main__":
    Path(sys.argv[1]).write_text(json.dumps(fingerprints("--exact" in sys.argv), sort_keys=True) + "\n")
