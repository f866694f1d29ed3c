"""The layering contract of ``src/netbarrier``, checked on the source (an AST import scan).

Every ``import`` and ``from ... import`` statement of every module counts, at module level and
inside functions (a lazy import is still a dependency), except those under
``if TYPE_CHECKING:``.  ``from .pkg import name`` is an edge to ``pkg.name`` when that is a
module, else to ``pkg``.  Imports built at run time (``importlib.import_module``: the solver
registry, the lazy ``netbarrier.__init__``) are not edges.

Contracts (issue 12, item 9):

* the math modules (``poly``, ``sets``, ``noise``, ``systems``, ``network``, ``bounds``,
  ``convert``, ``composition``, ``events``, ``published``) import no solver backend
  (``netbarrier.solvers`` and its modules, ``clarabel``, ``scs``, ``mosek``, ``sdpap``) and
  nothing of ``netbarrier.sos``, directly or through the modules they import at import time;
* ``netbarrier.sos`` imports no solver adapter module (``netbarrier.solvers.<name>_backend``,
  the fake solver, or a solver package): it may use the solver-neutral contract
  (``netbarrier.conic.contract``) and the registry (``netbarrier.solvers``), which loads
  adapters by name at run time;
* only ``netbarrier.interfaces.cli`` (and modules inside a ``netbarrier.interfaces.cli`` package) imports the CLI
  helpers (``netbarrier.interfaces.cli.*``, ``netbarrier.cli_*``, ``netbarrier._cli*``);
* nothing imports ``netbarrier.interfaces.cli`` except ``netbarrier.__main__``;
* no import cycles among the modules (strongly connected components of the graph with every
  edge above), nor among the subpackages (``netbarrier.sos.*`` counted as ``netbarrier.sos``).
  The cycles that exist today are listed in :data:`KNOWN_CYCLES` and
  :data:`KNOWN_PACKAGE_CYCLES` with the issue item that removes them; the test fails on a new
  cycle *and* on a listed cycle that has gone (so that the lists only shrink).
"""

from __future__ import annotations

import ast
from functools import lru_cache
from pathlib import Path

SRC = Path(__file__).resolve().parent.parent / "src"
PACKAGE = "netbarrier"

MATH = ("poly", "sets", "noise", "systems", "network", "bounds", "convert", "composition", "events", "published")
SOLVER_PACKAGES = ("clarabel", "scs", "mosek", "sdpap", "sdpa")

# Cycles present when this test was written, each with the issue-12 item that removes it.  Entries
# are the sets of modules of one strongly connected component.
KNOWN_CYCLES: dict[frozenset, str] = {
    frozenset({"netbarrier.math.compose", "netbarrier.math.parametric", "netbarrier.math.polynomial"}):
        "item 7: Polynomial operators return NotImplemented (lazy imports polynomial <-> parametric, "
        "polynomial <-> compose)",
}
# The same at the level of the subpackages (``netbarrier.sos.*`` counts as ``netbarrier.sos``).
KNOWN_PACKAGE_CYCLES: dict[frozenset, str] = {
    frozenset({"netbarrier.solvers", "netbarrier.sos"}):
        "item 6: the conic contract moves out of sos/ (every adapter imports netbarrier.conic.problem, "
        "and netbarrier.sos imports the registry netbarrier.solvers)",
}


def _module_names() -> dict[str, Path]:
    out = {}
    for path in sorted((SRC / PACKAGE).rglob("*.py")):
        rel = path.relative_to(SRC).with_suffix("")
        parts = list(rel.parts)
        if parts[-1] == "__init__":
            parts = parts[:-1]
        out[".".join(parts)] = path
    return out


MODULES = _module_names()


def _is_package(name: str) -> bool:
    return MODULES[name].name == "__init__.py"


def _type_checking_nodes(tree) -> set[int]:
    skip = set()
    for node in ast.walk(tree):
        if isinstance(node, ast.If):
            test = ast.unparse(node.test)
            if test in ("TYPE_CHECKING", "typing.TYPE_CHECKING"):
                for sub in node.body:
                    skip.update(id(n) for n in ast.walk(sub))
    return skip


