"""The package's layout: sub-packages whose imports point one way, and one NLP builder."""

from __future__ import annotations

import ast
from pathlib import Path

import rail_ocp

PACKAGE = Path(rail_ocp.__file__).resolve().parent


def _modules() -> dict[str, ast.Module]:
    out = {}
    for path in sorted(PACKAGE.rglob("*.py")):
        rel = path.relative_to(PACKAGE.parent).with_suffix("")
        name = ".".join(rel.parts).removesuffix(".__init__")
        out[name] = ast.parse(path.read_text(), filename=str(path))
    return out


def _imports(tree: ast.Module) -> set[str]:
    """Every rail_ocp module imported anywhere in the file, inside functions too."""
    found = set()
    for node in ast.walk(tree):
        if isinstance(node, ast.ImportFrom) and node.module and node.module.startswith("rail_ocp"):
            found.add(node.module)
            found |= {f"{node.module}.{a.name}" for a in node.names}
        elif isinstance(node, ast.Import):
            found |= {a.name for a in node.names if a.name.startswith("rail_ocp")}
    return found


def _stage(module: str) -> str:
    """The sub-package (or top-level module) a module belongs to."""
    parts = module.split(".")
    return parts[1] if len(parts) > 1 else "__init__"


def test_no_import_cycle_between_stages() -> None:
    modules = _modules()
    graph: dict[str, set[str]] = {}
    for name, tree in modules.items():
        if name == "rail_ocp":
            continue  # the top-level __init__ only re-exports
        deps = {_stage(m) for m in _imports(tree) if m in modules and m != "rail_ocp"}
        graph.setdefault(_stage(name), set()).update(deps - {_stage(name)})
    seen: dict[str, int] = {}
    path: list[str] = []

    def visit(node: str) -> None:
        seen[node] = 1
        path.append(node)
        for dep in sorted(graph.get(node, ())):
            assert seen.get(dep) != 1, f"import cycle: {' -> '.join([*path, dep])}"
            if dep not in seen:
                visit(dep)
        path.pop()
        seen[node] = 2

    for node in sorted(graph):
        if node not in seen:
            visit(node)
    # the order the package docstring gives
    assert graph["scenario"] <= {"errors", "io"}
    assert graph["io"] <= {"errors"}


def test_no_import_cycle_between_modules() -> None:
    modules = _modules()
    graph = {
        name: {m for m in _imports(tree) if m in modules and not modules[m].body == [] and m != name}
        for name, tree in modules.items()
        if not name.endswith("__init__") and name.count(".") > 0
    }
    # a package __init__ stands for what it re-exports: follow it to its modules
    inits = {n for n in modules if n in graph and n.count(".") == 1 and (PACKAGE / n.split(".")[1]).is_dir()}
    for name in graph:
        graph[name] = {d for d in graph[name] if d not in inits} | {
            m for d in graph[name] & inits for m in _imports(modules[d]) if m in modules
        }
    state: dict[str, int] = {}

    def visit(node: str, path: list[str]) -> None:
        state[node] = 1
        for dep in sorted(graph.get(node, ())):
            assert state.get(dep) != 1, f"import cycle: {' -> '.join([*path, node, dep])}"
            if dep not in state and dep in graph:
                visit(dep, [*path, node])
        state[node] = 2

    for node in sorted(graph):
        if node not in state:
            visit(node, [])


def test_exactly_one_module_builds_an_nlp() -> None:
    builders = [
        name
        for name, tree in _modules().items()
        for node in ast.walk(tree)
        if isinstance(node, ast.Attribute) and node.attr == "nlpsol" and isinstance(node.ctx, ast.Load)
        if isinstance(getattr(node, "value", None), ast.Name)
    ]
    calls = sorted(
        {
            name
            for name, tree in _modules().items()
            for node in ast.walk(tree)
            if isinstance(node, ast.Call)
            and isinstance(node.func, ast.Attribute)
            and node.func.attr == "nlpsol"
        }
    )
    assert builders, "no module calls nlpsol"
    assert len(calls) == 1, calls


def test_loading_a_route_does_not_import_pandas() -> None:
    import subprocess
    import sys

    code = "import sys, rail_ocp.scenario as s; s.load_route('test'); print('pandas' in sys.modules)"
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True)
    assert out.stdout.strip() == "False"


def test_the_command_line_imports_rich_console_only_to_print() -> None:
    """A quiet run prints nothing: ``rail_ocp.cli`` makes its rich consoles on first use."""
    import subprocess
    import sys

    code = (
        "import sys, rail_ocp.cli as cli; before = 'rich.console' in sys.modules; "
        "cli.console.print('x'); print(before, 'rich.console' in sys.modules)"
    )
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True)
    assert out.stdout.split()[-2:] == ["False", "True"]
