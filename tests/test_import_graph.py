"""vmlab's import graph: no circle, and the layout floor (vmlab/layout.py) under everything.

The graph is read from the source with ast, without importing anything. Its nodes are the modules
of vmlab/ (a package is its __init__.py); its edges every import statement of a module, at module
level or inside a function, class, `if` or `try` alike (a function-level import still binds the two
modules: it only moves the failure of a circle from import time to the first call).

The rule for an edge:
- `import vmlab.a.b`, `from vmlab.a import b` and `from . import b` where b is a module of vmlab:
  an edge to vmlab.a.b (relative imports are resolved against the importing module's package);
- `from vmlab.a import name`, name not a module: an edge to the package vmlab.a, its __init__.py;
- parent packages are not counted: Python initialises vmlab.a before it runs vmlab.a.b, but a
  package is charged with its own imports only. Counting every parent would put every module on a
  circle through vmlab/__init__.py, which imports the public API. So a package's __init__ that
  re-exports its submodules owns those edges, and a submodule that takes a name from its own
  package's __init__ (`from . import bidirectional` in engine/sppm.py, once) closes a circle and
  is reported.

Imports of modules outside vmlab are not edges; importlib calls are not read (vmlab.extend has
the only ones, and they import user code, not vmlab).
"""

import ast
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent / "vmlab"


def module_name(path):
    parts = list(path.relative_to(ROOT.parent).with_suffix("").parts)
    return ".".join(parts[:-1] if parts[-1] == "__init__" else parts)


MODULES = {module_name(p): p for p in sorted(ROOT.rglob("*.py"))}


def imports(name, path):
    """(imported module, line) for every import of vmlab in the module `name` (the rule above)."""
    package = name if path.name == "__init__.py" else name.rpartition(".")[0]
    for node in ast.walk(ast.parse(path.read_text(), str(path))):
        if isinstance(node, ast.Import):
            for alias in node.names:
                yield alias.name, node.lineno
        elif isinstance(node, ast.ImportFrom):
            if node.level:
                base = package.split(".")[: len(package.split(".")) - node.level + 1]
                target = ".".join(base + ([node.module] if node.module else []))
            else:
                target = node.module
            for alias in node.names:
                sub = f"{target}.{alias.name}"
                yield (sub if sub in MODULES else target), node.lineno


def graph():
    """{module: {imported module: first line}} over vmlab's modules."""
    out = {}
    for name, path in MODULES.items():
        edges = out.setdefault(name, {})
        for target, line in imports(name, path):
            if target in MODULES and target != name:
                edges.setdefault(target, line)
    return out


def strongly_connected(g):
    """The sets of two or more modules that import one another, directly or not (Tarjan 1972)."""
    index, low, stack, on_stack, found = {}, {}, [], set(), []

    def visit(v):
        index[v] = low[v] = len(index)
        stack.append(v)
        on_stack.add(v)
        for w in g[v]:
            if w not in index:
                visit(w)
                low[v] = min(low[v], low[w])
            elif w in on_stack:
                low[v] = min(low[v], index[w])
        if low[v] == index[v]:
            part = set()
            while True:
                w = stack.pop()
                on_stack.discard(w)
                part.add(w)
                if w == v:
                    break
            if len(part) > 1:
                found.append(part)

    for v in sorted(g):
        if v not in index:
            visit(v)
    return found


def a_cycle(g, part):
    """One circle through the modules of `part` (strongly connected): [a, b, .., a]."""
    path = [min(part)]
    while True:  # walk inside part until a module repeats
        nxt = min(w for w in g[path[-1]] if w in part)
        if nxt in path:
            return path[path.index(nxt) :] + [nxt]
        path.append(nxt)


def described(g, loop):
    """'a (vmlab/a.py:12) -> b (vmlab/b.py:40) -> a': each import with its file and line."""
    steps = [
        f"{a} ({MODULES[a].relative_to(ROOT.parent)}:{g[a][b]})" for a, b in zip(loop, loop[1:])
    ]
    return " -> ".join(steps + [loop[-1]])


def test_the_import_graph_has_no_cycle():
    g = graph()
    found = [described(g, a_cycle(g, p)) for p in strongly_connected(g)]
    assert not found, "import cycles in vmlab/:\n" + "\n".join(found)


def test_the_graph_sees_function_level_and_relative_imports():
    g = graph()
    # function-level (scene/__init__.py's load_scene imports the XML importer where it needs it)
    assert "vmlab.scene.mitsuba_xml" in g["vmlab.scene"]
    # `from .iteration import bidirectional` in engine/sppm.py: a module, resolved relatively
    assert "vmlab.engine.iteration" in g["vmlab.engine.sppm"]
    # `from ..mergegrid import empty_grid`: a name of a module two levels up
    assert "vmlab.mergegrid" in g["vmlab.engine.iteration"]
    # a circle is found, and one loop through it
    toy = {"a": {"b": 3}, "b": {"c": 5, "d": 6}, "c": {"a": 7}, "d": {}}
    assert strongly_connected(toy) == [{"a", "b", "c"}]
    assert a_cycle(toy, {"a", "b", "c"}) == ["a", "b", "c", "a"]


def test_the_layout_floor_imports_nothing_of_vmlab_and_kernels_stay_below_scene_and_engine():
    g = graph()
    assert g["vmlab.layout"] == {}
    upward = [
        f"{a} -> {b}"
        for a, edges in g.items()
        if a.startswith("vmlab.kernels")
        for b in edges
        if b.startswith(("vmlab.scene", "vmlab.engine"))
    ]
    assert not upward, f"kernels/ imports scene/ or engine/: {upward}"
