"""docs/architecture.md's import table is the package graph: every import in the code is allowed there.

The table (between the ``<!-- imports -->`` markers) has one row per package: the project packages it
may import, each either a whole package (``nao``) or named modules (``agent_client.local_server``).
This test reads every ``import`` of every module (function-level ones included) with ``ast`` and fails
on an edge the table does not allow, and on an allowed edge that no module uses any more (a stale
doc). So the page and the code cannot drift apart.
"""

from __future__ import annotations

import ast
import re
from collections import defaultdict
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
DOC = ROOT / "docs" / "architecture.md"


def _allowed_table() -> dict[str, set[str]]:
    """``{package: {allowed import target, ...}}`` from the doc's marked table."""
    text = DOC.read_text()
    m = re.search(r"<!-- imports -->(.*?)<!-- /imports -->", text, re.S)
    assert m, "docs/architecture.md lost its <!-- imports --> table"
    table: dict[str, set[str]] = {}
    for line in m.group(1).splitlines():
        cells = [c.strip() for c in line.strip().strip("|").split("|")]
        if len(cells) < 2 or not cells[0].startswith("`"):
            continue
        package = cells[0].strip("`/")
        # A row may name its own modules to say what it holds; those are not edges.
        targets = {t for t in re.findall(r"`([a-z_.]+)`", cells[1]) if t.split(".")[0] != package}
        table[package] = targets
    return table


def _project_imports(packages: set[str]) -> dict[str, dict[str, set[str]]]:
    """``{package: {imported module: {file, ...}}}`` for imports of other project packages."""
    found: dict[str, dict[str, set[str]]] = defaultdict(lambda: defaultdict(set))
    for package in packages:
        for path in sorted((ROOT / package).rglob("*.py")):
            tree = ast.parse(path.read_text(), filename=str(path))
            for node in ast.walk(tree):
                if isinstance(node, ast.Import):
                    modules = [alias.name for alias in node.names]
                elif isinstance(node, ast.ImportFrom) and node.level == 0 and node.module:
                    # `from pkg import mod` names a module when pkg/mod.py exists.
                    modules = [node.module]
                    base = ROOT / Path(*node.module.split("."))
                    modules += [f"{node.module}.{a.name}" for a in node.names if (base / f"{a.name}.py").exists()]
                else:
                    continue
                for module in modules:
                    top = module.split(".")[0]
                    if top in packages and top != package:
                        found[package][module].add(str(path.relative_to(ROOT)))
    return found


def _allows(targets: set[str], module: str) -> bool:
    return any(module == t or module.startswith(t + ".") for t in targets)


def test_every_project_package_has_a_row() -> None:
    table = _allowed_table()
    on_disk = {p.parent.name for p in ROOT.glob("*/__init__.py")} - {"tests", "bench", "scripts"}
    assert on_disk <= set(table), f"packages without a row in docs/architecture.md: {sorted(on_disk - set(table))}"
    assert set(table) <= on_disk, f"rows for packages that do not exist: {sorted(set(table) - on_disk)}"


def test_imports_follow_the_documented_graph() -> None:
    table = _allowed_table()
    imports = _project_imports(set(table))
    wrong = [
        f"{package} imports {module} ({', '.join(sorted(files))})"
        for package, modules in imports.items()
        for module, files in modules.items()
        if not _allows(table[package], module)
    ]
    assert not wrong, "imports the architecture page does not allow:\n" + "\n".join(wrong)


def test_no_stale_edges_in_the_table() -> None:
    table = _allowed_table()
    imports = _project_imports(set(table))
    stale = [
        f"{package} -> {target}"
        for package, targets in table.items()
        for target in targets
        if not any(m == target or m.startswith(target + ".") for m in imports.get(package, {}))
    ]
    assert not stale, "edges in docs/architecture.md that no module uses:\n" + "\n".join(stale)


def test_algorithms_see_only_gymnasium() -> None:
    """The learners import nothing of the project outside ``algorithms`` (issue 17's bar)."""
    imports = _project_imports(set(_allowed_table()))
    assert not imports.get("algorithms"), dict(imports["algorithms"])
