"""``umirobot-edu hub --demo --port PORT``: the course's JupyterHub on this machine, for a try-out.

It builds the students' environment from the course source
(:mod:`.environment`), writes a hub configuration into a state folder (a
temporary one unless ``--state``), starts JupyterHub (which starts
configurable-http-proxy) on ``127.0.0.1:PORT`` only, and prints the demo users
and their password. Each user's server runs in its own bubblewrap sandbox
(:mod:`.spawner`) and opens the course workspace at its index.

Ctrl-C (or SIGTERM) stops the hub, which stops the proxy and every server;
whatever of the hub's process tree is still running after that is killed,
so nothing is left behind.
"""
from __future__ import annotations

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
from pathlib import Path

from umirobot_edu.instructor.hub import processes
from umirobot_edu.instructor.hub.environment import StudentEnvironment, build_environment

DEMO_USERS = ("alice", "bob", "carol")
#: the demo's hub admin (the instructor): collects quiz responses and assignments
DEMO_ADMIN = "instructor"
SETTINGS = "demo.json"
#: optional demo settings of the quiz service, from the environment (``ASSIGNMENT=ISO-TIME,...``; bytes)
ENV_DUE = "UMIROBOT_HUB_DUE"
ENV_MAX_UPLOAD = "UMIROBOT_HUB_MAX_UPLOAD_BYTES"


class DemoError(RuntimeError):
    """The demo hub cannot start here; ``str()`` names what is missing and how to get it."""


def default_source(out_dir: Path | None = None) -> Path:
    """What students get installed: the student edition of this course, released into ``out_dir``.

    ``build_edition`` writes it (default: a new temporary folder), so the hub
    serves the edition and never the instructor's repository (no solutions,
    hidden tests or quiz keys reach a student's server). ``--source EDITION``
    passes an edition released before instead.
    """
    from umirobot_edu.instructor.release.edition import build_edition

    out = Path(out_dir) if out_dir is not None else Path(tempfile.mkdtemp(prefix="umirobot-hub-edition-"))
    return build_edition(out)


def instructor_course() -> Path:
    """The instructor's course folder: the quiz service reads the answer keys here, on the hub side only."""
    from umirobot_edu.course.launcher import course_root

    return course_root()


def proxy_search_dirs() -> list[Path]:
    """Where ``./course`` installs configurable-http-proxy: ``<venv>/node_modules/.bin``."""
    return [Path(sys.prefix) / "node_modules" / ".bin"]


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
        found.append("JupyterHub is not installed: pip install 'jupyterhub>=5.4.4,<6' (./course test does)")
    if find_proxy(proxy_search_dirs()) is None:
        found.append("configurable-http-proxy is not installed: "
                     f"npm install --prefix {sys.prefix} configurable-http-proxy@5 (./course test does)")
    if shutil.which("bwrap") is None:
        found.append("bubblewrap is not installed: sudo apt-get install bubblewrap")
    elif shutil.which("setpriv") is None and os.geteuid() == 0:
        found.append("setpriv is missing (Debian: util-linux)")
    return found


