"""The house rules, checked on the source: imports flow one way, no private reach across modules.

Floors are listed bottom to top in `FLOORS`: a module may import its own floor and the floors
below it, never one above; function-level imports count too. docs/design.md draws them.
"""

import ast
import re
from pathlib import Path

import pytest

PACKAGE = Path(__file__).parents[1] / "steerlab"

#: bottom to top; names are top-level modules or packages of steerlab ("" is the package root)
FLOORS = (
    ("", "runtime", "conventions", "io", "stats", "knobs"),
    ("sim",),
    ("expert",),
    ("data",),
    ("viz",),
    ("commands",),
    ("policy",),
    ("vlm",),
    ("control",),
    ("reasoner",),
    ("incontext",),
    ("affordance",),
    ("bench", "report", "cli"),
)
FLOOR = {name: i for i, names in enumerate(FLOORS) for name in names}

#: private names of other libraries that steerlab may use
FOREIGN_PRIVATE = {"_exit"}


def module_name(path: Path) -> str:
    parts = path.relative_to(PACKAGE.parent).with_suffix("").parts
    return ".".join(parts[:-1] if parts[-1] == "__init__" else parts)


MODULES = {module_name(p): p for p in sorted(PACKAGE.rglob("*.py"))}


def top(module: str) -> str:
    """``steerlab.control.loop`` -> ``control``; ``steerlab`` -> ``""``."""
    parts = module.split(".")
    return parts[1] if len(parts) > 1 else ""


def imports(module: str) -> list[tuple[str, int, bool]]:
    """(imported steerlab module, line, at module level) for every import in ``module``."""
    tree = ast.parse(MODULES[module].read_text())
    top_level = {id(node) for node in tree.body}
    out = []
    for node in ast.walk(tree):
        if isinstance(node, ast.Import):
            names = [a.name for a in node.names]
        elif isinstance(node, ast.ImportFrom) and node.level == 0 and node.module:
            # ``from steerlab import sim`` imports steerlab.sim
            names = [
                f"{node.module}.{a.name}" if f"{node.module}.{a.name}" in MODULES else node.module
                for a in node.names
            ]
        else:
            continue
        out += [
            (n, node.lineno, id(node) in top_level) for n in names if n.split(".")[0] == "steerlab"
        ]
    return out


def test_every_module_is_on_a_floor():
    unplaced = sorted({top(m) for m in MODULES} - set(FLOOR))
    assert not unplaced, f"put {unplaced} on a floor in FLOORS"


def test_no_relative_imports():
    found = [
        f"{m}:{node.lineno}"
        for m, path in MODULES.items()
        for node in ast.walk(ast.parse(path.read_text()))
        if isinstance(node, ast.ImportFrom) and node.level
    ]
    assert not found, f"relative imports (use absolute ones): {found}"


def test_imports_flow_one_way():
    upward = [
        f"{m}:{line} imports {target} (floor {FLOOR[top(target)]} above {FLOOR[top(m)]})"
        for m in MODULES
        for target, line, _ in imports(m)
        if FLOOR[top(target)] > FLOOR[top(m)]
    ]
    assert not upward, "upward imports:\n" + "\n".join(upward)


def test_no_import_cycle_between_modules():
    graph = {m: {t for t, _, at_top in imports(m) if at_top and t in MODULES} for m in MODULES}
    for m in graph:  # a package's __init__ may import its own modules; they may not import it back
        graph[m] = {t for t in graph[m] if not (t != m and m.startswith(t + "."))}
    state: dict[str, int] = {}

    def visit(node, path):
        state[node] = 1
        for nxt in sorted(graph[node]):
            if state.get(nxt) == 1:
                pytest.fail("import cycle: " + " -> ".join([*path, node, nxt]))
            if nxt not in state:
                visit(nxt, [*path, node])
        state[node] = 2

    for m in sorted(graph):
        if m not in state:
            visit(m, [])


def _defined_private_names(tree: ast.AST) -> set[str]:
    names = set()
    for node in ast.walk(tree):
        if isinstance(node, (ast.FunctionDef, ast.AsyncFunctionDef, ast.ClassDef)):
            names.add(node.name)
        elif isinstance(node, ast.Attribute) and isinstance(node.ctx, ast.Store):
            names.add(node.attr)
        elif isinstance(node, ast.Name) and isinstance(node.ctx, ast.Store):
            names.add(node.id)
    return {n for n in names if n.startswith("_")}


def test_no_private_reach_across_modules():
    reach = []
    for m, path in MODULES.items():
        tree = ast.parse(path.read_text())
        own = _defined_private_names(tree)
        for node in ast.walk(tree):
            if (
                isinstance(node, ast.ImportFrom)
                and node.module
                and node.module.startswith("steerlab")
            ):
                reach += [
                    f"{m}:{node.lineno} imports {node.module}.{a.name}"
                    for a in node.names
                    if a.name.startswith("_") and not a.name.startswith("__")
                ]
            if (
                isinstance(node, ast.Attribute)
                and re.fullmatch(r"_[a-z]\w*", node.attr)
                and node.attr not in own | FOREIGN_PRIVATE
                and not (isinstance(node.value, ast.Name) and node.value.id in ("self", "cls"))
            ):
                reach.append(f"{m}:{node.lineno} reads .{node.attr}")
    assert not reach, "private names used across modules:\n" + "\n".join(reach)
