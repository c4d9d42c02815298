"""``umirobot-edu collect --hub URL ASSIGNMENT --out DIR``: the instructor fetches an assignment's uploads (and quiz responses).

Each student's last upload goes to ``DIR/STUDENT/NOTEBOOK.ipynb`` (the
folders ``umirobot-edu grade`` reads) and ``DIR/submissions.csv`` lists the
server's time stamp, the due date and the late mark. The token is a hub
admin's, from ``$JUPYTERHUB_API_TOKEN`` (make one at ``URL/hub/token``).
"""
from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path

from umirobot_edu.course.hub_client import HubServiceError, request
from umirobot_edu.course.quiz.keys import file_stem
from umirobot_edu.course.safe_files import write_atomic
from umirobot_edu.instructor.grading.csv_safe import csv_text


def collect_responses(out_dir: str | Path, **kwargs) -> list[Path]:
    """Write every response file (signed by the server) into ``out_dir``; admins only. Returns the files."""
    data = request("GET", "api/responses", **kwargs)
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    written = []
    for name, record in sorted(data.get("responses", {}).items()):
        if Path(name).name != name or not name.endswith(".json"):  # never a path from the wire
            raise HubServiceError(0, f"the service sent a bad file name {name!r}")
        write_atomic(out / name, json.dumps(record, indent=1, ensure_ascii=False) + "\n")
        written.append(out / name)
    return written


def collect_assignment(assignment: str, out_dir: str | Path, **kwargs) -> list[dict]:
    """Write ``out_dir/STUDENT/NOTEBOOK.ipynb`` (each student's last upload) and ``out_dir/submissions.csv``.

    ``grade ASSIGNMENT out_dir`` reads the folders; the CSV lists time, late and upload count.
    """
    data = request("GET", f"api/assignments/{assignment}", **kwargs)
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    rows = [["student", "time", "due", "late", "uploads", "sha256"]]
    entries = data.get("submissions", [])
    for entry in entries:
        folder = out / file_stem(entry["student"])
        notebook = Path(entry["notebook_name"]).name
        folder.mkdir(exist_ok=True)
        write_atomic(folder / notebook, entry["notebook"])
        rows.append([entry["student"], entry["time"], entry.get("due") or "", "late" if entry["late"] else "",
                     entry["uploads"], entry["sha256"]])
    write_atomic(out / "submissions.csv", csv_text(rows))
    return entries


def cli(command: str, argv: list[str]) -> int:
    parser = argparse.ArgumentParser(prog=f"umirobot-edu {command}",
                                     description="instructors: collect an assignment's submissions from the hub")
    parser.add_argument("--hub", required=True, help="the hub's URL, e.g. https://hub.example.edu")
    parser.add_argument("assignment", help="the assignment's name, e.g. 01_servo_maths")
    parser.add_argument("--out", required=True, help="folder for one sub-folder per student")
    args = parser.parse_args(argv)
    try:
        entries = collect_assignment(args.assignment, args.out, hub_url=args.hub)
    except HubServiceError as exc:
        print(f"umirobot-edu {command}: {exc}", file=sys.stderr)
        return 1
    late = [e["student"] for e in entries if e["late"]]
    print(f"collected {len(entries)} submission(s) of {args.assignment} -> {args.out}"
          + (f"; late: {', '.join(late)}" if late else "")
          + f"\nnext: umirobot-edu grade assignments/{args.assignment} {args.out} --out RESULTS")
    return 0
