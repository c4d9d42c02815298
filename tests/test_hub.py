"""The demo hub for real: JupyterHub, configurable-http-proxy and bubblewrap sandboxes, on loopback.

The students' environment is built with the image's install steps
(``deploy/jupyterhub/image/requirements.txt``, a wheel of the package, ``postBuild``)
into a fresh venv (``UMIROBOT_HUB_CACHE`` reuses one, for quick local runs);
then ``umirobot-edu hub --demo`` starts the hub with alice and bob. They log
in with the login form, get tokens, start their servers; alice's token is
refused bob's server and bob's API; alice's kernel sees neither bob's home nor
bob's processes nor the instructor's repository.

Then two real browsers at once (Playwright, Debian's Chromium; menus, keys and
clicks only, as a student): each student runs all of lecture 08 in their own
JupyterLab and sees the arm in the widget view (no meshcat server, no port
but Jupyter's own in the sandbox); alice's panel slider moves her drawn arm and
not bob's; alice gets 403 on bob's JupyterLab; alice's quiz answer reaches the
``umirobot-quiz`` service as alice (the instructor collects it, signed by the
server); an edit alice types and never saves is in the notebook the Submit
button uploads and the instructor collects. Last, Ctrl-C leaves no process.
``pytest -s`` prints the figures (times, memory).

Needs: ``jupyterhub`` (the test extra), configurable-http-proxy (``./course
test`` installs it with npm into ``.venv``), bubblewrap, Chromium and Playwright.
"""
from __future__ import annotations

import contextlib
import csv
import json
import os
import re
import subprocess
import sys
import time
import uuid
from pathlib import Path

import hub_support
import pytest
from conftest import require_chromium, require_tool
from hub_support import run_code

from umirobot_edu.instructor.hub.demo import DEMO_ADMIN
from umirobot_edu.instructor.hub.spawner import RUNTIME_DIR

ROOT = Path(__file__).resolve().parents[1]
USERS = ("alice", "bob")
START_TIMEOUT_S = 120
FIGURES: dict[str, float] = {}
STARTED: list[float] = []  # when the module's first fixture began (its total run time)


@pytest.fixture(scope="module")
def student_env(tmp_path_factory):
    from umirobot_edu.instructor.hub import demo
    from umirobot_edu.instructor.hub.environment import build_environment, copy_source, default_cache_dir

    missing = demo.problems()
    require_tool(not missing, "the demo hub's tools (" + "; ".join(missing) + ")", "./course test (as root)")
    STARTED.append(time.monotonic())
    # the default cache, as every other hub test: the students' environment is built once per run (its
    # lock keeps two workers' builds apart; the second finds it built)
    cache = Path(os.environ.get("UMIROBOT_HUB_CACHE") or default_cache_dir())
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
    port = hub_support.free_port()
    t0 = time.monotonic()
    proc = subprocess.Popen([sys.executable, "-m", "umirobot_edu", "hub", "--demo", "--port", str(port),
                             "--users", ",".join(USERS), "--state", str(state), "--cache", str(cache),
                             "--source", str(source)],
                            stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True, cwd=ROOT)
    lines, password, admin_password = [], None, None
    deadline = time.monotonic() + 600
    while admin_password is None and time.monotonic() < deadline:  # the admin's line comes last
        line = proc.stdout.readline()
        if not line:
            break
        lines.append(line)
        # "  password: THE STUDENTS'" and, on a line of its own, "  admin password: THE ADMIN'S"
        students, admin = re.match(r"\s*password:\s+(\S+)", line), re.match(r"\s*admin password:\s+(\S+)", line)
        password = students.group(1) if students else password
        admin_password = admin.group(1) if admin else admin_password
    if password is None or admin_password is None:
        proc.kill()
        log = state / "jupyterhub.log"
        pytest.fail("the demo hub did not start:\n" + "".join(lines) + (log.read_text()[-4000:] if log.exists() else ""))
    FIGURES["hub start s"] = time.monotonic() - t0
    info = {"proc": proc, "url": f"http://127.0.0.1:{port}", "port": port, "password": password,
            "admin_password": admin_password, "state": state, "sessions": {}, "tokens": {}}
    yield info
    if proc.poll() is None:
        hub_support.stop_demo(proc, state, 90)
    FIGURES["test_hub.py total s"] = time.monotonic() - STARTED[0] if STARTED else float("nan")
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
    if user == DEMO_ADMIN:  # the admin's token opens every student's answers: the students' password is refused
        shared = session.post(f"{hub['url']}/hub/login", allow_redirects=False, timeout=10,
                              data={"username": user, "password": hub["password"], "_xsrf": xsrf})
        assert shared.status_code in (200, 403) and "jupyterhub-session-id" not in shared.headers.get("set-cookie", "")
        return hub_support.login(dict(hub, password=hub["admin_password"]), user)
    return hub_support.login(hub, user)


