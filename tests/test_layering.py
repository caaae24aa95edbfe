"""Imports point down the layers only (docs/architecture.md).

Every import of every source file is parsed with :mod:`ast`, lazy ones inside functions too:

- L0 ``chemcompact_core`` imports the standard library, numpy, scipy and numba only;
- L1 ``dem`` and ``porescale`` import ``chemcompact_core`` and themselves, never each other and
  never the application (:class:`porescale.Snapshot` is the contract between them);
- L2 ``chemcompact`` (the application) imports anything below it;
- L3 ``workflows`` and ``benchmarks`` are scripts on top;
- nowhere is a ``_private`` name imported from another module or reached through one
  (``module._name``), and the modules have no cycle.

``KNOWN`` lists the violations still to be removed: a new violation fails, and so does a listed one
that no longer occurs (so the list only shrinks).
"""

from __future__ import annotations

import ast
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent
PACKAGES = ("chemcompact_core", "dem", "porescale", "chemcompact")
SCRIPTS = ("workflows", "benchmarks")
ALLOWED = {
    "chemcompact_core": {"chemcompact_core"},
    "dem": {"chemcompact_core", "dem"},
    "porescale": {"chemcompact_core", "porescale"},
    "chemcompact": {"chemcompact_core", "dem", "porescale", "chemcompact"},
    "workflows": set(PACKAGES) | {"workflows"},
    "benchmarks": set(PACKAGES) | {"benchmarks"},
}
CORE_THIRD_PARTY = {"numpy", "scipy", "numba"}

KNOWN: set[str] = set()


def _module_name(path: Path) -> str:
    parts = list(path.relative_to(ROOT).with_suffix("").parts)
    if parts[-1] == "__init__":
        parts.pop()
    return ".".join(parts)


def _sources():
    for top in PACKAGES + SCRIPTS:
        for path in sorted((ROOT / top).rglob("*.py")):
            yield path, _module_name(path)


def _is_module(name: str) -> bool:
    p = ROOT.joinpath(*name.split("."))
    return p.with_suffix(".py").is_file() or (p / "__init__.py").is_file()


def _imports_of(node: ast.ImportFrom, path: Path, module: str):
    """(target module, imported names, line) of one ``from ... import``; a submodule is its own target."""
    package = module if path.name == "__init__.py" else module.rpartition(".")[0]
    if node.level:
        base = package.split(".")
        base = base[: len(base) - node.level + 1]
        target = ".".join(base + ([node.module] if node.module else []))
    else:
        target = node.module
    names = [a.name for a in node.names]
    subs = [n for n in names if _is_module(f"{target}.{n}")]
    for n in subs:
        yield f"{target}.{n}", [], node.lineno
    rest = [n for n in names if n not in subs]
    if rest or not subs:
        yield target, rest, node.lineno


def _imports(path: Path, module: str):
    """(target module, imported names, line) for every import in ``path``; relative ones resolved."""
    for node in ast.walk(ast.parse(path.read_text(), str(path))):
        if isinstance(node, ast.Import):
            for a in node.names:
                yield a.name, [], node.lineno
        elif isinstance(node, ast.ImportFrom):
            yield from _imports_of(node, path, module)


def _module_aliases(path: Path, module: str) -> dict[str, str]:
    """Local name -> project module for every module bound by an import in ``path``."""
    bound = {}
    for node in ast.walk(ast.parse(path.read_text(), str(path))):
        if isinstance(node, ast.Import):
            for a in node.names:
                if a.name.split(".")[0] in PACKAGES + SCRIPTS:
                    bound[a.asname or a.name.split(".")[0]] = a.name if a.asname else a.name.split(".")[0]
        elif isinstance(node, ast.ImportFrom) and node.names[0].name != "*":
            for target, names, _line in _imports_of(node, path, module):
                if not names and target.split(".")[0] in PACKAGES + SCRIPTS:
                    short = target.rpartition(".")[2]
                    for a in node.names:
                        if a.name == short:
                            bound[a.asname or a.name] = target
    return bound


