"""The plugin registry: entry-point group ``mgmpc.plugins``, names ``kind.name``.

Entry-point names are ``kind.name`` (``model.robot-detailed``; ``kind:name`` is accepted too).
Built-ins are registered from mgmpc's own pyproject.toml exactly like a third party's. Entry
points are discovered from metadata at start-up, and a plugin's module is imported (and validated
against its kind's protocol) when it is first asked for, or listed; a broken third-party plugin is
a ``RuntimeWarning`` naming its distribution and what is wrong, and the rest still load. An unknown
name lists the closest matches. ``MGMPC_DISABLE_PLUGIN_AUTOLOAD=1`` loads only mgmpc's own plugins.

Protocols
---------
:mod:`mgmpc.specs` states them as :class:`typing.Protocol` classes.

model
    ``Params`` (a pydantic model) and ``create(params) -> Model``.
projection
    ``Params`` and ``create(params, source, target) -> Projection``.
scheme
    ``Params`` and ``create(params) -> Scheme``.

``create`` is validated by its parameter *names*, as pluggy validates hook implementations, and
called with keyword arguments (:meth:`Registry.create`): a plugin may name its parameters only as the
protocol does, may leave out none, and may add only parameters with defaults. A plugin whose import
or validation failed is remembered: asking for it by name says why it failed, not that it does not
exist.
backend
    a subclass of :class:`mgmpc.backend.Backend`.
example
    an object with ``path`` (an existing problem file) and ``description`` (one line).
"""

from __future__ import annotations

import difflib
import inspect
import os
import threading
import warnings
from dataclasses import dataclass
from importlib import metadata
from pathlib import Path
from typing import Any

from mgmpc.errors import PluginError, UnknownPluginError
from mgmpc.specs import SPECS, create_parameters

__all__ = ["Registry", "PluginInfo", "registry", "KINDS", "ENTRY_POINT_GROUP", "CREATE_SPEC",
           "check_create_signature", "validate_plugin"]

ENTRY_POINT_GROUP = "mgmpc.plugins"
KINDS = ("model", "projection", "scheme", "backend", "example")
#: The parameter names of ``create`` per kind (the protocol, as pluggy's hook specifications).
CREATE_SPEC: dict[str, tuple[str, ...]] = {kind: create_parameters(kind) for kind in SPECS}
AUTOLOAD_ENV = "MGMPC_DISABLE_PLUGIN_AUTOLOAD"


@dataclass(frozen=True)
class PluginInfo:
    """A loaded plugin and where it came from."""

    kind: str
    name: str
    obj: Any
    distribution: str
    version: str
    entry_point: str


def validate_plugin(kind: str, name: str, obj: Any, where: str) -> None:
    """Raise :class:`PluginError` when ``obj`` does not implement the ``kind`` protocol."""
    # local: importing the registry (the CLI, mgmpc's pytest plugin) loads neither pydantic nor
    # the numerical stack; a plugin being validated has imported them already
    from pydantic import BaseModel

    from mgmpc.backend import Backend

    if kind not in KINDS:
        raise PluginError(f"{where}: unknown plugin kind '{kind}'; expected one of {list(KINDS)} "
                          f"(entry point names are 'kind.name').")
    if kind == "example":
        path = getattr(obj, "path", None)
        if path is None or not hasattr(obj, "description"):
            raise PluginError(f"{where}: example plugin '{name}' needs 'path' and 'description'.")
        if not Path(path).is_file():
            raise PluginError(f"{where}: example plugin '{name}': its problem file {path} does not "
                              f"exist; ship it as package data.")
        return
    if kind == "backend":
        if not (inspect.isclass(obj) and issubclass(obj, Backend)):
            raise PluginError(f"{where}: backend plugin '{name}' must be a subclass of "
                              f"mgmpc.backend.Backend, found {obj!r}.")
        if getattr(obj, "solve", None) is Backend.solve:
            raise PluginError(f"{where}: backend plugin '{name}' does not implement solve().")
        return
    params = getattr(obj, "Params", None)
    if not (inspect.isclass(params) and issubclass(params, BaseModel)):
        raise PluginError(f"{where}: {kind} plugin '{name}' needs a 'Params' attribute that is a "
                          f"pydantic BaseModel subclass; found {params!r}.")
    if params.model_config.get("extra") != "forbid":
        raise PluginError(f"{where}: {kind} plugin '{name}': Params must set "
                          f"model_config = ConfigDict(extra='forbid') so misspelt keys are errors.")
    create = getattr(obj, "create", None)
    if not callable(create):
        raise PluginError(f"{where}: {kind} plugin '{name}' needs a callable 'create'.")
    check_create_signature(kind, name, create, where)


