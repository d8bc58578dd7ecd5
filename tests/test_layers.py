"""Layers that point one way, in the package and in the engine.

Python: every module of ``fvsa_env`` belongs to a layer, lowest first: the runtime (the
engine's binding, scenarios, the envs), the adapters to other libraries (SB3, RLlib),
the controllers, the benchmark, training, and the command line with the package's own
namespace. A module imports only from its own layer or below, and no import circle exists
(imports inside functions count: a lazy import is still a dependency). Read with the
standard library's ``ast``, nothing is imported.

Rust: the ``crate::`` paths of every module (outside its unit tests and comments) go only
to modules at or below its row of the layer table in ``src/lib.rs``, and the module graph
has no cycle.
"""

from __future__ import annotations

import ast
import re
from pathlib import Path

from tests.helpers.common import top_level_imports

ROOT = Path(__file__).resolve().parent.parent
PKG = ROOT / "fvsa_env"

#: The package's layers, lowest first: module name prefixes (``fvsa_env.`` omitted).
LAYERS: list[tuple[str, tuple[str, ...]]] = [
    (
        "runtime",
        (
            "_core",
            "_io",
            "observation",
            "scenario",
            "scenarios",
            "gains",
            "conditions",
            "presets",
            "report",
            "render",
            "plotting",
            "envs",
            "fvsa_v0",
            "testing",
        ),
    ),  # fmt: skip
    # the adapters to other libraries and processes: SB3, RLlib, the environment server and
    # its dm_env_rpc clients, and FVSA-v0's entry points (in process, or on a server)
    ("adapters", ("sb3", "rllib", "server", "remote", "_entry")),
    # the controllers, and the package's example of a user controller
    ("controllers", ("controllers", "examples")),
    ("benchmark", ("benchmark",)),
    ("training", ("training",)),
    ("cli", ("__main__", "__init__")),
]


def _modules() -> dict[str, Path]:
    out = {}
    for p in PKG.rglob("*.py"):
        rel = p.relative_to(PKG).with_suffix("")
        parts = list(rel.parts)
        if parts[-1] == "__init__" and len(parts) > 1:
            parts = parts[:-1]
        out[".".join(parts)] = p
    out["_core"] = PKG / "_core.pyi"
    return out


def _imports(name: str, path: Path, modules: dict[str, Path]) -> set[str]:
    """The package modules that module ``name`` imports, anywhere in its body."""
    is_pkg = path.name == "__init__.py"
    here = name.split(".") if name != "__init__" else []
    tree = ast.parse(path.read_text(encoding="utf-8"))
    out: set[str] = set()

    def add(target: str) -> None:
        while target and target not in modules:  # a name inside a module: the module
            target = target.rpartition(".")[0]
        if target and target != name:
            out.add(target)

    for node in ast.walk(tree):
        if isinstance(node, ast.Import):
            for a in node.names:
                if a.name.startswith("fvsa_env."):
                    add(a.name.removeprefix("fvsa_env."))
        elif isinstance(node, ast.ImportFrom):
            if node.level:
                base = here if is_pkg else here[:-1]
                base = base[: len(base) - (node.level - 1)]
                mod = ".".join([*base, *(node.module.split(".") if node.module else [])])
            elif node.module and node.module.startswith("fvsa_env"):
                mod = node.module.removeprefix("fvsa_env").lstrip(".")
            else:
                continue
            for a in node.names:
                full = f"{mod}.{a.name}" if mod else a.name
                add(full if full in modules else mod)
    return out


def _layer(name: str) -> int:
    for i, (_, prefixes) in enumerate(LAYERS):
        if any(name == p or name.startswith(p + ".") for p in prefixes):
            return i
    raise AssertionError(f"fvsa_env.{name} is in no layer of {__name__}.LAYERS")


def _cycles(graph: dict[str, set[str]]) -> list[list[str]]:
    """The strongly connected components of more than one node (Tarjan)."""
    index: dict[str, int] = {}
    low: dict[str, int] = {}
    stack: list[str] = []
    on: set[str] = set()
    out: list[list[str]] = []

    def visit(v: str) -> None:
        index[v] = low[v] = len(index)
        stack.append(v)
        on.add(v)
        for w in graph.get(v, ()):
            if w not in index:
                visit(w)
                low[v] = min(low[v], low[w])
            elif w in on:
                low[v] = min(low[v], index[w])
        if low[v] == index[v]:
            comp = []
            while True:
                w = stack.pop()
                on.discard(w)
                comp.append(w)
                if w == v:
                    break
            if len(comp) > 1:
                out.append(sorted(comp))

    for v in sorted(graph):
        if v not in index:
            visit(v)
    return out


