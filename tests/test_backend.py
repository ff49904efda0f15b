"""The backend's place in the import graph: the core modules import downward only.

The graph is read from the source files (every ``import opspace…`` / ``from opspace… import``,
at module level or inside functions), not from the running interpreter.
"""

import ast
from pathlib import Path

import opspace

SRC = Path(opspace.__file__).parent
CORE = ("model", "dynamics", "control", "tasks", "behaviors", "backend")


def _module_name(path: Path, src: Path = SRC) -> str:
    rel = path.relative_to(src.parent).with_suffix("")
    parts = list(rel.parts)
    if parts[-1] == "__init__":
        parts.pop()
    return ".".join(parts)


def _is_module(src: Path, name: str) -> bool:
    """``name`` (opspace.…) is a module under ``src``: a .py file, a package, or one of the
    compiled extensions (installed beside the sources, not in them)."""
    where = src.parent / Path(*name.split("."))
    return where.with_suffix(".py").is_file() or (where / "__init__.py").is_file() or \
        name in ("opspace._kernel", "opspace._strips")


def _imports(path: Path, name: str, src: Path = SRC) -> set[str]:
    """The opspace modules ``path`` imports (``from opspace import x`` counts as opspace.x when
    x is a module, as an import of the package ``opspace`` otherwise)."""
    out = set()
    package = name if path.name == "__init__.py" else name.rpartition(".")[0]
    for node in ast.walk(ast.parse(path.read_text())):
        if isinstance(node, ast.Import):
            out |= {a.name for a in node.names if a.name.startswith("opspace")}
        elif isinstance(node, ast.ImportFrom):
            base = node.module or ""
            if node.level:
                base = ".".join(package.split(".")[:len(package.split(".")) - node.level + 1] +
                                ([node.module] if node.module else []))
            if not base.startswith("opspace"):
                continue
            for a in node.names:  # a submodule, else a name of the module `base`
                sub = f"{base}.{a.name}"
                out.add(sub if _is_module(src, sub) else base)
    return out


def _graph(src: Path) -> dict[str, set[str]]:
    """Module → the opspace modules it imports, over every module under ``src``."""
    graph = {_module_name(p, src): _imports(p, _module_name(p, src), src)
             for p in sorted(src.rglob("*.py"))}
    return {m: {d for d in deps if d in graph and d != m} for m, deps in graph.items()}


def _core(name: str) -> bool:
    return any(name == f"opspace.{c}" or name.startswith(f"opspace.{c}.") for c in CORE)


def core_cycles(src: Path) -> list[list[str]]:
    """Import cycles through a core module (as paths m → … → m), one per core module."""
    graph = _graph(src)
    cycles = []
    for m in sorted(n for n in graph if _core(n)):
        parent, stack = {m: None}, [m]
        while stack:  # depth-first search for a path back to m
            n = stack.pop()
            if m in graph[n]:
                path = [m]
                while n is not None:
                    path.append(n)
                    n = parent[n]
                cycles.append(path[::-1])
                break
            for d in sorted(graph[n]):
                if d not in parent:
                    parent[d] = n
                    stack.append(d)
    return cycles


def test_no_import_cycle_through_the_core_modules():
    assert "opspace.backend" in _graph(SRC)
    assert core_cycles(SRC) == []


def test_the_cycle_check_finds_a_cycle(tmp_path):
    """The check itself: a core module importing a module that imports it back is found."""
    pkg = tmp_path / "opspace"
    (pkg / "tasks").mkdir(parents=True)
    (pkg / "__init__.py").write_text("")
    (pkg / "tasks" / "__init__.py").write_text("from opspace.tasks import frame\n")
    (pkg / "tasks" / "frame.py").write_text("def f():\n    from opspace import helper\n")
    (pkg / "helper.py").write_text("from opspace.tasks.frame import f\n")
    cycles = core_cycles(pkg)
    assert ["opspace.tasks.frame", "opspace.helper", "opspace.tasks.frame"] in cycles


def test_the_backend_imports_no_task_behaviour_or_controller():
    deps = _imports(SRC / "backend.py", "opspace.backend")
    assert deps <= {"opspace", "opspace._kernel", "opspace._strips", "opspace._validate",
                    "opspace.errors"}, deps


def test_only_the_backend_imports_the_kernels():
    importers = set()
    for path in SRC.rglob("*.py"):
        name = _module_name(path)
        if _imports(path, name) & {"opspace._kernel", "opspace._strips"}:
            importers.add(name)
    assert importers <= {"opspace.backend"}, importers
