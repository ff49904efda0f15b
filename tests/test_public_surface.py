"""The public surface: what each package exports exists, and no module reaches into another
object's or module's underscore names.

An underscore name is private to the object (or module) that owns it: a module may use
``self._x`` / ``cls._x`` / ``super()._x`` on itself, never ``other._x``, ``from m import _x``
or ``getattr(other, "_x")``. Two things are not private although they start with an underscore:
dunders (``__init__``, ``__dict__``) and the documented methods of :func:`collections.namedtuple`
(``_replace``, ``_asdict``, ``_fields``, ``_make``, ``_field_defaults``: underscored so they
cannot clash with field names). The one module allowed to import the compiled extensions
(``opspace._kernel``, ``opspace._strips``) is ``opspace.backend``.
"""

from __future__ import annotations

import ast
import importlib
from pathlib import Path

import pytest

import opspace

SRC = Path(opspace.__file__).parent
NAMEDTUPLE_API = {"_replace", "_asdict", "_fields", "_make", "_field_defaults"}
EXTENSIONS = {"_kernel", "_strips"}
BACKEND = "opspace/backend.py"


def packages() -> list[str]:
    return sorted(".".join(("opspace",) + p.parent.relative_to(SRC).parts)
                  for p in SRC.rglob("__init__.py"))


def private(name: str) -> bool:
    return name.startswith("_") and not (name.startswith("__") and name.endswith("__")) \
        and name not in NAMEDTUPLE_API


def own(node: ast.expr) -> bool:
    """``self``, ``cls`` or ``super()``: the object itself."""
    if isinstance(node, ast.Name):
        return node.id in ("self", "cls")
    return isinstance(node, ast.Call) and isinstance(node.func, ast.Name) \
        and node.func.id == "super" and not node.args


def violations(source: str, path: str) -> list[str]:
    """Each place in ``source`` (the module at ``path``, relative to src/) that uses an underscore
    name of another object or module, as ``path:line: code``."""
    out = []

    def hit(node, what):
        out.append(f"{path}:{node.lineno}: {what}")

    for node in ast.walk(ast.parse(source)):
        if isinstance(node, ast.Attribute) and private(node.attr) and not own(node.value):
            hit(node, ast.unparse(node))
        elif isinstance(node, ast.ImportFrom):
            for alias in node.names:
                ext = node.module in ("opspace", None) and alias.name in EXTENSIONS
                if private(alias.name) and not (ext and path == BACKEND):
                    hit(node, f"from {'.' * node.level}{node.module or ''} import {alias.name}")
        elif isinstance(node, ast.Import):
            for alias in node.names:
                parts = alias.name.split(".")
                if len(parts) > 1 and parts[-1] in EXTENSIONS and path != BACKEND:
                    hit(node, f"import {alias.name}")
        elif isinstance(node, ast.Call) and isinstance(node.func, ast.Name) \
                and node.func.id in ("getattr", "setattr", "hasattr", "delattr") \
                and len(node.args) >= 2 and isinstance(node.args[1], ast.Constant) \
                and isinstance(node.args[1].value, str) and private(node.args[1].value) \
                and not own(node.args[0]):
            hit(node, ast.unparse(node))
    return out


def test_the_scan_catches_planted_violations_and_passes_own_use():
    planted = (
        "from opspace.strips.geometry import _kinds\n"
        "import opspace._kernel\n"
        "from opspace import _strips\n"
        "def f(task, o):\n"
        "    task._fid = 3\n"
        "    return o.inner._cache, getattr(o, '_hidden', None), o.__mangled\n"
    )
    found = violations(planted, "opspace/control.py")
    assert sorted(v.split(": ", 1)[1] for v in found) == sorted([
        "from opspace.strips.geometry import _kinds", "import opspace._kernel",
        "from opspace import _strips", "task._fid", "o.inner._cache",
        "getattr(o, '_hidden', None)", "o.__mangled"]), found
    assert {v.split(":")[1] for v in found} == {"1", "2", "3", "5", "6"}
    clean = (
        "import collections\n"
        "class A:\n"
        "    def __init__(self):\n"
        "        self._x = 1\n"
        "    @classmethod\n"
        "    def make(cls):\n"
        "        return cls._y, super()._z, getattr(self, '_w', 0), type(cls).__name__\n"
        "def g(ev):\n"
        "    return ev._replace(a=1)._asdict(), ev.__dict__\n"
    )
    assert violations(clean, "opspace/tasks/base.py") == []
    # the compiled extensions: only the backend imports them
    assert violations("from opspace import _kernel\n", BACKEND) == []
    assert len(violations("from opspace import _kernel\n", "opspace/dynamics.py")) == 1


def test_no_module_reaches_into_another_objects_underscore_names():
    found = []
    for path in sorted(SRC.rglob("*.py")):
        rel = path.relative_to(SRC.parent).as_posix()
        found += violations(path.read_text(encoding="utf-8"), rel)
    assert found == [], "\n".join(found)


@pytest.mark.parametrize("name", packages())
def test_each_package_declares_all_and_its_names_exist(name):
    pkg = importlib.import_module(name)
    assert isinstance(getattr(pkg, "__all__", None), list), f"{name} has no __all__ list"
    names = pkg.__all__
    assert len(set(names)) == len(names), f"{name}.__all__ repeats a name"
    ns: dict = {}
    exec(f"from {name} import *", ns)  # noqa: S102 (what a user's star import gets: each name)
    missing = [n for n in names if n not in ns]
    assert missing == [], f"{name}.__all__ names what it does not define: {missing}"
    # what the package's __init__ takes from its own modules (not as _private) it exports
    tree = ast.parse(Path(pkg.__file__).read_text(encoding="utf-8"))
    imported = {a.asname or a.name for node in tree.body if isinstance(node, ast.ImportFrom)
                and (node.level or (node.module or "").startswith(name + "."))
                for a in node.names}
    unexported = sorted(n for n in imported if not n.startswith("_") and n not in names)
    assert unexported == [], f"{name} imports but does not export {unexported}"


def test_packages_found():
    """The parametrisation above covers the package tree (not an empty list)."""
    found = packages()
    assert "opspace" in found and "opspace.bench" in found and "opspace.compliance" in found
    assert len(found) == len(list(SRC.rglob("__init__.py")))
