"""The package's shape, so later work cannot undo it (``docs/architecture.md``).

Every import in the package is read from the source (function-level imports
included) and checked against the layers: a subpackage imports only the ones
below it, nothing cycles, ipywidgets lives only in ``ui/``, no module imports
another module's private name, and hand-written modules stay small.
"""
from __future__ import annotations

import ast
import re
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
PACKAGE = ROOT / "umirobot_edu"
NAME = "umirobot_edu"

#: subpackage -> the other subpackages (or single modules) it may import
ALLOWED: dict[str, set[str]] = {
    "maths": set(),
    "control": {"maths"},
    "arms": {"maths"},
    "teleop": {"maths", "control", "arms", "course.safe_files"},
    "viz": {"maths", "course.safe_files"},
    "ui": {"maths", "control", "arms", "teleop", "viz", "course"},
    "course": set(),
}
#: third-party packages only one layer may import
ONLY_IN = {"ipywidgets": "ui", "anywidget": "ui"}
#: generated modules are exempt from the size ceiling (a test checks they are up to date)
GENERATED = {"umirobot_edu.maths._generated"}
MAX_LINES = 450


def module_name(path: Path) -> str:
    parts = list(path.relative_to(ROOT).with_suffix("").parts)
    if parts[-1] == "__init__":
        parts.pop()
    return ".".join(parts)


MODULES = {module_name(p): p for p in sorted(PACKAGE.rglob("*.py"))}


def is_package(module: str) -> bool:
    return MODULES[module].name == "__init__.py"


def imports_of(module: str) -> list[tuple[int, str, list[str]]]:
    """``(line, imported module, names)`` of every import statement anywhere in a module."""
    tree = ast.parse(MODULES[module].read_text(), filename=str(MODULES[module]))
    base = module if is_package(module) else module.rpartition(".")[0]
    found = []
    for node in ast.walk(tree):
        if isinstance(node, ast.Import):
            found += [(node.lineno, alias.name, []) for alias in node.names]
        elif isinstance(node, ast.ImportFrom):
            if node.level:
                anchor = base.split(".")
                anchor = anchor[: len(anchor) - (node.level - 1)]
                target = ".".join(anchor + ([node.module] if node.module else []))
            else:
                target = node.module or ""
            found.append((node.lineno, target, [alias.name for alias in node.names]))
    return found


def edges_of(module: str) -> list[tuple[int, str, str | None]]:
    """Edges to package modules: ``(line, target module, imported name or None)``."""
    edges = []
    for line, target, names in imports_of(module):
        if not (target == NAME or target.startswith(NAME + ".")):
            continue
        if not names:
            edges.append((line, target, None))
        for name in names:
            sub = f"{target}.{name}"
            # `from pkg import submodule` imports the submodule; otherwise a name of pkg
            edges.append((line, sub, None) if sub in MODULES else (line, target, name))
    return edges


def layer(module: str) -> str | None:
    parts = module.split(".")
    return parts[1] if len(parts) > 1 and parts[1] in ALLOWED else None


def allows(source_layer: str, target: str) -> bool:
    rest = target.split(".", 1)[1] if "." in target else ""
    target_layer = rest.split(".")[0]
    if target_layer == source_layer:
        return True
    return any(rest == a or rest.startswith(a + ".") or target_layer == a for a in ALLOWED[source_layer]
               if "." not in a) or any(rest == a for a in ALLOWED[source_layer] if "." in a)


def test_every_subpackage_is_a_layer():
    subpackages = {p.parent.name for p in PACKAGE.glob("*/__init__.py")}
    assert subpackages == set(ALLOWED), "a new subpackage needs its place in ALLOWED and docs/architecture.md"
    top_level = {p.name for p in PACKAGE.glob("*.py")}
    assert top_level <= {"__init__.py", "__main__.py", "cli.py"}, f"flat modules crept back: {top_level}"


@pytest.mark.parametrize("module", [m for m in MODULES if layer(m)])
def test_imports_go_only_downward(module):
    src = layer(module)
    bad = [f"line {line}: {target}" for line, target, _ in edges_of(module)
           if target != NAME and layer(target) and not allows(src, target)]
    top = [f"line {line}: {NAME}" for line, target, _ in edges_of(module) if target == NAME]
    assert not bad, f"{module} ({src}) may import only {sorted(ALLOWED[src]) or 'nothing'} of the package: {bad}"
    assert not top, f"{module} imports the top-level package (it imports every layer): {top}"


