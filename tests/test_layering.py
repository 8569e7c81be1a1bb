"""Imports run one way (docs/architecture.md): no import cycle in `sfm/`, `learned/` or `bench/`, and in
`learned/` no layer imports a higher one. Every import statement counts, also those inside functions,
under ``if TYPE_CHECKING:`` and relative ones; the graph is read from the source (AST), nothing is imported.
"""
from __future__ import annotations

import ast
from collections.abc import Iterable, Mapping
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
PACKAGES = ("sfm", "learned", "bench")

# Low to high. A module belongs to the longest prefix naming it; `learned` itself (its __init__, which
# exposes runtime names lazily) sits at the top with the CLI, so no layer may import it.
LAYERS = (
    ("sfm",),
    ("learned.protocol",),
    ("learned.features",),
    ("learned.model",),
    ("learned.runtime",),
    ("learned.apps",),
    ("learned.cli", "learned"),
    ("bench",),
)
TORCH_FREE = ("sfm", "learned.protocol", "learned.features")  # NumPy (+ sfm) only


def _module_name(path: Path) -> tuple[str, bool]:
    """Dotted name of a source file and whether it is a package's ``__init__``."""
    parts = list(path.relative_to(ROOT).with_suffix("").parts)
    is_pkg = parts[-1] == "__init__"
    if is_pkg:
        parts.pop()
    return ".".join(parts), is_pkg


def _sources() -> dict[str, tuple[bool, str]]:
    """``{module: (is_package, source)}`` for every ``.py`` file of the three trees."""
    out = {}
    for pkg in PACKAGES:
        for path in sorted((ROOT / pkg).rglob("*.py")):
            name, is_pkg = _module_name(path)
            out[name] = (is_pkg, path.read_text(encoding="utf-8"))
    return out


def _known(name: str, known: Iterable[str]) -> str | None:
    """The longest prefix of ``name`` that is a known module (None: an outside package)."""
    known = set(known)
    parts = name.split(".")
    for n in range(len(parts), 0, -1):
        candidate = ".".join(parts[:n])
        if candidate in known:
            return candidate
    return None


def imported_names(module: str, is_pkg: bool, source: str) -> list[tuple[str, str | None]]:
    """What each import statement of ``source`` loads, made absolute: ``(name, fallback)`` pairs, where
    ``from a import b`` gives ``("a.b", "a")`` (the module ``a.b`` if there is one, else a name in ``a``)
    and ``import a.b`` gives ``("a.b", None)``."""
    package = module if is_pkg else module.rpartition(".")[0]
    names: list[tuple[str, str | None]] = []
    for node in ast.walk(ast.parse(source)):
        if isinstance(node, ast.Import):
            names += [(alias.name, None) for alias in node.names]
        elif isinstance(node, ast.ImportFrom):
            prefix = node.module or ""
            if node.level:
                base = package.split(".")[: len(package.split(".")) - (node.level - 1)]
                if not package or not base:
                    raise ValueError(f"{module}: relative import beyond its top package")
                prefix = ".".join(base + ([node.module] if node.module else []))
            names += [(f"{prefix}.{alias.name}", prefix) for alias in node.names]
    return names


def import_graph(sources: Mapping[str, tuple[bool, str]]) -> tuple[dict[str, set[str]], dict[str, set[str]]]:
    """(edges between the given modules, the outside top-level packages each module imports).

    Importing ``a.b`` also runs ``a/__init__.py``; that implicit step is not an edge (else every package
    whose ``__init__`` re-exports its submodules would be a cycle)."""
    edges: dict[str, set[str]] = {m: set() for m in sources}
    outside: dict[str, set[str]] = {m: set() for m in sources}
    for module, (is_pkg, source) in sources.items():
        for name, fallback in imported_names(module, is_pkg, source):
            target = name if name in sources else _known(fallback or name, sources)
            if target is None:
                outside[module].add(name.split(".")[0])
            elif target != module:
                edges[module].add(target)
    return edges, outside


def find_cycles(edges: Mapping[str, Iterable[str]]) -> list[list[str]]:
    """Strongly connected components with more than one module, or a module importing itself (Tarjan)."""
    index: dict[str, int] = {}
    low: dict[str, int] = {}
    stack: list[str] = []
    on_stack: set[str] = set()
    cycles: list[list[str]] = []

    def visit(v: str) -> None:
        index[v] = low[v] = len(index)
        stack.append(v)
        on_stack.add(v)
        for w in edges.get(v, ()):
            if w not in index:
                visit(w)
                low[v] = min(low[v], low[w])
            elif w in on_stack:
                low[v] = min(low[v], index[w])
        if low[v] == index[v]:
            component = []
            while True:
                w = stack.pop()
                on_stack.discard(w)
                component.append(w)
                if w == v:
                    break
            if len(component) > 1 or v in edges.get(v, ()):
                cycles.append(sorted(component))

    for v in sorted(edges):
        if v not in index:
            visit(v)
    return cycles


