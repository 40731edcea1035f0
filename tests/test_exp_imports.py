"""The experiment layer's modules import each other without a circle, counting the imports inside
functions too: each step of the pipeline (vmlab/exp/pipeline.py) depends only on the ones below
it."""

import ast
import pathlib

import vmlab.exp

EXP = pathlib.Path(vmlab.exp.__file__).parent


def exp_imports():
    """{module: modules of vmlab.exp it imports}, module names relative to vmlab.exp."""
    modules = {p.stem for p in EXP.glob("*.py") if p.stem != "__init__"}
    graph = {}
    for m in modules:
        deps = set()
        for node in ast.walk(ast.parse((EXP / f"{m}.py").read_text())):
            if isinstance(node, ast.ImportFrom) and node.level == 1:
                names = [node.module] if node.module else [a.name for a in node.names]
            elif isinstance(node, ast.ImportFrom) and node.module:
                names = [node.module.removeprefix("vmlab.exp.")]
            elif isinstance(node, ast.Import):
                names = [a.name.removeprefix("vmlab.exp.") for a in node.names]
            else:
                continue
            deps |= {n for n in names if n in modules and n != m}
        graph[m] = deps
    return graph


def find_cycle(graph):
    """A list of modules that import each other in a circle, or None."""
    state, path = {}, []

    def visit(m):
        state[m] = "open"
        path.append(m)
        for d in sorted(graph[m]):
            if state.get(d) == "open":
                return path[path.index(d) :] + [d]
            if d not in state:
                found = visit(d)
                if found:
                    return found
        state[m] = "done"
        path.pop()
        return None

    for m in sorted(graph):
        if m not in state:
            found = visit(m)
            if found:
                return found
    return None


def test_no_import_circle_in_the_experiment_layer():
    graph = exp_imports()
    assert {"pipeline", "renders", "states", "measure", "cluster"} <= set(graph)
    assert graph["pipeline"] >= {"renders", "measure", "reference", "runstate", "fit", "report"}
    cycle = find_cycle(graph)
    assert cycle is None, " -> ".join(cycle)


def test_the_cycle_finder_finds_a_circle():
    assert find_cycle({"a": {"b"}, "b": {"c"}, "c": {"a"}}) == ["a", "b", "c", "a"]
    assert find_cycle({"a": {"b"}, "b": set()}) is None
