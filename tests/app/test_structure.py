"""app/ stays findable: no module over 600 lines, and no import cycle between app's modules.

Imports are read with `ast` (every ``import`` / ``from ... import`` anywhere in a module,
including function bodies and ``if TYPE_CHECKING:`` blocks), so a cycle that only a type
checker or a lazy import sees is still a cycle.
"""

from __future__ import annotations

import ast
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[2]
APP = ROOT / "app"
MAX_LINES = 600


def module_name(path: Path, root: Path = ROOT) -> str:
    """``app/viz/draw.py`` -> ``app.viz.draw``; a package's ``__init__.py`` -> the package."""
    parts = list(path.relative_to(root).with_suffix("").parts)
    if parts[-1] == "__init__":
        parts.pop()
    return ".".join(parts)


def app_modules(root: Path = APP) -> dict[str, Path]:
    """Module name -> file of every module of the package at ``root``."""
    return {module_name(p): p for p in sorted(root.rglob("*.py"))}


def imports_of(name: str, path: Path, known: set[str]) -> set[str]:
    """The modules of ``known`` that module ``name`` (file ``path``) imports."""
    is_pkg = path.name == "__init__.py"
    package = name if is_pkg else name.rpartition(".")[0]
    out: set[str] = set()
    for node in ast.walk(ast.parse(path.read_text(encoding="utf-8"), str(path))):
        if isinstance(node, ast.Import):
            targets = [a.name for a in node.names]
        elif isinstance(node, ast.ImportFrom):
            if node.level:
                base_parts = package.split(".")
                base_parts = base_parts[: len(base_parts) - (node.level - 1)]
                base = ".".join(base_parts + ([node.module] if node.module else []))
            else:
                base = node.module or ""
            # `from app.viz import draw` imports the module app.viz.draw (a name that is not a
            # submodule comes from ``base`` itself)
            subs = [f"{base}.{a.name}" for a in node.names]
            targets = [t for t in subs if t in known]
            if len(targets) < len(subs):
                targets.append(base)
        else:
            continue
        for t in targets:
            if t in known and t != name:
                out.add(t)
    return out


def import_graph(root: Path = APP) -> dict[str, set[str]]:
    mods = app_modules(root)
    known = set(mods)
    return {m: imports_of(m, p, known) for m, p in mods.items()}


def find_cycle(graph: dict[str, set[str]]) -> list[str] | None:
    """One import cycle as [a, b, ..., a], or None."""
    state: dict[str, int] = {}  # 1 = on the current path, 2 = done
    stack: list[str] = []

    def visit(m: str) -> list[str] | None:
        state[m] = 1
        stack.append(m)
        for n in sorted(graph.get(m, ())):
            if state.get(n) == 1:
                return stack[stack.index(n):] + [n]
            if n not in state:
                found = visit(n)
                if found:
                    return found
        stack.pop()
        state[m] = 2
        return None

    for m in sorted(graph):
        if m not in state:
            found = visit(m)
            if found:
                return found
    return None


def test_no_app_module_over_600_lines() -> None:
    long = {
        str(p.relative_to(ROOT)): n
        for p in app_modules().values()
        if (n := len(p.read_text(encoding="utf-8").splitlines())) > MAX_LINES
    }
    assert not long, f"modules over {MAX_LINES} lines (split them by role): {long}"


def test_app_import_graph_has_no_cycle() -> None:
    graph = import_graph()
    assert "app.services" in graph and "app.viz.viewer" in graph  # the scan sees the packages
    assert "app.services.labels" in graph["app.services"]
    cycle = find_cycle(graph)
    assert cycle is None, "import cycle in app/: " + " -> ".join(cycle or [])


def test_the_cycle_check_finds_a_cycle(tmp_path: Path) -> None:
    """The checker itself: a two-module cycle hidden in a TYPE_CHECKING block and a relative
    import are found; the same package without the back edge passes."""
    pkg = tmp_path / "app"
    (pkg / "viz").mkdir(parents=True)
    (pkg / "__init__.py").write_text("")
    (pkg / "viz" / "__init__.py").write_text("")
    (pkg / "viz" / "viewer.py").write_text("from . import replay\n")
    (pkg / "viz" / "replay.py").write_text(
        "from typing import TYPE_CHECKING\nif TYPE_CHECKING:\n    from app.viz.viewer import V\n"
    )
    mods = {module_name(p, tmp_path): p for p in sorted(pkg.rglob("*.py"))}
    graph = {m: imports_of(m, p, set(mods)) for m, p in mods.items()}
    assert graph["app.viz.viewer"] == {"app.viz.replay"}
    assert find_cycle(graph) == ["app.viz.replay", "app.viz.viewer", "app.viz.replay"]
    (pkg / "viz" / "replay.py").write_text("import numpy\n")
    graph = {m: imports_of(m, p, set(mods)) for m, p in mods.items()}
    assert find_cycle(graph) is None


@pytest.mark.parametrize(
    ("question", "module", "needle"),
    [
        ("stores a label", "app/services/labels.py", "def set_labels"),
        ("reads an uploaded zip", "app/services/uploads.py", "def _read_zip"),
        ("queues a batch run", "app/services/runs.py", "def create_run"),
        ("saves a preset", "app/services/presets.py", "def put_preset"),
        ("builds the dashboard's tabs", "app/viz/viewer/tabs.py", "def _build_gui"),
    ],
)
def test_a_newcomer_finds_the_code_by_file_name(question: str, module: str, needle: str) -> None:
    assert needle in (ROOT / module).read_text(encoding="utf-8"), f"the code that {question}"
