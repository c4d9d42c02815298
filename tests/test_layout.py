"""The package's shape, so later work cannot undo it (``docs/architecture.md``).

Every import in the package is read from the source (function-level imports
included) and checked against the layers: a subpackage imports only the ones
below it, nothing cycles, the students' library never imports the instructor's
tools, ipywidgets lives only in ``ui/``, no module imports another module's
private name, and a module is as long as its concept needs (a warning above
:data:`WARN_LINES`, a failure above :data:`MAX_LINES`).
"""
from __future__ import annotations

import ast
import importlib
import re
import warnings
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
PACKAGE = ROOT / "umirobot_edu"
NAME = "umirobot_edu"

#: subpackage -> the other subpackages (or single modules) it may import
ALLOWED: dict[str, set[str]] = {
    "maths": set(),
    "control": {"maths"},
    "arms": {"maths", "course.course_files"},  # where the firmware's sources are (a clone or the wheel)
    "teleop": {"maths", "control", "arms", "course.safe_files"},
    "viz": {"maths", "course.safe_files"},
    "ui": {"maths", "control", "arms", "teleop", "viz", "course"},
    "course": set(),
    "instructor": {"course"},
}
#: the second product: only the CLI names it (by string, to add its commands where it is installed)
INSTRUCTOR = "instructor"
#: third-party packages only one layer may import
ONLY_IN = {"ipywidgets": "ui", "anywidget": "ui"}
#: generated modules are exempt from the size rule (a test checks they are up to date)
GENERATED = {"umirobot_edu.maths._generated"}
#: a module longer than this gets a warning (is it two concepts?); longer than MAX_LINES fails
WARN_LINES = 600
MAX_LINES = 900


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


def test_no_student_module_imports_the_instructors_tools():
    bad = [f"{m}:{line} imports {target}" for m in MODULES if layer(m) != INSTRUCTOR
           for line, target, _ in edges_of(m) if layer(target) == INSTRUCTOR]
    assert not bad, ("the students' library must work without umirobot_edu.instructor (the edition does not ship it); "
                     "move the code down into the students' side, or plug it in from above: " + "; ".join(bad))


def test_the_boundary_test_sees_a_function_level_import(tmp_path, monkeypatch):
    # the check above must not be blind to an import inside a function (how the launcher once reached grading)
    fake = tmp_path / "umirobot_edu" / "course" / "leaky.py"
    fake.parent.mkdir(parents=True)
    fake.write_text("def f():\n    from umirobot_edu.instructor.grading import commands\n")
    monkeypatch.setitem(MODULES, "umirobot_edu.course.leaky", fake)
    assert [t for _, t, _ in edges_of("umirobot_edu.course.leaky")] == ["umirobot_edu.instructor.grading.commands"]
    with pytest.raises(AssertionError, match="course.leaky:2 imports umirobot_edu.instructor"):
        test_no_student_module_imports_the_instructors_tools()


def test_modules_are_as_long_as_their_concept_needs():
    sizes = {m: len(p.read_text().splitlines()) for m, p in MODULES.items() if m not in GENERATED}
    for m, n in sorted(sizes.items()):
        if WARN_LINES < n <= MAX_LINES:
            warnings.warn(f"{m} has {n} lines (over {WARN_LINES}): is it one concept?", stacklevel=1)
    big = {m: n for m, n in sizes.items() if n > MAX_LINES}
    assert not big, f"modules over {MAX_LINES} lines (split them by concept): {big}"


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


def dotted_names(text: str) -> set[str]:
    """Every backticked ``layer.module[.name]`` (or ``umirobot_edu.``...) in a text."""
    layers = "|".join(ALLOWED)
    return set(re.findall(rf"`((?:{NAME}\.)?(?:{layers})(?:\.[A-Za-z_][A-Za-z_0-9]*)+)(?:\(\))?`", text))


def resolve(dotted: str) -> bool:
    """Whether ``layer.module.attribute...`` names a module of the package, or something in one."""
    parts = (dotted if dotted.startswith(NAME + ".") else f"{NAME}.{dotted}").split(".")
    for cut in range(len(parts), 1, -1):
        module = ".".join(parts[:cut])
        if module in MODULES:
            obj = importlib.import_module(module)
            try:
                for attr in parts[cut:]:
                    obj = getattr(obj, attr)
            except AttributeError:
                return False
            return True
    return False


