"""The layout holds: every module imports on its own in a fresh interpreter, no import circles
(static check over module-level and function-level imports), no module over ~400 lines."""

from __future__ import annotations

import ast
import subprocess
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[2]
PACKAGES = ("forecaster", "testbed")
MAX_LINES = 420


def _modules() -> dict[str, Path]:
    out = {}
    for pkg in PACKAGES:
        for path in (ROOT / pkg).rglob("*.py"):
            rel = path.relative_to(ROOT).with_suffix("")
            parts = rel.parts[:-1] if rel.name == "__init__" else rel.parts
            out[".".join(parts)] = path
    return out


def _imports(path: Path, module: str, known: set[str]) -> set[str]:
    """Project modules imported anywhere in the file (``from x import y`` counts y when it is a module)."""
    tree = ast.parse(path.read_text())
    pkg = module if path.name == "__init__.py" else module.rpartition(".")[0]
    found = set()
    for node in ast.walk(tree):
        if isinstance(node, ast.Import):
            names = [a.name for a in node.names]
        elif isinstance(node, ast.ImportFrom):
            base = node.module or ""
            if node.level:
                base = ".".join(pkg.split(".")[: len(pkg.split(".")) - node.level + 1] + ([base] if base else []))
            names = [f"{base}.{a.name}" if f"{base}.{a.name}" in known else base for a in node.names]
        else:
            continue
        for n in names:
            while n and n not in known:
                n = n.rpartition(".")[0]
            if n and n != module:
                found.add(n)
    return found


def test_no_import_circles():
    mods = _modules()
    known = set(mods)
    graph = {m: {d for d in _imports(p, m, known) if not m.startswith(d + ".")} for m, p in mods.items()}
    state: dict[str, int] = {}
    stack: list[str] = []

    def visit(m: str) -> None:
        state[m] = 1
        stack.append(m)
        for d in sorted(graph[m]):
            if state.get(d) == 1:
                cycle = stack[stack.index(d):] + [d]
                pytest.fail("import circle: " + " -> ".join(cycle))
            if d not in state:
                visit(d)
        stack.pop()
        state[m] = 2

    for m in sorted(graph):
        if m not in state:
            visit(m)


def test_forecaster_never_imports_testbed():
    mods = _modules()
    for m, p in mods.items():
        if m.startswith("forecaster"):
            bad = [d for d in _imports(p, m, set(mods)) if d.startswith("testbed")]
            assert not bad, f"{m} imports {bad}"


def test_every_module_imports_alone_in_a_fresh_interpreter():
    mods = sorted(_modules())
    code = "import importlib, sys\nfor m in sys.argv[1:]:\n    importlib.import_module(m)\n"
    # one interpreter per package keeps this fast; order-dependence is covered by the static check above
    for pkg in PACKAGES:
        group = [m for m in mods if m == pkg or m.startswith(pkg + ".")]
        for m in group:
            r = subprocess.run([sys.executable, "-c", code, m], cwd=ROOT, capture_output=True, text=True, timeout=120)
            assert r.returncode == 0, f"{m}: {r.stderr[-800:]}"


def test_no_module_over_the_size_limit():
    big = {m: n for m, p in _modules().items() if (n := len(p.read_text().splitlines())) > MAX_LINES}
    assert not big, f"modules over {MAX_LINES} lines: {big}"


def test_long_functions_say_why():
    """No function over ~60 lines without a reason ("Long because ...") in its docstring."""
    long = []
    for m, p in _modules().items():
        for n in ast.walk(ast.parse(p.read_text())):
            if isinstance(n, (ast.FunctionDef, ast.AsyncFunctionDef)) and n.end_lineno - n.lineno + 1 > 60:
                if "long because" not in (ast.get_docstring(n) or "").lower():
                    long.append(f"{m}.{n.name} ({n.end_lineno - n.lineno + 1} lines)")
    assert not long, f"functions over 60 lines with no reason in their docstring: {long}"
