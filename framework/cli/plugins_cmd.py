"""``mgmpc plugins``: every plugin with kind, name, distribution and version."""

from __future__ import annotations

from rich.console import Console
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
    Console().print(table)
