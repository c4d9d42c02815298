"""JupyterHub for a class on one Linux machine (see docs/deploy.md; never run against a real class here).

What it sets up (the shared part is ``umirobot_edu.instructor.hub.config.configure``):

* JupyterHub with configurable-http-proxy on ``UMIROBOT_HUB_URL`` (default
  ``http://127.0.0.1:8000``: put a TLS reverse proxy such as Caddy or nginx in
  front of it, or set ``c.JupyterHub.ssl_cert``/``ssl_key`` below);
* each student's server in its own bubblewrap sandbox (``BubblewrapSpawner``:
  a uid of its own without a system account, a private home under
  ``UMIROBOT_HUB_STATE/homes``, private ``/tmp`` and ``/dev/shm``, its own PID
  namespace), running the students' environment ``UMIROBOT_HUB_ENV`` built
  from the student edition with
  ``umirobot-edu hub --build-env --source EDITION --cache /srv/umirobot-hub/env``;
* ``umirobot-quiz``, the quiz and assignment service (``umirobot_edu.instructor.hub.service``):
  students' quiz attempts and notebook uploads are recorded under their hub
  name with the server's time; it reads the answer keys from the instructor's
  course folder ``UMIROBOT_HUB_COURSE`` (never served to students), keeps its
  data and its signing key in ``UMIROBOT_HUB_STATE/quiz-service``, marks uploads
  late after ``UMIROBOT_HUB_DUE`` (``01_servo_maths=2027-03-01T23:59+01:00,...``)
  and refuses uploads over ``UMIROBOT_HUB_MAX_UPLOAD_BYTES`` (default 5 MB); per-user quotas
  (``UMIROBOT_HUB_QUOTAS``, e.g. ``attempts_per_minute=30,uploads_per_hour=12``; defaults in
  docs/deploy.md) answer a flood with 429;
* the authenticator chosen by ``UMIROBOT_HUB_AUTH``: ``native`` (default),
  ``oauth`` or ``lti13``; see the blocks below. The demo's dummy authenticator
  (one shared password) is never an option here.

It runs from the *instructor's* checkout (``/srv/umirobot-hub/course``): it
needs ``umirobot_edu.instructor`` (the spawner, the quiz service), which the
student edition does not ship; students' servers get only the edition's
environment. Run it as root (the sandboxes get uids of their own only then)::

    sudo UMIROBOT_HUB_ENV=... UMIROBOT_HUB_COURSE=/srv/umirobot-hub/course \
        /srv/umirobot-hub/venv/bin/jupyterhub -f /srv/umirobot-hub/course/deploy/jupyterhub/jupyterhub_config.py

(the whole sequence: docs/deploy.md, "One machine, for a class"; ``tests/test_hub_service.py`` runs it).
"""
import os
import sys
from pathlib import Path

from umirobot_edu.instructor.hub.config import (HubSettings, configure, find_proxy,
                                                uid_base_from_environment)
from umirobot_edu.instructor.hub.environment import StudentEnvironment

c = get_config()  # noqa: F821 (JupyterHub provides get_config)

state = Path(os.environ.get("UMIROBOT_HUB_STATE", "/srv/umirobot-hub"))
env_prefix = Path(os.environ.get("UMIROBOT_HUB_ENV", state / "env" / "current"))
students = StudentEnvironment(env_prefix, source_key="")
configure(c, HubSettings(
    bind_url=os.environ.get("UMIROBOT_HUB_URL", "http://127.0.0.1:8000"),
    state_dir=state,
    environment_prefix=env_prefix,
    interpreter_prefix=students.base_prefix(),
    workspace_template=students.template,
    proxy_command=find_proxy([Path(sys.prefix) / "node_modules" / ".bin"]) or "configurable-http-proxy",
    service_course=Path(os.environ["UMIROBOT_HUB_COURSE"]) if os.environ.get("UMIROBOT_HUB_COURSE") else None,
    # the loopback ports behind the proxy (defaults 8081, 8001, 8002): change them only if taken
    hub_port=int(os.environ.get("UMIROBOT_HUB_HUB_PORT", "8081")),
    proxy_api_port=int(os.environ.get("UMIROBOT_HUB_PROXY_API_PORT", "8001")),
    service_port=int(os.environ.get("UMIROBOT_HUB_SERVICE_PORT", "8002")),
    service_due=os.environ.get("UMIROBOT_HUB_DUE", ""),
    service_max_upload_bytes=int(os.environ.get("UMIROBOT_HUB_MAX_UPLOAD_BYTES", "5000000")),
    service_quotas=os.environ.get("UMIROBOT_HUB_QUOTAS", ""),
    uid_base=uid_base_from_environment(),  # UMIROBOT_HUB_UID_BASE: one base per hub on a machine
))

