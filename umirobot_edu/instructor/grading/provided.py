"""An assignment's provided module (``provided_NN.py``): the earlier assignments' code it builds on.

Assignment 04 needs 02's quaternion product and 03's transforms. Pasting the
earlier solutions into 04's cells would hand them to anyone who opens 04
before 02 and 03 are due; instead the manifest names what 04 needs::

    "provided": {"module": "provided_04",
                 "library": ["umirobot_edu.maths.quaternion.hamilton_product",
                             "umirobot_edu.maths.dh.dh_transform"],
                 "code": "provided_code.py"}

(``code`` may list several files, e.g. 06's ``["../05_switching_control/provided_code.py",
"provided_code.py"]``: 06 builds on 05's glue) and :func:`build_provided` writes one standalone module: the named functions
of the course library, copied from their source with the private helpers
and imports they use (only those), then the assignment's own glue code
(``code``: the DH table as plain arrays, ``frames(q)``...). The module imports
nothing of ``umirobot_edu``: it ships beside the student notebook, and the
grader mounts it in the sandbox, where the library is not.
``assignments/README.md`` states when such a module may hold an earlier
assignment's solution (once that assignment is due), and
``tests/test_assignment_policy.py`` checks every assignment against
``course.toml``.
"""
from __future__ import annotations

import ast
import importlib
import inspect
from pathlib import Path

#: the package whose functions a provided module may copy (the students' library: they have it anyway)
LIBRARY = "umirobot_edu"


class ProvidedError(ValueError):
    """The manifest's ``provided`` entry cannot be built; ``str()`` names the entry and the cause."""


def _module_parts(module_name: str) -> tuple[ast.Module, str, dict[str, ast.stmt], dict[str, ast.stmt]]:
    module = importlib.import_module(module_name)
    source = inspect.getsource(module)
    tree = ast.parse(source)
    defs: dict[str, ast.stmt] = {}
    imports: dict[str, ast.stmt] = {}
    for node in tree.body:
        if isinstance(node, (ast.FunctionDef, ast.ClassDef)):
            defs[node.name] = node
        elif isinstance(node, (ast.Assign, ast.AnnAssign)):
            targets = node.targets if isinstance(node, ast.Assign) else [node.target]
            for t in targets:
                for n in ast.walk(t):
                    if isinstance(n, ast.Name):
                        defs[n.id] = node
        elif isinstance(node, (ast.Import, ast.ImportFrom)):
            if isinstance(node, ast.ImportFrom) and node.module == "__future__":
                continue
            for alias in node.names:
                imports[(alias.asname or alias.name).split(".")[0]] = node
    return tree, source, defs, imports


def _names_used(node: ast.AST) -> set[str]:
    return {n.id for n in ast.walk(node) if isinstance(n, ast.Name)}


def library_source(dotted_names: list[str]) -> str:
    """The source of the named library functions, with the helpers and imports they need, nothing else.

    Raises
    ------
    ProvidedError
        A name outside the library, a missing function, or a helper that comes
        from a relative import (the module must stand alone).

    Examples
    --------
    >>> src = library_source(["umirobot_edu.maths.quaternion.conjugate"])
    >>> "def conjugate(" in src and "def _as_quat(" in src and "def hamilton_product(" not in src
    True
    """
    by_module: dict[str, list[str]] = {}
    for dotted in dotted_names:
        module_name, _, name = dotted.rpartition(".")
        if not module_name.startswith(LIBRARY + ".") or module_name.startswith(LIBRARY + ".instructor"):
            raise ProvidedError(f"provided function {dotted!r}: only the students' library ({LIBRARY}.maths, "
                                f"{LIBRARY}.control, ...) can be copied into a provided module")
        by_module.setdefault(module_name, []).append(name)
    header: list[str] = []
    bodies: list[str] = []
    for module_name, names in by_module.items():
        tree, source, defs, imports = _module_parts(module_name)
        wanted: set[int] = set()
        needed_imports: list[ast.stmt] = []
        todo = list(names)
        for name in names:
            if not isinstance(defs.get(name), ast.FunctionDef):
                raise ProvidedError(f"provided function {module_name}.{name}: no such function in {module_name}")
        while todo:
            name = todo.pop()
            node = defs.get(name)
            if node is None or id(node) in wanted:
                continue
            wanted.add(id(node))
            for used in _names_used(node):
                if used in defs:
                    todo.append(used)
                elif used in imports:
                    imp = imports[used]
                    if isinstance(imp, ast.ImportFrom) and imp.level:
                        raise ProvidedError(f"{module_name}.{name} uses {used!r}, a relative import of the "
                                            "library; list the function it needs instead")
                    if imp not in needed_imports:
                        needed_imports.append(imp)
        for imp in needed_imports:
            line = ast.get_source_segment(source, imp)
            if line not in header:
                header.append(line)
        bodies.append(f"# -- from {module_name} " + "-" * max(4, 70 - len(module_name)))
        for node in tree.body:  # in the library's own order, so helpers come before their users
            if id(node) in wanted:
                start = node.decorator_list[0].lineno if getattr(node, "decorator_list", None) else node.lineno
                bodies.append("\n".join(source.splitlines()[start - 1:node.end_lineno]))
    return "\n".join(sorted(header)) + "\n\n\n" + "\n\n\n".join(bodies) + "\n"


