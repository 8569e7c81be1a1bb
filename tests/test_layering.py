"""Imports run one way (docs/architecture.md): no import cycle in `sfm/`, `learned/` or `bench/`, and in
`learned/` no layer imports a higher one. Every import statement counts, also those inside functions,
under ``if TYPE_CHECKING:`` and relative ones; the graph is read from the source (AST), nothing is imported.

Besides the imports: the library (`sfm/` and the layers of `learned/` below `learned.apps`) never writes the
process environment (settings arrive as parameters); `bench/` never monkeypatches (a benchmark goes through
the library's own parameters); and no module of `sfm/` or `learned/` refers to "issue N", which users
cannot read.
"""
from __future__ import annotations

import ast
import re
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
    ("learned.envs",),
    ("learned.apps",),
    ("learned.cli", "learned"),
    ("bench",),
)
TORCH_FREE = ("sfm", "learned.protocol", "learned.features")  # NumPy (+ sfm) only
LIBRARY = ("sfm", "learned.protocol", "learned.features", "learned.model", "learned.runtime",
           "learned.envs")  # no env writes
ISSUE_REFERENCE = re.compile(r"\bissues?\s*#?\s*\d+", re.IGNORECASE)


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


def _is_environ(node: ast.AST) -> bool:
    """``os.environ`` or a bare ``environ`` (``from os import environ``)."""
    return ((isinstance(node, ast.Attribute) and node.attr == "environ") or
            (isinstance(node, ast.Name) and node.id == "environ"))


def environment_writes(source: str) -> list[int]:
    """Lines of ``source`` that change the process environment: ``os.environ[k] = v`` (also ``del``, ``+=``),
    ``os.environ.update/setdefault/pop/popitem/clear(...)``, ``os.putenv``, ``os.unsetenv``."""
    lines = []
    for node in ast.walk(ast.parse(source)):
        targets: list[ast.AST] = []
        if isinstance(node, (ast.Assign, ast.Delete)):
            targets = node.targets
        elif isinstance(node, (ast.AugAssign, ast.AnnAssign)):
            targets = [node.target]
        if any(isinstance(t, ast.Subscript) and _is_environ(t.value) for t in targets):
            lines.append(node.lineno)
        if isinstance(node, ast.Call) and isinstance(node.func, ast.Attribute):
            f = node.func
            if _is_environ(f.value) and f.attr in ("update", "setdefault", "pop", "popitem", "clear", "__setitem__"):
                lines.append(node.lineno)
            if isinstance(f.value, ast.Name) and f.value.id == "os" and f.attr in ("putenv", "unsetenv"):
                lines.append(node.lineno)
    return sorted(set(lines))


def monkeypatches(source: str) -> list[int]:
    """Lines of ``source`` that replace a name inside an imported module or class (``module.f = g``,
    ``setattr(module, ...)``) or use ``unittest.mock``'s patching."""
    tree = ast.parse(source)
    imported = set()
    for node in ast.walk(tree):
        if isinstance(node, ast.Import):
            imported |= {(a.asname or a.name).split(".")[0] for a in node.names}
        elif isinstance(node, ast.ImportFrom):
            imported |= {a.asname or a.name for a in node.names}
    lines = []
    for node in ast.walk(tree):
        targets = node.targets if isinstance(node, ast.Assign) else [node.target] if isinstance(
            node, (ast.AugAssign, ast.AnnAssign)) else []
        for t in targets:
            base = t.value if isinstance(t, ast.Attribute) else None
            while isinstance(base, ast.Attribute):
                base = base.value
            if isinstance(base, ast.Name) and base.id in imported:
                lines.append(node.lineno)
        if isinstance(node, ast.Call):
            f = node.func
            if (isinstance(f, ast.Name) and f.id == "setattr" and node.args and isinstance(node.args[0], ast.Name)
                    and node.args[0].id in imported):
                lines.append(node.lineno)
            if (isinstance(f, ast.Attribute) and f.attr in ("patch", "setattr") and isinstance(f.value, ast.Name)
                    and f.value.id in ("mock", "monkeypatch")) or (isinstance(f, ast.Name) and f.id == "patch"):
                lines.append(node.lineno)
        if isinstance(node, ast.ImportFrom) and node.module == "unittest.mock":
            lines.append(node.lineno)
    return sorted(set(lines))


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


def test_the_library_never_writes_the_environment() -> None:
    """Settings reach the library as parameters (``data_root=``, ``threads=``); only an entry point that owns
    its process (`learned.cli`, `learned.apps`, `bench`) may set thread or socket variables before torch or
    Ray loads, and says why there."""
    bad = {m: environment_writes(src) for m, (_, src) in _sources().items()
           if any(m == p or m.startswith(p + ".") for p in LIBRARY)}
    assert {m: lines for m, lines in bad.items() if lines} == {}


def test_bench_never_monkeypatches() -> None:
    bad = {m: monkeypatches(src) for m, (_, src) in _sources().items() if m == "bench" or m.startswith("bench.")}
    assert {m: lines for m, lines in bad.items() if lines} == {}


def test_no_issue_numbers_in_the_code() -> None:
    """Users read the code and docs/, not our issue tracker: a criterion or a reason is stated, not cited."""
    bad = {m: [i + 1 for i, line in enumerate(src.splitlines()) if ISSUE_REFERENCE.search(line)]
           for m, (_, src) in _sources().items() if not m.startswith("bench")}
    assert {m: lines for m, lines in bad.items() if lines} == {}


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


def test_checker_flags_environment_writes_monkeypatches_and_issue_numbers() -> None:
    env = ("import os\nfrom os import environ\nos.environ['A'] = '1'\nos.environ.setdefault('B', '2')\n"
           "environ.update(C='3')\ndel os.environ['A']\nos.putenv('D', '4')\nx = os.environ.get('E')\n")
    assert environment_writes(env) == [3, 4, 5, 6, 7]
    patch = ("import learned.model.sampling as sampling\nfrom learned.model import kmeans\nfrom unittest import mock\n"
             "sampling.kmeans = print\nkmeans.impl.fn = print\nsetattr(sampling, 'x', 1)\nmock.patch('a.b')\n"
             "local = object()\nlocal.attr = 1\n")
    assert monkeypatches(patch) == [4, 5, 6, 7]
    assert ISSUE_REFERENCE.search("criteria of issue 10") and ISSUE_REFERENCE.search("Issues #3")
    assert not ISSUE_REFERENCE.search("no issue here; 10 agents")