def test_no_import_cycle():
    graph = {m: {t for _, t, _ in edges_of(m) if t in MODULES and t != m} for m in MODULES}
    index, low, stack, on_stack, cycles, counter = {}, {}, [], set(), [], [0]

    def strongconnect(v):  # Tarjan
        index[v] = low[v] = counter[0]
        counter[0] += 1
        stack.append(v)
        on_stack.add(v)
        for w in graph[v]:
            if w not in index:
                strongconnect(w)
                low[v] = min(low[v], low[w])
            elif w in on_stack:
                low[v] = min(low[v], index[w])
        if low[v] == index[v]:
            component = []
            while True:
                w = stack.pop()
                on_stack.discard(w)
                component.append(w)
                if w == v:
                    break
            if len(component) > 1:
                cycles.append(sorted(component))

    for v in graph:
        if v not in index:
            strongconnect(v)
    assert not cycles, f"import cycles (function-level imports count): {cycles}"


@pytest.mark.parametrize("library,home", sorted(ONLY_IN.items()))
def test_widget_libraries_only_in_ui(library, home):
    users = [f"{m}:{line}" for m in MODULES for line, target, _ in imports_of(m)
             if (target == library or target.startswith(library + ".")) and layer(m) != home]
    assert not users, f"{library} is imported outside {home}/: {users}"


def test_no_private_name_imported_across_modules():
    bad = []
    for m in MODULES:
        for line, target, name in edges_of(m):
            if name and name.startswith("_") and not name.startswith("__"):
                bad.append(f"{m}:{line} imports {target}.{name}")
            private_module = target.rpartition(".")[2].startswith("_") and target in MODULES
            same_package = target.rpartition(".")[0] == (m if is_package(m) else m.rpartition(".")[0])
            if private_module and not same_package:
                bad.append(f"{m}:{line} imports the private module {target}")
    assert not bad, "private names are a module's own; make them public or move the code: " + "; ".join(bad)


def test_modules_stay_small():
    big = {m: n for m, p in MODULES.items() if m not in GENERATED
           and (n := len(p.read_text().splitlines())) > MAX_LINES}
    assert not big, f"modules over {MAX_LINES} lines (split them by responsibility): {big}"


def test_architecture_doc_matches_the_tree():
    doc = (ROOT / "docs" / "architecture.md").read_text()
    readme = (ROOT / "README.md").read_text()
    for sub in ALLOWED:
        assert re.search(rf"^#+ .*`{sub}/`", doc, re.M), f"docs/architecture.md has no section for {sub}/"
        assert f"`{sub}/`" in readme, f"the README's module table does not list {sub}/"
    layers = "|".join(ALLOWED)
    named = set(re.findall(rf"`((?:{layers})/(?:[a-z_]+/)*[a-z_0-9]+\.py)`", doc))
    for path in named:
        assert (PACKAGE / path).exists(), f"docs/architecture.md names umirobot_edu/{path}, which does not exist"
    missing = [m for m, p in MODULES.items() if layer(m) and p.name != "__init__.py"
               and str(p.relative_to(PACKAGE)) not in named]
    assert not missing, f"docs/architecture.md does not say what these modules own: {missing}"


def test_nothing_cites_a_file_outside_the_repository():
    pattern = re.compile(r"shared/docs|umirobot-facts|the facts page", re.I)
    hits = []
    for folder in ("umirobot_edu", "tests", "benchmarks", "docs", "lectures", "assignments", "quizzes", "firmware"):
        for p in (ROOT / folder).rglob("*"):
            if p.is_file() and p.suffix in {".py", ".md", ".ipynb", ".cpp", ".h", ".c", ".ino", ".txt"}:
                if p == Path(__file__):
                    continue
                for n, text in enumerate(p.read_text(errors="replace").splitlines(), 1):
                    if pattern.search(text):
                        hits.append(f"{p.relative_to(ROOT)}:{n}")
    assert not hits, f"cite docs/robot-facts.md instead: {hits[:20]}"


def test_old_flat_paths_name_their_new_home():
    import importlib

    import umirobot_edu

    for old, new in umirobot_edu.MOVED.items():
        with pytest.raises(ImportError, match=re.escape(f"umirobot_edu.{new}")):
            importlib.import_module(f"umirobot_edu.{old}")
        assert f"{NAME}.{new}" in MODULES, f"MOVED names {new}, which does not exist"