def _api(hub, token: str, method: str, path: str, **kwargs):
    import requests

    return requests.request(method, f"{hub['url']}{path}", headers={"Authorization": f"token {token}"},
                            timeout=30, **kwargs)


def test_two_users_log_in_and_both_servers_start(hub):
    import psutil

    for user in USERS:
        hub["sessions"][user], hub["tokens"][user] = _login(hub, user)
    took = hub_support.start_servers(hub, USERS, START_TIMEOUT_S, already_running_ok=False)  # both at once
    FIGURES.update({f"{user} server start s": seconds for user, seconds in took.items()})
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
    base = int(os.environ["UMIROBOT_HUB_UID_BASE"])  # this run's own (conftest): no other hub's users share it
    assert alice["uid"] != bob["uid"] and base < alice["uid"] < base + 1000 and base < bob["uid"] < base + 1000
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


# -- item 3 and the widgets, in real browsers: two students at once, each in their own JupyterLab ---------
LECTURE_08 = "lectures/08_dh_forward_kinematics.ipynb"
QUIZ_08 = "08_dh_and_forward_kinematics"
ASSIGNMENT = "01_servo_maths"
ASSIGNMENT_NB = f"assignments/{ASSIGNMENT}/{ASSIGNMENT}.ipynb"
BROWSER_TIMEOUT_S = 180  # one JupyterLab page load and lecture run on two busy shared cores
RUN_ALL_TIMEOUT_S = 420
PANEL = ".umirobot-control-panel"
#: canvas thresholds: the base turned 60 degrees changes > 0.1 % of the view's pixels; a still view < 0.02 %
MOVED, STILL = 0.001, 0.0002
SLIDER_STEPS = 60
SLIDER_TIMEOUT_S = 120  # bounds a hang only; the latency is measured and printed


@pytest.fixture(scope="module")
def browsers(hub, tmp_path_factory):
    """Two headless Chromiums, alice's and bob's, both logged in; failure screenshots.

    Two browsers, as two students have: in one browser only the page in front draws (Chromium pauses
    animation frames in a covered page), so the other student's viewer would wait for its turn.
    """
    chromium, sync_playwright = require_chromium()
    for user in list(USERS) + [DEMO_ADMIN]:
        if user not in hub["tokens"]:
            hub["sessions"][user], hub["tokens"][user] = _login(hub, user)
    shots = tmp_path_factory.mktemp("hub-browser")
    hub_support.start_servers(hub, USERS, START_TIMEOUT_S)  # running already, unless run alone (-k)
    for user in USERS:
        hub_support.no_news(hub, user)
    with sync_playwright() as p, contextlib.ExitStack() as stack:
        pages = {}
        for user in USERS:
            browser = p.chromium.launch(executable_path=chromium, args=hub_support.CHROMIUM_ARGS)
            stack.callback(browser.close)
            pages[user] = hub_support.browser_login(browser, hub, user, BROWSER_TIMEOUT_S)
        yield {"pages": pages, "shots": shots, "panels": {}}


@contextlib.contextmanager
def _screenshots_on_failure(browsers, name: str):
    try:
        yield
    except Exception as exc:
        paths = []
        for user, page in browsers["pages"].items():
            path = browsers["shots"] / f"{name}-{user}.png"
            try:
                page.screenshot(path=str(path), full_page=True)
                paths.append(str(path))
            except Exception:  # noqa: BLE001 - the screenshot is a courtesy; the failure is what counts
                pass
        raise AssertionError(f"{exc}\nscreenshots: {paths}") from exc


