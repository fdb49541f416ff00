"""The package's shape: the layers of the data flow hold, and no two modules import each other in a circle."""

import ast
import graphlib
import pathlib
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
