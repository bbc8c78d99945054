"""The package's layout (issue 35): no module at the top of ``sdfrecon/`` besides ``__init__.py``
and ``__main__.py`` (every other module sits in the subpackage of its layer), no module over 450
lines, and the architecture page (``docs/architecture.md``) and the README's layout section name
exactly the subpackages that exist — the page's table with each one's modules."""
from __future__ import annotations

import re
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
PKG = ROOT / "sdfrecon"
MAX_LINES = 450


def subpackages() -> set[str]:
    """The subpackages, as paths below ``sdfrecon/`` with a trailing slash (``records/report/``)."""
    return {p.parent.relative_to(PKG).as_posix() + "/" for p in PKG.rglob("__init__.py") if p.parent != PKG}


def modules_of(sub: str) -> set[str]:
    return {p.stem for p in (PKG / sub).glob("*.py") if p.stem not in ("__init__", "__main__")}


def test_no_top_level_module_but_init_and_main():
    assert sorted(p.name for p in PKG.glob("*.py")) == ["__init__.py", "__main__.py"]


def test_no_module_over_450_lines():
    long = {p.relative_to(ROOT).as_posix(): n for p in PKG.rglob("*.py")
            if (n := len(p.read_text(encoding="utf-8").splitlines())) > MAX_LINES}
    assert long == {}


def _architecture_table() -> dict[str, set[str]]:
    """``docs/architecture.md``'s table: subpackage → the modules its row names."""
    rows = {}
    for line in (ROOT / "docs" / "architecture.md").read_text(encoding="utf-8").splitlines():
        m = re.match(r"^\| `([a-z_/]+/)` \| (.+?) \| .+ \|$", line)
        if m:
            rows[m.group(1)] = set(re.findall(r"`([a-z_0-9]+)`", m.group(2)))
    return rows


def test_the_architecture_page_names_every_subpackage_and_its_modules():
    table = _architecture_table()
    assert set(table) == subpackages()
    for sub, named in table.items():
        assert named == modules_of(sub), sub


def _readme_layout() -> set[str]:
    """The subpackages the README's layout block names: its indented ``name/`` entries under
    ``sdfrecon/``."""
    text = (ROOT / "README.md").read_text(encoding="utf-8")
    block = text.split("## Layout", 1)[1].split("```", 2)[1]
    names, inside = set(), False
    for line in block.splitlines():
        if line.startswith("sdfrecon/"):
            inside = True
        elif line and not line.startswith(" "):
            inside = False
        elif inside and (m := re.match(r"^  ([a-z_]+(?:/[a-z_]+)*/)\s", line)):
            names.add(m.group(1))
    return names


def test_the_readme_layout_names_every_subpackage():
    assert _readme_layout() == subpackages()


def test_the_finders_see_the_layers():
    assert {"config/", "records/", "records/report/", "tasks/"} <= subpackages()
    assert "runs" in modules_of("records/") and "write" in modules_of("records/report/")


def test_ci_runs_every_marked_group_and_make_test_leaves_out_only_those():
    """`make test` leaves out the groups other targets run (Ray: make test-cluster; the benchmark
    scripts end to end: make test-bench), every test file under tests/benchmarks/ is marked so, and
    .ci/run runs all three targets: no test is run by none."""
    make = (ROOT / "Makefile").read_text()
    test_cmd = re.search(r"^test: setup\n\t(.+)$", make, re.M).group(1)
    assert '-m "not ray and not bench"' in test_cmd
    assert re.search(r"^test-bench: setup\n\t.+-m bench tests/benchmarks$", make, re.M)
    assert re.search(r"^test-cluster: setup\n\t.+-m ray ", make, re.M)
    ci = [line.split("#")[0].strip() for line in (ROOT / ".ci" / "run").read_text().splitlines()]
    assert {"make test", "make test-bench", "make test-cluster"} <= set(ci)
    for f in sorted((ROOT / "tests" / "benchmarks").glob("test_*.py")):
        assert re.search(r"^pytestmark = pytest\.mark\.bench$", f.read_text(), re.M), f.name
    assert not [f for f in (ROOT / "tests").rglob("test_*.py") if "mark.bench" in f.read_text()
                and f.parent.name != "benchmarks" and f.name != "test_layout.py"]
