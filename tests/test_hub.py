"""The demo hub for real: JupyterHub, configurable-http-proxy and bubblewrap sandboxes, on loopback.

The students' environment is built with the image's install steps
(``deploy/jupyterhub/image/requirements.txt``, a wheel of the package, ``postBuild``)
into a fresh venv (``UMIROBOT_HUB_CACHE`` reuses one, for quick local runs);
then ``umirobot-edu hub --demo`` starts the hub with alice and bob. They log
in with the login form, get tokens, start their servers; alice's token is
refused bob's server and bob's API; alice's kernel sees neither bob's home nor
bob's processes nor the instructor's repository; Ctrl-C leaves no process.

Needs: ``jupyterhub`` (the test extra), configurable-http-proxy (``./course
test`` installs it with npm into ``.venv``) and bubblewrap.
"""
from __future__ import annotations

import json
import os
import re
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest

from conftest import require_tool
from hub_support import run_code

ROOT = Path(__file__).resolve().parents[1]
USERS = ("alice", "bob")
START_TIMEOUT_S = 120
FIGURES: dict[str, float] = {}


def _free_port() -> int:
    import socket

    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


@pytest.fixture(scope="module")
def student_env(tmp_path_factory):
    from umirobot_edu.course.hub import demo
    from umirobot_edu.course.hub.environment import build_environment, copy_source

    missing = demo.problems()
    require_tool(not missing, "the demo hub's tools (" + "; ".join(missing) + ")", "./course test (as root)")
    cache = Path(os.environ.get("UMIROBOT_HUB_CACHE") or tmp_path_factory.mktemp("hub-cache"))
    # one snapshot of the course for the build and the hub both (the working tree may change meanwhile)
    source = copy_source(ROOT, tmp_path_factory.mktemp("hub-source") / "course")
    t0 = time.monotonic()
    env = build_environment(source, cache, log=lambda line: None)
    FIGURES["environment build s"] = time.monotonic() - t0
    return env, cache, source


def test_image_install_steps_give_an_installed_package_and_the_workspace(student_env):
    env, _, _ = student_env
    out = subprocess.run([str(env.python), "-I", "-c",
                          "import umirobot_edu, jupyterhub, sys; print(umirobot_edu.__file__); "
                          "print(jupyterhub.__version__)"],
                         capture_output=True, text=True, check=True, cwd="/").stdout.split()
    installed = Path(out[0]).resolve()
    assert env.prefix.resolve() in installed.parents and ROOT not in installed.parents
    # no .pth or direct_url pointing back at the source: a normal install, not editable
    site = installed.parents[1]
    for pth in site.glob("*.pth"):
        assert str(ROOT) not in pth.read_text(), pth
    for record in site.glob("umirobot_edu-*.dist-info/direct_url.json"):
        assert '"editable": true' not in record.read_text()
    assert (env.template / "index.ipynb").is_file()
    assert (env.template / "lectures" / "08_dh_forward_kinematics.ipynb").is_file()
    assert not list(env.template.rglob("tests_hidden.py")), "the workspace template holds hidden tests"


@pytest.fixture(scope="module")
def hub(student_env, tmp_path_factory):
    _, cache, source = student_env
    state = tmp_path_factory.mktemp("hub-state")
    port = _free_port()
    t0 = time.monotonic()
    proc = subprocess.Popen([sys.executable, "-m", "umirobot_edu", "hub", "--demo", "--port", str(port),
                             "--users", ",".join(USERS), "--state", str(state), "--cache", str(cache),
                             "--source", str(source)],
                            stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True, cwd=ROOT)
    lines, password = [], None
    deadline = time.monotonic() + 600
    while password is None and time.monotonic() < deadline:
        line = proc.stdout.readline()
        if not line:
            break
        lines.append(line)
        match = re.search(r"password:\s+(\S+)", line)
        password = match.group(1) if match else None
    if password is None:
        proc.kill()
        log = state / "jupyterhub.log"
        pytest.fail("the demo hub did not start:\n" + "".join(lines) + (log.read_text()[-4000:] if log.exists() else ""))
    FIGURES["hub start s"] = time.monotonic() - t0
    info = {"proc": proc, "url": f"http://127.0.0.1:{port}", "port": port, "password": password,
            "state": state, "sessions": {}, "tokens": {}}
    yield info
    if proc.poll() is None:
        proc.send_signal(signal.SIGINT)
        try:
            proc.wait(60)
        except subprocess.TimeoutExpired:
            proc.kill()
    print("\nhub figures: " + ", ".join(f"{k} = {v:.2f}" for k, v in FIGURES.items()))