# Who teaches: hub admins can see every server and stop it.
c.Authenticator.admin_users = set(filter(None, os.environ.get("UMIROBOT_HUB_ADMINS", "").split(",")))

auth = os.environ.get("UMIROBOT_HUB_AUTH", "native")
if auth == "native":
    # NativeAuthenticator (pip install jupyterhub-nativeauthenticator): students sign up at
    # /hub/signup with a password; an admin authorizes each account at /hub/authorize.
    # Good for a class without a university login; passwords are stored hashed in the hub's database.
    c.JupyterHub.authenticator_class = "native"
    c.NativeAuthenticator.open_signup = False  # an admin approves each sign-up
    c.NativeAuthenticator.minimum_password_length = 10
    c.Authenticator.allow_all = True  # every *authorized* account may log in
elif auth == "oauth":
    # The university's single sign-on (pip install oauthenticator): any OpenID Connect provider.
    c.JupyterHub.authenticator_class = "generic-oauth"
    c.GenericOAuthenticator.client_id = os.environ["OAUTH_CLIENT_ID"]
    c.GenericOAuthenticator.client_secret = os.environ["OAUTH_CLIENT_SECRET"]
    c.GenericOAuthenticator.oauth_callback_url = os.environ["OAUTH_CALLBACK_URL"]  # .../hub/oauth_callback
    c.GenericOAuthenticator.authorize_url = os.environ["OAUTH_AUTHORIZE_URL"]
    c.GenericOAuthenticator.token_url = os.environ["OAUTH_TOKEN_URL"]
    c.GenericOAuthenticator.userdata_url = os.environ["OAUTH_USERDATA_URL"]
    c.GenericOAuthenticator.username_claim = "preferred_username"
    c.GenericOAuthenticator.scope = ["openid", "profile", "email"]
    # only the class: a roster file with one hub user name per line
    roster = Path(os.environ.get("UMIROBOT_HUB_ROSTER", state / "roster.txt"))
    c.GenericOAuthenticator.allowed_users = set(roster.read_text().split()) if roster.is_file() else set()
elif auth == "lti13":
    # Students arrive from the LMS (Moodle, Canvas) by an LTI 1.3 launch (pip install jupyterhub-ltiauthenticator);
    # the LMS decides who is in the course. Register the hub as an LTI tool in the LMS first.
    c.JupyterHub.authenticator_class = "ltiauthenticator.lti13.auth.LTI13Authenticator"
    c.LTI13Authenticator.issuer = os.environ["LTI_ISSUER"]
    c.LTI13Authenticator.authorize_url = os.environ["LTI_AUTHORIZE_URL"]
    c.LTI13Authenticator.jwks_endpoint = os.environ["LTI_JWKS_URL"]
    c.LTI13Authenticator.client_id = [os.environ["LTI_CLIENT_ID"]]
    c.LTI13Authenticator.username_key = "email"
    c.Authenticator.allow_all = True  # the LMS launch is the admission
else:
    raise SystemExit(f"UMIROBOT_HUB_AUTH must be native, oauth or lti13, not {auth!r}")

# TLS directly on the hub, if no reverse proxy terminates it:
# c.JupyterHub.ssl_cert = "/etc/letsencrypt/live/hub.example.edu/fullchain.pem"
# c.JupyterHub.ssl_key = "/etc/letsencrypt/live/hub.example.edu/privkey.pem"

# Stop servers idle for an hour (pip install jupyterhub-idle-culler).
# (appended: configure() registered umirobot-quiz and the students' role already)
c.JupyterHub.services.append({
    "name": "idle-culler",
    "command": [sys.executable, "-m", "jupyterhub_idle_culler", "--timeout=3600"],
})
c.JupyterHub.load_roles.append({
    "name": "idle-culler", "services": ["idle-culler"],
    "scopes": ["list:users", "read:users:activity", "read:servers", "delete:servers"],
})
