"""``mgmpc plugins``: every plugin with kind, name, distribution and version."""

from __future__ import annotations

from rich.console import Console
from rich.markup import escape
from rich.table import Table

from mgmpc.cli import app


@app.command("plugins")
def plugins() -> None:
    """List every registered plugin (kind, name, distribution, version, object)."""
    from mgmpc.registry import registry

    table = Table(title="mgmpc plugins")
    for col in ("kind", "name", "distribution", "version", "object"):
        table.add_column(col)
    for p in registry.all():
        obj = p.entry_point if p.kind != "example" else f"{p.obj.description} ({p.obj.path.name})"
        table.add_row(p.kind, p.name, p.distribution, p.version, obj)
    console = Console()
    console.print(table)
    for kind, name, dist, why in registry.failures():
        console.print(f"[red]failed to load[/red]: {kind} plugin {escape(repr(name))} of "
                      f"{escape(repr(dist))}: {escape(why)}", highlight=False)
