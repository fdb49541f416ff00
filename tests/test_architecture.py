"""The package's shape: the layers of the data flow hold, and no two modules import each other in a circle."""

import ast
import graphlib
import pathlib
import re
import subprocess
import sys

import pytest

ROOT = pathlib.Path(__file__).resolve().parents[1]
SRC = ROOT / "src"


def _module_graph() -> dict[str, set[str]]:
    """Every module of coopmanip and the coopmanip modules it imports (TYPE_CHECKING imports included)."""
    mods = {}
    for p in (SRC / "coopmanip").rglob("*.py"):
        parts = list(p.relative_to(SRC).with_suffix("").parts)
        if parts[-1] == "__init__":
            parts = parts[:-1]
        mods[".".join(parts)] = p

    def resolve(name: str) -> str | None:
        while name and name not in mods:
            name = name.rpartition(".")[0]
        return name or None

    graph: dict[str, set[str]] = {m: set() for m in mods}
    for m, p in mods.items():
        pkg = m if p.name == "__init__.py" else m.rpartition(".")[0]
        for node in ast.walk(ast.parse(p.read_text())):
            targets = []
            if isinstance(node, ast.ImportFrom):
                base = node.module or ""
                if node.level:
                    up = pkg.split(".")[: len(pkg.split(".")) - node.level + 1]
                    base = ".".join(up + ([node.module] if node.module else []))
                targets = [resolve(f"{base}.{a.name}") or resolve(base) for a in node.names]
            elif isinstance(node, ast.Import):
                targets = [resolve(a.name) for a in node.names]
            for t in targets:
                # a package's __init__ only re-exports: importing it is not a dependency on its siblings
                if t and t != m and mods[t].name != "__init__.py":
                    graph[m].add(t)
    return graph


def test_no_import_circles():
    try:
        order = list(graphlib.TopologicalSorter(_module_graph()).static_order())
    except graphlib.CycleError as e:
        pytest.fail(f"import circle: {' -> '.join(e.args[1])}")
    assert "coopmanip.cli" in order


def test_layers_of_the_data_flow():
    """import-linter's layers contract in pyproject.toml: models < dynamics < control < sim < viz < app < cli."""
    linter = pathlib.Path(sys.executable).with_name("lint-imports")
    p = subprocess.run([str(linter)], cwd=ROOT, capture_output=True, text=True, timeout=120)
    assert p.returncode == 0 and "1 kept, 0 broken" in p.stdout, p.stdout[-3000:]


def test_the_graph_sees_a_circle(tmp_path, monkeypatch):
    """The circle test can fail: two modules importing each other are found."""
    pkg = tmp_path / "coopmanip"
    pkg.mkdir()
    (pkg / "__init__.py").write_text("")
    (pkg / "a.py").write_text("from .b import x\n")
    (pkg / "b.py").write_text("from .a import y\n")
    monkeypatch.setattr(sys.modules[__name__], "SRC", tmp_path)
    with pytest.raises(graphlib.CycleError):
        list(graphlib.TopologicalSorter(_module_graph()).static_order())


def _tool(name: str) -> str:
    return str(pathlib.Path(sys.executable).with_name(name))


def test_ruff_lint_and_format_are_clean():
    """The configuration in pyproject.toml; `ruff check --fix` and `ruff format` mend most findings."""
    for args in (["check", "src", "tests", "benchmarks"], ["format", "--check", "src", "tests", "benchmarks"]):
        p = subprocess.run([_tool("ruff"), *args], cwd=ROOT, capture_output=True, text=True, timeout=120)
        assert p.returncode == 0, p.stdout[-3000:] + p.stderr[-1000:]


@pytest.mark.slow
def test_mypy_is_clean():
    p = subprocess.run([_tool("mypy")], cwd=ROOT, capture_output=True, text=True, timeout=300)
    assert p.returncode == 0, p.stdout[-3000:]


# --- the compiled core is bindings only -----------------------------------------------------------

CORE_PY = ROOT / "core" / "python" / "coopmanip_core"