def test_every_dotted_name_in_the_architecture_doc_exists():
    doc = (ROOT / "docs" / "architecture.md").read_text()
    names = dotted_names(doc)
    assert len(names) >= 10, f"the map names too few modules to be a map: {sorted(names)}"
    wrong = sorted(n for n in names if not resolve(n))
    assert not wrong, f"docs/architecture.md names what does not exist: {wrong}"


def test_the_dotted_name_check_can_fail():
    assert resolve("maths.quaternion.hamilton_product") and resolve("arms.serial.driver.SerialArm")
    assert not resolve("maths.quaternion.no_such_function") and not resolve("arms.serial_arm")
    assert dotted_names("see `arms.serial_arm` and `course.launcher.sync_workspace()`") == {
        "arms.serial_arm", "course.launcher.sync_workspace"}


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



def canonical(name: str) -> str:
    return re.sub(r"[-_.]+", "-", name).lower()


def declared() -> tuple[set[str], dict[str, set[str]]]:
    """(the core dependencies, extra -> its distributions) of pyproject.toml, as normalised names.

    Read with regular expressions, not a TOML parser, so the test needs nothing beyond Python 3.10.
    """
    text = (ROOT / "pyproject.toml").read_text()

    def names(block: str) -> set[str]:
        block = re.sub(r"#[^\n]*", "", block)  # comments may quote names
        return {canonical(re.match(r"[A-Za-z0-9_.-]+", r).group(0)) for r in re.findall(r'"([^"]+)"', block)}

    core = names(re.search(r"^dependencies = \[(.*?)^\]", text, re.M | re.S).group(1))
    section = re.search(r"^\[project\.optional-dependencies\]\n(.*?)^\[", text, re.M | re.S).group(1)
    extras = {m.group(1): names(m.group(2)) - {"umirobot-edu"}
              for m in re.finditer(r"^([a-z][a-z0-9-]*) = \[(.*?)\]\s*$", section, re.M | re.S)}
    return core, extras


#: declared yet never imported: run or named instead (and where)
NOT_IMPORTED = {
    "jupyterlab": "[lab]: run as `python -m jupyter lab` (course/launcher.py)",
    "jupyterhub-nativeauthenticator": "[hub]: named by deploy/jupyterhub/jupyterhub_config.py",
    "setuptools": "[instructor]: release/edition.py builds the edition's wheel with its PEP 517 hook",
    "jupyter-book": "[book]: run as its own process by course/book.py (jupyter_book.cli.main)",
    "sphinx-mathjax-offline": "[book]: course/book.py copies its MathJax files (importlib.metadata), never imports it",
}
#: extra -> the modules (or subpackages) whose imports it serves; the rest of the library is the core
EXTRA_MODULES = {
    "cvxpy": ("umirobot_edu.control.qp_cvxpy",),
    "instructor": ("umirobot_edu.instructor",),
    "hub": ("umirobot_edu.instructor.hub",),
    "book": ("umirobot_edu.course.book",),
}


#: import name -> distribution, where they differ: packages_distributions() does not know every install
#: (pyzmq's wheel on Python 3.10 lists no top-level names, for one)
IMPORT_NAMES = {"zmq": "pyzmq", "serial": "pyserial", "umsgpack": "u-msgpack-python", "IPython": "ipython",
                "yaml": "pyyaml"}


def _third_party(modules_imports) -> dict[str, str]:
    """Distribution (normalised) -> where it is first imported, for ``(where, imported module)`` pairs."""
    import sys
    from importlib.metadata import packages_distributions

    owners = packages_distributions()
    found: dict[str, str] = {}
    for where, target in modules_imports:
        top = target.split(".")[0]
        # lecture_checks: the lectures' own catalogues, beside them in the workspace
        # tomllib: the standard library's from 3.11 (3.10 imports tomli instead, the [instructor] extra)
        if top and top not in (NAME, "lecture_checks", "__future__", "tomllib") and top not in sys.stdlib_module_names:
            for dist in owners.get(top) or [IMPORT_NAMES.get(top, top)]:
                found.setdefault(canonical(dist), where)
    return found