def _python_graph() -> dict[str, set[str]]:
    modules = _modules()
    return {n: _imports(n, p, modules) for n, p in modules.items() if p.suffix == ".py"}


def test_python_imports_form_no_circle():
    graph = _python_graph()
    assert graph["benchmark.runner"], "the import reader found no import"
    assert _cycles(graph) == []


def test_python_modules_import_only_their_layer_or_below():
    bad = [
        f"fvsa_env.{a} ({LAYERS[_layer(a)][0]}) imports fvsa_env.{b} ({LAYERS[_layer(b)][0]})"
        for a, deps in sorted(_python_graph().items())
        for b in sorted(deps)
        if _layer(b) > _layer(a)
    ]
    assert bad == []


def test_the_import_reader_sees_a_circle():
    """The checks can fail: a circle and an upward import are found."""
    assert _cycles({"a": {"b"}, "b": {"c"}, "c": {"a"}, "d": {"a"}}) == [["a", "b", "c"]]
    modules = _modules()
    graph = _python_graph()
    assert "controllers.base" in graph["controllers.planner"]
    assert "_core" in graph["observation"] and "observation" in modules


def test_the_set_network_imports_torch_and_no_sb3():
    top = top_level_imports(PKG / "controllers" / "setnet.py")
    assert "torch" in top and "stable_baselines3" not in top and "gymnasium" not in top


# -- Rust -------------------------------------------------------------------------------


def _rust_layers() -> dict[str, int]:
    """Module → row of the layer table in src/lib.rs."""
    text = (ROOT / "src" / "lib.rs").read_text(encoding="utf-8")
    rows = [ln for ln in text.splitlines() if ln.startswith("//! | ") and "`" in ln]
    out: dict[str, int] = {}
    for i, row in enumerate(rows):
        cell = row.split("|")[2]
        for name in re.findall(r"`([a-z_:]+)`", cell):
            out[name] = i
            out.setdefault(name.split("::")[0], i)  # model::x: its parent is of its row
    return out


def _rust_node(path: Path) -> str:
    rel = path.relative_to(ROOT / "src").with_suffix("")
    parts = [p for p in rel.parts if p != "mod"]
    if parts[0] == "model" and len(parts) > 1:
        return "::".join(parts[:2])
    return parts[0]


def _reexports() -> dict[str, str]:
    """Items that src/lib.rs re-exports (``crate::Item``) → the module that defines them."""
    text = (ROOT / "src" / "lib.rs").read_text(encoding="utf-8")
    out = {}
    for path, names in re.findall(r"^pub use ([a-z_:]+)::\{?([^;}]*)\}?;", text, re.M):
        parts = path.split("::")
        node = "::".join(parts[:2]) if parts[0] == "model" and len(parts) > 1 else parts[0]
        for name in re.findall(r"\w+", names):
            out[name] = node
    return out


def _rust_graph() -> dict[str, set[str]]:
    reexported = _reexports()
    graph: dict[str, set[str]] = {}
    for path in (ROOT / "src").rglob("*.rs"):
        node = _rust_node(path)
        if node in ("lib", "proptests"):
            continue
        text = path.read_text(encoding="utf-8")
        cut = re.search(r"^#\[cfg\(test\)\]\s*\nmod tests", text, re.M)
        code = text[: cut.start()] if cut else text
        code = "\n".join(ln.split("//")[0] for ln in code.splitlines())
        deps = graph.setdefault(node, set())
        for a, b in re.findall(r"crate::(\w+)(?:::(\w+))?", code):
            dep = f"model::{b}" if a == "model" and b else reexported.get(a, a)
            if dep != node:
                deps.add(dep)
    return graph


def test_rust_modules_use_only_their_layer_or_below_and_form_no_cycle():
    layers = _rust_layers()
    graph = _rust_graph()
    assert "model::integrator" in graph["env"] and "scenario" in graph["model::integrator"]
    bad = []
    for a, deps in sorted(graph.items()):
        assert a in layers, f"{a}: not in the layer table of src/lib.rs"
        for b in sorted(deps):
            assert b in layers, f"{a} uses crate::{b}, which the layer table does not name"
            if layers[b] > layers[a]:
                bad.append(f"{a} (row {layers[a]}) uses {b} (row {layers[b]})")
    assert bad == []
    assert _cycles(graph) == []
