"""``mgmpc plugins``: every plugin with kind, name, distribution and version; ``--params NAME``
prints one plugin's parameters."""

from __future__ import annotations

import inspect
from typing import TYPE_CHECKING, Any

import typer

from mgmpc.cli import app, epilog

if TYPE_CHECKING:
    from rich.table import Table


def _type_name(annotation: Any) -> str:
    """``list[mgmpc.plugins.schemes.tube.RowParam] | None`` -> ``list[RowParam] | None``."""
    import re

    if isinstance(annotation, type):
        return annotation.__name__
    return re.sub(r"\b(?:[A-Za-z_]\w*\.)+([A-Za-z_]\w*)", r"\1", str(annotation))


def params_table(kind: str, name: str, obj: Any) -> Table:
    """A plugin's parameters: name, type, default (or "required") and description.

    Parameters
    ----------
    kind : str
        Plugin kind.
    name : str
        Plugin name.
    obj : object
        The plugin (a ``Params`` model for models, projections and schemes; the class for back
        ends, whose constructor keywords are listed).

    Returns
    -------
    rich.table.Table
        One row per parameter.
    """
    from pydantic_core import PydanticUndefined
    from rich.markup import escape
    from rich.table import Table

    t = Table(title=f"{kind} plugin '{escape(name)}': parameters")
    for col in ("parameter", "type", "default", "description"):
        t.add_column(col)
    params = getattr(obj, "Params", None)
    if params is not None:
        for field, info in params.model_fields.items():
            if info.is_required():
                default = "required"
            elif info.default_factory is not None:
                default = repr(info.default_factory())  # type: ignore[call-arg]
            else:
                default = "" if info.default is PydanticUndefined else repr(info.default)
            t.add_row(field, escape(_type_name(info.annotation)), escape(default),
                      escape(info.description or ""))
    elif kind == "backend":
        sig = inspect.signature(obj.__init__)
        for p in list(sig.parameters.values())[2:]:  # self, transcription
            if p.kind in (p.VAR_KEYWORD, p.VAR_POSITIONAL) or p.name == "allow_unsafe":
                continue  # allow_unsafe comes from the command line, never from a file
            default = "required" if p.default is p.empty else repr(p.default)
            t.add_row(p.name, escape(_type_name(p.annotation)), escape(default),
                      "see docs/problem-files.md (back-end options)")
    elif kind == "example":
        t.add_row("path", "file", escape(str(obj.path)), escape(obj.description))
    return t


@app.command("plugins", epilog=epilog(
    ["mgmpc plugins", "mgmpc plugins --params tube", "mgmpc plugins --params model.linear"],
    {0: "listed", 2: "no plugin of that name"}))
def plugins(
    params: str | None = typer.Option(
        None, "--params", help="Print this plugin's parameters (NAME or KIND.NAME) with types and "
        "defaults."),
) -> None:
    """List every registered plugin (kind, name, distribution, version, object)."""
    from rich.console import Console
    from rich.markup import escape
    from rich.table import Table

    from mgmpc.errors import UnknownPluginError
    from mgmpc.registry import KINDS, registry, split_entry_point_name

    console = Console()
    if params is not None:
        kind, name = split_entry_point_name(params)
        wanted = [(kind, name)] if kind in KINDS and name else [
            (p.kind, p.name) for p in registry.all() if p.name == params]
        if not wanted:
            names = sorted({p.name for p in registry.all()})
            import difflib

            close = difflib.get_close_matches(params, names, n=3, cutoff=0.4)
            raise UnknownPluginError(
                f"no plugin named '{params}'."
                + (f" Did you mean {' or '.join(repr(c) for c in close)}?" if close else "")
                + " `mgmpc plugins` lists them all.")
        for k, n in wanted:
            console.print(params_table(k, n, registry.get(k, n)))
        return
    table = Table(title="mgmpc plugins")
    for col in ("kind", "name", "distribution", "version", "object"):
        table.add_column(col)
    for p in registry.all():
        obj = p.entry_point if p.kind != "example" else f"{p.obj.description} ({p.obj.path.name})"
        table.add_row(p.kind, p.name, p.distribution, p.version, obj)
    console.print(table)
    for kind, name, dist, why in registry.failures():
        console.print(f"[red]failed to load[/red]: {kind} plugin {escape(repr(name))} of "
                      f"{escape(repr(dist))}: {escape(why)}", highlight=False)