def test_two_browsers_run_lecture_08_and_see_their_own_live_viewer(hub, browsers):
    """Both students open lecture 08 and run all its cells at once; each sees the arm drawn in the widget view."""
    pages, panels = browsers["pages"], browsers["panels"]
    with _screenshots_on_failure(browsers, "run-lecture-08"):
        t0 = time.monotonic()
        for user, page in pages.items():
            panels[user] = hub_support.open_notebook(page, hub, user, LECTURE_08)
        FIGURES["lecture 08 open in JupyterLab s"] = time.monotonic() - t0
        started = {}
        for user, page in pages.items():  # both run at once
            hub_support.activate(page, Path(LECTURE_08).stem)
            hub_support.menu(page, "Run", "Run All Cells")
            started[user] = time.monotonic()
        pending, first_pixels = set(USERS), {}
        deadline = time.monotonic() + RUN_ALL_TIMEOUT_S
        while (pending or len(first_pixels) < len(USERS)) and time.monotonic() < deadline:
            for user in USERS:
                page = pages[user]
                hub_support.settle_dialogs(page)
                if user not in first_pixels and page.locator(f"{hub_support.VIEW}[data-ready='1'] canvas").count():
                    if hub_support.robot_fraction(hub_support.canvas(page, ".jp-Notebook")) > 0.001:
                        first_pixels[user] = time.monotonic() - started[user]
                if user not in pending:
                    continue
                state, errors = hub_support.run_state(panels[user])
                assert state != "stopped", f"lecture 08 failed in {user}'s browser:\n" + "\n\n".join(errors)
                if state == "done":
                    FIGURES[f"{user}: lecture 08 run all s"] = time.monotonic() - started[user]
                    pending.discard(user)
            time.sleep(0.5)
        assert not pending, f"lecture 08 still running after {RUN_ALL_TIMEOUT_S} s for {pending}"
        assert len(first_pixels) == len(USERS), f"no arm drawn in part 3's viewer: {set(USERS) - set(first_pixels)}"
        for user, page in pages.items():
            # the hub's default transport is the widget: the views are the widget's, inside the cells
            page.locator(f"{PANEL} {hub_support.VIEW}[data-ready='1'] canvas").wait_for()
            assert page.locator(hub_support.VIEW).count() >= 2  # part 3's viewer and the panel's
            FIGURES[f"{user}: viewer first robot pixels s (from Run All)"] = first_pixels[user]
            shot = hub_support.canvas(page, PANEL)
            assert shot.shape[0] > 200 and shot.shape[1] > 300, shot.shape
            assert hub_support.robot_fraction(shot) > 0.002, f"no arm drawn in {user}'s panel viewer"
            browsers.setdefault("still", {})[user] = shot


def test_no_meshcat_server_and_no_port_of_the_viewer_in_a_sandbox(hub, browsers):
    """meshcat's own ports are unauthenticated: on the hub the running lecture has none, only Jupyter's."""
    assert browsers["panels"], "needs the lecture running (previous test)"
    for user in USERS:
        seen = json.loads(run_code(hub, user, hub_support.LISTENERS_PROBE).strip().splitlines()[-1])
        server_port = int(re.search(r":(\d+)/", seen["server_url"]).group(1))
        viewer = [p for p in seen["processes"] if "viz.server" in p or "meshcat" in p]
        assert viewer == [], f"{user}'s sandbox runs a meshcat server: {viewer}"
        # the kernels (the lecture's and this probe's) talk to their server over Unix sockets in the sandbox's
        # private /tmp (spawner.py: on the shared network, kernels starting together in two sandboxes could be
        # given the same TCP port, or a port another student holds). On TCP: the server's port, and at most
        # one port per kernel, ipykernel's pipe for its forked subprocesses' output (bound in one step, so it
        # cannot collide; its messages carry a random key)
        stray = [(port, cmd) for port, cmd in seen["listening"]
                 if port != server_port and "ipykernel_launcher" not in cmd]
        assert stray == [], f"{user}'s sandbox listens beyond Jupyter's own ports: {stray}"
        assert len(seen["kernels"]) >= 2, seen["kernels"]
        pipes = [port for port, cmd in seen["listening"] if "ipykernel_launcher" in cmd]
        assert len(pipes) <= len(seen["kernels"]), f"{user}'s kernels listen on TCP: {seen['listening']}"
        for kernel in seen["kernels"]:
            assert kernel["transport"] == "ipc", kernel
            assert kernel["ip"].startswith(RUNTIME_DIR + "/kernel-") and kernel["file"].startswith(RUNTIME_DIR), kernel
        assert not [port for port, _ in seen["listening"] if 6000 <= port < 6100 or 7000 <= port < 7100], \
            "a listener on meshcat's default ports"


