"""The package layout: one folder per pipeline stage, no import cycles, modules of a few hundred
lines, no private names imported across stages."""

import ast
from pathlib import Path

import pytest

PACKAGE = Path(__file__).resolve().parents[1] / "jaxstrain"
STAGES = (
    "_util", "_surfaces", "_strain", "_mesh", "_relax", "_pairing", "_similarity", "_sequence", "_figures", "_cli"
)
MAX_LINES = 400


def _modules():
    for f in sorted(PACKAGE.rglob("*.py")):
        parts = f.relative_to(PACKAGE.parent).with_suffix("").parts
        name = ".".join(parts[:-1] if parts[-1] == "__init__" else parts)
        yield f, name, f.name == "__init__.py"


def _imports(f, name, is_pkg):
    """(target module, imported names) of every relative import, at any depth of the file."""
    base = name.split(".") if is_pkg else name.split(".")[:-1]
    for node in ast.walk(ast.parse(f.read_text())):
        if isinstance(node, ast.ImportFrom) and node.level:
            pkg = base[: len(base) - node.level + 1]
            target = ".".join(pkg + ([node.module] if node.module else []))
            yield target, [a.name for a in node.names]


def _graph():
    known = {name for _, name, _ in _modules()}
    graph = {}
    for f, name, is_pkg in _modules():
        edges = set()
        for target, names in _imports(f, name, is_pkg):
            for n in names:  # `from . import x` imports the submodule x
                if f"{target}.{n}" in known:
                    edges.add(f"{target}.{n}")
            if target in known and not name.startswith(target + ".") and target != name:
                edges.add(target)
        graph[name] = edges
    return graph


def _stage(module: str) -> str:
    parts = module.split(".")
    return parts[1] if len(parts) > 1 else "top"


def test_every_module_belongs_to_a_stage():
    top_level = {"jaxstrain", "jaxstrain.__main__", "jaxstrain.shapes", "jaxstrain.plot"}
    for _, name, _ in _modules():
        assert name in top_level or _stage(name) in STAGES, name


def test_no_import_cycles():
    graph = _graph()
    # the package's own __init__ re-exports everything; leave it out of the cycle search
    graph = {k: {e for e in v if e != "jaxstrain"} for k, v in graph.items() if k != "jaxstrain"}
    state, stack, cycles = {}, [], []

    def visit(n):
        state[n] = 1
        stack.append(n)
        for m in sorted(graph.get(n, ())):
            if state.get(m) == 1:
                cycles.append(stack[stack.index(m) :] + [m])
            elif m not in state:
                visit(m)
        stack.pop()
        state[n] = 2

    for n in sorted(graph):
        if n not in state:
            visit(n)
    assert not cycles, "import cycles: " + "; ".join(" -> ".join(c) for c in cycles)


def test_the_relaxation_engine_knows_no_meshes():
    """`_relax` (grids, steps, level loop, result) imports nothing from `_mesh`: the mesh-pair work
    (alignment, landmarks, holes, starts) is `_pairing`'s, above both (issue 27, item 5)."""
    graph = _graph()
    bad = sorted(f"{a} -> {b}" for a, bs in graph.items() for b in bs if _stage(a) == "_relax" and _stage(b) == "_mesh")
    assert not bad, bad


def test_stages_depend_in_one_direction():
    graph = _graph()
    deps = {}
    for a, targets in graph.items():
        for b in targets:
            sa, sb = _stage(a), _stage(b)
            if sa != sb and "top" not in (sa, sb):
                deps.setdefault(sa, set()).add(sb)

    def reaches(a, b, seen=()):
        return any(x == b or (x not in seen and reaches(x, b, seen + (x,))) for x in deps.get(a, ()))

    loops = [s for s in deps if reaches(s, s)]
    assert not loops, f"stages that depend on themselves through others: {loops} ({deps})"


@pytest.mark.parametrize("path", [f for f, _, _ in _modules()], ids=lambda p: str(p.relative_to(PACKAGE)))
def test_module_size(path):
    n = len(path.read_text().splitlines())
    assert n <= MAX_LINES, f"{path.relative_to(PACKAGE)} has {n} lines (at most {MAX_LINES})"


def test_no_private_names_across_stages():
    bad = []
    for f, name, is_pkg in _modules():
        for target, names in _imports(f, name, is_pkg):
            if _stage(target) != _stage(name) and _stage(name) != "top":
                bad += [f"{name} imports {target}.{n}" for n in names if n.startswith("_") and not n.startswith("__")]
    assert not bad, bad
