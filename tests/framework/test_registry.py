"""The plugin registry: entry points, validation on load, broken plugins, closest matches."""

from __future__ import annotations

import warnings
from importlib import metadata
from types import SimpleNamespace

import pytest
from pydantic import BaseModel, ConfigDict

from mgmpc.errors import PluginError, UnknownPluginError
from mgmpc.registry import Registry, validate_plugin


class _EP:
    """A stand-in for importlib.metadata.EntryPoint from a third-party distribution."""

    def __init__(self, name: str, obj: object, dist: str = "thirdparty-mgmpc", fail: str | None = None):
        self.name, self.value = name, f"thirdparty.module:{name.split(':')[-1]}"
        self.dist = SimpleNamespace(name=dist, version="9.9")
        self._obj, self._fail = obj, fail

    def load(self) -> object:
        if self._fail:
            raise ImportError(self._fail)
        return self._obj


class GoodModel:
    class Params(BaseModel):
        model_config = ConfigDict(extra="forbid")
        k: float = 1.0

    @staticmethod
    def create(params):  # noqa: ANN001, ANN205
        from mgmpc.plugins.robot.models import coarse_model

        return coarse_model(params.k)


class NoParams:
    @staticmethod
    def create(params):  # noqa: ANN001, ANN205
        return None


class LooseParams:
    class Params(BaseModel):
        x: int = 0

    @staticmethod
    def create(params):  # noqa: ANN001, ANN205
        return None


def _with_fake_entry_points(monkeypatch, extra: list[_EP]) -> Registry:
    real = metadata.entry_points(group="mgmpc.plugins")

    def fake(group: str):  # noqa: ANN202
        assert group == "mgmpc.plugins"
        return list(real) + extra

    import mgmpc.registry as reg_mod

    monkeypatch.setattr(reg_mod.metadata, "entry_points", fake)
    return Registry()


def test_builtins_come_from_entry_points() -> None:
    reg = Registry()
    infos = {(p.kind, p.name): p for p in reg.all()}
    for key in [("model", "robot-detailed"), ("model", "robot-coarse"), ("projection", "robot"),
                ("scheme", "nominal"), ("scheme", "robot-granularity"), ("backend", "casadi")]:
        assert key in infos
        assert infos[key].distribution == "mgmpc" and infos[key].version == "0.1.0"


def test_third_party_plugin_loads_and_broken_one_warns(monkeypatch) -> None:
    reg = _with_fake_entry_points(monkeypatch, [
        _EP("model:good", GoodModel),
        _EP("model:noparams", NoParams, dist="broken-dist"),
        _EP("model:importfail", None, dist="crashy-dist", fail="No module named 'numpyy'"),
        _EP("model:loose", LooseParams, dist="loose-dist"),
        _EP("nokind", GoodModel, dist="badname-dist"),
    ])
    with warnings.catch_warnings(record=True) as rec:
        warnings.simplefilter("always")
        names = reg.names("model")
    msgs = [str(w.message) for w in rec if issubclass(w.category, RuntimeWarning)]
    assert "good" in names and "robot-detailed" in names
    assert not {"noparams", "importfail", "loose"} & set(names)
    joined = "\n".join(msgs)
    assert "broken-dist" in joined and "needs a 'Params' attribute" in joined
    assert "crashy-dist" in joined and "numpyy" in joined
    assert "loose-dist" in joined and "extra='forbid'" in joined
    assert "badname-dist" in joined and "'kind.name'" in joined
    info = [p for p in reg.all() if p.name == "good"][0]
    assert info.distribution == "thirdparty-mgmpc" and info.version == "9.9"


def test_autoload_switch_keeps_only_builtins(monkeypatch) -> None:
    monkeypatch.setenv("MGMPC_DISABLE_PLUGIN_AUTOLOAD", "1")
    reg = _with_fake_entry_points(monkeypatch, [_EP("model:good", GoodModel)])
    assert "good" not in reg.names("model") and "robot-detailed" in reg.names("model")


def test_unknown_name_lists_closest_matches() -> None:
    reg = Registry()
    with pytest.raises(UnknownPluginError) as exc:
        reg.get("scheme", "robot-granularty")
    assert "Did you mean 'robot-granularity'" in str(exc.value)
    assert "Installed scheme plugins:" in str(exc.value)


def test_validation_names_plugin_and_signature() -> None:
    class BadSig:
        Params = GoodModel.Params

        @staticmethod
        def create(params, extra):  # noqa: ANN001, ANN205
            return None

    with pytest.raises(PluginError) as exc:
        validate_plugin("model", "badsig", BadSig, "entry point 'model:badsig' of 'x'")
    assert "expected signature create(params)" in str(exc.value) and "badsig" in str(exc.value)
    with pytest.raises(PluginError, match="subclass of mgmpc.backend.Backend"):
        validate_plugin("backend", "b", object, "here")
    with pytest.raises(PluginError, match="unknown plugin kind 'modle'"):
        validate_plugin("modle", "b", GoodModel, "here")


def test_programmatic_registration_is_validated() -> None:
    reg = Registry()
    reg.register("model", "good", GoodModel, distribution="tests")
    assert reg.get("model", "good") is GoodModel
    with pytest.raises(PluginError):
        reg.register("model", "bad", NoParams)


def test_plugins_cli_lists_kind_name_distribution_version() -> None:
    from typer.testing import CliRunner

    from mgmpc.cli import app

    r = CliRunner().invoke(app, ["plugins"], env={"COLUMNS": "200"})
    assert r.exit_code == 0
    line = [ln for ln in r.output.splitlines() if "robot-detailed" in ln][0]
    assert "model" in line and "mgmpc" in line and "0.1.0" in line