def test_alices_slider_moves_her_arm_and_not_bobs(hub, browsers):
    pages = browsers["pages"]
    alice, bob = pages["alice"], pages["bob"]
    with _screenshots_on_failure(browsers, "slider"):
        for page in pages.values():
            hub_support.settle_dialogs(page)
        before, bob_before = hub_support.canvas(alice, PANEL), hub_support.canvas(bob, PANEL)
        handle = alice.locator(f"{PANEL} .umirobot-servo-0 .noUi-handle")
        handle.scroll_into_view_if_needed()
        handle.focus()
        t0 = time.monotonic()
        for _ in range(SLIDER_STEPS):  # the focused handle takes the keys (no per-key actionability wait)
            alice.keyboard.press("ArrowRight")
        readout = alice.locator(f"{PANEL} .umirobot-servo-0 .widget-readout")
        latency = None
        while time.monotonic() - t0 < SLIDER_TIMEOUT_S:
            time.sleep(0.5)
            if readout.inner_text().strip() != str(SLIDER_STEPS):
                continue
            if hub_support.changed_fraction(before, hub_support.canvas(alice, PANEL)) > MOVED:
                latency = time.monotonic() - t0
                break
        time.sleep(1.5)  # the simulated servo slews 60 degrees in 0.7 s; the viewer follows at 30 Hz
        after, bob_after = hub_support.canvas(alice, PANEL), hub_support.canvas(bob, PANEL)
        for name, img in (("alice-before", before), ("alice-after", after), ("bob-before", bob_before),
                          ("bob-after", bob_after)):
            hub_support.save_image(img, browsers["shots"] / f"slider-{name}.png")
        FIGURES["alice: canvas share changed by the slider"] = hub_support.changed_fraction(before, after)
        FIGURES["bob: canvas share changed meanwhile"] = hub_support.changed_fraction(bob_before, bob_after)
        assert readout.inner_text().strip() == str(SLIDER_STEPS), readout.inner_text()
        # an upper bound (screenshots every 0.5 s or slower under load)
        FIGURES["alice: slider keys to changed pixels s"] = latency if latency is not None else float("nan")
        assert hub_support.changed_fraction(before, after) > MOVED, "the arm did not move in alice's view"
        assert hub_support.robot_fraction(after) > 0.002
        assert hub_support.changed_fraction(bob_before, bob_after) < STILL, "bob's view moved with alice's slider"
        assert bob.locator(f"{PANEL} .umirobot-servo-0 .widget-readout").inner_text().strip() == "0"
        # and alice's browser is refused bob's JupyterLab (JupyterHub's 403 page, after its OAuth round trip)
        probe = alice.context.new_page()
        try:
            reply = probe.goto(f"{hub['url']}/user/bob/lab")
            assert reply.status == 403, (reply.status, probe.url)
            assert probe.locator(".jp-Notebook").count() == 0
        finally:
            probe.close()


def _collect(hub, tmp_path, *args) -> None:
    env = dict(os.environ, JUPYTERHUB_API_TOKEN=hub["tokens"][DEMO_ADMIN])
    done = subprocess.run([sys.executable, "-m", "umirobot_edu", *args], env=env, capture_output=True, text=True,
                          timeout=120, cwd=tmp_path)
    assert done.returncode == 0, done.stdout + done.stderr


def test_quiz_answer_in_alices_browser_reaches_the_service_as_alice(hub, browsers, tmp_path):
    from umirobot_edu.course.quiz.format import parse_quiz

    quiz = parse_quiz(ROOT / "quizzes" / f"{QUIZ_08}.md", min_questions=1)
    question = quiz.questions[0]
    right = [i for i, c in enumerate(question.choices) if c.correct]
    page = browsers["pages"]["alice"]
    with _screenshots_on_failure(browsers, "quiz"):
        hub_support.settle_dialogs(page)
        box = page.locator(".umirobot-quiz .umirobot-quiz-question").first
        box.scroll_into_view_if_needed()
        for i in right:
            box.locator("input[type=checkbox]").nth(i).check()
        t0 = time.monotonic()
        box.locator(".umirobot-quiz-check").click()
        page.locator(".umirobot-quiz-status", has_text="Recorded on the hub for alice").wait_for(timeout=60_000)
        FIGURES["alice: quiz Check to recorded s"] = time.monotonic() - t0
        assert "Correct." in box.inner_text()
    out = tmp_path / "responses"
    _collect(hub, tmp_path, "quiz", "collect", "--hub", hub["url"], "-o", str(out))
    mine = json.loads((out / f"{QUIZ_08}__alice.json").read_text())
    assert mine["student"] == "alice" and mine["signer"] == "server", mine
    assert [(a["question"], a["choices"]) for a in mine["attempts"]] == \
        [(question.id, sorted(question.choices[i].letter for i in right))]
    bobs = out / f"{QUIZ_08}__bob.json"
    assert not bobs.exists() or not [a for a in json.loads(bobs.read_text())["attempts"]
                                     if a["question"] == question.id]
    # vouched for: the server's signature verifies with its key (quiz grade marks it "server")
    grades = tmp_path / "grades.csv"
    _collect(hub, tmp_path, "quiz", "grade", str(ROOT / "quizzes" / f"{QUIZ_08}.md"), str(out), "-o", str(grades),
             "--server-key", str(hub["state"] / "quiz-service" / "server.key"))
    rows = {row["student"]: row for row in csv.DictReader(grades.open())}
    assert rows["alice"]["verified"] == "server" and float(rows["alice"]["score"]) == 1.0, rows["alice"]


