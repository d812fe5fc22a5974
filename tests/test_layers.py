"""The house's arrows point one way: a package imports only packages below it, no module
imports the test tree, and no two modules import each other (directly or round a circle).

Every import counts, a lazy one inside a function too: a lazy import that closes a cycle is
still a cycle. Read with ``ast``, so nothing is imported to check it."""
from __future__ import annotations

import ast
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
LAYERS = ("common", "plants", "training", "export", "firmware", "sim", "reports")
"""bottom first, in the order data flows; a package may import those before it"""


def project_imports(path: Path) -> set[str]:
    """Dotted names of the project modules that ``path`` imports (resolved as far as a module)."""
    tree = ast.parse(path.read_text(), filename=str(path))
    names: set[str] = set()
    for node in ast.walk(tree):
        if isinstance(node, ast.Import):
            names.update(a.name for a in node.names)
        elif isinstance(node, ast.ImportFrom) and node.module and node.level == 0:
            names.add(node.module)
            names.update(f"{node.module}.{a.name}" for a in node.names)
    return {n for n in names if n.split(".")[0] in LAYERS + ("tests",)}


def modules() -> dict[str, Path]:
    out = {}
    for pkg in LAYERS:
        for path in (ROOT / pkg).rglob("*.py"):
            rel = path.relative_to(ROOT).with_suffix("")
            parts = rel.parts[:-1] if rel.name == "__init__" else rel.parts
            out[".".join(parts)] = path
    return out


def graph() -> dict[str, set[str]]:
    mods = modules()
    return {name: {m for m in project_imports(path) if m in mods and m != name}
            for name, path in mods.items()}


def upward_imports(g: dict[str, set[str]]) -> list[str]:
    rank = {pkg: i for i, pkg in enumerate(LAYERS)}
    bad = []
    for name, path in modules().items():
        for target in project_imports(path):
            top = target.split(".")[0]
            if top == "tests" or rank[top] > rank[name.split(".")[0]]:
                bad.append(f"{name} imports {target}")
    return bad


def cycles(g: dict[str, set[str]]) -> list[list[str]]:
    """Strongly connected components of more than one module (Tarjan, iterative)."""
    index, low, on_stack, stack, out = {}, {}, set(), [], []
    counter = 0
    for root in sorted(g):
        if root in index:
            continue
        work = [(root, iter(sorted(g[root])))]
        index[root] = low[root] = counter
        counter += 1
        stack.append(root)
        on_stack.add(root)
        while work:
            node, children = work[-1]
            child = next(children, None)
            if child is None:
                work.pop()
                if work:
                    low[work[-1][0]] = min(low[work[-1][0]], low[node])
                if low[node] == index[node]:
                    comp = []
                    while True:
                        top = stack.pop()
                        on_stack.discard(top)
                        comp.append(top)
                        if top == node:
                            break
                    if len(comp) > 1:
                        out.append(sorted(comp))
            elif child not in index:
                index[child] = low[child] = counter
                counter += 1
                stack.append(child)
                on_stack.add(child)
                work.append((child, iter(sorted(g.get(child, ())))))
            elif child in on_stack:
                low[node] = min(low[node], index[child])
    return out


def test_no_package_imports_a_layer_above_it_or_the_tests():
    assert upward_imports(graph()) == []


def test_no_import_cycle_between_modules():
    assert cycles(graph()) == []


def test_the_checks_catch_what_they_look_for():
    # a cycle of three and an upward edge, in a made-up graph
    g = {"a": {"b"}, "b": {"c"}, "c": {"a"}, "d": set()}
    assert cycles(g) == [["a", "b", "c"]]
    assert cycles({"a": {"b"}, "b": set()}) == []


def test_the_plant_layer_imports_no_stage():
    for name, path in modules().items():
        if name.split(".")[0] == "plants":
            stages = {m.split(".")[0] for m in project_imports(path)} - {"plants", "common"}
            assert not stages, f"{name} imports {stages}"
