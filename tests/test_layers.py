"""The package layering of DESIGN.md ("Layers"), checked on the source with :mod:`ast`.

Order, lowest first: the single-file helper modules (errors, fileio, config, jit, progress,
_version, ...: every top-level module except ``__init__`` and ``cli``) < robot < channel,
forecast < data < recovery < experiments < runtime < top (the package ``__init__`` and cli).

What an "import" is here: every ``import foreco...`` / ``from foreco... import`` (absolute or
relative) anywhere in a module: at module level, nested in module-level ``try``/``if``, inside
functions and methods (lazy imports), and under ``if TYPE_CHECKING:``. ``from foreco.x import
name`` is an edge to the module ``foreco.x.name`` when that is a module, else to ``foreco.x``;
a package's ``__init__`` is the module ``foreco.<package>``.

Checks:

* no module imports from a layer above its own, nor from another package of its own layer
  (all imports above count, lazy and TYPE_CHECKING ones too; inside its own package is fine);
* no import cycle through the imports that run when a module is loaded (module level, not
  TYPE_CHECKING, not inside functions): such a cycle breaks depending on which module is
  imported first;
* no import cycle either when the lazy (function-level) imports are added (TYPE_CHECKING
  imports excluded: they never run): a lazy import that closes a circle is still a circle
  between the two modules, only hidden until the function runs.

``KNOWN_CLIMBS`` and ``KNOWN_LAZY_CYCLES`` are empty: every violation fails. They stay as the
place to name, with its fix, an exception someone must accept for a while (the tests also fail
on a listed one that has been fixed, so the list cannot go stale).
"""

from __future__ import annotations

import ast
from pathlib import Path

SRC = Path(__file__).resolve().parents[1] / "src" / "foreco"

#: rank of each package (same rank: neither may import the other)
RANKS = {
    "robot": 1,
    "channel": 2,
    "forecast": 2,
    "data": 3,
    "recovery": 4,
    "experiments": 5,
    "runtime": 6,
    "top": 7,  # foreco/__init__.py and foreco/cli.py
}
LOWEST = 0  # errors, fileio, config, jit, progress, ... (single-file modules)

#: (importer, imported) -> what resolves it; still open (none: keep it empty)
KNOWN_CLIMBS: dict[tuple[str, str], str] = {}
#: modules of a cycle that closes only through a lazy import -> what resolves it; still open
#: (none: keep it empty)
KNOWN_LAZY_CYCLES: dict[frozenset, str] = {}


def _module_name(path: Path) -> str:
    rel = path.relative_to(SRC.parent).with_suffix("")
    parts = list(rel.parts)
    if parts[-1] == "__init__":
        parts = parts[:-1]
    return ".".join(parts)


def _modules() -> dict[str, Path]:
    return {_module_name(p): p for p in sorted(SRC.rglob("*.py"))}


def _is_package(name: str, modules: dict[str, Path]) -> bool:
    return modules[name].name == "__init__.py"


def _is_type_checking(test: ast.expr) -> bool:
    return (isinstance(test, ast.Name) and test.id == "TYPE_CHECKING") or (
        isinstance(test, ast.Attribute) and test.attr == "TYPE_CHECKING")


LOAD, LAZY, TYPING = "load", "lazy", "typing"


def _imports(name: str, path: Path, modules: dict[str, Path]) -> list[tuple[str, str, int]]:
    """``(target module, kind, line)`` for every foreco import in the file; kind is LOAD (runs
    when the module is loaded), LAZY (inside a function) or TYPING (``if TYPE_CHECKING:``)."""
    tree = ast.parse(path.read_text(encoding="utf-8"), filename=str(path))
    package = name if _is_package(name, modules) else name.rpartition(".")[0]
    found: list[tuple[str, str, int]] = []

    def resolve(node: ast.ImportFrom) -> str | None:
        if node.level == 0:
            return node.module
        base = package.split(".")
        if node.level > 1:
            base = base[: len(base) - (node.level - 1)]
        return ".".join(base + ([node.module] if node.module else []))

    def visit(node: ast.AST, kind: str) -> None:
        if isinstance(node, ast.Import):
            for alias in node.names:
                if alias.name == "foreco" or alias.name.startswith("foreco."):
                    found.append((alias.name, kind, node.lineno))
            return
        if isinstance(node, ast.ImportFrom):
            base = resolve(node)
            if base is None or not (base == "foreco" or base.startswith("foreco.")):
                return
            for alias in node.names:
                sub = f"{base}.{alias.name}"
                found.append((sub if sub in modules else base, kind, node.lineno))
            return
        if isinstance(node, ast.If) and _is_type_checking(node.test):
            for child in node.body:
                visit(child, TYPING)
            for child in node.orelse:
                visit(child, kind)
            return
        # a class body runs at load time; a function body only when called
        inner = LAZY if kind == LOAD and isinstance(
            node, (ast.FunctionDef, ast.AsyncFunctionDef, ast.Lambda)) else kind
        for child in ast.iter_child_nodes(node):
            visit(child, inner)

    for stmt in tree.body:
        visit(stmt, LOAD)
    return found


def _layer(module: str) -> tuple[str, int]:
    parts = module.split(".")
    if len(parts) == 1 or parts[1] == "cli":  # the package's own __init__, and the CLI
        return "top", RANKS["top"]
    head = parts[1]
    if head in RANKS:
        return head, RANKS[head]
    return head, LOWEST


def _graph() -> tuple[dict[str, Path], list[tuple[str, str, str, int]]]:
    """The modules under src/foreco and every ``(importer, imported, kind, line)``."""
    modules = _modules()
    edges = []
    for name, path in modules.items():
        for target, kind, line in _imports(name, path, modules):
            edges.append((name, target, kind, line))
    return modules, edges