def test_examples_are_plugins_and_load_by_name(tmp_path, monkeypatch) -> None:
    from mgmpc.build import load

    reg = Registry()
    names = reg.names("example")
    assert {"robot", "robot_full", "robot_paper", "robot_three_level"} <= set(names)
    ex = reg.get("example", "robot")
    assert ex.path.name == "robot.toml" and ex.path.is_file()
    monkeypatch.chdir(tmp_path)  # no examples/ folder here: the name resolves to the plugin
    built = load("robot")
    assert built.spec.name == "robot" and built.problem.n_stages == 2
    with pytest.raises(UnknownPluginError, match="Did you mean 'robot_full'"):
        load("robot_ful")


def test_example_plugin_protocol() -> None:
    with pytest.raises(PluginError, match="needs 'path' and 'description'"):
        validate_plugin("example", "x", object(), "here")

    class Missing:
        description = "d"
        path = "/nonexistent/problem.toml"

    with pytest.raises(PluginError, match="does not exist"):
        validate_plugin("example", "x", Missing, "here")


def test_a_plugin_that_failed_to_load_says_why_when_asked_for(monkeypatch) -> None:
    reg = _with_fake_entry_points(monkeypatch, [
        _EP("model:importfail", None, dist="crashy-dist", fail="No module named 'numpyy'")])
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        with pytest.raises(PluginError) as exc:
            reg.get("model", "importfail")
    msg = str(exc.value)
    assert not isinstance(exc.value, UnknownPluginError)
    assert "of distribution 'crashy-dist' is installed but failed to load" in msg
    assert "ImportError: No module named 'numpyy'" in msg
    assert reg.failures() == [("model", "importfail", "crashy-dist",
                               "ImportError: No module named 'numpyy'")]


def test_create_is_validated_by_parameter_names() -> None:
    class WrongName:
        Params = GoodModel.Params

        @staticmethod
        def create(p):  # noqa: ANN001, ANN205
            return None

    class ExtraWithDefault:
        Params = GoodModel.Params

        @staticmethod
        def create(params, verbose=False):  # noqa: ANN001, ANN205
            return None

    class ProjectionSwapped:
        Params = GoodModel.Params

        @staticmethod
        def create(params, target, src):  # noqa: ANN001, ANN205
            return None

    with pytest.raises(PluginError, match=r"expected signature create\(params\), found "
                       r"create\(p\) \(missing \['params'\]; unexpected required \['p'\]\)"):
        validate_plugin("model", "wrong", WrongName, "here")
    validate_plugin("model", "ok", ExtraWithDefault, "here")  # optional extras are fine
    with pytest.raises(PluginError, match=r"missing \['source'\]; unexpected required \['src'\]"):
        validate_plugin("projection", "swapped", ProjectionSwapped, "here")


def test_create_that_raises_is_a_plugin_error_naming_it() -> None:
    from mgmpc.errors import ConfigError

    class Crashes:
        Params = GoodModel.Params

        @staticmethod
        def create(params):  # noqa: ANN001, ANN205
            return {}["missing"]

    class Refuses:
        Params = GoodModel.Params

        @staticmethod
        def create(params):  # noqa: ANN001, ANN205
            raise ConfigError("k must be positive")

    reg = Registry()
    reg.register("model", "crashes", Crashes, distribution="tests")
    reg.register("model", "refuses", Refuses, distribution="tests")
    with pytest.raises(PluginError) as exc:
        reg.create("model", "crashes", params=Crashes.Params())
    assert "the model plugin 'crashes' (distribution 'tests'" in str(exc.value)
    assert "failed in create(): KeyError: 'missing'" in str(exc.value)
    with pytest.raises(ConfigError, match="k must be positive"):  # mgmpc errors pass through
        reg.create("model", "refuses", params=Refuses.Params())
    model = reg.create("model", "robot-coarse", params=reg.get("model", "robot-coarse").Params())
    assert model.nx == 2


def test_specs_are_protocols_the_registry_validates_against() -> None:
    """The parameter names come from the Protocols, and the built-ins implement them."""
    from mgmpc.registry import CREATE_SPEC, registry
    from mgmpc.specs import SPECS, ModelPlugin, ProjectionPlugin, SchemePlugin

    assert CREATE_SPEC == {"model": ("params",), "projection": ("params", "source", "target"),
                           "scheme": ("params",)}
    for kind, proto in SPECS.items():
        for name in registry.names(kind):
            assert isinstance(registry.get(kind, name), proto), (kind, name)
    assert not isinstance(object(), ModelPlugin)
    assert {ModelPlugin, ProjectionPlugin, SchemePlugin} == set(SPECS.values())


def test_a_plugin_module_is_imported_only_when_asked_for(monkeypatch) -> None:
    """Start-up reads metadata only: asking for one plugin imports that one, not its neighbours."""
    loaded: list[str] = []

    class _Counting(_EP):
        def load(self):  # noqa: ANN201
            loaded.append(self.name)
            return super().load()

    reg = _with_fake_entry_points(monkeypatch, [
        _Counting("model:good", GoodModel), _Counting("model:other", GoodModel)])
    reg.load()
    assert loaded == []
    assert reg.get("model", "good") is GoodModel
    assert loaded == ["model:good"]
    assert "other" in reg.names("model") and loaded == ["model:good", "model:other"]
