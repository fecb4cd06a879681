"""The house: packages with one concern each, layers that only point down, no import circle.

The layers are declared in ``pyproject.toml`` (``[tool.importlinter]``) and checked by
import-linter's ``lint-imports``; the rest (circles inside a package, module and package
sizes, docstrings) is measured here on the import graph that import-linter itself builds
(grimp), imports inside functions included.
"""
import ast
import os
import re
import shutil
import subprocess
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]

#: The project's packages, from the top floor down (as pyproject.toml's layers contract).
PACKAGES = ("qlqg", "studies", "report", "artefacts", "cosim", "design", "controller_fmu", "plant_fmu",
            "fmi_common")


def _python_files(package):
    return sorted(p for p in (ROOT / package).rglob("*.py") if "__pycache__" not in p.parts)


def _lines(path):
    return len(path.read_text(encoding="utf-8").splitlines())


def test_lint_imports_keeps_the_layers():
    exe = shutil.which("lint-imports", path=os.path.dirname(sys.executable)) or shutil.which("lint-imports")
    assert exe, "lint-imports (import-linter, a test extra) is not installed"
    p = subprocess.run([exe, "--no-cache"], cwd=ROOT, capture_output=True, text=True, timeout=300)
    assert p.returncode == 0, p.stdout + p.stderr
    assert "0 broken" in p.stdout and "kept" in p.stdout


def _graph():
    import grimp

    sys.path.insert(0, str(ROOT))
    try:
        return grimp.build_graph(*PACKAGES, include_external_packages=False, cache_dir=None)
    finally:
        sys.path.remove(str(ROOT))


def _cycles(edges):
    """The strongly connected components with more than one module (Tarjan), or a self-loop."""
    index, low, on, stack, out, counter = {}, {}, set(), [], [], [0]

    def visit(v):
        index[v] = low[v] = counter[0]
        counter[0] += 1
        stack.append(v)
        on.add(v)
        for w in edges.get(v, ()):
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
            if len(comp) > 1 or v in edges.get(v, ()):
                out.append(sorted(comp))

    sys.setrecursionlimit(max(10000, sys.getrecursionlimit()))
    for v in sorted(edges):
        if v not in index:
            visit(v)
    return out


def test_no_module_imports_a_module_that_imports_it_back():
    g = _graph()
    # A package's face (its __init__) is a module too: `from cosim import master` inside the
    # package would tie it to its __init__; such a tie counts as a circle here.
    edges = {m: set(g.find_modules_directly_imported_by(m)) for m in g.modules}
    assert _cycles(edges) == []


def test_the_circle_finder_finds_a_circle():
    assert _cycles({"a": {"b"}, "b": {"c"}, "c": {"a"}, "d": {"a"}}) == [["a", "b", "c"]]


def test_no_python_module_holds_more_than_700_lines():
    big = {str(p.relative_to(ROOT)): _lines(p) for pkg in PACKAGES for p in _python_files(pkg) if _lines(p) > 700}
    assert big == {}


def test_no_top_level_package_holds_more_than_30_percent_of_the_lines():
    sizes = {pkg: sum(_lines(p) for p in _python_files(pkg)) for pkg in PACKAGES}
    total = sum(sizes.values())
    assert {pkg: round(n / total, 3) for pkg, n in sizes.items() if n > 0.30 * total} == {}


@pytest.mark.parametrize("package", PACKAGES)
def test_every_module_opens_with_a_line_on_what_it_holds(package):
    for p in _python_files(package):
        doc = ast.get_docstring(ast.parse(p.read_text(encoding="utf-8")))
        assert doc and doc.strip().splitlines()[0].strip(), f"{p.relative_to(ROOT)} has no opening docstring"


def test_docstrings_speak_of_the_code_not_of_the_tracker():
    cite = re.compile(r"\bissues? \d+\b|\(issue\b", re.IGNORECASE)
    found = []
    for pkg in PACKAGES:
        for p in _python_files(pkg):
            for node in ast.walk(ast.parse(p.read_text(encoding="utf-8"))):
                if isinstance(node, (ast.Module, ast.FunctionDef, ast.AsyncFunctionDef, ast.ClassDef)):
                    doc = ast.get_docstring(node)
                    if doc and cite.search(doc):
                        found.append(f"{p.relative_to(ROOT)}: {cite.search(doc).group(0)}")
    assert found == []


def test_each_package_face_maps_its_room():
    for pkg in PACKAGES:
        doc = ast.get_docstring(ast.parse((ROOT / pkg / "__init__.py").read_text(encoding="utf-8")))
        assert doc and len(doc.splitlines()) >= 3, f"{pkg}/__init__.py: no map of the room"


def test_build_is_an_output_folder_not_a_package():
    assert not (ROOT / "build" / "__init__.py").exists()
    assert not list((ROOT / "build").glob("*.py"))
