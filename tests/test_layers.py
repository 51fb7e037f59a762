"""The import layering of the package (README "Architecture"): walks every import of every
module under ``rangebench/`` with ``ast`` (function-level imports included) and fails on
an import of a later layer, on a cycle between packages, and on a cycle between modules.
The protocol registry's ``importlib`` loads count as imports of the plugins it names."""

from __future__ import annotations

import ast
from pathlib import Path

import pytest

PKG = Path(__file__).resolve().parent.parent / "rangebench"

# Bottom to top; a module may import its own layer's units and the layers below it.
# detect and viz sit below the stages that feed them: scenes segment ground with a
# segmentation model and bodies extract cutouts with the pose model (detect), and
# place, evaluate and replay write their Rerun recordings and figures through viz.
# The protocol contract and its names (``rangebench/protocols/base.py``, ``catalog.py``)
# are at the bottom, so every stage can use the types and a scene can check its
# ``protocol:`` key. The plugins (the modules the registry loads by name with importlib:
# its built-in table and the ``rangebench.protocols`` entry points, ``PLUGINS`` below)
# use the stages, so they sit above them, and so does the registry
# (``rangebench/protocols/__init__.py``), whose loads are edges to every plugin
# (``registration_edges``). The stages never import the registry: their caller hands
# place and eval the protocol or its lookup.
# The Python API (``api``) sits on top of the stages, and the package root above it: it
# only re-exports the API's names, lazily (``import rangebench`` imports nothing).
LAYERS = [
    {"__main__", "types", "errors", "boxes", "camera", "env", "runio", "runfolder", "video", "render",
     "progress", "binning", "schedule", "poseset", "protocol interface"},
    {"telemetry"},
    {"detect"},
    {"viz"},
    {"scenes"},
    {"bodies"},
    {"place"},
    {"export"},
    {"track"},
    {"intent"},
    {"evaluate"},
    {"replay"},
    {"protocols"},
    {"study"},
    {"api"},
    {"commands"},
    {"__init__"},
]
LAYER_OF = {unit: i for i, units in enumerate(LAYERS) for unit in units}


def module_name(path: Path) -> str:
    parts = path.relative_to(PKG.parent).with_suffix("").parts
    name = ".".join(parts)
    return name[: -len(".__init__")] if name.endswith(".__init__") else name


def registered_plugins() -> dict[str, str]:
    """name -> "module:attr" of every protocol the registry loads with importlib: its
    built-in table, the entry points pyproject declares and those installed."""
    import tomllib

    from rangebench.protocols import catalog

    declared = tomllib.loads((PKG.parent / "pyproject.toml").read_text())["project"]["entry-points"]
    return {**catalog.BUILTIN, **declared.get(catalog.ENTRY_POINT_GROUP, {}), **catalog.entry_points()}


PLUGINS = {target.split(":")[0] for target in registered_plugins().values()}
REGISTRY = "rangebench.protocols"  # the module whose importlib loads are edges to every plugin


def unit_of(module: str) -> str:
    """``rangebench.place.run`` -> ``place``; ``rangebench.camera`` -> ``camera``; ``rangebench`` -> ``__init__``;
    the protocol registry (``REGISTRY``) and the modules it loads by name (``PLUGINS``) ->
    ``protocols``; the rest of ``rangebench.protocols`` (contract, names) -> ``protocol interface``."""
    if module in PLUGINS or module == REGISTRY:
        return "protocols"
    if module == "rangebench.protocols" or module.startswith("rangebench.protocols."):
        return "protocol interface"
    parts = module.split(".")
    return parts[1] if len(parts) > 1 else "__init__"


def imports_of(path: Path, package: str) -> list[tuple[str, int]]:
    """Every ``rangebench`` module imported anywhere in ``path`` (names of ``from X import
    name`` count as modules when such a module file exists), with its line."""
    out = []
    for node in ast.walk(ast.parse(path.read_text(), str(path))):
        if isinstance(node, ast.Import):
            out += [(a.name, node.lineno) for a in node.names]
        elif isinstance(node, ast.ImportFrom):
            if node.level:  # relative import
                base = package.split(".")[: len(package.split(".")) - node.level + 1]
                mod = ".".join(base + ([node.module] if node.module else []))
            else:
                mod = node.module or ""
            out.append((mod, node.lineno))
            for a in node.names:
                sub = f"{mod}.{a.name}"
                if _exists(sub):
                    out.append((sub, node.lineno))
    return [(m, ln) for m, ln in out if m == "rangebench" or m.startswith("rangebench.")]


def _exists(module: str) -> bool:
    p = PKG.parent.joinpath(*module.split("."))
    return p.with_suffix(".py").exists() or (p / "__init__.py").exists()


def _graph():
    edges: dict[str, dict[str, int]] = {}
    for path in sorted(PKG.rglob("*.py")):
        mod = module_name(path)
        package = mod if path.name == "__init__.py" else mod.rsplit(".", 1)[0]
        edges[mod] = {}
        for target, line in imports_of(path, package):
            while target not in edges and not _exists(target) and "." in target:
                target = target.rsplit(".", 1)[0]
            if target != mod:
                edges[mod].setdefault(target, line)
    for plugin in registration_edges():
        edges[REGISTRY].setdefault(plugin, 0)  # line 0: a load by name, not an import statement
    return edges


def registration_edges() -> list[str]:
    """The rangebench plugin modules the registry imports by name (its ``importlib`` loads)."""
    return sorted(m for m in PLUGINS if m.startswith("rangebench."))


GRAPH = _graph()


