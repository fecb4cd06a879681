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

#: The house's rooms, from the top floor down (as pyproject.toml's layers contract): the
#: namespace ``qlqg`` holds all but the card's three; ``qlqg`` itself is its own modules and the benchmarks.
PACKAGES = ("qlqg", "qlqg.studies", "qlqg.report", "qlqg.artefacts", "qlqg.cosim", "design", "controller_fmu",
            "plant_fmu", "qlqg.fmi")
#: The top-level packages the wheel installs (the card's three and the namespace).
TOP_LEVEL = ("qlqg", "design", "controller_fmu", "plant_fmu")


def _room_dir(package):
    return ROOT.joinpath(*package.split("."))


def _python_files(package):
    """The room's modules, without the rooms nested in it (``qlqg`` holds the others)."""
    here = _room_dir(package)
    nested = [_room_dir(p) for p in PACKAGES if p != package and _room_dir(p).is_relative_to(here)]
    return sorted(p for p in here.rglob("*.py") if "__pycache__" not in p.parts
                  and not any(p.is_relative_to(d) for d in nested))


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
        return grimp.build_graph(*TOP_LEVEL, include_external_packages=False, cache_dir=None)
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
        doc = ast.get_docstring(ast.parse((_room_dir(pkg) / "__init__.py").read_text(encoding="utf-8")))
        assert doc and len(doc.splitlines()) >= 3, f"{pkg}/__init__.py: no map of the room"


def test_build_is_an_output_folder_not_a_package():
    assert not (ROOT / "build" / "__init__.py").exists()
    assert not list((ROOT / "build").glob("*.py"))


def test_the_namespace_face_imports_nothing():
    """``qlqg/__init__.py`` runs whenever plant_fmu or qlqg.fmi is imported."""
    tree = ast.parse((ROOT / "qlqg" / "__init__.py").read_text(encoding="utf-8"))
    assert [n for n in tree.body if not (isinstance(n, ast.Expr) and isinstance(n.value, ast.Constant))] == []


def test_importing_the_models_loads_no_command_line_plot_or_cluster():
    code = ("import sys, plant_fmu, controller_fmu.model, qlqg.fmi.fmi_base; "
            "bad = sorted(m for m in sys.modules if m.split('.')[0] in ('matplotlib', 'dask', 'distributed', 'scipy', "
            "'design') or m in ('qlqg.cli', 'qlqg.commands', 'qlqg.cosim', 'qlqg.run')); print(bad)")
    p = subprocess.run([sys.executable, "-c", code], cwd=ROOT, capture_output=True, text=True, timeout=120)
    assert p.returncode == 0 and p.stdout.strip() == "[]", p.stdout + p.stderr


def test_the_wheel_installs_exactly_the_namespace_and_the_cards_packages(tmp_path):
    """Built from the sources as pip builds it; its top-level names read from the archive."""
    import zipfile
    p = subprocess.run([sys.executable, "-m", "pip", "wheel", "--no-deps", "-q", "-w", str(tmp_path), str(ROOT)],
                       capture_output=True, text=True, timeout=600)
    assert p.returncode == 0, p.stdout + p.stderr
    (wheel,) = tmp_path.glob("qlqg_servo-*.whl")
    with zipfile.ZipFile(wheel) as zf:
        tops = {n.split("/")[0] for n in zf.namelist() if not n.split("/")[0].endswith(".dist-info")}
        names = set(zf.namelist())
    assert tops == set(TOP_LEVEL)
    # the namespace holds every room, with its C sources (the native builds read them from the install)
    for room in ("studies", "report", "artefacts", "cosim", "fmi", "bench"):
        assert f"qlqg/{room}/__init__.py" in names, room
    assert {"qlqg/fmi/fmi2_slave.c", "qlqg/fmi/fmi3_slave.c", "qlqg/cosim/lean_loop.c",
            "qlqg/studies/sampled_loop.c"} <= names


#: The longest function the house takes (def to last line, docstring included; C likewise).
MAX_FUNCTION_LINES = 120


def _c_functions(text):
    """(name, first line, last line) of each function definition of a C file: a line at column 0
    that opens a parameter list and is not a declaration, to the brace that closes its body."""
    lines = text.splitlines()
    out, i = [], 0
    head = re.compile(r"^(?:[A-Za-z_][\w\*]*[\s\*]+)*([A-Za-z_]\w*)\s*\(")
    while i < len(lines):
        m = head.match(lines[i])
        if m and not lines[i].rstrip().endswith(";") and not lines[i].startswith(("typedef", "return")):
            j = i
            while j < len(lines) and "{" not in lines[j] and not lines[j].rstrip().endswith(";"):
                j += 1
            if j < len(lines) and "{" in lines[j]:
                depth, k = 0, j
                while k < len(lines):
                    depth += lines[k].count("{") - lines[k].count("}")
                    if depth == 0:
                        break
                    k += 1
                out.append((m.group(1), i + 1, k + 1))
                i = k
        i += 1
    return out


def test_the_c_function_finder_finds_a_function():
    text = "static int\nf(int a,\n  int b)\n{\n    if (a) { return b; }\n    return a;\n}\nint g(void);\n"
    assert _c_functions(text) == [("f", 2, 7)]


def test_no_function_outside_tests_holds_more_than_120_lines():
    long = []
    for p in (p for pkg in PACKAGES for p in _python_files(pkg)):
        for n in ast.walk(ast.parse(p.read_text(encoding="utf-8"))):
            if isinstance(n, (ast.FunctionDef, ast.AsyncFunctionDef)):
                if n.end_lineno - n.lineno + 1 > MAX_FUNCTION_LINES:
                    long.append(f"{p.relative_to(ROOT)}::{n.name} {n.end_lineno - n.lineno + 1}")
    for pkg in TOP_LEVEL:
        for p in sorted(_room_dir(pkg).rglob("*.c")):
            for name, a, b in _c_functions(p.read_text(encoding="utf-8")):
                if b - a + 1 > MAX_FUNCTION_LINES:
                    long.append(f"{p.relative_to(ROOT)}::{name} {b - a + 1}")
    assert long == []