@dataclass
class DemoHub:
    """A running demo hub: its process, URL, users, password and state folder."""

    process: subprocess.Popen
    url: str
    users: tuple[str, ...]
    password: str
    state_dir: Path
    log_path: Path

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
                 password: str) -> Path:
    """Write the demo's settings (0600: they hold the password) and its ``jupyterhub_config.py``."""
    from umirobot_edu.instructor.hub.config import find_proxy

    state_dir.mkdir(parents=True, exist_ok=True)
    settings = {
        "bind_url": f"http://127.0.0.1:{port}", "state_dir": str(state_dir),
        "environment_prefix": str(env.prefix), "interpreter_prefix": str(env.base_prefix()),
        "workspace_template": str(env.template), "proxy_command": find_proxy(proxy_search_dirs()),
        "hub_port": free_port(), "proxy_api_port": free_port(), "users": list(users), "password": password,
        "admin": DEMO_ADMIN, "service_course": str(instructor_course()), "service_port": free_port(),
        "service_due": os.environ.get(ENV_DUE, ""),
        "service_max_upload_bytes": int(os.environ.get(ENV_MAX_UPLOAD) or 5_000_000),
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
    """The demo's hub config: :func:`.config.configure` plus the dummy authenticator, demo only."""
    from umirobot_edu.instructor.hub.config import HubSettings, configure

    data = json.loads(Path(settings_path).read_text())
    configure(c, HubSettings(
        bind_url=data["bind_url"], state_dir=Path(data["state_dir"]),
        environment_prefix=Path(data["environment_prefix"]), interpreter_prefix=Path(data["interpreter_prefix"]),
        workspace_template=Path(data["workspace_template"]), proxy_command=data["proxy_command"],
        hub_port=data["hub_port"], proxy_api_port=data["proxy_api_port"],
        service_course=Path(data["service_course"]), service_port=data["service_port"],
        service_due=data["service_due"], service_max_upload_bytes=data["service_max_upload_bytes"]))
    # one shared password, printed at start: for a demo on loopback only, never for a class
    c.JupyterHub.authenticator_class = "dummy"
    c.DummyAuthenticator.password = data["password"]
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
               timeout_s: float = 60.0) -> DemoHub:
    """Build the environment, write the config, start JupyterHub; return once it answers."""
    missing = problems()
    if missing:
        raise DemoError("the demo hub cannot start:\n  " + "\n  ".join(missing))
    if not 0 < port < 65536:
        raise DemoError(f"--port must be a TCP port (1-65535), got {port}")
    if not users or len(set(users)) != len(users):
        raise DemoError(f"--users must name distinct users, got {users!r}")
    state_dir = Path(state_dir or tempfile.mkdtemp(prefix="umirobot-hub-demo-"))
    if source is None:
        log("hub: releasing the student edition (the hub serves it, never this repository) ...")
        source = default_source(state_dir / "edition")
    env = build_environment(source, cache_dir, log=log)
    password = secrets.token_urlsafe(9)
    config = write_config(state_dir, env, port, users, password)
    log_path = state_dir / "jupyterhub.log"
    url = f"http://127.0.0.1:{port}"
    with open(log_path, "ab") as log_file:
        # its own session: a Ctrl-C reaches this launcher only, which stops the hub once, in order
        hub = subprocess.Popen([sys.executable, "-m", "jupyterhub", "-f", str(config)], cwd=state_dir,
                               stdin=subprocess.DEVNULL, stdout=log_file, stderr=subprocess.STDOUT,
                               start_new_session=True)
    demo = DemoHub(hub, url, tuple(users), password, state_dir, log_path)
    try:
        _wait_ready(hub, url, log_path, timeout_s)
    except BaseException:
        demo.stop()
        raise
    return demo


def run_demo(port: int, users: tuple[str, ...], source: Path | None, state_dir: Path | None,
             cache_dir: Path | None) -> int:
    """Start the demo hub, print how to log in, and run until Ctrl-C or SIGTERM."""
    keep_state = state_dir is not None
    demo = start_demo(port, users, source, state_dir, cache_dir)
    print(f"\nThe course hub is up (this machine only): {demo.url}\n"
          f"  users:    {', '.join(demo.users)}\n  admin:    {DEMO_ADMIN} (collects quizzes and assignments)\n"
          f"  password: {demo.password}  (the same for every demo user)\n"
          f"  quiz server key: {demo.state_dir / 'quiz-service' / 'server.key'} (quiz grade --server-key)\n"
          f"  log:      {demo.log_path}\nCtrl-C stops the hub, the proxy and every user's server.", flush=True)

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
        if not keep_state:
            shutil.rmtree(demo.state_dir, ignore_errors=True)
    print("hub: stopped; no process left.", flush=True)
    return status