def check_create_signature(kind: str, name: str, create: Any, where: str) -> None:
    """Raise :class:`PluginError` unless ``create`` takes the protocol's parameters by name.

    Parameters
    ----------
    kind : str
        Plugin kind (a key of :data:`CREATE_SPEC`).
    name : str
        Plugin name, for the message.
    create : callable
        The plugin's ``create``.
    where : str
        Where the plugin comes from (entry point and distribution), for the message.
    """
    spec = CREATE_SPEC[kind]
    try:
        sig = inspect.signature(create)
    except (TypeError, ValueError):
        return  # a builtin or C callable: nothing to inspect
    params = sig.parameters
    has_var_kw = any(p.kind is inspect.Parameter.VAR_KEYWORD for p in params.values())
    named = {n for n, p in params.items()
             if p.kind in (inspect.Parameter.POSITIONAL_OR_KEYWORD, inspect.Parameter.KEYWORD_ONLY)}
    missing = [n for n in spec if n not in named and not has_var_kw]
    extra = [n for n, p in params.items()
             if n not in spec and p.default is inspect.Parameter.empty
             and p.kind not in (inspect.Parameter.VAR_POSITIONAL, inspect.Parameter.VAR_KEYWORD)]
    if missing or extra:
        expected = f"create({', '.join(spec)})"
        parts = ([f"missing {missing}"] if missing else []) + (
            [f"unexpected required {extra}"] if extra else [])
        raise PluginError(
            f"{where}: {kind} plugin '{name}': expected signature {expected}, found "
            f"create{sig} ({'; '.join(parts)}); mgmpc calls create with these keyword arguments, "
            f"so the names must match.")


def split_entry_point_name(name: str) -> tuple[str, str]:
    """``"model.robot-detailed"`` (or ``"model:robot-detailed"``) -> ``("model", "robot-detailed")``.

    The dot form follows the packaging spec's recommended entry-point name pattern ``[\\w.-]+``.
    """
    sep = ":" if ":" in name else "."
    kind, _, rest = name.partition(sep)
    return kind, rest