def layer_of(module: str) -> int:
    """Index into `LAYERS` of the longest prefix naming ``module``."""
    best, best_len = None, -1
    for i, prefixes in enumerate(LAYERS):
        for p in prefixes:
            if (module == p or module.startswith(p + ".")) and len(p) > best_len:
                best, best_len = i, len(p)
    if best is None:
        raise ValueError(f"{module} is in no layer")
    return best


def back_edges(edges: Mapping[str, Iterable[str]]) -> list[tuple[str, str]]:
    """Imports from a lower layer into a higher one (`bench` may import anything)."""
    return sorted((a, b) for a, targets in edges.items() for b in targets if layer_of(b) > layer_of(a))


def torch_users(outside: Mapping[str, Iterable[str]]) -> list[str]:
    """Modules of the torch-free layers that import torch (or, in `sfm`, `learned`)."""
    bad = []
    for module, packages in outside.items():
        if any(module == p or module.startswith(p + ".") for p in TORCH_FREE) and "torch" in packages:
            bad.append(module)
    return sorted(bad)


@pytest.fixture(scope="module")
def graph() -> tuple[dict[str, set[str]], dict[str, set[str]]]:
    return import_graph(_sources())


# ------------------------------------------------------------------------------------------- the tree
def test_the_graph_sees_the_tree(graph) -> None:
    edges, _ = graph
    # The walk found the layers and known edges, so the checks below look at something.
    assert {"sfm.forces", "learned.protocol.data", "learned.model.sampling", "bench.engine"} <= set(edges)
    assert "learned.protocol.data" in edges["learned.features.dataset"]
    assert "sfm" in edges["learned.features.dataset"]
    assert "learned.runtime.predictor" in edges["learned.apps.replay"]  # inside a function


def test_no_import_cycle(graph) -> None:
    edges, _ = graph
    assert find_cycles(edges) == []


def test_no_layer_imports_a_higher_one(graph) -> None:
    edges, _ = graph
    assert back_edges(edges) == []


def test_sfm_imports_neither_learned_nor_torch_nor_bench(graph) -> None:
    edges, outside = graph
    sfm = {m for m in edges if layer_of(m) == 0}
    assert not [(m, t) for m in sfm for t in edges[m] if layer_of(t) != 0]
    assert not [m for m in sfm if outside[m] & {"torch", "learned", "bench"}]


def test_protocol_and_features_stay_torch_free(graph) -> None:
    _, outside = graph
    assert torch_users(outside) == []


def test_at_most_six_modules_directly_in_learned() -> None:
    assert len(list((ROOT / "learned").glob("*.py"))) <= 6


# ---------------------------------------------------------------------------- the checker itself
def _synthetic(modules: Mapping[str, str]) -> dict[str, tuple[bool, str]]:
    return {m.removesuffix(".__init__"): (m.endswith(".__init__"), src) for m, src in modules.items()}


def test_checker_flags_a_back_edge_inside_a_function() -> None:
    sources = _synthetic({
        "learned.__init__": "",
        "learned.protocol.__init__": "",
        "learned.protocol.data": "def f():\n    from ..model import net\n",
        "learned.model.__init__": "",
        "learned.model.net": "from learned.protocol import data\n",
    })
    edges, _ = import_graph(sources)
    assert edges["learned.protocol.data"] == {"learned.model.net"}
    assert back_edges(edges) == [("learned.protocol.data", "learned.model.net")]
    assert find_cycles(edges) == [["learned.model.net", "learned.protocol.data"]]


def test_checker_flags_cycles_and_torch() -> None:
    assert find_cycles({"a": {"b"}, "b": {"c"}, "c": {"a"}, "d": {"a"}}) == [["a", "b", "c"]]
    assert find_cycles({"a": {"a"}}) == [["a"]]
    assert find_cycles({"a": {"b"}, "b": set()}) == []
    sources = _synthetic({"sfm.__init__": "", "sfm.forces": "import torch.nn\nfrom . import params\n",
                          "sfm.params": "from learned import Predictor\n"})
    edges, outside = import_graph(sources)
    assert edges["sfm.forces"] == {"sfm.params"} and outside["sfm.forces"] == {"torch"}
    assert torch_users(outside) == ["sfm.forces"] and outside["sfm.params"] == {"learned"}