def code_files(spec: dict | None) -> list[str]:
    """The glue files a ``provided`` entry names (``code``: one path or a list), relative to the assignment."""
    code = (spec or {}).get("code") or []
    return [code] if isinstance(code, str) else list(code)


def is_source(spec: dict | None, root: Path) -> bool:
    """Whether ``root`` is an instructor source folder of this entry (its glue is there), not a grading bundle."""
    names = code_files(spec)
    return bool(spec) and bool(names) and all((Path(root) / name).is_file() for name in names)


def build_provided(spec: dict, root: Path, title: str) -> tuple[str, str]:
    """``(module name, source)`` of an assignment's provided module (see the module doc)."""
    module = spec.get("module")
    if not isinstance(module, str) or not module.isidentifier():
        raise ProvidedError(f"{root}/manifest.json: provided.module must be a Python module name, got {module!r}")
    library = list(spec.get("library", []))
    parts = [f'"""Provided with {title}: code from earlier assignments, ready to use.\n\n'
             f"Written by ``umirobot-edu assign`` from the course library ({', '.join(library) or 'nothing'})\n"
             'and the assignment\'s own provided code. Read it, use it; the grader uses its own copy.\n"""\n'
             "from __future__ import annotations\n"]
    if library:
        parts.append(library_source(library))
    for name in code_files(spec):
        # a file of this assignment, or of another one (06 builds on 05's glue): never outside assignments/
        path = (root / name).resolve()
        if root.resolve().parent not in path.parents:
            raise ProvidedError(f"{root}/manifest.json: provided.code names {name}, outside the assignments folder")
        if not path.is_file():
            raise ProvidedError(f"{root}/manifest.json: provided.code names {name}, which does not exist")
        parts.append(f"# -- provided code ({name}) " + "-" * 40 + "\n" + path.read_text(encoding="utf-8"))
    source = "\n".join(parts)
    try:
        compile(source, f"{module}.py", "exec")
    except SyntaxError as exc:
        raise ProvidedError(f"the provided module {module}.py of {root} does not compile: {exc}") from None
    return module, source


def stale_provided(spec: dict | None, root: Path, title: str) -> str | None:
    """Why the committed ``provided_NN.py`` of the source folder ``root`` is not what it would be built as, or None.

    The built module is committed beside the instructor notebook so that the
    notebook runs where it is; a change to the library or to the glue code
    must be followed by ``python -m umirobot_edu.instructor.grading.provided FOLDER``.
    """
    if not spec:
        return None
    module, source = build_provided(spec, root, title)
    path = root / f"{module}.py"
    if not path.is_file():
        return f"{path} is missing"
    if path.read_text(encoding="utf-8") != source:
        return f"{path} is out of date with the library or {spec.get('code')}"
    return None


def write_provided(spec: dict | None, root: Path, title: str, folder: Path) -> Path | None:
    """Write the provided module into ``folder``; its path, or ``None`` when the assignment has none."""
    if not spec:
        return None
    module, source = build_provided(spec, root, title)
    folder.mkdir(parents=True, exist_ok=True)
    path = folder / f"{module}.py"
    path.write_text(source, encoding="utf-8")
    return path


def main(argv: list[str] | None = None) -> int:
    """``python -m umirobot_edu.instructor.grading.provided assignments/04_jacobians ...``: rebuild them."""
    import json
    import sys

    for folder in map(Path, argv if argv is not None else sys.argv[1:]):
        manifest = json.loads((folder / "manifest.json").read_text())
        path = write_provided(manifest.get("provided"), folder, manifest.get("title", folder.name), folder)
        print(f"{path or folder}: {'written' if path else 'no provided module'}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
