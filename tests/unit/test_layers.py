"""The package's dependency rules, read from the imports (module level and inside functions):
each layer imports only what lies to its left (docs/architecture.md), the pure-numpy layers
load no dolfinx, ufl, petsc4py or mpi4py, solvers see a model only through their protocol,
the CLI only calls workflows, and no two modules import each other, even indirectly."""

import ast
from pathlib import Path

import pytest

PACKAGE = Path(__file__).resolve().parents[2] / "src" / "cornea_fenicsx"
BASE = {"errors", "validation", "inputs", "exports", "plot_process"}  # importable by every layer
LAYERS = ["geometry", "constitutive", "microstructure", "fem", "solvers", "analysis", "results",
          "workflows", "cli"]
PURE = ("geometry", "constitutive", "microstructure")
HEAVY = ("dolfinx", "ufl", "petsc4py", "mpi4py", "basix", "ffcx")


def _modules() -> dict[str, Path]:
    out = {}
    for path in PACKAGE.rglob("*.py"):
        parts = path.relative_to(PACKAGE.parent).with_suffix("").parts
        name = ".".join(parts[:-1] if parts[-1] == "__init__" else parts)
        out[name] = path
    return out


MODULES = _modules()


def _imports(name: str, path: Path) -> list[str]:
    """Every module `name` imports (absolute names), wherever the import statement is."""
    is_package = path.name == "__init__.py"
    found = []
    for node in ast.walk(ast.parse(path.read_text())):
        if isinstance(node, ast.Import):
            found += [alias.name for alias in node.names]
        elif isinstance(node, ast.ImportFrom):
            if node.level:
                base = name.split(".")[: len(name.split(".")) - (0 if is_package else 1)]
                base = base[: len(base) - (node.level - 1)]
                target = ".".join(base + ([node.module] if node.module else []))
            else:
                target = node.module
            subs = [f"{target}.{alias.name}" for alias in node.names if f"{target}.{alias.name}" in MODULES]
            found += subs if len(subs) == len(node.names) else [target] + subs
    return found


GRAPH = {name: _imports(name, path) for name, path in MODULES.items()}


def _layer(module: str):
    parts = module.split(".")
    if parts[0] != "cornea_fenicsx":
        return None
    if len(parts) == 1 or parts[1] in BASE:
        return "base"
    return parts[1]


def _internal(name):
    return [m for m in GRAPH[name] if m.startswith("cornea_fenicsx")]


def test_the_rules_see_every_layer():
    """A rule that reads no module cannot fail: every layer exists and has imports to check."""
    layers = {_layer(m) for m in MODULES}
    assert set(LAYERS) | {"base"} == layers
    assert sum(len(v) for v in GRAPH.values()) > 100


@pytest.mark.parametrize("module", sorted(MODULES))
def test_each_layer_imports_only_what_lies_to_its_left(module):
    here = _layer(module)
    if here == "base":
        assert all(_layer(m) == "base" for m in _internal(module)), GRAPH[module]
        return
    for target in _internal(module):
        there = _layer(target)
        if there != "base":
            assert LAYERS.index(there) <= LAYERS.index(here), f"{module} imports {target}"


@pytest.mark.parametrize("module", sorted(m for m in MODULES if _layer(m) in PURE))
def test_pure_layers_load_no_fem_stack(module):
    heavy = [m for m in GRAPH[module] if m.split(".")[0] in HEAVY]
    assert not heavy, f"{module} imports {heavy}"


@pytest.mark.parametrize("module", sorted(m for m in MODULES if _layer(m) == "solvers"))
def test_solvers_see_a_model_only_through_their_protocol(module):
    banned = [m for m in _internal(module) if _layer(m) in ("fem", "workflows", "analysis", "results")]
    assert not banned, f"{module} imports {banned}"


def test_the_cli_only_calls_workflows():
    assert {_layer(m) for m in _internal("cornea_fenicsx.cli")} <= {"workflows", "base"}


def test_no_import_cycles():
    """Depth-first search over the internal import graph; a back edge is a cycle."""
    state, stack = {}, []

    def visit(node):
        state[node] = "open"
        stack.append(node)
        for nxt in _internal(node):
            nxt = nxt if nxt in MODULES else nxt.rsplit(".", 1)[0]
            if state.get(nxt) == "open":
                pytest.fail("import cycle: " + " -> ".join(stack[stack.index(nxt):] + [nxt]))
            if nxt not in state:
                visit(nxt)
        stack.pop()
        state[node] = "done"

    for name in sorted(MODULES):
        if name not in state:
            visit(name)


def test_the_rules_catch_a_breach(tmp_path):
    """The resolver reads a relative upward import inside a function as what it is."""
    path = tmp_path / "probe.py"
    path.write_text("def f():\n    from ..fem.model import CorneaModel\n    import ufl\n")
    found = _imports("cornea_fenicsx.geometry.probe", path)
    assert "cornea_fenicsx.fem.model" in found and "ufl" in found
