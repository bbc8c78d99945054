"""The library's import graph has no circles: every ``import``/``from … import`` of an sdfrecon
module, at the top of a file or inside a function (a lazy import still ties the two modules
together), read from the sources with ``ast``. Data flows one way (config → dataset → model →
renderer → losses → run record → service), and so should imports."""
from __future__ import annotations

import ast
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]


def import_graph(package: str = "sdfrecon") -> dict[str, set[str]]:
    """Module → the package's modules it imports (``from a.b import c`` counts ``a.b.c`` where that
    is a module, else ``a.b``)."""
    mods = {}
    for p in (ROOT / package).rglob("*.py"):
        name = ".".join(p.relative_to(ROOT).with_suffix("").parts)
        mods[name.removesuffix(".__init__")] = p
    graph: dict[str, set[str]] = {m: set() for m in mods}
    for m, p in mods.items():
        for node in ast.walk(ast.parse(p.read_text(encoding="utf-8"))):
            if isinstance(node, ast.ImportFrom) and node.module and node.module.split(".")[0] == package:
                subs = {f"{node.module}.{a.name}" for a in node.names} & set(mods)
                graph[m] |= subs or ({node.module} & set(mods))
            elif isinstance(node, ast.Import):
                graph[m] |= {a.name for a in node.names} & set(mods)
        graph[m].discard(m)
    return graph


def cycles(graph: dict[str, set[str]]) -> list[list[str]]:
    """The strongly connected components of more than one module (Tarjan)."""
    index: dict[str, int] = {}
    low: dict[str, int] = {}
    stack: list[str] = []
    on: set[str] = set()
    out: list[list[str]] = []

    def visit(v: str) -> None:
        index[v] = low[v] = len(index)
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
            if len(comp) > 1:
                out.append(sorted(comp))

    for v in sorted(graph):
        if v not in index:
            visit(v)
    return out


def test_the_finder_sees_a_circle():
    assert cycles({"a": {"b"}, "b": {"c"}, "c": {"a"}, "d": {"a"}}) == [["a", "b", "c"]]
    assert cycles({"a": {"b"}, "b": set()}) == []


def test_no_import_circle_in_the_library():
    graph = import_graph()
    assert "sdfrecon.report" in graph and "sdfrecon.runs" in graph["sdfrecon.report"]  # the graph is read
    assert cycles(graph) == []
