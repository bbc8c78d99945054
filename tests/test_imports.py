"""The library's import graph has no circles: every ``import``/``from … import`` of an sdfrecon
module, read from the sources with ``ast`` (relative imports resolved against the importing
module's package), neither among the imports at module level (those run when a module is first
imported) nor counting the lazy ones inside functions too (a lazy import still ties the two
modules together). Data flows one way (config → dataset → model → renderer → losses → run record
→ service), and so should imports: the record layer imports no other layer at module level."""
from __future__ import annotations

import ast
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]


def _modules(root: Path, package: str) -> dict[str, Path]:
    mods = {}
    for p in (root / package).rglob("*.py"):
        name = ".".join(p.relative_to(root).with_suffix("").parts)
        mods[name.removesuffix(".__init__")] = p
    return mods


def _absolute(node: ast.ImportFrom, module: str, is_package: bool) -> str | None:
    """The module ``from … import`` names, relative levels resolved (``from .x import y`` in
    ``a.b.c`` → ``a.b.x``; in the package ``a.b`` itself → ``a.b.x``)."""
    if not node.level:
        return node.module
    base = module.split(".") if is_package else module.split(".")[:-1]
    if node.level > 1:
        base = base[: len(base) - (node.level - 1)]
    return ".".join(base + ([node.module] if node.module else [])) or None


def _top_level(tree: ast.Module) -> list[ast.stmt]:
    """The statements that run when the module is imported: its body, with the branches of
    ``if``/``try``/``with`` blocks, but not the bodies of functions or classes' methods."""
    out, todo = [], list(tree.body)
    while todo:
        st = todo.pop(0)
        out.append(st)
        if isinstance(st, (ast.If, ast.Try, ast.With, ast.ClassDef)):
            for field in ("body", "orelse", "finalbody", "handlers"):
                todo.extend(getattr(st, field, []) or [])
        elif isinstance(st, ast.ExceptHandler):
            todo.extend(st.body)
    return out


def import_graph(package: str = "sdfrecon", lazy: bool = True, root: Path = ROOT) -> dict[str, set[str]]:
    """Module → the package's modules it imports (``from a.b import c`` counts ``a.b.c`` where that
    is a module, else ``a.b``); ``lazy``: the imports inside functions too, else module level only."""
    mods = _modules(root, package)
    graph: dict[str, set[str]] = {m: set() for m in mods}
    for m, p in mods.items():
        tree = ast.parse(p.read_text(encoding="utf-8"))
        nodes = ast.walk(tree) if lazy else _top_level(tree)
        for node in nodes:
            if isinstance(node, ast.ImportFrom):
                target = _absolute(node, m, p.name == "__init__.py")
                if not target or target.split(".")[0] != package:
                    continue
                subs = {f"{target}.{a.name}" for a in node.names} & set(mods)
                graph[m] |= subs or ({target} & set(mods))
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


def test_relative_and_lazy_imports_are_resolved(tmp_path):
    pkg = tmp_path / "pk"
    (pkg / "sub").mkdir(parents=True)
    (pkg / "__init__.py").write_text("from .a import x\n")
    (pkg / "a.py").write_text("from pk.sub import b\nx = 1\n")
    (pkg / "sub" / "__init__.py").write_text("")
    (pkg / "sub" / "b.py").write_text("from .. import a\n\ndef f():\n    from ..sub.c import y\n")
    (pkg / "sub" / "c.py").write_text("y = 2\n")
    top = import_graph("pk", lazy=False, root=tmp_path)
    assert top == {"pk": {"pk.a"}, "pk.a": {"pk.sub.b"}, "pk.sub": set(), "pk.sub.b": {"pk.a"},
                   "pk.sub.c": set()}
    assert import_graph("pk", root=tmp_path)["pk.sub.b"] == {"pk.a", "pk.sub.c"}
    assert cycles(top) == [["pk.a", "pk.sub.b"]]


def test_no_import_circle_at_module_level():
    graph = import_graph(lazy=False)
    assert "sdfrecon.records.runs" in graph["sdfrecon.records.scan"]  # the graph is read
    assert cycles(graph) == []


def test_no_import_circle_counting_lazy_imports():
    graph = import_graph()
    assert "sdfrecon.render.viz" in graph["sdfrecon.tasks.fit_run"]  # a lazy import is seen
    assert cycles(graph) == []


def test_the_record_layer_imports_no_other_layer_at_module_level():
    graph = import_graph(lazy=False)
    out = {m: sorted(d for d in deps if not d.startswith("sdfrecon.records"))
           for m, deps in graph.items() if m.startswith("sdfrecon.records")}
    assert {m: d for m, d in out.items() if d} == {}
