"""Layer contract of ``formationkit``, checked statically with :mod:`ast` (no imports).

All imports of ``formationkit.*`` modules (module- and function-level: a lazy import
still couples two modules) must respect ``LAYERS`` and form no cycle.
``formationkit/__init__.py`` only re-exports lazily (PEP 562): it is skipped as an
importer, and imports of the bare package ``formationkit`` are ignored.
"""

from __future__ import annotations

import ast
import itertools
from pathlib import Path

import pytest

#: Lowest to highest; ``formationkit.X.Y`` belongs to the layer of ``formationkit.X``.
LAYERS: list[list[str]] = [
    ["errors", "enums", "expressions", "graphs", "registry", "params", "exports"],
    ["shapes"],
    ["dynamics"],
    ["controllers"],
    ["plants"],
    ["protocols"],
    ["network"],
    ["scenarios"],
    ["synthesis"],
    ["safety"],
    ["sim"],
    ["analysis"],
    ["io"],
    ["viz"],
    ["studies"],
    ["lab"],
    ["envs"],
    ["cli"],
]
PACKAGE = "formationkit"
SRC = Path(__file__).resolve().parents[1] / "src" / PACKAGE
Import = tuple[str, str, str, int]  # importer, imported, file, line


def collect_imports(pkg_root: Path) -> tuple[set[str], list[Import]]:
    """All module names under ``pkg_root``, and their imports of ``formationkit.*``."""
    modules: dict[str, tuple[Path, bool]] = {}
    for path in sorted(pkg_root.rglob("*.py")):
        parts = [PACKAGE, *path.relative_to(pkg_root).with_suffix("").parts]
        is_pkg = parts[-1] == "__init__"
        modules[".".join(parts[:-1] if is_pkg else parts)] = (path, is_pkg)
    found: set[Import] = set()
    for name, (path, is_pkg) in modules.items():
        if name == PACKAGE:
            continue  # lazy re-exporter: exempt as an importer
        where = path.relative_to(pkg_root.parents[1]).as_posix()
        for node in ast.walk(ast.parse(path.read_text(), filename=str(path))):
            targets = []
            if isinstance(node, ast.Import):
                targets = [alias.name for alias in node.names]
            elif isinstance(node, ast.ImportFrom):
                base = node.module or ""
                if node.level:  # relative: resolve against the module's package
                    package = name.split(".")[: None if is_pkg else -1]
                    if node.level > len(package):
                        continue
                    package = package[: len(package) - node.level + 1]
                    base = ".".join(package + ([node.module] if node.module else []))
                for alias in node.names:  # `from pkg import sub` imports pkg.sub
                    sub = f"{base}.{alias.name}"
                    targets.append(sub if sub in modules else base)
            found |= {(name, t, where, node.lineno) for t in targets if t.startswith(PACKAGE + ".") and t != name}
    return set(modules) - {PACKAGE}, sorted(found, key=lambda i: (i[2], i[3], i[1]))


def layer_of(module: str) -> tuple[int, str] | None:
    """(layer index, short label) of ``module``, or None if it is in no layer."""
    head = module.split(".")[1] if "." in module else ""
    return next(((i, head) for i, group in enumerate(LAYERS) if head in group), None)


def layer_violations(pkg_root: Path) -> list[str]:
    """Modules in no layer, then every import of a higher layer, one per line."""
    modules, imports = collect_imports(pkg_root)
    hint = "add it to LAYERS in tests/test_layers.py"
    out = [f"module {m} is in no layer: {hint}" for m in sorted(modules) if not layer_of(m)]
    for importer, target, path, line in imports:
        src, dst = layer_of(importer), layer_of(target)
        if src and not dst:
            out.append(f"{path}:{line}: {importer} imports {target}, in no layer: {hint}")
        elif src and dst and dst[0] > src[0]:
            out.append(
                f"{path}:{line}: {importer} ({src[1]}) imports {target} "
                f"({dst[1]}), a higher layer ({dst[0]} > {src[0]})"
            )
    return out