def _cycles(graph: dict[str, set[str]]) -> list[list[str]]:
    """Strongly connected components of more than one module (Tarjan, iterative), sorted."""
    index: dict[str, int] = {}
    low: dict[str, int] = {}
    on_stack: set[str] = set()
    stack: list[str] = []
    result: list[list[str]] = []
    for root in sorted(graph):
        if root in index:
            continue
        work = [(root, iter(sorted(graph[root])))]
        index[root] = low[root] = len(index)
        stack.append(root)
        on_stack.add(root)
        while work:
            v, children = work[-1]
            w = next(children, None)
            if w is not None:
                if w not in index:
                    index[w] = low[w] = len(index)
                    stack.append(w)
                    on_stack.add(w)
                    work.append((w, iter(sorted(graph[w]))))
                elif w in on_stack:
                    low[v] = min(low[v], index[w])
                continue
            work.pop()
            if work:
                low[work[-1][0]] = min(low[work[-1][0]], low[v])
            if low[v] == index[v]:
                comp = []
                while True:
                    w = stack.pop()
                    on_stack.discard(w)
                    comp.append(w)
                    if w == v:
                        break
                if len(comp) > 1:
                    result.append(sorted(comp))
    return result


def _cycle_report(kinds: tuple[str, ...]) -> dict[frozenset, str]:
    """Each import cycle over the edges of ``kinds``: its modules -> the edges inside it."""
    modules, edges = _graph()
    graph: dict[str, set[str]] = {name: set() for name in modules}
    where: dict[tuple[str, str], str] = {}
    for src, target, kind, line in edges:
        if kind in kinds and target in modules and target != src:
            graph[src].add(target)
            where.setdefault((src, target), f"{src}:{line} -> {target}"
                             + ("" if kind == LOAD else f" ({kind})"))
    out = {}
    for comp in _cycles(graph):
        members = set(comp)
        inner = sorted(where[(a, b)] for a in comp for b in graph[a] if b in members)
        out[frozenset(comp)] = "cycle among " + ", ".join(comp) + ":\n    " + "\n    ".join(inner)
    return out


def test_the_import_scan_sees_the_package():
    modules, edges = _graph()
    assert {"foreco.cli", "foreco.channel.ieee80211", "foreco.runtime.transport"} <= set(modules)
    kinds = {kind for *_, kind, _ in edges}
    assert {LOAD, LAZY} <= kinds <= {LOAD, LAZY, TYPING}
    # a lazy import and a relative one are both seen (the factory of the optional transports)
    assert ("foreco.runtime.transport", "foreco.runtime.ros1") in {(a, b) for a, b, *_ in edges}


def test_the_import_scan_tells_the_kinds_apart(tmp_path):
    """Each kind on a made-up module (the package itself may have no TYPE_CHECKING import)."""
    source = tmp_path / "probe.py"
    source.write_text(
        "import typing\n"
        "from foreco.errors import DataError\n"
        "from . import base\n"
        "if typing.TYPE_CHECKING:\n"
        "    from foreco.robot import servo\n"
        "else:\n"
        "    import foreco.fileio\n"
        "class Probe:\n"
        "    from foreco.data import trajectory\n"
        "    def method(self):\n"
        "        from foreco.recovery.core import RecoveryStream\n", encoding="utf-8")
    modules = {**_modules(), "foreco.forecast.probe": source}
    found = {(target, kind) for target, kind, _ in _imports("foreco.forecast.probe", source,
                                                             modules)}
    assert found == {("foreco.errors", LOAD), ("foreco.forecast.base", LOAD),
                     ("foreco.robot.servo", TYPING), ("foreco.fileio", LOAD),
                     ("foreco.data.trajectory", LOAD), ("foreco.recovery.core", LAZY)}


def test_no_module_imports_from_a_layer_above_its_own():
    modules, edges = _graph()
    bad, seen = [], set()
    for src, target, kind, line in edges:
        src_pkg, src_rank = _layer(src)
        dst_pkg, dst_rank = _layer(target)
        if src_pkg == dst_pkg:
            continue
        if dst_rank > src_rank or (dst_rank == src_rank and dst_rank != LOWEST):
            if (src, target) in KNOWN_CLIMBS:
                seen.add((src, target))
                continue
            where = "" if kind == LOAD else f" ({kind})"
            bad.append(f"{src}:{line} -> {target}{where}  [{src_pkg} may not import {dst_pkg}]")
    assert not bad, "imports that climb a layer (DESIGN.md 'Layers'):\n  " + "\n  ".join(bad)
    fixed = sorted(set(KNOWN_CLIMBS) - seen)
    assert not fixed, f"fixed, delete from KNOWN_CLIMBS: {fixed}"


def test_no_import_cycles_at_load_time():
    cycles = _cycle_report((LOAD,))
    assert not cycles, "module-level import cycles:\n  " + "\n  ".join(cycles.values())


def test_no_import_cycles_counting_lazy_imports():
    cycles = _cycle_report((LOAD, LAZY))
    new = [text for comp, text in cycles.items() if comp not in KNOWN_LAZY_CYCLES]
    assert not new, ("import cycles closed by a function-level import (move the shared piece "
                     "into a module both import):\n  " + "\n  ".join(new))
    fixed = [sorted(comp) for comp in KNOWN_LAZY_CYCLES if comp not in cycles]
    assert not fixed, f"fixed, delete from KNOWN_LAZY_CYCLES: {fixed}"
