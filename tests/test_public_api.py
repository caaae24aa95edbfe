"""The names users import exist: a move that loses one fails here at once.

Collected from the Python code blocks of README.md and docs/*.md and from the imports of
workflows/ and benchmarks/ (static parse: nothing is run), plus every name each package root
declares in ``__all__``.
"""

from __future__ import annotations

import ast
import importlib
import re
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parent.parent
PACKAGES = ("chemcompact_core", "dem", "porescale", "chemcompact")


def _from_imports(source: str):
    try:
        tree = ast.parse(source)
    except SyntaxError:
        return
    for node in ast.walk(tree):
        if isinstance(node, ast.ImportFrom) and not node.level and node.module \
                and node.module.split(".")[0] in PACKAGES:
            for a in node.names:
                yield node.module, a.name


def _used_names() -> set[tuple[str, str]]:
    used = set()
    for md in [ROOT / "README.md", *sorted((ROOT / "docs").glob("*.md"))]:
        for block in re.findall(r"```python\n(.*?)```", md.read_text(), flags=re.S):
            used.update(_from_imports(block))
    for top in ("workflows", "benchmarks"):
        for path in sorted((ROOT / top).rglob("*.py")):
            used.update(_from_imports(path.read_text()))
    return used


USED = sorted(_used_names())


def test_the_readme_example_imports_from_package_roots():
    readme = {m for m, _ in _from_imports("\n".join(
        re.findall(r"```python\n(.*?)```", (ROOT / "README.md").read_text(), flags=re.S)))}
    assert readme and readme <= set(PACKAGES), f"README example imports submodules: {sorted(readme)}"


@pytest.mark.parametrize(("module", "name"), USED, ids=[f"{m}:{n}" for m, n in USED])
def test_an_imported_name_exists(module, name):
    mod = importlib.import_module(module)
    assert hasattr(mod, name) or importlib.util.find_spec(f"{module}.{name}") is not None, \
        f"{module} has no {name}"


@pytest.mark.parametrize("package", PACKAGES)
def test_package_roots_export_what_they_declare(package):
    mod = importlib.import_module(package)
    exported = getattr(mod, "__all__", None)
    assert exported, f"{package}/__init__.py declares no __all__"
    missing = [n for n in exported if not hasattr(mod, n)]
    assert not missing, f"{package}.__all__ names missing attributes: {missing}"