def _sccs(graph: dict[str, dict[str, str]]) -> list[list[str]]:
    """Strongly connected components of ``graph`` (Tarjan's algorithm)."""
    index: dict[str, int] = {}
    low: dict[str, int] = {}
    stack: list[str] = []
    result: list[list[str]] = []

    def visit(v: str) -> None:
        index[v] = low[v] = len(index)
        stack.append(v)
        for w in graph[v]:
            if w not in index:
                visit(w)
                low[v] = min(low[v], low[w])
            elif w in stack:
                low[v] = min(low[v], index[w])
        if low[v] == index[v]:
            cut = stack.index(v)
            result.append(stack[cut:])
            del stack[cut:]

    for v in sorted(graph):
        if v not in index:
            visit(v)
    return result


def _shortest_cycle(graph: dict[str, dict[str, str]], start: str) -> list[str]:
    """A shortest cycle through ``start`` (breadth-first), as [start, ..., start]."""
    prev: dict[str, str] = {}
    queue = [start]
    for v in queue:
        for w in sorted(graph[v]):
            if w == start:
                chain = [v]
                while chain[-1] != start:
                    chain.append(prev[chain[-1]])
                return [*reversed(chain), start]
            if w not in prev:
                prev[w] = v
                queue.append(w)
    raise AssertionError(f"{start} is on no cycle")


def import_cycles(pkg_root: Path) -> list[str]:
    """Cycles as ``a -> b -> a (file:line, ...)``, together covering every SCC."""
    modules, imports = collect_imports(pkg_root)
    graph: dict[str, dict[str, str]] = {m: {} for m in modules}
    for importer, target, path, line in imports:
        if target in graph:  # implicit parent-package imports are not edges
            graph[importer].setdefault(target, f"{path}:{line}")
    out, covered = [], set()
    for start in sorted(v for c in _sccs(graph) if len(c) > 1 for v in c):
        if start not in covered:
            chain = _shortest_cycle(graph, start)
            covered.update(chain)
            where = ", ".join(graph[a][b] for a, b in itertools.pairwise(chain))
            out.append(f"cycle: {' -> '.join(chain)} ({where})")
    return out


def test_layers() -> None:
    """Every module is in a layer and no module imports a higher layer."""
    if violations := layer_violations(SRC):
        pytest.fail("layer violations:\n" + "\n".join(violations), pytrace=False)


def test_no_import_cycles() -> None:
    """The import graph among formationkit modules is acyclic."""
    if cycles := import_cycles(SRC):
        pytest.fail("import cycles:\n" + "\n".join(cycles), pytrace=False)


def test_checker_self_test(tmp_path: Path) -> None:
    """The checker reports exactly the planted stray module, upward import and cycles."""
    root = tmp_path / "src" / PACKAGE
    for rel, text in {
        "__init__.py": "from .cli import main\n",  # exempt importer
        "errors.py": "import numpy\nfrom formationkit import __version__\n"
        "def f():\n    from .shapes.core import x, y\n",  # upward, lazy
        "shapes/__init__.py": "from . import core\nthing = 1\n",
        "shapes/core.py": "from . import thing\nfrom ..errors import E\n",
        "cli.py": "import formationkit.shapes.core\n",  # downward: allowed
        "foo.py": "",
    }.items():
        (root / rel).parent.mkdir(parents=True, exist_ok=True)
        (root / rel).write_text(text)
    assert layer_violations(root) == [
        "module formationkit.foo is in no layer: add it to LAYERS in tests/test_layers.py",
        "src/formationkit/errors.py:4: formationkit.errors (errors) imports "
        "formationkit.shapes.core (shapes), a higher layer (1 > 0)",
    ]
    assert import_cycles(root) == [
        "cycle: formationkit.errors -> formationkit.shapes.core -> formationkit.errors "
        "(src/formationkit/errors.py:4, src/formationkit/shapes/core.py:2)",
        "cycle: formationkit.shapes -> formationkit.shapes.core -> formationkit.shapes "
        "(src/formationkit/shapes/__init__.py:1, src/formationkit/shapes/core.py:1)",
    ]
