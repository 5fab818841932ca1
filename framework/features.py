"""What an OCP uses beyond a QP with hard polytopic rows, and which back ends take each feature.

A back end that cannot take a feature refuses the transcription at build with a
:class:`~mgmpc.errors.ConfigError` naming the feature, the stages that use it and the back ends
that can (:func:`refuse_features`).
"""

from __future__ import annotations

from collections.abc import Iterable

from mgmpc.errors import ConfigError
from mgmpc.graph import Segment
from mgmpc.sets import Polytope
from mgmpc.transcription import Transcription

__all__ = ["FEATURES", "refuse_features", "inner_input_set"]

#: feature -> (what it is, in words; the built-in back ends that take it)
FEATURES: dict[str, tuple[str, tuple[str, ...]]] = {
    "norm-bound": ("Euclidean norm bounds (second-order cones, constraints.norms, terminal.norms)",
                   ("cvxpy", "casadi")),
    "norm-cost": ("1- and inf-norm cost terms (cost.norms)", ("cvxpy",)),
    "soft": ("soft constraints (slack variables with exact penalties)", ("cvxpy", "qp", "casadi")),
}


def refuse_features(tr: Transcription, backend: str, supported: Iterable[str]) -> None:
    """Raise :class:`ConfigError` when ``tr`` uses a feature outside ``supported``.

    Parameters
    ----------
    tr : Transcription
        The OCP.
    backend : str
        The refusing back end's name (for the message).
    supported : iterable of str
        The features of :data:`FEATURES` the back end takes.
    """
    ok = set(supported)
    for feature, where in tr.features().items():
        if feature in ok:
            continue
        what, who = FEATURES[feature]
        raise ConfigError(
            f"back end '{backend}' cannot take {what}, used by {', '.join(where)}; back ends that "
            f"can: {', '.join(repr(b) for b in who)}; choose one of them (backend.plugin, or "
            f"--backend) or remove the feature from the problem file."
        )


def inner_input_set(seg: Segment) -> Polytope:
    """The segment's input set inside its input norm bounds: ``input_set`` intersected with the
    inscribed box of each Euclidean bound on inputs (:meth:`mgmpc.cost.NormBound.inner_polytope`).

    Constructions that need a polytope (the shifted candidate's closing input, the terminal-set
    check) choose their inputs here, so what they choose satisfies the cones too.

    Parameters
    ----------
    seg : Segment
        A prediction segment.

    Returns
    -------
    Polytope
        ``seg.input_set`` itself when the stage has no input norm bounds.
    """
    U = seg.input_set
    for nb in seg.cost.norm_bounds:
        if nb.on == "inputs":
            U = U.intersect(nb.inner_polytope(seg.model.nu))
    return U