def test_every_unit_has_a_layer():
    units = {unit_of(m) for m in GRAPH}
    assert units - set(LAYER_OF) == set(), "add the new module or package to LAYERS (and to README 'Architecture')"


def test_no_module_imports_a_later_layer():
    bad = []
    for mod, targets in GRAPH.items():
        src = unit_of(mod)
        for target, line in targets.items():
            dst = unit_of(target)
            if dst == "__init__" and target == "rangebench" and src != "__init__":
                continue  # ``from rangebench import progress`` imports the submodule, not the root's API
            if LAYER_OF.get(dst, -1) > LAYER_OF.get(src, -1):
                bad.append(f"{mod}:{line} imports {target} ({dst} is above {src})")
    assert not bad, "\n".join(bad)


def _cycles(nodes, edges_of) -> list[list[str]]:
    """Strongly connected components with more than one node (Tarjan)."""
    index, low, stack, on, out = {}, {}, [], set(), []

    def visit(v):
        index[v] = low[v] = len(index)
        stack.append(v)
        on.add(v)
        for w in edges_of(v):
            if w not in index:
                visit(w)
                low[v] = min(low[v], low[w])
            elif w in on:
                low[v] = min(low[v], index[w])
        if low[v] == index[v]:
            comp = stack[stack.index(v):]
            del stack[stack.index(v):]
            on.difference_update(comp)
            if len(comp) > 1:
                out.append(sorted(comp))

    for v in nodes:
        if v not in index:
            visit(v)
    return out


def _package_cycles(graph: dict[str, dict[str, int]]) -> list[list[str]]:
    units = {unit_of(m) for m in graph} | {unit_of(t) for ts in graph.values() for t in ts}
    succ = {u: set() for u in units}
    for mod, targets in graph.items():
        for t in targets:
            if t != "rangebench" and unit_of(t) != unit_of(mod):
                succ[unit_of(mod)].add(unit_of(t))
    return _cycles(sorted(units), lambda u: sorted(succ[u]))


def test_no_cycle_between_packages():
    assert _package_cycles(GRAPH) == []


def test_no_cycle_between_modules():
    """A package's ``__init__`` re-exporting its modules is not a cycle of theirs: imports
    of a package are followed only when the package is the one being entered."""
    def succ(m):
        return sorted(t for t in GRAPH.get(m, {}) if t in GRAPH and not _is_parent_package(t, m))

    assert _cycles(sorted(GRAPH), succ) == []


def _is_parent_package(target: str, module: str) -> bool:
    return module.startswith(target + ".")


@pytest.mark.parametrize("case", ["upward", "cycle", "registry"])
def test_the_checks_can_fail(case):
    """The walkers see a planted upward import, a planted cycle, and the loop a stage
    importing the registry would close through the registry's loads of the plugins."""
    if case == "upward":
        assert LAYER_OF["evaluate"] > LAYER_OF["place"]
        src = "def f():\n    from rangebench.evaluate.metrics import bin_table\n"
        tree = [(m, ln) for m, ln in _imports_from_source(src, "rangebench.place")]
        assert ("rangebench.evaluate.metrics", 2) in tree
    elif case == "cycle":
        g = {"a": ["b"], "b": ["c"], "c": ["a"], "d": ["a"]}
        assert _cycles(sorted(g), lambda v: g[v]) == [["a", "b", "c"]]
    else:
        planted = {**GRAPH, "rangebench.evaluate.pipeline": {**GRAPH["rangebench.evaluate.pipeline"], REGISTRY: 1}}
        assert any({"evaluate", "protocols"} <= set(c) for c in _package_cycles(planted))


def _imports_from_source(src: str, package: str):
    import tempfile

    with tempfile.NamedTemporaryFile("w", suffix=".py", delete=False) as f:
        f.write(src)
    return imports_of(Path(f.name), package)


def test_registrations_name_plugin_modules_that_exist():
    """The importlib targets the registry loads are real modules of the plugin layer;
    pyproject's entry points and the built-in fallback table agree; the graph holds the
    registry's loads; the interface (contract, names) imports no plugin and no registry,
    and no stage imports the registry."""
    import tomllib

    from rangebench.protocols import catalog

    declared = tomllib.loads((PKG.parent / "pyproject.toml").read_text())["project"]["entry-points"]
    assert declared[catalog.ENTRY_POINT_GROUP] == catalog.BUILTIN
    assert registration_edges() == ["rangebench.protocols.park", "rangebench.protocols.resort"]
    assert set(registration_edges()) <= set(GRAPH[REGISTRY]) and unit_of(REGISTRY) == "protocols"
    for name, target in registered_plugins().items():
        module, _, attr = target.partition(":")
        assert _exists(module) or not module.startswith("rangebench."), f"{name}: {module} not found"
        if module.startswith("rangebench."):
            assert module in GRAPH and attr in module_source(module), f"{name}: {target}"
    interface = [m for m in GRAPH if unit_of(m) == "protocol interface"]
    assert {"rangebench.protocols.base", "rangebench.protocols.catalog"} <= set(interface)
    assert not [(m, t) for m in interface for t in GRAPH[m] if t in PLUGINS or t == REGISTRY]
    stages = {u for units in LAYERS[: LAYER_OF["protocols"]] for u in units}
    assert not [m for m in GRAPH if unit_of(m) in stages and REGISTRY in GRAPH[m]]


def module_source(module: str) -> str:
    p = PKG.parent.joinpath(*module.split("."))
    return (p.with_suffix(".py") if p.with_suffix(".py").exists() else p / "__init__.py").read_text()