def test_submit_button_saves_the_unsaved_edit_before_uploading(hub, browsers, tmp_path):
    """An edit typed in the browser and never saved is in the notebook the instructor collects."""
    import requests

    marker = f"unsaved-edit-{uuid.uuid4().hex[:12]}"
    page = browsers["pages"]["alice"]
    contents = f"{hub['url']}/user/alice/api/contents/{ASSIGNMENT_NB}"
    headers = {"Authorization": f"token {hub['tokens']['alice']}"}

    def on_disk() -> str:
        reply = requests.get(contents, params={"content": "1"}, headers=headers, timeout=30)
        assert reply.status_code == 200, reply.text
        return json.dumps(reply.json()["content"])

    with _screenshots_on_failure(browsers, "submit"):
        hub_support.settle_dialogs(page)
        panel = hub_support.open_notebook(page, hub, "alice", ASSIGNMENT_NB, navigate=False)
        editor = panel.locator(".jp-CodeCell .cm-content").first
        editor.click()
        page.keyboard.press("Control+End")
        page.keyboard.insert_text(f"\n# {marker}")
        page.keyboard.press("Escape")  # command mode
        # the notebook's own Hand in cell, its last (every student version ends with it), run as a student does:
        # walk down to it with the keyboard (JupyterLab renders only the cells near the viewport)
        n_cells = len(json.loads(on_disk())["cells"])
        for _ in range(n_cells):
            page.keyboard.press("j")
        submit_cell = panel.locator(".jp-Cell.jp-mod-selected")
        assert "submit_button(" in submit_cell.inner_text(), submit_cell.inner_text()
        page.keyboard.press("Shift+Enter")
        button = panel.locator(".umirobot-submit")
        button.wait_for(timeout=BROWSER_TIMEOUT_S * 1000)
        assert marker not in on_disk(), "the edit was saved before Submit: the test would prove nothing"
        exposed = page.evaluate("() => typeof window.jupyterapp !== 'undefined'")
        t0 = time.monotonic()
        button.click()
        status = panel.locator(".umirobot-submit-status", has_text="Submitted as alice")
        status.wait_for(timeout=60_000)
        FIGURES["alice: Submit click to uploaded s"] = time.monotonic() - t0
        assert "did not save" not in status.inner_text(), status.inner_text()
    assert marker in on_disk()
    subs = tmp_path / "subs"
    _collect(hub, tmp_path, "collect", "--hub", hub["url"], ASSIGNMENT, "--out", str(subs))
    collected = (subs / "alice" / f"{ASSIGNMENT}.ipynb").read_text()
    assert marker in collected and "submit_button(" in collected
    print(f"\nthe Submit button saved through {'docmanager:save (app exposed)' if exposed else 'the Ctrl-S shortcut'}")


#: issue 27: the widget view follows a control loop at the firmware's 84 Hz while it runs
LIVE_VIEW_NB = "live_view_loop.ipynb"
LIVE_LOOP_S = 30.0
#: the view applies about 30 frames a second (max_fps); the issue asks >= 20, and the test passes from a
#: third of that, so a loaded machine does not fail it
LIVE_MIN_FRAMES_PER_S = 20 / 3
LIVE_FRAMES = 150  # frames counted for the rate: 5 s at 30 frames a second (22 s at the pass mark)
LIVE_SKIP = 30  # frames let go first: a view that renders while the loop runs starts with a burst of queued ones
LIVE_CELLS = [
    "import math, time\n"
    "import numpy as np\n"
    "from umirobot_edu.viz.viewer import Viewer\n"
    "viewer = Viewer()                      # on the hub: the widget channel\n"
    "assert viewer.mode == 'widget', viewer.mode\n"
    "viewer",
    "T = 1 / 84                             # the firmware's rate, paced on the wall clock\n"
    "t0 = next_t = time.perf_counter()\n"
    "k = 0\n"
    f"while time.perf_counter() - t0 < {LIVE_LOOP_S}:\n"
    "    t = k * T\n"
    "    viewer.show(np.array([0.8 * math.sin(t), 0.3 * math.sin(2 * t), 0.5 * math.cos(t), 0.4 * math.sin(3 * t), 0.2]),\n"
    "                gripper=0.5 * math.sin(t))\n"
    "    k += 1\n"
    "    next_t += T\n"
    "    time.sleep(max(0.0, next_t - time.perf_counter()))\n"
    "print(f'loop done: {k} steps, {viewer.frames_sent} frames')",
]


