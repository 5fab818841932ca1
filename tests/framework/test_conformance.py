"""Every registered plugin passes the conformance suite; broken plugins fail it."""

from __future__ import annotations

import re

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
    cls = registry.get("backend", name)
    for module in getattr(cls, "optional_modules", ()):  # an optional extra not installed
        pytest.importorskip(module)
    check_backend(cls)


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


# --------------------------------------------------------------------------------------------
# check_scheme: the typed scheme -> checker contract
# --------------------------------------------------------------------------------------------


def _integrator_stage(scheme: object) -> object:
    from mgmpc.cost import QuadraticCost
    from mgmpc.plugins.robot.models import coarse_model
    from mgmpc.problem import Stage
    from mgmpc.sets import Box, TimeVaryingSet, TimeWindow

    X = Box([0.0, -1.0], [30.0, 1.0])
    m = coarse_model().with_sets(X, Box([-3.0, -3.0], [3.0, 3.0]))
    win = TimeWindow(3.0, 3.5, Box([-np.inf, 0.4], [np.inf, 1.0]))
    return Stage(m, 5, QuadraticCost.build(2, 2, [1, 1], [1, 1], x_ref=[30, 0]),
                 state_set=TimeVaryingSet(X, [win], name="Z"), scheme=scheme)


def test_check_scheme_accepts_the_built_in_schemes() -> None:
    from mgmpc.conformance import check_scheme
    from mgmpc.plugins.schemes.scenario_tree import ScenarioTreeScheme
    from mgmpc.plugins.schemes.tube import TubeScheme
    from mgmpc.scheme import Scheme

    for sch in (Scheme(), TubeScheme({"px": 0.05, "py": 0.05}),
                ScenarioTreeScheme([{}, {"px": 0.05}, {"px": -0.05}], robust_horizon=2)):
        stage = _integrator_stage(sch)
        segs = check_scheme(sch, stage)  # type: ignore[arg-type]
        assert segs[0].scheme == sch.name
    tube_seg = check_scheme(TubeScheme({"px": 0.05, "py": 0.05}),
                            _integrator_stage(None))[0]  # type: ignore[arg-type]
    assert tube_seg.tube is not None and tube_seg.tightening is not None


def test_check_scheme_rejects_broken_contracts() -> None:
    import dataclasses

    from mgmpc.conformance import check_scheme
    from mgmpc.errors import PluginError
    from mgmpc.graph import Segment, TubeCertificate
    from mgmpc.scheme import Scheme
    from mgmpc.sets import Box

    class Silent(Scheme):
        """Tightens the sets but does not say so: the checker could not verify them."""

        name = "silent"

        def expand(self, stage: object, ctx: object) -> list[Segment]:
            return [self.segment(stage, ctx,  # type: ignore[arg-type]
                                 input_set=Box([-1.0, -1.0], [1.0, 1.0]))]

    class Loosening(Scheme):
        """Records the declared sets but 'tightens' outward."""

        name = "loosening"

        def expand(self, stage: object, ctx: object) -> list[Segment]:
            return [self.tightened_segment(stage, ctx, stage.state_set,  # type: ignore[arg-type,attr-defined]
                                           Box([-4.0, -4.0], [4.0, 4.0]))]

    class ThinTube(Scheme):
        """A tube half as wide as the dead-beat tube Omega = D: not invariant."""

        name = "thin"

        def expand(self, stage: object, ctx: object) -> list[Segment]:
            D = Box([-0.1, -0.1], [0.1, 0.1])
            K = -np.eye(2) / stage.model.dt  # type: ignore[attr-defined]
            return [self.tightened_segment(stage, ctx, stage.state_set,  # type: ignore[arg-type,attr-defined]
                                           stage.input_set,  # type: ignore[attr-defined]
                                           tube=TubeCertificate(D, K, D.scaled(0.5)))]

    class WrongGain(ThinTube):
        name = "wrong-gain"

        def expand(self, stage: object, ctx: object) -> list[Segment]:
            seg = super().expand(stage, ctx)[0]
            assert seg.tube is not None
            seg.tube = dataclasses.replace(seg.tube, K=np.zeros((1, 2)))
            return [seg]

    class Forgetful(ThinTube):
        name = "forgetful"

        def expand(self, stage: object, ctx: object) -> list[Segment]:
            seg = super().expand(stage, ctx)[0]
            assert seg.tube is not None
            seg.tube = dataclasses.replace(seg.tube, tube=seg.tube.D)  # the right Omega
            seg.tightening = None
            return [seg]

    cases = {Silent(): "segment.tightening is None", Loosening(): "not inside the declared",
             ThinTube(): "not robust positively invariant", WrongGain(): "has shape (1, 2)",
             Forgetful(): "must record the declared sets"}
    for sch, msg in cases.items():
        with pytest.raises(PluginError, match=re.escape(msg)):
            check_scheme(sch, _integrator_stage(sch))  # type: ignore[arg-type]
    # the right dead-beat tube passes: Omega = D is invariant for e+ = d
    class Right(ThinTube):
        name = "right"

        def expand(self, stage: object, ctx: object) -> list[Segment]:
            seg = super().expand(stage, ctx)[0]
            assert seg.tube is not None
            seg.tube = dataclasses.replace(seg.tube, tube=seg.tube.D)
            return [seg]

    assert check_scheme(Right(), _integrator_stage(None))[0].tube is not None  # type: ignore[arg-type]
