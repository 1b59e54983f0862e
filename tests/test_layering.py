"""The import contract: layers import downwards only, no cycles, no foreign private modules.

Layers (lowest first): errors -> network -> measurements (and their files), quadratic -> build
-> solvers -> observability -> estimate with what its tables need (CRLB, residuals, tables) ->
analyses on an estimate (bad data, placement, interop, plotting),
lifting, monitor -> the ``pmuse_opt`` facade (``__init__``) -> formulations, scenarios,
sweeps -> cli/demo.  Every ``import`` statement counts, function-level ones included.
The graph is read with :mod:`ast` from the source files, so the test does not depend on
what happens to be imported at run time.
"""

import ast
import pathlib

import networkx as nx
import pytest

ROOT = pathlib.Path(__file__).resolve().parents[1]
PACKAGES = ("pmuse_opt", "formulations")

#: module-name prefix -> layer; the longest matching prefix wins
LAYERS = {
    "pmuse_opt.errors": 0,
    "pmuse_opt.linalg": 1,          # factorizations: numpy/scipy/numba (+ qdldl, cvxopt)
    "pmuse_opt.model_kernels": 1,   # the quadratic model's compiled loops
    "pmuse_opt.network": 1,
    "pmuse_opt.measurements": 2,
    "pmuse_opt.measurement_files": 2,
    "pmuse_opt.quadratic": 2,
    "pmuse_opt.build": 3,
    "pmuse_opt.solvers": 4,
    "pmuse_opt.observability": 5,
    "pmuse_opt.estimate": 6,
    "pmuse_opt.estimator": 6,       # the Estimator: a plan built once, snapshots and series
    "pmuse_opt.crlb": 6,            # bounds and residuals at a state: the tables of an estimate
    "pmuse_opt.residuals": 6,
    "pmuse_opt.tables": 6,
    "pmuse_opt.baddata": 7,
    "pmuse_opt.plotting": 7,
    "pmuse_opt.tracking": 7,
    "pmuse_opt.placement": 7,
    "pmuse_opt.interop": 7,
    "pmuse_opt.lifting": 7,
    "pmuse_opt.monitor": 7,
    "pmuse_opt": 8,                 # the facade: pmuse_opt/__init__.py
    "formulations": 9,
    "pmuse_opt.scenarios": 9,
    "pmuse_opt.sweeps": 9,
    "pmuse_opt.cli": 10,
    "pmuse_opt.demo": 10,
}


def _modules():
    out = {}
    for pkg in PACKAGES:
        for path in (ROOT / pkg).rglob("*.py"):
            parts = list(path.relative_to(ROOT).with_suffix("").parts)
            is_pkg = parts[-1] == "__init__"
            if is_pkg:
                parts = parts[:-1]
            out[".".join(parts)] = (path, is_pkg)
    return out


def _imports(name, path, is_pkg, known):
    """Modules imported by ``name`` (absolute names, resolved to known modules)."""
    tree = ast.parse(path.read_text(), filename=str(path))
    base = name.split(".") if is_pkg else name.split(".")[:-1]
    found = set()

    def resolve(mod):
        while mod and mod not in known:
            mod = mod.rpartition(".")[0]
        return mod or None

    for node in ast.walk(tree):
        if isinstance(node, ast.Import):
            for a in node.names:
                m = resolve(a.name)
                if m:
                    found.add(m)
        elif isinstance(node, ast.ImportFrom):
            if node.level:
                pkg = base[:len(base) - node.level + 1]
                mod = ".".join(pkg + ([node.module] if node.module else []))
            else:
                mod = node.module or ""
            for a in node.names:   # `from pkg import submodule` imports the submodule
                m = resolve(f"{mod}.{a.name}")
                if m and m != resolve(mod):
                    found.add(m)
            m = resolve(mod)
            if m:
                found.add(m)
    found.discard(name)
    return found


def _layer(name):
    best = max((p for p in LAYERS if name == p or name.startswith(p + ".")), key=len,
               default=None)
    assert best is not None, f"module {name} has no layer in LAYERS: add it"
    return LAYERS[best]


@pytest.fixture(scope="module")
def graph():
    mods = _modules()
    g = nx.DiGraph()
    for name, (path, is_pkg) in mods.items():
        g.add_node(name)
        for dep in _imports(name, path, is_pkg, mods):
            g.add_edge(name, dep)
    return g


def test_no_import_cycles(graph):
    cycles = [sorted(c) for c in nx.strongly_connected_components(graph) if len(c) > 1]
    assert cycles == []


def test_no_private_module_of_another_package(graph):
    bad = []
    for a, b in graph.edges:
        private = [p for p in b.split(".") if p.startswith("_") and p != "__init__"]
        if private:
            owner = b[:b.index("." + private[0])]
            if not (a == owner or a.startswith(owner + ".")):
                bad.append((a, b))
    assert bad == []


def test_layers_import_downwards_only(graph):
    upward = [(a, b) for a, b in graph.edges
              if not b.startswith(a + ".")           # a package's __init__ may import its parts
              and _layer(a) < _layer(b)]
    assert upward == []


def test_the_contract_sees_function_level_imports():
    """The reader is not blind: it finds a known function-level import of the CLI."""
    mods = _modules()
    path, is_pkg = mods["pmuse_opt.cli"]
    assert "pmuse_opt.solvers" in _imports("pmuse_opt.cli", path, is_pkg, mods) or \
        "pmuse_opt" in _imports("pmuse_opt.cli", path, is_pkg, mods)
