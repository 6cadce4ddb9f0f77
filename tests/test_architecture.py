"""The shape of the package, read from its source with ``ast``: no import cycle between
modules and no import from a lower layer to a higher one (docs/architecture.md).

Every ``import`` counts, at module level, inside a function (a lazy import is still a
dependency) or under ``if TYPE_CHECKING:`` (an import for types only still ties the two
modules together: a cycle through it is a cycle).
"""

from __future__ import annotations

import ast
from pathlib import Path

import pytest

PACKAGE = Path(__file__).resolve().parents[1] / "moderl_ocp"

#: Layers from the bottom up: a module may import its own layer and the ones below it.
LAYERS: list[set[str]] = [
    {"words", "checks", "atomic", "_quiet", "extras"},
    {"envs", ""},  # "" is the package root: it registers the environments
    {"dynamics"},
    {"export"},
    {"ocp", "rollout"},
    {"runfiles", "testing"},
    {"plotting"},
    {"agent"},
    {"cli"},
]


def _module_name(path: Path) -> str:
    parts = list(path.relative_to(PACKAGE.parent).with_suffix("").parts)
    if parts[-1] == "__init__":
        parts = parts[:-1]
    return ".".join(parts)


def _resolve(name: str) -> str:
    """The module a dotted name refers to: itself if it is a module, else its parent."""
    path = PACKAGE.parent / name.replace(".", "/")
    if path.with_suffix(".py").exists() or path.is_dir():
        return name
    return name.rsplit(".", 1)[0]


def _imports(path: Path) -> set[str]:
    module = _module_name(path)
    package = module if path.name == "__init__.py" else module.rsplit(".", 1)[0]
    found: set[str] = set()

    def visit(node: ast.AST) -> None:
        for child in ast.iter_child_nodes(node):
            if isinstance(child, ast.Import):
                found.update(_resolve(a.name) for a in child.names)
            elif isinstance(child, ast.ImportFrom):
                base = child.module or ""
                if child.level:
                    parts = package.split(".")[: len(package.split(".")) - child.level + 1]
                    base = ".".join(parts + ([child.module] if child.module else []))
                for alias in child.names:
                    found.add(_resolve(f"{base}.{alias.name}"))
            visit(child)

    visit(ast.parse(path.read_text()))
    return {m for m in found if m == "moderl_ocp" or m.startswith("moderl_ocp.")} - {module}


GRAPH = {_module_name(p): _imports(p) for p in sorted(PACKAGE.rglob("*.py"))}


def _layer(module: str) -> int:
    top = module.split(".")[1] if "." in module else ""
    for i, names in enumerate(LAYERS):
        if top in names:
            return i
    raise AssertionError(f"{module} belongs to no layer of LAYERS: add its package there")


def _cycles(graph: dict[str, set[str]]) -> list[list[str]]:
    """Strongly connected components with more than one module (Tarjan)."""
    index: dict[str, int] = {}
    low: dict[str, int] = {}
    stack: list[str] = []
    on_stack: set[str] = set()
    out: list[list[str]] = []

    def strongconnect(v: str) -> None:
        index[v] = low[v] = len(index)
        stack.append(v)
        on_stack.add(v)
        for w in graph.get(v, ()):
            if w not in graph:
                continue
            if w not in index:
                strongconnect(w)
                low[v] = min(low[v], low[w])
            elif w in on_stack:
                low[v] = min(low[v], index[w])
        if low[v] == index[v]:
            comp = []
            while True:
                w = stack.pop()
                on_stack.discard(w)
                comp.append(w)
                if w == v:
                    break
            if len(comp) > 1:
                out.append(sorted(comp))

    for v in sorted(graph):
        if v not in index:
            strongconnect(v)
    return out


def test_the_graph_is_read():
    """The reader sees the imports it must (else the checks below would pass vacuously)."""
    assert "moderl_ocp.dynamics.predictions" in GRAPH["moderl_ocp.dynamics.model"]
    assert "moderl_ocp.agent.rundir" in GRAPH["moderl_ocp.agent.loop"]
    assert "moderl_ocp.runfiles" in GRAPH["moderl_ocp.plotting.figures"]
    # imports for types only count too
    assert "moderl_ocp.envs.transitions" in GRAPH["moderl_ocp.dynamics.model"]
    assert _cycles({"a": {"b"}, "b": {"c"}, "c": {"a"}, "d": {"a"}}) == [["a", "b", "c"]]


def test_no_import_cycles():
    assert _cycles(GRAPH) == []


@pytest.mark.parametrize("module", sorted(GRAPH))
def test_no_import_runs_up_a_layer(module):
    mine = _layer(module)
    upward = sorted(t for t in GRAPH[module] if _layer(t) > mine)
    assert upward == [], f"{module} (layer {mine}) imports higher layers: {upward}"


