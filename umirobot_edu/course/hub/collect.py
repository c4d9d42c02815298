"""``umirobot-edu collect --hub URL ASSIGNMENT --out DIR``: the instructor fetches an assignment's uploads.

Each student's last upload goes to ``DIR/STUDENT/NOTEBOOK.ipynb`` (the
folders ``umirobot-edu grade`` reads) and ``DIR/submissions.csv`` lists the
server's time stamp, the due date and the late mark. The token is a hub
admin's, from ``$JUPYTERHUB_API_TOKEN`` (make one at ``URL/hub/token``).
"""
from __future__ import annotations

import argparse
import sys

from .client import HubServiceError, collect_assignment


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
