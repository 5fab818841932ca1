"""Recorded shifted candidates of every example's closed loop (before/after checks of mgmpc.shift).

``python tests/framework/shift_fingerprint.py OUT.json [NAME.toml ...]`` runs every example's
(or only the named examples', updating their entries of an existing OUT.json) closed loop for
``STEPS`` steps with every back end that takes it, and records, per solved step, the inputs of
:func:`mgmpc.shift.shifted_candidate` exactly as the controller passes them (the transcriptions'
phases, the solution ``w``, the time, the measured next state) and a digest of the raw bytes of
what it returns (``w``, ``x_next``, the failure texts). ``test_shift_fingerprint.py`` replays the
recorded inputs against today's code, so a restructuring of the shift that changes no bit of any
candidate shows no difference, and the replay needs no solver of the closed loop.
"""

from __future__ import annotations

import base64
import hashlib
import json
import sys
import zlib
from pathlib import Path
from typing import Any

import numpy as np

from mgmpc.build import load
from mgmpc.multirate import phase_plan, phase_problem
from mgmpc.problem import Problem
from mgmpc.shift import ShiftedCandidate, shifted_candidate
from mgmpc.transcription import Transcription

ROOT = Path(__file__).resolve().parents[2]
EXAMPLES = sorted(p for p in (ROOT / "examples").glob("*.toml"))
BACKENDS = ("casadi", "qp", "sqp", "cvxpy")
STEPS = 3


def pack(a: np.ndarray) -> str:
    """An array of float64 as text, bit for bit."""
    return base64.b64encode(zlib.compress(np.ascontiguousarray(a, float).tobytes())).decode()


def unpack(s: str) -> np.ndarray:
    """The inverse of :func:`pack`."""
    return np.frombuffer(zlib.decompress(base64.b64decode(s)), float).copy()


def candidate_digest(c: ShiftedCandidate) -> str:
    """The raw bytes of the candidate's ``w`` and ``x_next`` and its failure texts, hashed."""
    h = hashlib.sha256()
    for a in (c.w, c.x_next):
        a = np.ascontiguousarray(a, float)
        h.update(str(a.shape).encode())
        h.update(a.tobytes())
    h.update("\n".join(c.failures).encode())
    return h.hexdigest()[:20]


def phase_transcriptions(problem: Problem) -> list[Transcription]:
    """The problem's OCPs, one per phase, built as :class:`mgmpc.controller.Controller` does."""
    plan = phase_plan(problem)
    problems = [problem] if plan is None else [phase_problem(problem, plan, p)
                                               for p in range(plan.period)]
    return [Transcription(q.graph()) for q in problems]


def transcriptions(path: Path) -> list[Transcription]:
    """The example's OCPs, one per phase (:func:`phase_transcriptions` of the file loaded)."""
    return phase_transcriptions(load(path).problem)


def replay(trs: list[Transcription], case: dict[str, Any], nominal: bool) -> ShiftedCandidate:
    """The candidate of one recorded case (``nominal``: without the measured state)."""
    tr, nxt = trs[case["phase"]], trs[case["phase_next"]]
    return shifted_candidate(tr, unpack(case["w"]), case["t"],
                             x_meas=None if nominal else unpack(case["x_meas"]),
                             tr_next=None if nxt is tr else nxt)


def record(names: list[str] | None = None) -> dict[str, Any]:
    """Per example (every one, or those in ``names``): the recorded cases of every back end that takes it."""
    out: dict[str, Any] = {}
    for path in EXAMPLES:
        if names and path.name not in names:
            continue
        built = load(path)
        cases: list[dict[str, Any]] = []
        for name in BACKENDS:
            try:
                ctrl = built.controller(name)
            except Exception:  # noqa: BLE001 - a back end that does not take the example
                continue
            trs = ctrl.transcriptions
            model = built.problem.first_model
            dist = built.disturbance()
            x, t = np.asarray(built.x0, float), float(built.spec.simulation.t0)
            dt = ctrl.graphs[0].segments[0].dt
            for k in range(STEPS):
                try:
                    res = ctrl.step(x, t)
                except Exception:  # noqa: BLE001 - the loop ends where a step fails
                    break
                x1 = np.asarray(model.f(x, res.u), float).reshape(-1)
                if dist is not None:
                    x1 = x1 + np.asarray(dist(k, x), float)
                case = {"backend": name, "step": k, "phase": ctrl.phase_at(t),
                        "phase_next": ctrl.phase_at(t + dt), "t": t, "w": pack(res.w),
                        "x_meas": pack(x1)}
                case["digest"] = candidate_digest(replay(trs, case, False))
                case["digest_nominal"] = candidate_digest(replay(trs, case, True))
                cases.append(case)
                x, t = x1, t + dt
        out[path.name] = cases
    return out


if __name__ == "__main__":
    target, names = Path(sys.argv[1]), sys.argv[2:]
    recorded = json.loads(target.read_text()) if names and target.exists() else {}
    recorded.update(record(names))
    target.write_text(json.dumps(recorded, sort_keys=True, indent=0) + "\n")
