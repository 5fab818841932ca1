"""Meta-tests in the spirit of python-control: every documented parameter list is complete."""

from __future__ import annotations

import importlib
import inspect
import pkgutil
import re

import pytest

import mgmpc
import mgmpc.plugins
import mgmpc.proofs


def _public_callables() -> list[tuple[str, object, str]]:
    out = []
    for pkg in (mgmpc, mgmpc.plugins, mgmpc.proofs):
        for m in pkgutil.walk_packages(pkg.__path__, pkg.__name__ + "."):
            if m.name.rsplit(".", 1)[-1].startswith("_") or ".cli" in m.name:
                continue
            mod = importlib.import_module(m.name)
            for name, obj in vars(mod).items():
                if name.startswith("_") or getattr(obj, "__module__", None) != mod.__name__:
                    continue
                if inspect.isfunction(obj):
                    out.append((f"{mod.__name__}.{name}", obj, obj.__doc__ or ""))
                elif inspect.isclass(obj):
                    for n, f in vars(obj).items():
                        if not inspect.isfunction(f):
                            continue
                        if n == "__init__":
                            out.append((f"{mod.__name__}.{name}", f, obj.__doc__ or ""))
                        elif not n.startswith("_"):
                            out.append((f"{mod.__name__}.{name}.{n}", f, f.__doc__ or ""))
    return out


CALLABLES = _public_callables()


def test_there_is_something_to_check() -> None:
    assert len(CALLABLES) > 150


@pytest.mark.parametrize(("qualname", "func", "doc"), [c for c in CALLABLES if "Parameters\n" in c[2]],
                         ids=lambda v: v if isinstance(v, str) and "." in v and "\n" not in v else "")
def test_documented_parameters_are_complete(qualname: str, func, doc: str) -> None:
    """Where a docstring has a numpydoc Parameters section, it names every parameter."""
    section = doc.split("Parameters", 1)[1]
    names = [p.name for p in inspect.signature(func).parameters.values()
             if p.name not in ("self", "cls") and p.kind not in (p.VAR_KEYWORD, p.VAR_POSITIONAL)]
    undocumented = [n for n in names
                    if not re.search(rf"(^|\n)\s*([\w]+, )*{re.escape(n)}(, [\w]+)*\s*:", section)]
    assert not undocumented, f"{qualname}: undocumented parameters {undocumented}"
