"""The hub's configuration, shared by ``deploy/jupyterhub/jupyterhub_config.py`` and the demo.

:func:`configure` sets everything but the authenticator: where the hub keeps
its state, the proxy (configurable-http-proxy, on loopback ports), the
:class:`~.spawner.BubblewrapSpawner` with the students' environment, and each
server opening the course workspace at its index. The caller picks the
authenticator (``deploy/jupyterhub/jupyterhub_config.py`` documents the real
choices; the demo uses JupyterHub's ``DummyAuthenticator`` with one shared
password, see :mod:`.demo`).
"""
from __future__ import annotations

import os
import shutil
import sys
from dataclasses import dataclass
from pathlib import Path

from umirobot_edu.course.workspace import WORKSPACE

#: the course file the quiz service's challenge and survey read, when not the course folder's course.toml
#: (read when the hub loads its configuration; the service itself does not see the hub's environment)
ENV_COURSE_FILE = "UMIROBOT_HUB_COURSE_FILE"
#: the users' uid base (a user's uid is it + her hub id): a second hub on the machine needs another one
ENV_UID_BASE = "UMIROBOT_HUB_UID_BASE"


@dataclass
class HubSettings:
    """Where the hub listens and keeps its files, and what students run.

    ``bind_url`` is the public address (the proxy's); ``state_dir`` holds the
    database, cookie secret and the homes (``state_dir/homes/NAME``);
    ``environment_prefix``/``interpreter_prefix``/``workspace_template`` come
    from :func:`.environment.build_environment` (or the image).
    ``proxy_api_port``/``hub_port`` are loopback ports of the proxy's REST
    API and the hub itself. ``proxy_command`` is configurable-http-proxy.
    """

    bind_url: str
    state_dir: Path
    environment_prefix: Path
    interpreter_prefix: Path
    workspace_template: Path | None
    proxy_command: str
    hub_port: int = 8081
    proxy_api_port: int = 8001
    start_timeout_s: int = 120
    #: the instructor's course folder the ``umirobot-quiz`` service reads the answer keys from
    #: (None: no service); its data go to ``state_dir/quiz-service``
    service_course: Path | None = None
    service_port: int = 8002
    #: ``ASSIGNMENT=ISO-TIME,...``: uploads after it are marked late
    service_due: str = ""
    service_max_upload_bytes: int = 5_000_000
    #: per-user quotas of the service, ``NAME=N,...`` (:mod:`.quotas`; ``""``: the defaults)
    service_quotas: str = ""
    #: a user's uid is ``uid_base`` + her hub id: two hubs on one machine need bases further apart than
    #: either hub's user count, or their users share uids (one limit, one owner of files outside)
    uid_base: int = 200000


def find_proxy(extra_dirs: list[Path] = ()) -> str | None:
    """configurable-http-proxy: in ``extra_dirs`` (e.g. ``.venv/node_modules/.bin``), else on PATH."""
    for folder in extra_dirs:
        candidate = Path(folder) / "configurable-http-proxy"
        if candidate.is_file():
            return str(candidate)
    return shutil.which("configurable-http-proxy")


def uid_base_from_environment() -> int:
    """``UMIROBOT_HUB_UID_BASE`` as a uid base (default 200000); a :class:`ValueError` naming it otherwise."""
    text = os.environ.get(ENV_UID_BASE, "").strip()
    if not text:
        return 200000
    # above the system's accounts (Debian's end below 60000, subordinate ranges start at 100000) and far
    # enough under 2**32 - 1 that uid_base + a hub id stays a valid uid
    low, high = 100_000, 2**32 - 2 - 1_000_000
    if not text.isdigit() or not low <= int(text) <= high:
        raise ValueError(f"{ENV_UID_BASE} must be a whole number from {low} to {high} (the first user's uid "
                         f"is it + 1), got {text!r}")
    return int(text)


