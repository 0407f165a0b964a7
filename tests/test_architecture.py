"""The package's layering (fishocp.ARCHITECTURE): no module imports one above it, lazy imports
included, and every module has a layer; the code meets its lint rules."""
import ast
from pathlib import Path

import pytest

import fishocp

PKG = Path(fishocp.__file__).parent
ROOT = PKG.parent
LAYER = {m: i for i, (_, _, mods) in enumerate(fishocp.ARCHITECTURE) for m in mods}


def _imports(module: str):
    """(line, imported fishocp module) for every relative or absolute import in ``module``."""
    tree = ast.parse((PKG / f"{module}.py").read_text(encoding="utf-8"))
    for node in ast.walk(tree):
        if isinstance(node, ast.ImportFrom):
            base = node.module or ""
            if node.level == 0 and not base.startswith("fishocp"):
                continue
            if node.level == 0:
                base = base[len("fishocp"):].lstrip(".")
            if base:
                yield node.lineno, base.split(".")[0]
            else:                           # from . import x: x is a submodule or a package name
                for alias in node.names:
                    yield node.lineno, alias.name if alias.name in LAYER else "__init__"
        elif isinstance(node, ast.Import):
            for alias in node.names:
                if alias.name.startswith("fishocp."):
                    yield node.lineno, alias.name.split(".")[1]


def test_every_module_has_one_layer():
    mods = sorted(p.stem for p in PKG.glob("*.py"))
    listed = [m for _, _, ms in fishocp.ARCHITECTURE for m in ms]
    assert sorted(listed) == mods, "ARCHITECTURE must list each module of fishocp/ once"


def test_no_module_imports_one_above_it():
    upward = []
    for module, layer in LAYER.items():
        for line, target in _imports(module):
            assert target in LAYER, f"{module}.py:{line} imports unknown fishocp.{target}"
            if LAYER[target] > layer:
                upward.append(f"{module}.py:{line} ({fishocp.ARCHITECTURE[layer][0]}) imports "
                              f"{target} ({fishocp.ARCHITECTURE[LAYER[target]][0]})")
    assert not upward, "imports that go up the architecture:\n" + "\n".join(upward)


def test_the_check_finds_an_upward_import(tmp_path, monkeypatch):
    """The check itself can fail: a base module that imports the API is caught."""
    (tmp_path / "errors.py").write_text("from .api import solve\n")
    for p in Path(fishocp.__file__).parent.glob("*.py"):
        if p.name != "errors.py":
            (tmp_path / p.name).write_text(p.read_text(encoding="utf-8"), encoding="utf-8")
    monkeypatch.setitem(globals(), "PKG", tmp_path)
    try:
        test_no_module_imports_one_above_it()
    except AssertionError as exc:
        assert "errors.py:1 (base) imports api (api)" in str(exc)
    else:
        raise AssertionError("an upward import was not found")


def test_the_code_meets_its_lint_rules():
    """ruff with the rules pyproject.toml selects (pyflakes, syntax errors, bugbear): an unused
    import, an undefined name or a loop variable left unused fails the suite, as in CI."""
    import subprocess
    import sys

    pytest.importorskip("ruff")
    r = subprocess.run([sys.executable, "-m", "ruff", "check", "--output-format", "concise",
                        "fishocp", "tests", "benchmarks", "examples", "scripts"],
                       cwd=ROOT, capture_output=True, text=True)
    assert r.returncode == 0, r.stdout + r.stderr
