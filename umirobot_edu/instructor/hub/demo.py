"""``umirobot-edu hub --demo --port PORT``: the course's JupyterHub on this machine, for a try-out.

It builds the students' environment from the course source
(:mod:`.environment`), writes a hub configuration into a state folder
(``--state DIR``, default :func:`default_state_dir`, kept between runs),
installs configurable-http-proxy into this venv with npm on the first start if
it is missing (:func:`install_proxy`), starts JupyterHub (which starts
configurable-http-proxy) on ``127.0.0.1:PORT`` only, and prints the demo users,
the students' password and, on a line of its own, the admin's: the admin's
token opens every student's quiz answers, so the students' password never signs
in the admin (nor the admin's a student). Each user's server runs in its own
bubblewrap sandbox (:mod:`.spawner`) and opens the course workspace at its index.

Ctrl-C (or SIGTERM) stops the hub, which stops the proxy and every server;
whatever of the hub's process tree is still running after that is killed,
so nothing is left behind. The state folder stays: the hub's database, the
students' homes, and the quiz service's key, attempts, uploads and feedback
(``STATE/quiz-service``), so the next start goes on where this one stopped.
``--fresh`` starts from an empty state folder: the previous one is *renamed*
``STATE.old-TIME``, never deleted (it may hold the only copy of students'
uploads), and the command says where it went.
"""
from __future__ import annotations

import faulthandler
import importlib.util
import json
import os
import secrets
import shutil
import signal
import socket
import subprocess
import sys
import tempfile
import time
import urllib.request
from dataclasses import dataclass
from datetime import timedelta
from pathlib import Path

from umirobot_edu.instructor.hub import processes
from umirobot_edu.instructor.hub.config import uid_base_from_environment
from umirobot_edu.instructor.hub.environment import StudentEnvironment, build_environment

DEMO_USERS = ("alice", "bob", "carol")
#: the demo's hub admin (the instructor): collects quiz responses and assignments
DEMO_ADMIN = "instructor"
SETTINGS = "demo.json"
#: optional demo settings of the quiz service, from the environment (``ASSIGNMENT=ISO-TIME,...``; bytes)
ENV_DUE = "UMIROBOT_HUB_DUE"
ENV_MAX_UPLOAD = "UMIROBOT_HUB_MAX_UPLOAD_BYTES"
#: the service's per-user quotas, ``NAME=N,...`` (see :mod:`.quotas`)
ENV_QUOTAS = "UMIROBOT_HUB_QUOTAS"


class DemoError(RuntimeError):
    """The demo hub cannot start here; ``str()`` names what is missing and how to get it."""


def default_source(out_dir: Path | None = None) -> Path:
    """What students get installed: the student edition of this course, released into ``out_dir``.

    ``build_edition`` writes it (default: a new temporary folder), so the hub
    serves the edition and never the instructor's repository (no solutions,
    hidden tests or quiz keys reach a student's server): the assignments
    ``course.toml`` releases by today, from a committed tree. ``--source EDITION``
    passes an edition released before instead.
    """
    from umirobot_edu.instructor.release.edition import build_edition

    return build_edition(_edition_dir(out_dir))


def demo_source(out_dir: Path | None = None) -> Path:
    """The demo's edition: :func:`default_source` with every assignment of the course, for a try-out.

    Only the demo hub (on this machine, with demo users) uses it: a class's
    environment (``--build-env``) gets what ``course.toml`` releases by today.
    """
    from umirobot_edu.instructor.course_file import load_course
    from umirobot_edu.instructor.release.edition import ALL, build_edition

    root = instructor_course()
    course = load_course(root)
    # A demo shows every assignment. Released by today's date, course.toml would ship only some; and
    # shipping 06 before 05 is due is refused by the leak scan (06's provided module holds 05's
    # solution). So the demo releases all of them as on the day after the last due date, when no
    # solution is secret any more (hidden tests, quiz keys and grading files never ship, whatever the
    # date). allow_dirty: a try-out runs from the working tree, uncommitted edits included.
    on = max(a.due for a in course.assessments) + timedelta(days=1) if course and course.assessments else None
    return build_edition(_edition_dir(out_dir), root, assignments=ALL, on=on, allow_dirty=True)


