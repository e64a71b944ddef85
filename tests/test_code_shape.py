"""Imports between selgrasp's packages go one way (issue 43, docs/ARCHITECTURE.md): kernels <- robot <- models
<- pipeline <- experiments, and sim (the simulator) beside the pipeline, used only by experiments (and the CLI).
Parsed from the sources, nothing imported."""

import ast
from pathlib import Path

import pytest

import selgrasp

ROOT = Path(selgrasp.__file__).parent
FORBIDDEN = {"kernels": {"robot", "models", "pipeline", "sim", "experiments"},
             "robot": {"models", "pipeline", "sim", "experiments"}, "models": {"pipeline", "sim", "experiments"},
             "pipeline": {"sim", "experiments"}, "sim": {"models", "pipeline", "planner", "experiments"}}


def _imported_packages(path: Path) -> set[str]:
    """The selgrasp sub-packages that ``path`` imports (absolute or relative, at any depth of the file)."""
    package = path.relative_to(ROOT).parent.parts
    found = set()
    for node in ast.walk(ast.parse(path.read_text())):
        if isinstance(node, ast.ImportFrom):
            if node.level:
                base = package[:len(package) - node.level + 1]
                parts = [*base, *(node.module.split(".") if node.module else [])]
                names = [parts] if parts else [[alias.name] for alias in node.names]
            elif node.module and node.module.startswith("selgrasp."):
                names = [node.module.split(".")[1:]]
            else:
                continue
            found |= {name[0] for name in names if name}
        elif isinstance(node, ast.Import):
            found |= {a.name.split(".")[1] for a in node.names if a.name.startswith("selgrasp.")}
    return found


def test_no_package_imports_against_the_direction():
    arrows = set()
    for path in ROOT.rglob("*.py"):
        rel = path.relative_to(ROOT)
        if len(rel.parts) > 1 and rel.parts[0] in FORBIDDEN:
            arrows |= {(rel.as_posix(), target) for target in _imported_packages(path) & FORBIDDEN[rel.parts[0]]}
    assert not arrows, f"back-arrows: {sorted(arrows)}"


def test_the_parser_sees_relative_imports():
    source = ROOT / "kernels" / "collision.py"
    assert {"types", "backend", "kernels"} <= _imported_packages(source)  # ..types, ..backend, ._collision_jax


def _package_graph() -> dict[str, set[str]]:
    """Which of selgrasp's packages and top-level modules import which others."""
    graph: dict[str, set[str]] = {}
    for path in ROOT.rglob("*.py"):
        node = path.relative_to(ROOT).parts[0].removesuffix(".py")
        if node != "__init__":
            graph.setdefault(node, set()).update(_imported_packages(path) - {node, "__version__"})
    return graph


def _a_circle(graph: dict[str, set[str]]) -> list[str]:
    """One import circle between the graph's nodes (its nodes in order), or [] when there is none."""
    state: dict[str, str] = {}

    def visit(node, trail):
        state[node] = "open"
        for after in sorted(graph.get(node, ())):
            if state.get(after) == "open":
                return trail[trail.index(after):] + [after]
            if after not in state and (circle := visit(after, trail + [after])):
                return circle
        state[node] = "done"
        return []

    for start in sorted(graph):
        if start not in state and (circle := visit(start, [start])):
            return circle
    return []


def test_no_import_circle_between_packages():
    graph = _package_graph()
    assert {"kernels", "robot", "pipeline", "sim"} <= graph.keys() and "kernels" in graph["robot"]
    assert _a_circle(graph) == [], f"import circle: {' -> '.join(_a_circle(graph))}"
    assert _a_circle({"a": {"b"}, "b": {"c"}, "c": {"a"}, "d": set()}) == ["a", "b", "c", "a"]


MAX_FILE_LINES, MAX_FUNCTION_LINES = 500, 80  # what a reader can hold (issue 43)


def _too_long(folder: Path) -> list[str]:
    """The files over ``MAX_FILE_LINES`` lines and the functions over ``MAX_FUNCTION_LINES`` under ``folder``."""
    found = []
    for path in sorted(folder.rglob("*.py")):
        source = path.read_text()
        if source.count("\n") > MAX_FILE_LINES:
            found.append(f"{path.relative_to(folder.parent)}: {source.count(chr(10))} lines")
        for node in ast.walk(ast.parse(source)):
            if isinstance(node, (ast.FunctionDef, ast.AsyncFunctionDef)):
                if (length := node.end_lineno - node.lineno + 1) > MAX_FUNCTION_LINES:
                    found.append(f"{path.relative_to(folder.parent)}: {node.name}, {length} lines")
    return found


def test_no_file_or_function_too_long_to_read():
    for folder in (ROOT, ROOT.parent / "benchmarks", ROOT.parent / "tests"):
        if folder.is_dir():  # benchmarks and tests sit beside the package in a checkout
            assert _too_long(folder) == [], f"too long to read in {folder.name}: {_too_long(folder)}"


def test_the_length_check_finds_a_long_function(tmp_path):
    (tmp_path / "long.py").write_text("def f():\n" + "    x = 1\n" * MAX_FUNCTION_LINES)
    assert _too_long(tmp_path) == [f"{tmp_path.name}/long.py: f, {MAX_FUNCTION_LINES + 1} lines"]


def test_the_architecture_page_states_the_rules_this_test_checks():
    """docs/ARCHITECTURE.md's table: each package's "never" column is FORBIDDEN's entry for it."""
    page = ROOT.parent / "docs" / "ARCHITECTURE.md"
    if not page.is_file():
        pytest.skip("needs docs/ARCHITECTURE.md beside the package (a checkout, not an installed copy)")
    stated = {}
    for row in page.read_text().splitlines():
        cells = [c.strip() for c in row.strip().strip("|").split("|")]
        if len(cells) == 4 and cells[0].startswith("`") and cells[0].endswith("/`"):
            stated[cells[0].strip("`/")] = {n.strip() for n in cells[3].split(",") if n.strip()}
    assert {name: stated.get(name) for name in FORBIDDEN} == FORBIDDEN