def _imports_of(path: pathlib.Path) -> set[str]:
    """The top-level packages a Python file imports (relative imports excluded)."""
    out = set()
    for node in ast.walk(ast.parse(path.read_text())):
        if isinstance(node, ast.ImportFrom) and not node.level and node.module:
            out.add(node.module.split(".")[0])
        elif isinstance(node, ast.Import):
            out |= {a.name.split(".")[0] for a in node.names}
    return out


def test_the_core_imports_nothing_from_coopmanip():
    """coopmanip_core is pure bindings: the conversion from coopmanip's objects is coopmanip.sim.compiled's."""
    files = sorted(CORE_PY.glob("*.py"))
    assert files and (CORE_PY / "__init__.py") in files
    offenders = [str(p.relative_to(ROOT)) for p in files if "coopmanip" in _imports_of(p)]
    assert not offenders, f"coopmanip_core imports coopmanip in {offenders}"


def test_the_import_scan_sees_an_import(tmp_path):
    (tmp_path / "glue.py").write_text("def f():\n    from coopmanip.control import base\n")
    assert "coopmanip" in _imports_of(tmp_path / "glue.py")


# --- no function over 80 lines (Python in src/, C++ in core/src/) ---------------------------------

MAX_LINES = 80


def _python_functions(path: pathlib.Path):
    for node in ast.walk(ast.parse(path.read_text())):
        if isinstance(node, (ast.FunctionDef, ast.AsyncFunctionDef)):
            yield node.name, node.lineno, node.end_lineno - node.lineno + 1


def _cxx_functions(text: str):
    """``(signature, first line, lines)`` of every function body of C++ source written as this project
    writes it (Pinocchio's layout: a body's braces on their own lines); lambdas and blocks count
    towards the function around them, namespaces and classes do not."""
    text = re.sub(r"//[^\n]*", "", text)
    text = re.sub(r"/\*.*?\*/", lambda m: "\n" * m.group(0).count("\n"), text, flags=re.S)
    text = re.sub(r'"(?:\\.|[^"\\])*"', '""', text)
    text = re.sub(r"'(?:\\.|[^'\\])'", "''", text)
    stack: list[tuple[str, int, str]] = []
    pending, line = "", 1
    for ch in text:
        if ch == "\n":
            line += 1
        if ch == "{":
            head = " ".join(pending.split())
            in_function = any(kind == "fn" for kind, _, _ in stack)
            if re.match(r"^(namespace|extern)\b", head) or (not head and not stack):
                kind = "ns"
            elif re.search(r"\b(struct|class|union|enum)\b", head) and "(" not in head:
                kind = "type"
            elif not in_function and "(" in head and not re.match(r"^(if|for|while|switch|catch|do|else)\b", head):
                kind = "fn"
            else:
                kind = "block"
            stack.append((kind, line, head))
            pending = ""
        elif ch == "}":
            if stack:
                kind, first, head = stack.pop()
                if kind == "fn":
                    yield head[:80], first, line - first + 1
            pending = ""
        elif ch == ";":
            pending = ""
        else:
            pending += ch


def test_no_function_is_longer_than_80_lines():
    long = [
        f"{p.relative_to(ROOT)}:{first} {name} ({n} lines)"
        for p in sorted((SRC / "coopmanip").rglob("*.py"))
        for name, first, n in _python_functions(p)
        if n > MAX_LINES
    ]
    long += [
        f"{p.relative_to(ROOT)}:{first} {name} ({n} lines)"
        for p in sorted((ROOT / "core" / "src").rglob("*.[ch]pp"))
        for name, first, n in _cxx_functions(p.read_text())
        if n > MAX_LINES
    ]
    assert not long, "split these functions:\n" + "\n".join(long)


def test_the_cxx_scan_measures_functions():
    """The scanner finds a function's body and ignores namespaces, classes and nested blocks."""
    body = "\n".join(["    x += 1;"] * 90)
    src = f"namespace a\n{{\n  struct S\n  {{\n    int f() const {{ return 1; }}\n  }};\n  void g(int x)\n  {{\n    if (x)\n    {{\n{body}\n    }}\n  }}\n}}\n"
    found = {name.split("(")[0]: n for name, _, n in _cxx_functions(src)}
    assert found["void g"] == 95 and found["int f"] == 1 and "namespace a" not in found