def test_plotting_does_not_import_the_agent():
    reachable, todo = set(), ["moderl_ocp.plotting"]
    while todo:
        for dep in GRAPH.get(todo.pop(), ()):
            if dep not in reachable:
                reachable.add(dep)
                todo.append(dep)
    assert not any(m.startswith("moderl_ocp.agent") for m in reachable)


# ------------------------------------------------------- the run directory's one home
def _run_dir_names() -> set[str]:
    """The file and folder names of the run directory's layout (``moderl_ocp.runfiles``)."""
    from moderl_ocp import runfiles

    return {
        v for k, v in vars(runfiles).items()
        if isinstance(v, str) and (k.endswith(("_FILE", "_DIR")) or k == "CHECKPOINT")
    }  # fmt: skip


#: The agent's modules that own the run directory: the writes, and the lock and checks.
RUN_DIR_MODULES = {"moderl_ocp.agent.rundir_write", "moderl_ocp.agent.rundir"}
#: What writes a file (a call of one of these names, or ``open`` with a writing mode).
WRITERS = {
    "savez", "savez_compressed", "save", "save_snapshot", "dump", "write_text", "write_bytes",
    "atomic_write_bytes", "atomic_write_text", "atomic_write_json", "atomic_write_npz",
    "replace_directory", "rmtree", "replace", "rename",
}  # fmt: skip
#: Agent modules that write files of their own outside any run directory.
OWN_FILES = {"moderl_ocp.agent.sweep": "the sweep's aggregate table (aggregate.csv/.md)"}


def _writes(tree: ast.AST) -> list[str]:
    """The calls in ``tree`` that write a file: their names and line numbers."""
    found = []
    for node in ast.walk(tree):
        if not isinstance(node, ast.Call):
            continue
        f = node.func
        name = f.attr if isinstance(f, ast.Attribute) else getattr(f, "id", "")
        if name == "open":
            modes = [a for a in node.args[1:2] if isinstance(a, ast.Constant)]
            modes += [k.value for k in node.keywords if k.arg == "mode"]
            if any(isinstance(m, ast.Constant) and set(str(m.value)) & set("wax+") for m in modes):
                found.append(f"open:{node.lineno}")
        elif name in WRITERS and not (name == "replace" and not isinstance(f, ast.Attribute)):
            if name == "replace" and not (isinstance(f.value, ast.Name) and f.value.id == "os"):
                continue  # str.replace, dataclasses' replace, settings.replace
            found.append(f"{name}:{node.lineno}")
    return found


def _agent_modules() -> dict[str, Path]:
    return {_module_name(p): p for p in sorted((PACKAGE / "agent").glob("*.py"))}


def test_the_write_check_sees_writes():
    """The reader finds the writes it must (else the test below would pass vacuously)."""
    tree = ast.parse(
        "import os, json, numpy as np\nnp.savez(p, a=1)\nopen(p, 'w')\nopen(p)\n"
        "os.replace(a, b)\n'x'.replace('a', 'b')\np.write_text('x')\njson.dump(d, fh)\n"
    )
    assert [w.split(":")[0] for w in _writes(tree)] == [
        "savez", "open", "replace", "write_text", "dump"
    ]  # fmt: skip
    assert _writes(ast.parse((PACKAGE / "agent" / "rundir_write.py").read_text()))
    assert {"settings.json", "metrics.jsonl", "checkpoint", "episodes", "snapshots"} <= (
        _run_dir_names()
    )


def test_only_the_run_directory_modules_write_files_in_the_agent():
    """Every write of a run directory goes through ``agent/rundir_write.py`` (the lock file
    through ``agent/rundir.py``): no other agent module writes a file."""
    offenders = {}
    for module, path in _agent_modules().items():
        if module in RUN_DIR_MODULES or module in OWN_FILES:
            continue
        writes = _writes(ast.parse(path.read_text()))
        if writes:
            offenders[module] = writes
    assert offenders == {}


def test_no_module_but_the_layout_names_a_run_directory_file():
    """Paths into a run directory are built from ``moderl_ocp.runfiles``' names: no agent or
    plotting module joins a literal run-directory file name (``DIR / "settings.json"``) or
    spells an episode's file (``f"ep_{i:03d}"``)."""
    names = _run_dir_names()
    offenders = []
    paths = [*(PACKAGE / "agent").glob("*.py"), *(PACKAGE / "plotting").glob("*.py")]
    for path in sorted(paths):
        for node in ast.walk(ast.parse(path.read_text())):
            literal = None
            if isinstance(node, ast.BinOp) and isinstance(node.op, ast.Div):
                right = node.right
                if isinstance(right, ast.Constant) and right.value in names:
                    literal = right.value
            elif isinstance(node, ast.JoinedStr) and node.values:
                first = node.values[0]
                if isinstance(first, ast.Constant) and str(first.value).startswith("ep_"):
                    literal = "ep_…"
            if literal is not None:
                offenders.append(f"{path.relative_to(PACKAGE)}:{node.lineno}: {literal!r}")
    assert offenders == []