@lru_cache(maxsize=None)
def _imports(name: str) -> tuple[tuple[str, int, bool], ...]:
    """``(imported module, line, at module level)`` for every import statement of ``name``."""
    path = MODULES[name]
    tree = ast.parse(path.read_text(), str(path))
    skip = _type_checking_nodes(tree)
    top = {id(n) for n in tree.body}
    for node in tree.body:  # module level includes try/if blocks at the top
        if isinstance(node, (ast.Try, ast.If)):
            top.update(id(n) for n in ast.walk(node))
    base = name if _is_package(name) else name.rpartition(".")[0]
    out = []
    for node in ast.walk(tree):
        if id(node) in skip:
            continue
        if isinstance(node, ast.Import):
            for alias in node.names:
                out.append((alias.name, node.lineno, id(node) in top))
        elif isinstance(node, ast.ImportFrom):
            if node.level:
                parts = base.split(".")
                anchor = ".".join(parts[: len(parts) - (node.level - 1)])
                target = f"{anchor}.{node.module}" if node.module else anchor
            else:
                target = node.module
            for alias in node.names:
                sub = f"{target}.{alias.name}"
                out.append((sub if sub in MODULES else target, node.lineno, id(node) in top))
    return tuple(out)


@lru_cache(maxsize=None)
def _graph(module_level_only: bool = False) -> dict[str, set[str]]:
    graph: dict[str, set[str]] = {m: set() for m in MODULES}
    for m in MODULES:
        for target, _, top in _imports(m):
            if module_level_only and not top:
                continue
            if target in MODULES and target != m:
                graph[m].add(target)
    return graph


def _within(name: str, prefix: str) -> bool:
    return name == prefix or name.startswith(prefix + ".")


def _reachable(graph, start) -> dict[str, str]:
    """Modules reachable from ``start``, each with the module that first imports it."""
    seen, stack = {start: ""}, [start]
    while stack:
        m = stack.pop()
        for t in sorted(graph[m]):
            if t not in seen:
                seen[t] = m
                stack.append(t)
    return seen


def _path(parents, target) -> str:
    chain = [target]
    while parents[chain[-1]]:
        chain.append(parents[chain[-1]])
    return " -> ".join(reversed(chain))


def _sccs(graph) -> list[list[str]]:
    index, low, on, stack, out, counter = {}, {}, set(), [], [], [0]

    def visit(v):
        index[v] = low[v] = counter[0]
        counter[0] += 1
        stack.append(v)
        on.add(v)
        for w in sorted(graph[v]):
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
            out.append(sorted(comp))

    for v in sorted(graph):
        if v not in index:
            visit(v)
    return [c for c in out if len(c) > 1]


def _a_cycle(graph, comp) -> list[str]:
    """One cycle through the first module of the component, for the message."""
    members, start = set(comp), comp[0]
    parents, stack = {start: None}, [start]
    while stack:
        m = stack.pop()
        for t in sorted(graph[m]):
            if t == start:
                chain = [m]
                while parents[chain[-1]] is not None:
                    chain.append(parents[chain[-1]])
                return list(reversed(chain)) + [start]
            if t in members and t not in parents:
                parents[t] = m
                stack.append(t)
    return comp


def _violations(sources, forbidden, graph) -> list[str]:
    out = []
    for m in sorted(MODULES):
        if not any(_within(m, f"{PACKAGE}.{s}") for s in sources):
            continue
        for target, line, _ in _imports(m):
            if forbidden(target):
                out.append(f"{m} (line {line}) imports {target}")
        reach, direct = _reachable(graph, m), {x for x, _, _ in _imports(m)}
        for t in sorted(reach):
            if t != m and forbidden(t) and t not in direct:
                out.append(f"{m} imports {t} at import time through {_path(reach, t)}")
    return out