class Registry:
    """Plugins by kind and name."""

    def __init__(self) -> None:
        self._plugins: dict[tuple[str, str], PluginInfo] = {}
        self._failed: dict[tuple[str, str], tuple[str, str]] = {}  # (kind, name) -> (dist, why)
        # discovered but not imported yet: (kind, name) -> (entry point, dist, version, where)
        self._pending: dict[tuple[str, str], tuple[Any, str, str, str]] = {}
        self._loaded = False
        # discovery and a plugin's import are one step each for every thread: a campaign's
        # worker threads ask for plugins at once (without it one of them found a plugin
        # neither pending nor registered yet: "no model plugin named 'robot-detailed'")
        self._lock = threading.RLock()

    def load(self, *, force: bool = False) -> None:
        """Discover entry points (once); a plugin's module is imported when it is first asked for.

        Discovery reads only the installed distributions' metadata, so starting ``mgmpc`` does
        not import every plugin (and what they import); :meth:`get` / :meth:`info` import and
        validate the plugin asked for, :meth:`names`, :meth:`all` and :meth:`failures` every one
        of the kinds they list.
        """
        if self._loaded and not force:
            return
        with self._lock:
            if not self._loaded or force:
                self._discover()
                self._loaded = True

    def _discover(self) -> None:
        """Read the entry points into the pending plugins (:meth:`load`)."""
        only_builtin = os.environ.get(AUTOLOAD_ENV, "") not in ("", "0")
        dists: dict[int, tuple[str, str]] = {}  # name and version parse the metadata: once each
        for ep in metadata.entry_points(group=ENTRY_POINT_GROUP):
            if ep.dist is None:
                dist, version = "unknown", "?"
            else:
                if id(ep.dist) not in dists:
                    dists[id(ep.dist)] = (ep.dist.name, ep.dist.version)
                dist, version = dists[id(ep.dist)]
            if only_builtin and dist != "mgmpc":
                continue
            where = f"entry point '{ep.name} = {ep.value}' of distribution '{dist}'"
            kind, name = split_entry_point_name(ep.name)
            if not name:
                self._skip(ep.name, dist, PluginError(
                    f"{where}: the name must be 'kind.name' (or 'kind:name'), found '{ep.name}'."))
                continue
            self._pending[(kind, name)] = (ep, dist, version, where)

    def _skip(self, ep_name: str, dist: str, exc: Exception, warn: bool = True) -> None:
        """A broken third-party plugin must not break the rest: warn and remember why."""
        if warn:
            warnings.warn(f"mgmpc: skipping plugin from '{dist}': {exc}", RuntimeWarning,
                          stacklevel=3)
        k, n = split_entry_point_name(ep_name)
        if k in KINDS and n:
            self._failed[(k, n)] = (dist, f"{type(exc).__name__}: {exc}")

    def _resolve(self, key: tuple[str, str], warn: bool = True) -> None:
        """Import and validate the pending plugin ``key`` (a no-op when it is not pending).

        ``warn=False`` when the caller raises the failure itself (a plugin asked for by name):
        the error says it once, without a warning repeating it.
        """
        with self._lock:  # a thread resolving key makes the others wait for its result
            pending = self._pending.pop(key, None)
            if pending is None:
                return
            ep, dist, version, where = pending
            kind, name = key
            try:
                obj = ep.load()
                validate_plugin(kind, name, obj, where)
            except Exception as exc:  # a broken third-party plugin must not break the rest
                self._skip(ep.name, dist, exc, warn)
                return
            self._plugins.setdefault(key, PluginInfo(kind, name, obj, dist, version, ep.value))

    def _resolve_all(self, kind: str | None = None) -> None:
        """Import and validate every pending plugin (of one kind)."""
        self.load()
        with self._lock:
            for key in sorted(k for k in self._pending if kind is None or k[0] == kind):
                self._resolve(key)

    def register(self, kind: str, name: str, obj: Any, *, distribution: str = "local") -> None:
        """Register a plugin programmatically (validated like an entry point)."""
        self.load()
        self._pending.pop((kind, name), None)  # the programmatic one replaces an entry point
        validate_plugin(kind, name, obj, f"plugin '{kind}:{name}' registered by {distribution}")
        self._plugins[(kind, name)] = PluginInfo(kind, name, obj, distribution, "-", repr(obj))

    def unregister(self, kind: str, name: str) -> None:
        """Remove a plugin (tests use this)."""
        self._plugins.pop((kind, name), None)
        self._pending.pop((kind, name), None)

    def get(self, kind: str, name: str) -> Any:
        """The plugin object; :class:`UnknownPluginError` with the closest names otherwise."""
        return self.info(kind, name).obj

    def info(self, kind: str, name: str) -> PluginInfo:
        """The plugin with its distribution; the same errors as :meth:`get`.

        Parameters
        ----------
        kind : str
            Plugin kind.
        name : str
            Plugin name.

        Returns
        -------
        PluginInfo
            The plugin and where it came from.
        """
        self.load()
        self._resolve((kind, name), warn=False)  # a failure is the error below
        info = self._plugins.get((kind, name))
        if info is None and (kind, name) in self._failed:
            dist, why = self._failed[(kind, name)]
            raise PluginError(
                f"the {kind} plugin '{name}' of distribution '{dist}' is installed but failed to "
                f"load: {why}. Fix or reinstall '{dist}' (`mgmpc plugins` lists every failure)."
            )
        if info is None:
            names = self.names(kind)
            close = difflib.get_close_matches(name, names, n=3, cutoff=0.4)
            hint = f" Did you mean {' or '.join(repr(c) for c in close)}?" if close else ""
            raise UnknownPluginError(
                f"no {kind} plugin named '{name}'.{hint} Installed {kind} plugins: "
                f"{', '.join(names) or '(none)'}."
            )
        return info

    def create(self, kind: str, name: str, **kwargs: Any) -> Any:
        """Call the plugin's ``create`` with keyword arguments (the names of :data:`CREATE_SPEC`).

        An :class:`~mgmpc.errors.MgmpcError` from the plugin passes through; any other exception
        becomes a :class:`PluginError` naming the plugin, its distribution and what it raised, so
        a bug in a plugin is a one-paragraph message, not a traceback into its code.

        Parameters
        ----------
        kind : str
            ``"model"``, ``"projection"`` or ``"scheme"``.
        name : str
            Plugin name.
        **kwargs
            The protocol's arguments (``params``; for projections also ``source``, ``target``).

        Returns
        -------
        object
            What ``create`` returned.
        """
        from mgmpc.errors import MgmpcError

        info = self.info(kind, name)
        try:
            return info.obj.create(**kwargs)
        except MgmpcError:
            raise
        except Exception as exc:
            raise PluginError(
                f"the {kind} plugin '{name}' (distribution '{info.distribution}' "
                f"{info.version}, {info.entry_point}) failed in create(): "
                f"{type(exc).__name__}: {exc}. This is a bug in the plugin or a parameter it does "
                f"not validate; report it to its authors."
            ) from exc

    def failures(self) -> list[tuple[str, str, str, str]]:
        """Plugins that failed to load: ``(kind, name, distribution, why)``, sorted."""
        self._resolve_all()
        return sorted((k, n, d, why) for (k, n), (d, why) in self._failed.items())

    def names(self, kind: str) -> list[str]:
        """Sorted names of one kind."""
        self._resolve_all(kind)
        return sorted(n for (k, n) in self._plugins if k == kind)

    def all(self) -> list[PluginInfo]:
        """Every plugin, sorted by kind then name."""
        self._resolve_all()
        return sorted(self._plugins.values(), key=lambda p: (KINDS.index(p.kind), p.name))


registry = Registry()
