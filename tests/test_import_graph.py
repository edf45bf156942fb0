"""The layers, read from the source: core <- envs <- baselines <- training <- studies.

Every module's imports are parsed with :mod:`ast`, including the ones inside functions and
``if`` blocks, and resolved to absolute module names. The test fails on

- an import from the core (``cplx_marl/``) of anything but the standard library, numpy and
  scipy;
- an import that points up the layers (e.g. ``cplx_marl.envs`` importing
  ``cplx_marl.training``);
- an import cycle between modules, whatever the layers.
"""

from __future__ import annotations

import ast
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]

#: Folder -> package, as in pyproject's ``[tool.setuptools.package-dir]``; lowest layer first.
LAYERS = [
    ("cplx_marl", "cplx_marl"),
    ("envs", "cplx_marl.envs"),
    ("baselines", "cplx_marl.baselines"),
    ("training", "cplx_marl.training"),
    ("studies", "cplx_marl.studies"),
]
CORE_THIRD_PARTY = {"numpy", "scipy"}


def _modules() -> dict[str, Path]:
    mods: dict[str, Path] = {}
    for folder, package in LAYERS:
        base = ROOT / folder
        for path in sorted(base.rglob("*.py")):
            rel = path.relative_to(base).with_suffix("")
            parts = [p for p in rel.parts if p != "__init__"]
            mods[".".join([package, *parts])] = path
    return mods


MODULES = _modules()


def _layer(module: str) -> int:
    best = -1
    for i, (_, package) in enumerate(LAYERS):
        if module == package or module.startswith(package + "."):
            best = i  # the longest matching package wins (cplx_marl.envs over cplx_marl)
    return best


def _imports(module: str, path: Path) -> list[tuple[str, int]]:
    """Absolute names this module imports, with line numbers (every scope)."""
    tree = ast.parse(path.read_text(encoding="utf-8"), str(path))
    is_pkg = path.name == "__init__.py"
    package = module if is_pkg else module.rpartition(".")[0]
    out = []
    for node in ast.walk(tree):
        if isinstance(node, ast.Import):
            out += [(alias.name, node.lineno) for alias in node.names]
        elif isinstance(node, ast.ImportFrom):
            if node.level:
                base = package.split(".")
                base = base[: len(base) - (node.level - 1)]
                name = ".".join(base + ([node.module] if node.module else []))
            else:
                name = node.module or ""
            out.append((name, node.lineno))
            # `from pkg import mod` imports the submodule pkg.mod when it is one of ours.
            for alias in node.names:
                sub = f"{name}.{alias.name}"
                if sub in MODULES:
                    out.append((sub, node.lineno))
    return out


def _internal(name: str) -> str | None:
    """The module of ours that ``import name`` executes last (its own file), if any."""
    while name:
        if name in MODULES:
            return name
        name = name.rpartition(".")[0]
    return None


def _graph() -> dict[str, set[str]]:
    graph: dict[str, set[str]] = {m: set() for m in MODULES}
    for module, path in MODULES.items():
        for name, _ in _imports(module, path):
            target = _internal(name)
            if target and target != module:
                graph[module].add(target)
    return graph


def test_core_imports_only_stdlib_numpy_scipy():
    stdlib = set(sys.stdlib_module_names)
    bad = []
    for module, path in MODULES.items():
        if _layer(module) != 0:
            continue
        for name, line in _imports(module, path):
            top = name.split(".")[0]
            if top == "cplx_marl":
                if _layer(name) != 0:
                    bad.append(f"{path.relative_to(ROOT)}:{line}: imports {name}")
            elif top not in stdlib and top not in CORE_THIRD_PARTY:
                bad.append(f"{path.relative_to(ROOT)}:{line}: imports {name}")
    assert not bad, "the core may import only the standard library, numpy and scipy:\n" + "\n".join(
        bad
    )


def test_every_import_of_ours_resolves():
    """An import of a cplx_marl module that does not exist (say, after a move) is an error."""
    bad = []
    for module, path in MODULES.items():
        for name, line in _imports(module, path):
            if name.split(".")[0] == "cplx_marl" and name not in MODULES:
                parent, _, attr = name.rpartition(".")
                if parent in MODULES and attr and _defines(MODULES[parent], attr):
                    continue  # `from cplx_marl.x import name` where name is defined in x
                bad.append(f"{path.relative_to(ROOT)}:{line}: {module} imports {name}")
    assert not bad, "imports of modules that do not exist:\n" + "\n".join(bad)


def _defines(path: Path, name: str) -> bool:
    tree = ast.parse(path.read_text(encoding="utf-8"))
    for node in ast.walk(tree):
        if (
            isinstance(node, ast.FunctionDef | ast.ClassDef | ast.AsyncFunctionDef)
            and node.name == name
        ):
            return True
        if isinstance(node, ast.Name) and node.id == name and isinstance(node.ctx, ast.Store):
            return True
        if isinstance(node, ast.alias) and (node.asname or node.name).split(".")[0] == name:
            return True
    return False


def test_no_upward_imports():
    bad = []
    for module, path in MODULES.items():
        for name, line in _imports(module, path):
            if name.split(".")[0] == "cplx_marl" and _layer(name) > _layer(module):
                bad.append(f"{path.relative_to(ROOT)}:{line}: {module} imports {name}")
    assert not bad, (
        "imports must point down the layers core <- envs <- baselines <- "
        "training <- studies:\n" + "\n".join(bad)
    )


def _cycles(graph: dict[str, set[str]]) -> list[list[str]]:
    """Strongly connected components with more than one module (Tarjan)."""
    index: dict[str, int] = {}
    low: dict[str, int] = {}
    stack: list[str] = []
    on: set[str] = set()
    out: list[list[str]] = []
    counter = [0]

    def visit(v: str) -> None:
        index[v] = low[v] = counter[0]
        counter[0] += 1
        stack.append(v)
        on.add(v)
        for w in sorted(graph[v]):
            if w not in index:
                visit(w)
                low[v] = min(low[v], low[w])
            elif w in on:
                low[v] = min(low[v], index[w])
        if low[v] == index[v]:
            comp = []
            while True:
                w = stack.pop()
                on.discard(w)
                comp.append(w)
                if w == v:
                    break
            if len(comp) > 1:
                out.append(sorted(comp))

    sys.setrecursionlimit(max(10_000, sys.getrecursionlimit()))
    for v in sorted(graph):
        if v not in index:
            visit(v)
    return out


def test_no_import_cycles():
    graph = _graph()
    # A package's __init__ re-exporting its submodules is not a cycle of logic: a submodule
    # that imports a sibling goes through the package, which Python resolves by name.
    for pkg in [p for _, p in LAYERS] + [m for m in MODULES if MODULES[m].name == "__init__.py"]:
        for m in graph:
            if m.startswith(pkg + ".") and pkg in graph[m]:
                graph[m].discard(pkg)
    cycles = _cycles(graph)
    assert not cycles, "import cycles (imports inside functions count):\n" + "\n".join(
        " <-> ".join(c) for c in cycles
    )


@pytest.mark.parametrize(
    "source, expect",
    [
        ("import matplotlib\n", "core"),
        ("def f():\n    from cplx_marl.training import train\n", "up"),
    ],
)
def test_the_checks_can_fail(tmp_path, monkeypatch, source, expect):
    """The parser sees imports at module level and inside functions."""
    path = tmp_path / "fake.py"
    path.write_text(source)
    names = [n for n, _ in _imports("cplx_marl.fake", path)]
    if expect == "core":
        assert names == ["matplotlib"]
    else:
        assert "cplx_marl.training" in names and _layer("cplx_marl.training") > 0
