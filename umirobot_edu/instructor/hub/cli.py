"""``umirobot-edu hub``: the course's JupyterHub (``--demo`` on this machine; see docs/deploy.md)."""
from __future__ import annotations

import argparse
import sys
from pathlib import Path


def cli(command: str, argv: list[str]) -> int:
    from umirobot_edu.instructor.hub.demo import DEMO_USERS, DemoError, default_source, run_demo
    from umirobot_edu.instructor.course_file import CourseFileError
    from umirobot_edu.instructor.hub.environment import BuildError, build_environment
    from umirobot_edu.instructor.release.edition import DirtySource, NotAnEdition, ReleaseLeak

    parser = argparse.ArgumentParser(
        prog=f"umirobot-edu {command}",
        description="Run the course's JupyterHub on this machine (127.0.0.1 only), with demo users. "
                    "A hub for a class is deployed from deploy/jupyterhub/ (see docs/deploy.md).")
    mode = parser.add_mutually_exclusive_group(required=True)
    mode.add_argument("--demo", action="store_true", help="start the demo hub")
    mode.add_argument("--build-env", action="store_true",
                      help="only build the students' environment (for deploy/jupyterhub/jupyterhub_config.py) "
                           "and print its folder")
    parser.add_argument("--port", type=int, default=8000, help="the hub's port on 127.0.0.1 (default %(default)s)")
    parser.add_argument("--users", default=",".join(DEMO_USERS),
                        help="comma-separated demo user names (default %(default)s)")
    parser.add_argument("--source", type=Path, default=None,
                        help="the course folder students get installed: an edition released before "
                             "(default: release the student edition of this course now)")
    parser.add_argument("--state", type=Path, default=None,
                        help="the hub's state (database, homes, the quiz service's key, attempts and uploads), kept "
                             "between runs (default ~/.cache/umirobot-edu/hub-demo)")
    parser.add_argument("--fresh", action="store_true",
                        help="start from an empty state folder: the previous one is renamed STATE.old-TIME, "
                             "never deleted")
    parser.add_argument("--cache", type=Path, default=None,
                        help="where the students' environment is built (default ~/.cache/umirobot-edu/hub)")
    args = parser.parse_args(argv)
    users = tuple(u.strip() for u in args.users.split(",") if u.strip())
    try:
        if args.build_env:
            env = build_environment(args.source or default_source(), args.cache)
            print(env.prefix)
            return 0
        if args.fresh and not args.demo:
            parser.error("--fresh starts the demo hub clean: use it with --demo")
        return run_demo(args.port, users, args.source, args.state, args.cache, fresh=args.fresh)
    except (DemoError, BuildError, DirtySource, ReleaseLeak, NotAnEdition, CourseFileError) as exc:
        # the release of the edition the hub serves refused (uncommitted changes, a leak...): say why
        print(f"umirobot-edu {command}: {exc}", file=sys.stderr)
        return 1
