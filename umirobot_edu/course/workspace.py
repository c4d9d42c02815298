"""Seed a student's course workspace from the image's template, never overwriting their files.

On the demo hub the spawner calls :func:`seed_workspace` before each server
start; on Kubernetes the pod's ``postStart`` hook runs
``python -m umirobot_edu.course.workspace /opt/umirobot-course ~/umirobot-course``.
A file the workspace lacks is copied; every existing file is left alone, so a
student's notebook survives a newer image (they get the new version of a file
by deleting or renaming theirs).
"""
from __future__ import annotations

import shutil
import sys
from pathlib import Path

#: the course workspace's folder in a student's home
WORKSPACE = "umirobot-course"


def seed_workspace(template: Path, workspace: Path) -> list[str]:
    """Copy into ``workspace`` every file of ``template`` it lacks; return their relative paths."""
    template, workspace = Path(template), Path(workspace)
    if not (template / "index.ipynb").is_file():
        raise FileNotFoundError(f"{template} is not a course workspace template (no index.ipynb); "
                                "build the image (postBuild writes it)")
    added = []
    for src in sorted(p for p in template.rglob("*") if p.is_file()):
        rel = src.relative_to(template)
        dst = workspace / rel
        if dst.exists() or dst.is_symlink():
            continue
        dst.parent.mkdir(parents=True, exist_ok=True)
        shutil.copyfile(src, dst)
        added.append(rel.as_posix())
    return added


def main(argv: list[str] | None = None) -> int:
    args = sys.argv[1:] if argv is None else argv
    if len(args) != 2:
        print("usage: python -m umirobot_edu.course.workspace TEMPLATE WORKSPACE", file=sys.stderr)
        return 2
    added = seed_workspace(Path(args[0]), Path(args[1]).expanduser())
    print(f"{len(added)} course files added to {args[1]}")
    return 0


if __name__ == "__main__":  # pragma: no cover
    sys.exit(main())
