"""The README's problem-file reference is the one the code validates against."""
from conftest import ROOT
from fishocp.spec.schema import schema_markdown


def test_readme_reference_matches_code():
    from fishocp.results.runs import columns_markdown

    text = (ROOT / "README.md").read_text(encoding="utf-8")
    assert schema_markdown() in text and columns_markdown() in text


def test_readme_quick_start_test_command_is_the_ci_command():
    ci = (ROOT / ".ci" / "run").read_text()
    assert ".venv/bin/python -m pytest -q" in ci
    assert ".venv/bin/python -m pytest -q" in (ROOT / "README.md").read_text()


def test_check_path_does_not_import_matplotlib():
    import subprocess
    import sys

    code = ("import sys; from fishocp.cli.main import main; import fishocp.search.pipeline, fishocp.results.export; "
            "print('matplotlib' in sys.modules)")
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True)
    assert out.stdout.strip() == "False"


def test_the_public_functions_have_numpydoc_sections():
    """Every public function of ``fishocp`` (its API names) says its Parameters, Returns and Raises in numpydoc sections (keys, which takes
    nothing and cannot fail, only Returns)."""
    import inspect

    import fishocp

    names = [n for n in fishocp._API if inspect.isfunction(getattr(fishocp, n))]
    funcs = {n: getattr(fishocp, n) for n in names}
    missing = []
    for name, f in funcs.items():
        doc = inspect.getdoc(f) or ""
        need = ["Returns\n-------"] + ([] if name == "keys" else ["Raises\n------"])
        if inspect.signature(f).parameters:
            need.insert(0, "Parameters\n----------")
        missing += [f"{name}: {n.splitlines()[0]}" for n in need if n not in doc]
    assert not missing, missing