def _module_imports(select) -> list[tuple[str, str]]:
    return [(f"{m}:{line}", target) for m in MODULES if select(m) for line, target, _ in imports_of(m)]


def _lecture_imports() -> list[tuple[str, str]]:
    """What the lectures and their exercise catalogues import (the course ships them with the package)."""
    import nbformat

    out = []
    sources = [(p.name, p.read_text()) for p in sorted((ROOT / "lectures" / "lecture_checks").glob("*.py"))]
    for nb in sorted((ROOT / "lectures").glob("*.ipynb")):
        for i, cell in enumerate(nbformat.read(nb, as_version=4).cells):
            if cell.cell_type == "code":  # without IPython's magics and shell escapes
                code = "\n".join(line for line in cell.source.splitlines() if not line.lstrip().startswith(("%", "!")))
                sources.append((f"{nb.name} cell {i}", code))
    for where, code in sources:
        for node in ast.walk(ast.parse(code)):
            if isinstance(node, ast.Import):
                out += [(where, a.name) for a in node.names]
            elif isinstance(node, ast.ImportFrom) and not node.level and node.module:
                out.append((where, node.module))
    return out


def _in_extra(module: str) -> str | None:
    """The extra whose modules ``module`` belongs to (the most specific), or None for the core."""
    best = None
    for extra, prefixes in EXTRA_MODULES.items():
        for prefix in prefixes:
            if (module == prefix or module.startswith(prefix + ".")) and (best is None or len(prefix) > best[1]):
                best = (extra, len(prefix))
    return best[0] if best else None


def test_the_core_dependencies_are_what_the_library_and_the_lectures_import():
    core, _ = declared()
    imported = _third_party(_module_imports(lambda m: _in_extra(m) is None) + _lecture_imports())
    imported.pop("cvxpy", None)  # lecture 12 imports it when installed: the [cvxpy] extra (next test)
    undeclared = {d: w for d, w in imported.items() if d not in core}
    unused = core - set(imported) - set(NOT_IMPORTED)
    assert not undeclared, f"imported but not a core dependency in pyproject.toml (-> first use): {undeclared}"
    assert not unused, f"core dependencies nothing imports (move them to an extra, or drop them): {sorted(unused)}"


def test_each_extra_is_what_its_modules_import():
    core, extras = declared()
    assert {"lab", "cvxpy", "hub", "instructor", "test"} <= set(extras)
    assert extras["lab"] == {"jupyterlab"} and extras["cvxpy"] == {"cvxpy"}
    for extra in EXTRA_MODULES:
        mine = _third_party(_module_imports(lambda m: _in_extra(m) == extra))
        wanted = set(mine) - core
        given = extras[extra] - set(NOT_IMPORTED)
        if extra == "instructor":  # the hub's modules are instructor modules too: their own extra
            given |= extras["hub"] - set(NOT_IMPORTED)
            wanted |= set(_third_party(_module_imports(lambda m: _in_extra(m) == "hub"))) - core
        assert wanted == given, f"[{extra}]: imported {sorted(wanted)}, declared {sorted(given)}"
    lecture_12 = _third_party([(w, t) for w, t in _lecture_imports() if w.startswith("12_")])
    assert "cvxpy" in lecture_12, "lecture 12's modelling part is what [cvxpy] is for"


def test_requires_python_and_the_classifiers_name_exactly_the_tested_pythons():
    from test_pythons import SUPPORTED

    text = (ROOT / "pyproject.toml").read_text()
    listed = re.findall(r'"Programming Language :: Python :: (3\.\d+)"', text)
    assert tuple(listed) == SUPPORTED, listed
    low, high = SUPPORTED[0], SUPPORTED[-1]
    upper = f"3.{int(high.split('.')[1]) + 1}"
    assert re.search(rf'^requires-python = ">={re.escape(low)},<{re.escape(upper)}"$', text, re.M), \
        "requires-python must be exactly the tested range"
