"""The type stub ``amtc/_core.pyi`` is complete: every public name of the native module
and every public method of its classes is declared (no ``__getattr__`` catch-all)."""

from __future__ import annotations

import ast
from pathlib import Path

from amtc import _core

STUB = Path(_core.__file__).with_name("_core.pyi")
if not STUB.is_file():  # editable install: the stub sits in the source tree
    STUB = Path(__file__).parent.parent / "python" / "amtc" / "_core.pyi"


def _declared() -> tuple[set[str], dict[str, set[str]]]:
    tree = ast.parse(STUB.read_text(encoding="utf-8"))
    top: set[str] = set()
    classes: dict[str, set[str]] = {}
    for n in tree.body:
        if isinstance(n, ast.FunctionDef):
            top.add(n.name)
        elif isinstance(n, ast.AnnAssign) and isinstance(n.target, ast.Name):
            top.add(n.target.id)
        elif isinstance(n, ast.ClassDef):
            top.add(n.name)
            classes[n.name] = {m.name for m in n.body if isinstance(m, ast.FunctionDef)}
    return top, classes


def test_the_stub_declares_every_public_name_and_method() -> None:
    top, classes = _declared()
    runtime = {k for k in dir(_core) if not k.startswith("_")}
    assert runtime - top == set(), sorted(runtime - top)
    for name, methods in classes.items():
        assert "__getattr__" not in methods, name
        public = {k for k in dir(getattr(_core, name)) if not k.startswith("_")}
        assert public - methods == set(), (name, sorted(public - methods))