def _login(hub, user: str):
    import requests

    session = requests.Session()
    page = session.get(f"{hub['url']}/hub/login", timeout=10)
    assert page.status_code == 200
    xsrf = session.cookies.get("_xsrf") or re.search(r'name="_xsrf" value="([^"]+)"', page.text).group(1)
    wrong = session.post(f"{hub['url']}/hub/login", data={"username": user, "password": "wrong", "_xsrf": xsrf},
                         allow_redirects=False, timeout=10)
    assert wrong.status_code in (200, 403) and "jupyterhub-session-id" not in wrong.headers.get("set-cookie", "")
    reply = session.post(f"{hub['url']}/hub/login", data={"username": user, "password": hub["password"],
                                                          "_xsrf": xsrf}, allow_redirects=False, timeout=10)
    assert reply.status_code == 302, reply.text[:500]
    # the XSRF token is bound to the new login session: take the one the hub's page now carries
    home = session.get(f"{hub['url']}/hub/home", timeout=10)
    xsrf = re.search(r"xsrf_token:\s*['\"]([^'\"]+)", home.text).group(1)
    made = session.post(f"{hub['url']}/hub/api/users/{user}/tokens", json={"note": "test", "expires_in": 3600},
                        headers={"X-XSRFToken": xsrf}, timeout=10)
    assert made.status_code == 201, made.text
    return session, made.json()["token"]


def _api(hub, token: str, method: str, path: str, **kwargs):
    import requests

    return requests.request(method, f"{hub['url']}{path}", headers={"Authorization": f"token {token}"},
                            timeout=30, **kwargs)


def test_two_users_log_in_and_both_servers_start(hub):
    import psutil

    for user in USERS:
        hub["sessions"][user], hub["tokens"][user] = _login(hub, user)
    started = {}
    for user in USERS:  # both spawns run at once
        started[user] = time.monotonic()
        reply = _api(hub, hub["tokens"][user], "POST", f"/hub/api/users/{user}/server")
        assert reply.status_code in (201, 202), reply.text
    pending = set(USERS)
    deadline = time.monotonic() + START_TIMEOUT_S
    while pending and time.monotonic() < deadline:
        for user in sorted(pending):
            model = _api(hub, hub["tokens"][user], "GET", f"/hub/api/users/{user}").json()
            if model.get("servers", {}).get("", {}).get("ready"):
                FIGURES[f"{user} server start s"] = time.monotonic() - started[user]
                pending.discard(user)
        time.sleep(0.3)
    assert not pending, f"servers not ready in {START_TIMEOUT_S} s: {pending}\n" + \
        (hub["state"] / "jupyterhub.log").read_text()[-4000:]
    for user in USERS:
        status = _api(hub, hub["tokens"][user], "GET", f"/user/{user}/api/status")
        assert status.status_code == 200, status.text
    FIGURES.update({f"{user} server memory MB": mb for user, mb in _server_memory_mb(hub).items()})


def _server_memory_mb(hub) -> dict[str, float]:
    """Resident memory of each user's whole sandbox (bwrap and everything in it), in MB."""
    import psutil

    found = {}
    for p in psutil.Process(hub["proc"].pid).children(recursive=True):
        try:
            user = p.environ().get("JUPYTERHUB_USER") if p.name() == "bwrap" else None
            if user and p.parent().name() != "bwrap":
                tree = [p] + p.children(recursive=True)
                found[user] = sum(q.memory_info().rss for q in tree) / 1e6
        except psutil.Error:
            continue
    return found