def _edition_dir(out_dir: Path | None) -> Path:
    return Path(out_dir) if out_dir is not None else Path(tempfile.mkdtemp(prefix="umirobot-hub-edition-"))


def instructor_course() -> Path:
    """The instructor's course folder: the quiz service reads the answer keys here, on the hub side only."""
    from umirobot_edu.course.launcher import course_root

    return course_root()


def proxy_search_dirs() -> list[Path]:
    """Where ``./course`` and :func:`install_proxy` install configurable-http-proxy: ``<venv>/node_modules/.bin``."""
    return [Path(sys.prefix) / "node_modules" / ".bin"]


#: what :func:`install_proxy` installs (the same as ``./course test``, course.py's PROXY_PACKAGE)
PROXY_PACKAGE = "configurable-http-proxy@5"


def find_npm() -> str | None:
    """npm (Node.js), if installed."""
    return shutil.which("npm")


NO_NPM = ("configurable-http-proxy is not installed, and npm (Node.js) is not there to install it: install "
          "Node.js (Debian/Ubuntu: sudo apt-get install nodejs npm; elsewhere https://nodejs.org), then start the "
          "hub again, which installs the proxy into {prefix}/node_modules itself (or put configurable-http-proxy "
          "on PATH)")


def install_proxy(prefix: Path | None = None, log=print) -> str:
    """configurable-http-proxy, installed with npm into ``prefix/node_modules`` (default this venv) if missing.

    What ``./course test`` does, on the hub's first start instead, and said:
    ``npm install --prefix PREFIX configurable-http-proxy@5``. Returns the
    proxy's path; :class:`DemoError` when npm is missing (saying what to
    install) or fails (with its output).
    """
    from umirobot_edu.instructor.hub.config import find_proxy

    prefix = Path(prefix or sys.prefix)
    found = find_proxy([prefix / "node_modules" / ".bin"])
    if found:
        return found
    npm = find_npm()
    if npm is None:
        raise DemoError(NO_NPM.format(prefix=prefix))
    log(f"hub: configurable-http-proxy is missing: installing {PROXY_PACKAGE} into {prefix / 'node_modules'} "
        "with npm (first start only) ...")
    done = subprocess.run([npm, "install", "--prefix", str(prefix), "--no-save", "--no-fund", "--no-audit",
                           "--loglevel=error", PROXY_PACKAGE], stdout=subprocess.PIPE, stderr=subprocess.STDOUT,
                          text=True)
    found = find_proxy([prefix / "node_modules" / ".bin"])
    if done.returncode != 0 or not found:
        raise DemoError(f"npm could not install {PROXY_PACKAGE} into {prefix} (exit {done.returncode}):\n"
                        f"{done.stdout[-2000:]}")
    log(f"hub: configurable-http-proxy installed: {found}")
    return found


def default_state_dir() -> Path:
    """Where the demo keeps its state between runs: ``hub-demo`` in this user's cache folder.

    ``~/.cache/umirobot-edu/hub-demo`` on Linux (``$UMIROBOT_CACHE`` moves it,
    see :func:`umirobot_edu.course.course_files.user_cache_dir`).
    """
    from umirobot_edu.course.course_files import user_cache_dir

    return user_cache_dir() / "hub-demo"


def fresh_state(state_dir: Path, log=print) -> Path | None:
    """Make ``state_dir`` empty for a clean start: a previous one is renamed ``STATE.old-TIME``, never deleted.

    Returns where the previous state went (None: there was none, or it was empty).
    """
    state_dir = Path(state_dir)
    if not state_dir.exists() or not any(state_dir.iterdir()):
        return None
    stamp = time.strftime("%Y%m%dT%H%M%S", time.gmtime())
    aside = state_dir.with_name(f"{state_dir.name}.old-{stamp}")
    n = 1
    while aside.exists():
        n += 1
        aside = state_dir.with_name(f"{state_dir.name}.old-{stamp}-{n}")
    os.rename(state_dir, aside)
    log(f"hub: --fresh: the previous state (database, homes, quiz service's key, attempts and uploads) is kept "
        f"in {aside}; delete it yourself once nothing in it is needed")
    return aside


