"""The package's layering (fishocp.ARCHITECTURE): a package per layer, no module imports one
above it, lazy imports included, nothing imports fishocp by ``__import__`` or
``import_module`` (except the lazy public names of ``fishocp/__init__.py``), and there is no
import cycle; the code meets its lint rules."""
import ast
from pathlib import Path

import pytest

import fishocp

PKG = Path(fishocp.__file__).parent
ROOT = PKG.parent
#: the top-level modules every layer may import, and the package's own entry points
BASE = ("errors", "_version")
ENTRY = ("__init__", "__main__", "_entry")


def _layers():
    """{package or top-level module: its layer} from :data:`fishocp.ARCHITECTURE`."""
    layer = {m: -1 for m in BASE}
    layer.update({name: i for i, (name, _) in enumerate(fishocp.ARCHITECTURE)})
    layer.update({m: len(fishocp.ARCHITECTURE) for m in ENTRY})
    return layer


def _modules(pkg=None):
    """{dotted module name below fishocp: its file} of every module of the package."""
    pkg = pkg or PKG
    out = {}
    for p in sorted(pkg.rglob("*.py")):
        parts = list(p.relative_to(pkg).with_suffix("").parts)
        if parts[-1] == "__init__" and len(parts) > 1:
            parts = parts[:-1]
        out[".".join(parts)] = p
    return out


def _imports(module: str, path: Path, known):
    """(line, imported fishocp module) for every import in ``module`` (its dotted name below
    fishocp), at any depth: relative or absolute, in functions too, and ``__import__`` or
    ``import_module`` of a literal name."""
    is_pkg = path.name == "__init__.py"
    tree = ast.parse(path.read_text(encoding="utf-8"))

    def resolve(target, names=()):
        for cand in [f"{target}.{n}" if target else n for n in names] + [target]:
            while cand and cand not in known:
                cand = cand.rpartition(".")[0]
            if cand:
                yield cand
                return

    for node in ast.walk(tree):
        if isinstance(node, ast.ImportFrom):
            if node.level:
                base = module.split(".") if is_pkg else module.split(".")[:-1]
                base = base[:len(base) - (node.level - 1)]
                target = ".".join(base + ([node.module] if node.module else []))
            elif (node.module or "").startswith("fishocp"):
                target = node.module[len("fishocp"):].lstrip(".")
            else:
                continue
            for name in set(resolve(target, [a.name for a in node.names])):
                yield node.lineno, name
        elif isinstance(node, ast.Import):
            for alias in node.names:
                if alias.name.startswith("fishocp."):
                    yield from ((node.lineno, n) for n in resolve(alias.name[8:]))
        elif (isinstance(node, ast.Call) and node.args and isinstance(node.args[0], ast.Constant)
              and isinstance(node.args[0].value, str)
              and getattr(node.func, "id", getattr(node.func, "attr", None)) in
              ("__import__", "import_module")):
            name = node.args[0].value
            if name.startswith("fishocp") or (name.startswith(".") and module != "__init__"):
                yield node.lineno, "<dynamic import of fishocp>"


def _top(module: str) -> str:
    return module.split(".")[0]


def test_every_module_is_in_a_layer():
    layer = _layers()
    loose = [m for m in _modules() if _top(m) not in layer]
    assert not loose, f"modules outside every package of ARCHITECTURE: {loose}"
    missing = [name for name, _ in fishocp.ARCHITECTURE
               if name != "api" and not (PKG / name / "__init__.py").exists()]
    assert not missing, f"ARCHITECTURE names packages that do not exist: {missing}"
    assert len([n for n, _ in fishocp.ARCHITECTURE if n != "api"]) >= 8


def _upward(pkg=None):
    layer, mods = _layers(), _modules(pkg)
    up = []
    for module, path in mods.items():
        for line, target in _imports(module, path, mods):
            if target == "<dynamic import of fishocp>":
                up.append(f"{module}:{line} imports fishocp by name ({target})")
                continue
            lo, hi = layer[_top(module)], layer[_top(target)]
            if hi > lo:
                up.append(f"{module}:{line} ({_top(module)}) imports {target} ({_top(target)})")
    return up


def test_no_module_imports_one_above_it():
    up = _upward()
    assert not up, "imports that go up the architecture:\n" + "\n".join(up)


def _cycles(pkg=None):
    """The import cycles (strongly connected components of more than one module)."""
    mods = _modules(pkg)
    graph = {m: {t for _, t in _imports(m, p, mods) if t in mods and t != m}
             for m, p in mods.items()}
    index, low, stack, on, out = {}, {}, [], set(), []

    def visit(v):
        index[v] = low[v] = len(index)
        stack.append(v)
        on.add(v)
        for w in graph[v]:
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

    for v in graph:
        if v not in index:
            visit(v)
    return out


def test_there_is_no_import_cycle():
    cycles = _cycles()
    assert not cycles, f"import cycles (imports in functions included): {cycles}"


def _copy_package(tmp_path):
    for p in PKG.rglob("*.py"):
        q = tmp_path / p.relative_to(PKG)
        q.parent.mkdir(parents=True, exist_ok=True)
        q.write_text(p.read_text(encoding="utf-8"), encoding="utf-8")


def test_the_checks_find_an_upward_import_a_cycle_and_a_dynamic_import(tmp_path):
    """The checks themselves can fail: a runtime module that imports the API, a lazy import
    that closes a cycle and an ``__import__`` of the package are each caught."""
    _copy_package(tmp_path)
    bad = tmp_path / "runtime" / "budget.py"
    bad.write_text(bad.read_text(encoding="utf-8") + "\n\ndef _x():\n"
                   "    from ..api import solve\n    from .forked import cores\n"
                   "    return __import__('fishocp')\n", encoding="utf-8")
    up = "\n".join(_upward(tmp_path))
    assert "runtime.budget:" in up and "imports api (api)" in up
    assert "imports fishocp by name" in up
    assert any({"runtime.budget", "runtime.forked"} <= set(c) for c in _cycles(tmp_path))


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