def test_alice_is_refused_bobs_server_and_api(hub):
    alice = hub["tokens"]["alice"]
    assert _api(hub, alice, "GET", "/user/bob/api/status").status_code == 403
    assert _api(hub, alice, "GET", "/user/bob/api/contents").status_code == 403
    assert _api(hub, alice, "GET", "/hub/api/users/bob").status_code in (403, 404)
    assert _api(hub, alice, "DELETE", "/hub/api/users/bob/server").status_code in (403, 404)
    assert _api(hub, alice, "POST", "/hub/api/users/bob/tokens", json={}).status_code in (403, 404)
    # bob's browser session cookie does not open alice's server either
    bob_session = hub["sessions"]["bob"]
    reply = bob_session.get(f"{hub['url']}/user/alice/api/status", allow_redirects=False, timeout=10)
    assert reply.status_code in (302, 403) and reply.status_code != 200


PROBE = r"""
import json, os, pathlib, umirobot_edu
procs = []
for d in pathlib.Path('/proc').iterdir():
    if d.name.isdigit():
        try:
            procs.append((d / 'cmdline').read_bytes().replace(b'\0', b' ').decode())
        except OSError:
            pass
envs = []
for d in pathlib.Path('/proc').iterdir():
    if d.name.isdigit():
        try:
            envs.append((d / 'environ').read_bytes().decode('utf-8', 'replace'))
        except OSError:
            pass
pathlib.Path('/tmp/marker-' + os.environ['JUPYTERHUB_USER']).write_text('x')
pathlib.Path('/dev/shm/marker-' + os.environ['JUPYTERHUB_USER']).write_text('x')
print(json.dumps({
    'uid': os.getuid(), 'home': os.path.expanduser('~'), 'cwd': os.getcwd(),
    'homes': sorted(os.listdir('/home')), 'procs': procs,
    'users_in_environ': sorted({l.split('=', 1)[1] for e in envs for l in e.split('\0')
                                if l.startswith('JUPYTERHUB_USER=')}),
    'package': umirobot_edu.__file__,
    'exists': {p: os.path.exists(p) for p in PATHS},
    'tmp': sorted(os.listdir('/tmp')), 'shm': sorted(os.listdir('/dev/shm')),
    'workspace': sorted(os.listdir(os.path.expanduser('~/umirobot-course'))),
}))
"""


def test_servers_are_sandboxed_apart(hub):
    state = Path(hub["state"])
    paths = [str(ROOT), str(state), str(state / "homes" / "bob"), str(state / "jupyterhub.sqlite"),
             str(state / "jupyterhub_cookie_secret"), "/home/bob", "/root"]
    seen = {}
    for user in USERS:
        code = f"PATHS = {paths!r}\n" + PROBE
        seen[user] = json.loads(run_code(hub, user, code).strip().splitlines()[-1])
    alice, bob = seen["alice"], seen["bob"]
    assert alice["uid"] != bob["uid"] and alice["uid"] >= 200000 and bob["uid"] >= 200000
    assert alice["home"] == "/home/alice" and alice["homes"] == ["alice"] and bob["homes"] == ["bob"]
    assert alice["cwd"].startswith("/home/alice")
    assert not any(alice["exists"][p] for p in paths if p not in ("/root",)), alice["exists"]
    # only alice's own processes: no hub, no proxy, nothing of bob's (and so not his token)
    assert alice["users_in_environ"] == ["alice"] and bob["users_in_environ"] == ["bob"]
    assert not any("jupyterhub " in p and "-f" in p for p in alice["procs"])
    assert not any("configurable-http-proxy" in p for p in alice["procs"])
    assert len(alice["procs"]) < 10, alice["procs"]
    # a private /tmp and /dev/shm each
    assert "marker-alice" in alice["tmp"] and "marker-bob" not in alice["tmp"]
    assert "marker-alice" in alice["shm"] and "marker-bob" not in alice["shm"]
    assert "marker-bob" in bob["tmp"] and "marker-alice" not in bob["tmp"]
    # the installed package, not the instructor's repository; the course workspace opened
    assert not alice["package"].startswith(str(ROOT))
    assert "index.ipynb" in alice["workspace"] and "lectures" in alice["workspace"]
    # the host sees alice's files owned by alice's own uid when the hub runs as root
    if os.geteuid() == 0:
        assert (state / "homes" / "alice").stat().st_uid == alice["uid"]


