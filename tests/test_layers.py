"""The import layering of the package (README "Architecture"): walks every import of every
module under ``rangebench/`` with ``ast`` (function-level imports included) and fails on
an import of a later layer, on a cycle between packages, and on a cycle between modules."""

from __future__ import annotations

import ast
from pathlib import Path

import pytest

PKG = Path(__file__).resolve().parent.parent / "rangebench"

# Bottom to top; a module may import its own layer's units and the layers below it.
# detect and viz sit below the stages that feed them: scenes segment ground with a
# segmentation model and bodies extract cutouts with the pose model (detect), and
# place, evaluate and replay write their Rerun recordings and figures through viz.
# The protocol interface and registry (``rangebench/protocols/__init__.py``) is at the
# bottom, so place and eval can ask it for a protocol; the protocol plugins it finds at
# run time (``protocols/park.py``, ...) are near the top, since they use every stage.
LAYERS = [
    {"__init__", "__main__", "types", "errors", "boxes", "camera", "env", "runio", "runfolder", "video", "render",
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
    {"commands"},
]
LAYER_OF = {unit: i for i, units in enumerate(LAYERS) for unit in units}


def module_name(path: Path) -> str:
    parts = path.relative_to(PKG.parent).with_suffix("").parts
    name = ".".join(parts)
    return name[: -len(".__init__")] if name.endswith(".__init__") else name


def unit_of(module: str) -> str:
    """``rangebench.place.run`` -> ``place``; ``rangebench.camera`` -> ``camera``; ``rangebench`` -> ``__init__``;
    ``rangebench.protocols`` (the package's own module) -> ``protocol interface``."""
    if module == "rangebench.protocols":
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
    return edges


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
                continue  # the package root only sets the environment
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


def test_no_cycle_between_packages():
    units = {unit_of(m) for m in GRAPH}
    succ = {u: set() for u in units}
    for mod, targets in GRAPH.items():
        for t in targets:
            if t != "rangebench" and unit_of(t) != unit_of(mod):
                succ[unit_of(mod)].add(unit_of(t))
    assert _cycles(sorted(units), lambda u: sorted(succ[u])) == []


def test_no_cycle_between_modules():
    """A package's ``__init__`` re-exporting its modules is not a cycle of theirs: imports
    of a package are followed only when the package is the one being entered."""
    def succ(m):
        return sorted(t for t in GRAPH.get(m, {}) if t in GRAPH and not _is_parent_package(t, m))

    assert _cycles(sorted(GRAPH), succ) == []


def _is_parent_package(target: str, module: str) -> bool:
    return module.startswith(target + ".")


@pytest.mark.parametrize("case", ["upward", "cycle"])
def test_the_checks_can_fail(case):
    """The walkers see a planted upward import and a planted cycle."""
    if case == "upward":
        assert LAYER_OF["evaluate"] > LAYER_OF["place"]
        src = "def f():\n    from rangebench.evaluate.metrics import bin_table\n"
        tree = [(m, ln) for m, ln in _imports_from_source(src, "rangebench.place")]
        assert ("rangebench.evaluate.metrics", 2) in tree
    else:
        g = {"a": ["b"], "b": ["c"], "c": ["a"], "d": ["a"]}
        assert _cycles(sorted(g), lambda v: g[v]) == [["a", "b", "c"]]


def _imports_from_source(src: str, package: str):
    import tempfile

    with tempfile.NamedTemporaryFile("w", suffix=".py", delete=False) as f:
        f.write(src)
    return imports_of(Path(f.name), package)