def check_state_free(state_dir: Path) -> None:
    """:class:`DemoError` if a hub still runs on ``state_dir`` (its pid file names a live process)."""
    pid_file = Path(state_dir) / "jupyterhub.pid"
    try:
        pid = int(pid_file.read_text().strip())
        os.kill(pid, 0)
    except (OSError, ValueError):
        return  # no pid file, a stale one, or a process gone: the state is free
    raise DemoError(f"a hub (pid {pid}) still runs on the state folder {state_dir}: stop it first, or pass "
                    "--state DIR for another one")


def free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def problems() -> list[str]:
    """What the demo hub lacks on this machine (empty if nothing), each with its fix."""
    from umirobot_edu.instructor.hub.config import find_proxy

    found = []
    if not sys.platform.startswith("linux"):
        found.append("the demo hub's sandboxes need Linux namespaces (bubblewrap); use Linux or a VM")
    if importlib.util.find_spec("jupyterhub") is None:
        found.append("JupyterHub is not installed: pip install -e '.[hub]' (./course test does)")
    if importlib.util.find_spec("pyseccomp") is None:  # the spawner's seccomp filter (grading.isolation)
        found.append("pyseccomp is not installed (each server's seccomp filter): pip install -e '.[instructor]' "
                     "and sudo apt-get install libseccomp2 (./course test does)")
    if find_proxy(proxy_search_dirs()) is None and find_npm() is None:  # with npm, the start installs it
        found.append(NO_NPM.format(prefix=sys.prefix))
    if shutil.which("bwrap") is None:
        found.append("bubblewrap is not installed: sudo apt-get install bubblewrap")
    elif shutil.which("setpriv") is None and os.geteuid() == 0:
        found.append("setpriv is missing (Debian: util-linux)")
    return found


def admin_password() -> str:
    """A new password for the demo's admin: 32 characters, the least JupyterHub accepts for an admin's."""
    return secrets.token_urlsafe(24)


def check_users(users: tuple[str, ...]) -> tuple[str, ...]:
    """``users`` if they can be the demo's students, else :class:`DemoError` saying why."""
    if not users or len(set(users)) != len(users):
        raise DemoError(f"--users must name distinct users, got {users!r}")
    if DEMO_ADMIN in users:
        raise DemoError(f"--users must not name {DEMO_ADMIN!r}: that is the demo's admin, who signs in with "
                        "a password of its own")
    return tuple(users)


@dataclass
class DemoHub:
    """A running demo hub: its process, URL, users, the students' and the admin's passwords, state folder."""

    process: subprocess.Popen
    url: str
    users: tuple[str, ...]
    password: str  # the students'
    admin_password: str  # DEMO_ADMIN's alone
    state_dir: Path
    log_path: Path

    def summary(self) -> str:
        """How to sign in, printed at start: each password on a line of its own, the students' first."""
        return (f"\nThe course hub is up (this machine only): {self.url}\n"
                f"  users:    {', '.join(self.users)}\n"
                f"  password: {self.password}  (the students': the same for every demo user above)\n"
                f"  admin:    {DEMO_ADMIN} (collects quizzes and assignments)\n"
                f"  admin password: {self.admin_password}  (the admin's alone: it opens every student's "
                "answers; never give it to a student)\n"
                f"  quiz server key: {self.state_dir / 'quiz-service' / 'server.key'} (quiz grade --server-key)\n"
                f"  log:      {self.log_path}\nCtrl-C stops the hub, the proxy and every user's server.")

    def stop(self, timeout_s: float = 30.0) -> list[int]:
        """Stop the hub (SIGINT: it stops the proxy and every server); kill leftovers; return them."""
        tree = processes.descendants(self.process.pid)
        if self.process.poll() is None:
            self.process.send_signal(signal.SIGINT)
            try:
                self.process.wait(timeout_s)
            except subprocess.TimeoutExpired:
                self.process.terminate()
                try:
                    self.process.wait(5)
                except subprocess.TimeoutExpired:
                    self.process.kill()
                    self.process.wait()
        return processes.kill_all(tree)