def _solver_backend(target: str) -> bool:
    return _within(target, f"{PACKAGE}.solvers") or target.split(".")[0] in SOLVER_PACKAGES


def test_the_math_modules_import_no_solver_and_no_sos():
    graph = _graph(module_level_only=True)

    def forbidden(t):
        return _solver_backend(t) or _within(t, f"{PACKAGE}.sos")

    problems = _violations(MATH, forbidden, graph)
    assert not problems, "\n".join(problems)


def test_sos_imports_no_solver_adapter():
    allowed = {f"{PACKAGE}.solvers", f"{PACKAGE}.solvers.base"}

    def forbidden(t):
        return (_within(t, f"{PACKAGE}.solvers") and t not in allowed) or t.split(".")[0] in SOLVER_PACKAGES

    problems = []
    for m in sorted(MODULES):
        if _within(m, f"{PACKAGE}.sos"):
            problems += [f"{m} (line {line}) imports {t}" for t, line, _ in _imports(m) if forbidden(t)]
    assert not problems, "\n".join(problems)


def _cli_helper(t: str) -> bool:
    leaf = t[len(PACKAGE) + 1:] if t.startswith(PACKAGE + ".") else ""
    return t.startswith(f"{PACKAGE}.cli.") or leaf.startswith(("cli_", "_cli"))


def test_only_the_cli_imports_the_cli_helpers_and_nothing_imports_the_cli():
    problems = []
    for m in sorted(MODULES):
        in_cli = _within(m, f"{PACKAGE}.cli")
        for t, line, _ in _imports(m):
            if _cli_helper(t) and not in_cli and not _cli_helper(m):
                problems.append(f"{m} (line {line}) imports the CLI helper {t}")
            if t == f"{PACKAGE}.cli" and m not in (f"{PACKAGE}.__main__",) and not _within(m, f"{PACKAGE}.cli"):
                problems.append(f"{m} (line {line}) imports {PACKAGE}.cli")
    assert not problems, "\n".join(problems)


def _package_of(name: str) -> str:
    parts = name.split(".")
    return ".".join(parts[:2]) if len(parts) > 2 else name


def _package_graph(graph) -> dict[str, set[str]]:
    out: dict[str, set[str]] = {}
    for m, targets in graph.items():
        out.setdefault(_package_of(m), set()).update(_package_of(t) for t in targets if _package_of(t) != _package_of(m))
    return out


def _cycle_report(graph, known, label) -> list[str]:
    found = {frozenset(c): c for c in _sccs(graph)}
    new = [f"{label} cycle {' -> '.join(_a_cycle(graph, c))} (component: {', '.join(c)})"
           for key, c in found.items() if key not in known]
    gone = [f"known {label} cycle {sorted(key)} is gone: remove it from the list" for key in known if key not in found]
    return new + gone


def test_no_import_cycles():
    problems = _cycle_report(_graph(), KNOWN_CYCLES, "module")
    assert not problems, "\n".join(problems)


def test_no_import_cycles_between_subpackages():
    problems = _cycle_report(_package_graph(_graph()), KNOWN_PACKAGE_CYCLES, "package")
    assert not problems, "\n".join(problems)


def test_every_import_of_the_package_resolves_to_one_of_its_modules():
    problems = [f"{name} (line {line}) imports {target}, which is not a module of the package"
                for name in sorted(MODULES) for target, line, _ in _imports(name)
                if _within(target, PACKAGE) and target not in MODULES]
    assert len(MODULES) > 40 and not problems, "\n".join(problems)


def test_the_scan_sees_lazy_third_party_imports_and_finds_cycles():
    assert "clarabel" in {t for t, _, top in _imports(f"{PACKAGE}.solvers.clarabel_backend") if not top}
    graph = {"a": {"b"}, "b": {"c"}, "c": {"a"}, "d": {"a"}}
    assert _sccs(graph) == [["a", "b", "c"]]
    assert _a_cycle(graph, ["a", "b", "c"]) == ["a", "b", "c", "a"]
