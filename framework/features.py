"""What an OCP uses beyond a QP with hard polytopic rows, and which back ends take each feature.

A back end that cannot take a feature refuses the transcription at build with a
:class:`~mgmpc.errors.ConfigError` naming the feature, the stages that use it and the back ends
that can (:func:`refuse_features`).
"""

from __future__ import annotations

from collections.abc import Iterable

from mgmpc.errors import ConfigError
from mgmpc.transcription import Transcription

__all__ = ["FEATURES", "refuse_features"]

#: feature -> (what it is, in words; the built-in back ends that take it)
FEATURES: dict[str, tuple[str, tuple[str, ...]]] = {
    "norm-bound": ("Euclidean norm bounds (second-order cones, constraints.norms)",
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