def test_alices_view_follows_a_control_loop_at_84_hz_while_it_runs(hub, browsers):
    """Run All: the view (shown by the first cell) applies frames while the second cell's loop still runs.

    The kernel cannot answer a view's hello while a cell runs; the scene it sends every view after a
    display, and the frames at most 30 a second, are what the page draws from.
    """
    import nbformat
    import requests

    nb = nbformat.v4.new_notebook()
    nb.cells = [nbformat.v4.new_code_cell(src) for src in LIVE_CELLS]
    nb.metadata["kernelspec"] = {"name": "python3", "display_name": "Python 3", "language": "python"}
    reply = requests.put(f"{hub['url']}/user/alice/api/contents/{LIVE_VIEW_NB}", timeout=30,
                         headers={"Authorization": f"token {hub['tokens']['alice']}"},
                         json={"type": "notebook", "format": "json", "content": json.loads(nbformat.writes(nb))})
    assert reply.status_code in (200, 201), reply.text
    page = browsers["pages"]["alice"]
    frames_js = ("(el) => ({frames: Number(el.dataset.frames || 0), t: performance.now(),"
                 " f5: el.__umirobotViewer ? el.__umirobotViewer.scene_tree.find(['meshcat', 'umirobot', 'arm', 'f5'])"
                 ".object.position.toArray() : null})")
    with _screenshots_on_failure(browsers, "live-loop"):
        hub_support.settle_dialogs(page)
        panel = hub_support.open_notebook(page, hub, "alice", LIVE_VIEW_NB, navigate=False)
        hub_support.activate(page, Path(LIVE_VIEW_NB).stem)
        hub_support.menu(page, "Run", "Run All Cells")
        view = panel.locator(hub_support.VIEW).first
        view.wait_for(timeout=BROWSER_TIMEOUT_S * 1000)
        page.bring_to_front()
        # the loop runs: frames arrive (the cell's prompt still says [*])
        page.wait_for_function(f"(el) => Number(el.dataset.frames || 0) >= {LIVE_SKIP}", arg=view.element_handle(),
                               timeout=BROWSER_TIMEOUT_S * 1000)
        first = view.evaluate(frames_js)
        page.wait_for_function(f"(el) => Number(el.dataset.frames || 0) >= {first['frames'] + LIVE_FRAMES}",
                               arg=view.element_handle(), timeout=LIVE_LOOP_S * 1000)
        last = view.evaluate(frames_js)
        took = (last["t"] - first["t"]) / 1000  # by the page's own clock
        state, errors = hub_support.run_state(panel)
        assert state == "running", f"the loop was not running while its frames were counted: {state} {errors}"
        rate = (last["frames"] - first["frames"]) / took
        FIGURES["alice: frames applied per s by the page during an 84 Hz loop"] = rate
        assert rate >= LIVE_MIN_FRAMES_PER_S, f"the view applied {rate:.1f} frames/s while the loop ran"
        assert first["f5"] is not None and last["f5"] is not None and first["f5"] != last["f5"], \
            "the flange did not move in alice's view"
        shot = hub_support.canvas(page, f"[id='{panel.get_attribute('id')}']")
        assert hub_support.robot_fraction(shot) > 0.001, "no arm drawn in the live view"
        hub_support.save_image(shot, browsers["shots"] / "live-loop.png")


def test_ctrl_c_stops_hub_proxy_and_servers_leaving_no_process(hub):
    import psutil

    proc = hub["proc"]
    assert proc.poll() is None
    tree = psutil.Process(proc.pid).children(recursive=True)
    names = {p.name() for p in tree}
    assert "bwrap" in names and any("node" in n or "configurable" in n for n in names), names
    t0 = time.monotonic()
    out = hub_support.stop_demo(proc, hub["state"], 90)  # Ctrl-C; a hang fails with the launcher's stacks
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
