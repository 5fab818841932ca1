"""Every registered plugin passes the conformance suite; broken plugins fail it."""

from __future__ import annotations

import casadi as ca
import numpy as np
import pytest

from mgmpc.conformance import check_backend, check_model, check_model_plugin, check_projection
from mgmpc.errors import PluginError
from mgmpc.model import Model
from mgmpc.plugins.robot.models import coarse_model, detailed_model
from mgmpc.projection import LinearProjection, Projection
from mgmpc.registry import registry


@pytest.mark.parametrize("name", registry.names("model"))
def test_model_plugins_conform(name: str) -> None:
    plugin = registry.get("model", name)
    params = None
    if name == "linear":
        params = {"states": ["a", "b"], "inputs": ["u"], "dt": 0.1,
                  "A": [[1, 0.1], [0, 1]], "B": [[0], [0.1]]}
    elif name == "linear-ode":  # continuous-time matrices
        params = {"states": ["a", "b"], "inputs": ["u"], "dt": 0.1,
                  "A": [[0, 1], [-1, -0.5]], "B": [[0], [1]]}
    check_model_plugin(plugin, params)


@pytest.mark.parametrize("name", ["robot", "select"])
def test_projection_plugins_conform(name: str) -> None:
    plugin = registry.get("projection", name)
    params = {"z": ["px", "py"], "v": ["vx", "vy"]} if name == "select" else {}
    proj = plugin.create(plugin.Params.model_validate(params), detailed_model(), coarse_model())
    check_projection(proj)


@pytest.mark.parametrize("name", registry.names("backend"))
def test_backend_plugins_conform(name: str) -> None:
    check_backend(registry.get("backend", name))


def test_a_lying_linear_model_fails() -> None:
    class Liar(Model):
        is_linear = True
        A, B, c = np.eye(1), np.eye(1), np.zeros(1)  # claims x+ = x + u ...

    m = Liar("liar", ["a"], ["u"], 0.1, lambda x, u: 2 * x + u)  # ... but is x+ = 2x + u
    with pytest.raises(PluginError, match="claims to be linear"):
        check_model(m)


def test_numbers_and_symbols_must_agree() -> None:
    class Odd(Model):
        def f(self, x, u):  # noqa: ANN001, ANN201
            if isinstance(x, ca.SX):
                return self._dynamics(x, u)
            return np.asarray(x) + 1.0

    m = Odd("odd", ["a"], ["u"], 0.1, lambda x, u: x + u)
    with pytest.raises(PluginError, match="differs from f on CasADi symbols"):
        check_model(m)


def test_a_wrong_right_inverse_fails() -> None:
    d, c = detailed_model(), coarse_model()
    good = LinearProjection("p", d, c, np.eye(4)[[0, 2]], np.zeros((2, 2)), np.eye(4)[[1, 3]],
                            np.zeros((2, 2)))
    bad = Projection("p", d, c, good._fn, lift=lambda z, v: (np.zeros(4), np.zeros(2)))
    check_projection(good)
    with pytest.raises(PluginError, match="the right inverse is wrong"):
        check_projection(bad)