def write_config(state_dir: Path, env: StudentEnvironment, port: int, users: tuple[str, ...],
                 password: str, admin_password: str) -> Path:
    """Write the demo's settings (0600: they hold both passwords) and its ``jupyterhub_config.py``."""
    from umirobot_edu.instructor.hub.config import find_proxy

    state_dir.mkdir(parents=True, exist_ok=True)
    settings = {
        "bind_url": f"http://127.0.0.1:{port}", "state_dir": str(state_dir),
        "environment_prefix": str(env.prefix), "interpreter_prefix": str(env.base_prefix()),
        "workspace_template": str(env.template), "proxy_command": find_proxy(proxy_search_dirs()),
        "hub_port": free_port(), "proxy_api_port": free_port(), "users": list(users), "password": password,
        "admin": DEMO_ADMIN, "admin_password": admin_password,
        "service_course": str(instructor_course()), "service_port": free_port(),
        "service_due": os.environ.get(ENV_DUE, ""),
        "service_max_upload_bytes": int(os.environ.get(ENV_MAX_UPLOAD) or 5_000_000),
        "service_quotas": os.environ.get(ENV_QUOTAS, ""),
        "uid_base": uid_base_from_environment(),
    }
    path = state_dir / SETTINGS
    fd = os.open(path, os.O_WRONLY | os.O_CREAT | os.O_TRUNC, 0o600)
    with os.fdopen(fd, "w") as fh:
        json.dump(settings, fh, indent=1)
    config = state_dir / "jupyterhub_config.py"
    config.write_text("# written by umirobot-edu hub --demo\n"
                      "from umirobot_edu.instructor.hub.demo import configure_demo\n\n"
                      f"configure_demo(c, {str(path)!r})\n")
    return config


def configure_demo(c, settings_path: str) -> None:
    """The demo's hub config: :func:`.config.configure` plus the shared-password sign-in, demo only."""
    from umirobot_edu.instructor.hub.config import HubSettings, configure

    data = json.loads(Path(settings_path).read_text())
    configure(c, HubSettings(
        bind_url=data["bind_url"], state_dir=Path(data["state_dir"]),
        environment_prefix=Path(data["environment_prefix"]), interpreter_prefix=Path(data["interpreter_prefix"]),
        workspace_template=Path(data["workspace_template"]), proxy_command=data["proxy_command"],
        hub_port=data["hub_port"], proxy_api_port=data["proxy_api_port"],
        service_course=Path(data["service_course"]), service_port=data["service_port"],
        service_due=data["service_due"], service_max_upload_bytes=data["service_max_upload_bytes"],
        service_quotas=data.get("service_quotas", ""), uid_base=data.get("uid_base", 200000)))
    # JupyterHub's own SharedPasswordAuthenticator (5.3+): one password for the students, printed at
    # start, and one of the admin's, refused for a student; each compared in constant time. For a
    # demo on loopback only, never for a class (a student can sign in as another student).
    c.JupyterHub.authenticator_class = "shared-password"
    c.SharedPasswordAuthenticator.user_password = data["password"]
    c.SharedPasswordAuthenticator.admin_password = data["admin_password"]
    c.Authenticator.allowed_users = set(data["users"]) | {data["admin"]}
    c.Authenticator.admin_users = {data["admin"]}


def _wait_ready(hub: subprocess.Popen, url: str, log_path: Path, timeout_s: float) -> None:
    deadline = time.monotonic() + timeout_s
    while time.monotonic() < deadline:
        if hub.poll() is not None:
            raise DemoError(f"JupyterHub exited ({hub.returncode}); its log, {log_path}:\n"
                            + log_path.read_text()[-3000:])
        try:
            with urllib.request.urlopen(f"{url}/hub/api", timeout=2) as response:
                if response.status == 200:
                    return
        except OSError:
            pass
        time.sleep(0.3)
    raise DemoError(f"JupyterHub did not answer on {url} within {timeout_s:.0f} s; see {log_path}")