def _private_attributes(path: Path, module: str):
    """``alias._name`` where ``alias`` is another project module: a private name reached through it."""
    bound = _module_aliases(path, module)
    for node in ast.walk(ast.parse(path.read_text(), str(path))):
        if isinstance(node, ast.Attribute) and isinstance(node.value, ast.Name) and node.value.id in bound \
                and node.attr.startswith("_") and not node.attr.startswith("__") and bound[node.value.id] != module:
            yield f"{bound[node.value.id]}.{node.attr}"


def _scan():
    violations, graph = set(), {}
    for path, module in _sources():
        top = module.split(".")[0]
        rel = path.relative_to(ROOT)
        edges = graph.setdefault(module, set())
        for target, names, _line in _imports(path, module):
            ttop = target.split(".")[0]
            if top in SCRIPTS and ttop not in PACKAGES + SCRIPTS and _is_module(f"{top}.{target}"):
                ttop, target = top, f"{top}.{target}"   # a script's sibling (workflows/_figure.py)
            if ttop in PACKAGES + SCRIPTS:
                if ttop not in ALLOWED[top]:
                    violations.add(f"{rel} imports {target} ({top} may not import {ttop})")
                if target != module:
                    edges.add(target)
                    for n in names:
                        if n.startswith("_") and not n.startswith("__"):
                            violations.add(f"{rel} imports the private name {target}.{n}")
            elif top == "chemcompact_core" and ttop not in CORE_THIRD_PARTY \
                    and ttop not in sys.stdlib_module_names and ttop != "__future__":
                violations.add(f"{rel} imports {target} (chemcompact_core: stdlib, numpy, scipy, numba only)")
        for name in _private_attributes(path, module):
            violations.add(f"{rel} uses the private name {name}")
    return violations, graph


def _cycles(graph: dict[str, set[str]]) -> list[list[str]]:
    """Strongly connected components of more than one module (Tarjan)."""
    index, low, stack, on, out, counter = {}, {}, [], set(), [], [0]

    def visit(v):
        index[v] = low[v] = counter[0]
        counter[0] += 1
        stack.append(v)
        on.add(v)
        for w in graph.get(v, ()):
            if w not in graph:
                continue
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

    sys.setrecursionlimit(max(sys.getrecursionlimit(), 10_000))
    for v in sorted(graph):
        if v not in index:
            visit(v)
    return out


def _all_violations() -> set[str]:
    violations, graph = _scan()
    for comp in _cycles(graph):
        violations.add("module cycle: " + " <-> ".join(comp))
    return violations


def test_imports_point_down_the_layers():
    found = _all_violations()
    new = sorted(found - KNOWN)
    fixed = sorted(KNOWN - found)
    assert not new, "imports against the layering (docs/architecture.md):\n" + "\n".join(new)
    assert not fixed, "fixed, so delete from KNOWN in tests/test_layering.py:\n" + "\n".join(fixed)


def test_the_guard_sees_a_violation(tmp_path, monkeypatch):
    """The scanner is not blind: an upward import, a private import and a cycle are all reported."""
    monkeypatch.setattr(sys.modules[__name__], "ROOT", tmp_path)
    for pkg in PACKAGES + SCRIPTS:
        (tmp_path / pkg).mkdir()
        (tmp_path / pkg / "__init__.py").write_text("")
    (tmp_path / "dem" / "a.py").write_text("def f():\n    from porescale.b import _g\n")
    (tmp_path / "porescale" / "b.py").write_text("from . import c\n")
    (tmp_path / "porescale" / "c.py").write_text("from porescale import b\n")
    (tmp_path / "chemcompact_core" / "d.py").write_text("import matplotlib\nfrom chemcompact import x\n")
    (tmp_path / "chemcompact" / "e.py").write_text("from porescale import b as mod\nmod._h()\n")
    found = "\n".join(sorted(_all_violations()))
    assert "dem may not import porescale" in found
    assert "private name porescale.b._g" in found
    assert "module cycle: porescale.b <-> porescale.c" in found
    assert "matplotlib (chemcompact_core" in found
    assert "chemcompact_core may not import chemcompact" in found
    assert "chemcompact/e.py uses the private name porescale.b._h" in found