def test_alice_cannot_use_bobs_server_over_loopback_without_his_token(hub):
    bob_server = _api(hub, hub["tokens"]["bob"], "GET", "/hub/api/users/bob").json()["servers"][""]["url"]
    code = ("import urllib.request, urllib.error, os, json\n"
            f"url = 'http://127.0.0.1:{hub['port']}{bob_server}api/contents'\n"
            "req = urllib.request.Request(url, headers={'Authorization': 'token ' + os.environ['JUPYTERHUB_API_TOKEN']})\n"
            "try:\n    print(urllib.request.urlopen(req, timeout=10).status)\n"
            "except urllib.error.HTTPError as e:\n    print(e.code)\n")
    assert run_code(hub, "alice", code).strip() == "403"


LECTURE_08 = "lectures/08_dh_forward_kinematics.ipynb"
CHROMIUM_ARGS = ["--no-sandbox", "--disable-gpu", "--no-first-run", "--disable-background-networking",
                 "--disable-component-update", "--disable-sync"]


def test_two_browsers_log_in_and_open_lecture_08_in_jupyterlab(hub):
    """Item 3's first half: two real browsers at once, each in its own JupyterLab (not yet: run, viewer)."""
    import shutil

    try:
        from playwright.sync_api import sync_playwright
    except ImportError:
        sync_playwright = None
    chromium = shutil.which("chromium") or shutil.which("chromium-browser")
    require_tool(chromium is not None and sync_playwright is not None, "Chromium and Python Playwright",
                 "apt-get install -y chromium && pip install playwright")
    with sync_playwright() as p:
        browser = p.chromium.launch(executable_path=chromium, args=CHROMIUM_ARGS)
        try:
            pages = {}
            for user in USERS:  # two contexts: two separate browsers' cookies
                page = browser.new_context(viewport={"width": 1200, "height": 800}).new_page()
                page.goto(f"{hub['url']}/hub/login")
                page.fill("input[name=username]", user)
                page.fill("input[name=password]", hub["password"])
                page.click("#login_submit, input[type=submit], button[type=submit]")
                page.wait_for_url(re.compile(rf".*/user/{user}/lab.*"), timeout=START_TIMEOUT_S * 1000)
                pages[user] = page
            t0 = time.monotonic()
            for user, page in pages.items():
                page.goto(f"{hub['url']}/user/{user}/lab/tree/{LECTURE_08}")
            for user, page in pages.items():
                # the notebook's first markdown cell, rendered by JupyterLab
                page.wait_for_selector(".jp-Notebook .jp-Cell", timeout=90_000)
                page.wait_for_selector(f"li.lm-TabBar-tab[title*='08_dh_forward_kinematics']", timeout=30_000)
            FIGURES["lecture 08 open in JupyterLab s"] = time.monotonic() - t0
            # alice's browser is refused bob's JupyterLab (JupyterHub's 403 page, after its OAuth round trip)
            reply = pages["alice"].goto(f"{hub['url']}/user/bob/lab")
            assert reply.status == 403, (reply.status, pages["alice"].url)
            assert pages["alice"].locator(".jp-Notebook").count() == 0
        finally:
            browser.close()


def test_ctrl_c_stops_hub_proxy_and_servers_leaving_no_process(hub):
    import psutil

    proc = hub["proc"]
    assert proc.poll() is None
    tree = psutil.Process(proc.pid).children(recursive=True)
    names = {p.name() for p in tree}
    assert "bwrap" in names and any("node" in n or "configurable" in n for n in names), names
    t0 = time.monotonic()
    proc.send_signal(signal.SIGINT)
    out, _ = proc.communicate(timeout=90)
    FIGURES["shutdown s"] = time.monotonic() - t0
    assert proc.returncode == 0, out
    assert "no process left" in out
    deadline = time.monotonic() + 10
    while any(p.is_running() and p.status() != psutil.STATUS_ZOMBIE for p in tree) and time.monotonic() < deadline:
        time.sleep(0.1)
    left = [p for p in tree if p.is_running() and p.status() != psutil.STATUS_ZOMBIE]
    assert left == [], [(p.pid, p.name()) for p in left]
    # nothing anywhere still runs from the hub's state folder
    for p in psutil.process_iter(["cmdline"]):
        assert str(hub["state"]) not in " ".join(p.info["cmdline"] or []), p