def configure(c, settings: HubSettings) -> None:
    """Fill the traitlets config ``c`` of ``jupyterhub_config.py`` from ``settings``."""
    state = Path(settings.state_dir)
    state.mkdir(parents=True, exist_ok=True)
    state.chmod(0o711)
    c.JupyterHub.bind_url = settings.bind_url
    c.JupyterHub.hub_ip = "127.0.0.1"
    c.JupyterHub.hub_port = settings.hub_port
    c.JupyterHub.db_url = f"sqlite:///{state / 'jupyterhub.sqlite'}"
    c.JupyterHub.cookie_secret_file = str(state / "jupyterhub_cookie_secret")
    c.JupyterHub.pid_file = str(state / "jupyterhub.pid")
    # stopping the hub stops the proxy and every server: nothing outlives it
    c.JupyterHub.cleanup_servers = True
    c.JupyterHub.cleanup_proxy = True
    c.ConfigurableHTTPProxy.command = [settings.proxy_command]
    c.ConfigurableHTTPProxy.api_url = f"http://127.0.0.1:{settings.proxy_api_port}"
    c.ConfigurableHTTPProxy.pid_file = str(state / "jupyterhub-proxy.pid")
    c.ConfigurableHTTPProxy.should_start = True

    c.JupyterHub.spawner_class = "umirobot_edu.instructor.hub.spawner.BubblewrapSpawner"
    c.BubblewrapSpawner.homes_dir = str(state / "homes")
    c.BubblewrapSpawner.environment_prefix = str(settings.environment_prefix)
    c.BubblewrapSpawner.interpreter_prefix = str(settings.interpreter_prefix)
    c.BubblewrapSpawner.workspace_template = str(settings.workspace_template or "")
    c.BubblewrapSpawner.uid_base = settings.uid_base
    c.Spawner.cmd = [str(Path(settings.environment_prefix) / "bin" / "jupyterhub-singleuser")]
    c.Spawner.ip = "127.0.0.1"
    c.Spawner.notebook_dir = f"~/{WORKSPACE}"
    c.Spawner.default_url = "/lab/tree/index.ipynb"
    c.Spawner.start_timeout = settings.start_timeout_s
    c.Spawner.http_timeout = settings.start_timeout_s
    if settings.service_course is not None:
        add_quiz_service(c, settings)


def add_quiz_service(c, settings: HubSettings) -> None:
    """Register ``umirobot-quiz`` (:mod:`.service`, run as ``python -m``) as a managed service on loopback.

    Users (and their servers' ``$JUPYTERHUB_API_TOKEN``) may call it and nothing
    more; each server learns its URL from ``$UMIROBOT_QUIZ_SERVICE_URL``. Services
    and roles already in ``c`` (e.g. the idle culler) are kept: call this after them.
    """
    from umirobot_edu.instructor.hub.service.store import SERVICE_NAME

    data_dir = Path(settings.state_dir) / "quiz-service"
    command = [sys.executable, "-m", "umirobot_edu.instructor.hub.service", "--course", str(settings.service_course),
               "--data", str(data_dir), "--port", str(settings.service_port),
               "--max-upload-bytes", str(settings.service_max_upload_bytes)]
    if settings.service_due:
        command += ["--due", settings.service_due]
    if os.environ.get(ENV_COURSE_FILE):  # another course file than the course folder's (the demo's tests)
        command += ["--course-file", os.environ[ENV_COURSE_FILE]]
    if settings.service_quotas:
        from umirobot_edu.instructor.hub.quotas import Quotas

        Quotas.parse(settings.service_quotas)  # a typo stops the hub's start here, with its message
        command += ["--quotas", settings.service_quotas]
    services = [s for s in _already(c.JupyterHub, "services") if s.get("name") != SERVICE_NAME]
    c.JupyterHub.services = services + [{
        "name": SERVICE_NAME, "url": f"http://127.0.0.1:{settings.service_port}", "command": command,
        "display": False}]
    access = f"access:services!service={SERVICE_NAME}"
    roles = [r for r in _already(c.JupyterHub, "load_roles") if r.get("name") != "user"]
    # the default user role ('self') does not reach services; students need this one service only
    c.JupyterHub.load_roles = roles + [{"name": "user", "scopes": ["self", access]}]
    # the server's own token may submit for its owner (the quiz widget, the submit button)
    c.Spawner.server_token_scopes = ["users:activity!user", "access:servers!server", access]
    environment = dict(c.Spawner["environment"]) if "environment" in c.Spawner else {}
    environment["UMIROBOT_QUIZ_SERVICE_URL"] = f"{settings.bind_url.rstrip('/')}/services/{SERVICE_NAME}/"
    c.Spawner.environment = environment


def _already(section, key: str) -> list:
    # an unset traitlets config key reads as a lazy value, not as []
    return list(section[key]) if key in section else []
