"""Imports between selgrasp's packages go one way (issue 43): the kernels know no robot, model, pipeline or
simulator; models and the pipeline know no simulator. Parsed from the sources, nothing imported."""

import ast
from pathlib import Path

import selgrasp

ROOT = Path(selgrasp.__file__).parent
FORBIDDEN = {"kernels": {"robot", "models", "pipeline", "sim"}, "models": {"sim"}, "pipeline": {"sim"}}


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