def start_demo(port: int, users: tuple[str, ...] = DEMO_USERS, source: Path | None = None,
               state_dir: Path | None = None, cache_dir: Path | None = None, log=print,
               timeout_s: float = 60.0, fresh: bool = False) -> DemoHub:
    """Build the environment, write the config, start JupyterHub; return once it answers.

    ``state_dir`` defaults to :func:`default_state_dir` and is kept; ``fresh``
    starts from an empty one (:func:`fresh_state`: the old one is renamed, never deleted).
    """
    missing = problems()
    if missing:
        raise DemoError("the demo hub cannot start:\n  " + "\n  ".join(missing))
    if not 0 < port < 65536:
        raise DemoError(f"--port must be a TCP port (1-65535), got {port}")
    users = check_users(tuple(users))
    try:
        uid_base_from_environment()  # a bad value is refused now, not after the environment is built
    except ValueError as exc:
        raise DemoError(str(exc)) from None
    state_dir = Path(state_dir or default_state_dir()).expanduser().absolute()
    check_state_free(state_dir)
    if fresh:
        fresh_state(state_dir, log)
    install_proxy(log=log)
    log(f"hub: state folder (kept between runs; --fresh starts clean): {state_dir}")
    if source is None:
        log("hub: releasing the student edition, every assignment (the hub serves it, never this repository) ...")
        source = demo_source(state_dir / "edition")
    env = build_environment(source, cache_dir, log=log)
    password, admin = secrets.token_urlsafe(9), admin_password()
    config = write_config(state_dir, env, port, users, password, admin)
    log_path = state_dir / "jupyterhub.log"
    url = f"http://127.0.0.1:{port}"
    with open(log_path, "ab") as log_file:
        # its own session: a Ctrl-C reaches this launcher only, which stops the hub once, in order
        hub = subprocess.Popen([sys.executable, "-m", "jupyterhub", "-f", str(config)], cwd=state_dir,
                               stdin=subprocess.DEVNULL, stdout=log_file, stderr=subprocess.STDOUT,
                               start_new_session=True)
    demo = DemoHub(hub, url, tuple(users), password, admin, state_dir, log_path)
    try:
        _wait_ready(hub, url, log_path, timeout_s)
    except BaseException:
        demo.stop()
        raise
    return demo


def run_demo(port: int, users: tuple[str, ...], source: Path | None, state_dir: Path | None,
             cache_dir: Path | None, fresh: bool = False) -> int:
    """Start the demo hub, print how to log in, and run until Ctrl-C or SIGTERM; the state folder stays."""
    # Ctrl-C stops the demo however it was started: one started as a background job of a script ('&'
    # without job control) inherits SIGINT ignored, which Python keeps, and so would the hub it starts
    signal.signal(signal.SIGINT, signal.default_int_handler)
    demo = start_demo(port, users, source, state_dir, cache_dir, fresh=fresh)
    print(demo.summary(), flush=True)
    if hasattr(signal, "SIGUSR1"):  # kill -USR1 PID prints where this launcher is, should it ever hang
        faulthandler.register(signal.SIGUSR1, all_threads=True)

    def _terminate(signum, frame):
        raise KeyboardInterrupt

    previous = signal.signal(signal.SIGTERM, _terminate)
    try:
        while demo.process.poll() is None:
            time.sleep(0.5)
        print(f"hub: JupyterHub exited ({demo.process.returncode}); see {demo.log_path}", file=sys.stderr)
        status = 1
    except KeyboardInterrupt:
        print("\nhub: stopping ...", flush=True)
        status = 0
    finally:
        signal.signal(signal.SIGTERM, previous)
        left = demo.stop()
        if left:
            print(f"hub: killed {len(left)} processes that outlived the hub: {left}", file=sys.stderr)
    print(f"hub: stopped; no process left. The state (homes, quiz service's key, attempts, uploads) stays in "
          f"{demo.state_dir}.", flush=True)
    return status
