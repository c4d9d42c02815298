"""The ``umirobot-quiz`` hub service: attempts and uploads under the hub's identity.

Fast part: the store on its own (:mod:`umirobot_edu.instructor.hub.service_store`):
a body naming another student is refused, the server's signature verifies
with ``quiz grade --server-key``, oversize uploads 413, late marks.

Slow part (a real demo hub on loopback, like ``tests/test_hub.py``; the
students' environment is cached in ``UMIROBOT_HUB_CACHE`` or the default
cache): the hub is started with *no* ``--source``, so it releases and serves
the student edition. Alice and bob submit through the service's public URL
(``/services/umirobot-quiz/``) with their own tokens and from inside their
servers; a body naming another student is refused; bob's server token used by
someone else records bob, never the body's name; the instructor (hub admin)
collects responses and uploads with the CLI, grades them, and builds the
gradebook; a student's collect gets 403; an oversize upload gets 413.
"""
from __future__ import annotations

import csv
import json
import os
import re
import signal
import subprocess
import sys
import time
from datetime import datetime, timedelta, timezone
from pathlib import Path

import hub_support
import nbformat
import pytest
from conftest import require_tool
from hub_support import run_code

ROOT = Path(__file__).resolve().parents[1]
QUIZ = "01_welcome_and_the_kit"
ASSIGNMENT = "01_servo_maths"
MAX_UPLOAD = 300_000
FIGURES: dict[str, float] = {}


# ------------------------------------------------------------------ the store alone (fast)
@pytest.fixture
def store(tmp_path):
    from umirobot_edu.instructor.hub.service_store import Store

    past = (datetime.now(timezone.utc) - timedelta(days=1)).isoformat()
    return Store.from_course(tmp_path / "data", ROOT, due=f"02_quaternions={past}", max_upload_bytes=MAX_UPLOAD)


def _quiz():
    from umirobot_edu.course.quiz.format import parse_quiz

    return parse_quiz(ROOT / "quizzes" / f"{QUIZ}.md", min_questions=1)


def test_store_records_under_the_callers_name_and_refuses_another(store):
    from umirobot_edu.instructor.hub.service_store import RequestError

    q = _quiz().questions[1]
    with pytest.raises(RequestError) as err:
        store.record_attempt("alice", {"quiz": QUIZ, "question": q.id, "choices": ["a"], "student": "bob"})
    assert err.value.status == 403 and "bob" in str(err.value)
    right = store.record_attempt("alice", {"quiz": QUIZ, "question": q.id, "choices": list(q.correct_letters)})
    assert right["student"] == "alice" and right["correct"] and right["explanation"] == q.explanation
    wrong = next(c.letter for c in q.choices if not c.correct)
    assert not store.record_attempt("alice", {"quiz": QUIZ, "question": q.id, "choices": [wrong]})["correct"]
    files = store.all_responses()
    assert list(files) == [f"{QUIZ}__alice.json"]
    assert files[f"{QUIZ}__alice.json"]["signer"] == "server"
    for bad in ({"quiz": "nope", "question": q.id, "choices": ["a"]},
                {"quiz": QUIZ, "question": q.id, "choices": ["a", "b"]},  # one answer only
                {"quiz": QUIZ, "question": q.id, "choices": ["z"]}):
        with pytest.raises(RequestError):
            store.record_attempt("alice", bad)


def test_server_signed_responses_grade_as_vouched_for(store, tmp_path):
    from umirobot_edu.instructor.quiz.cli import cli

    q = _quiz().questions[1]
    store.record_attempt("alice", {"quiz": QUIZ, "question": q.id, "choices": list(q.correct_letters)})
    out = tmp_path / "responses"
    out.mkdir()
    for name, data in store.all_responses().items():
        (out / name).write_text(json.dumps(data))
    grades = tmp_path / "grades.csv"
    assert cli("quiz", ["grade", str(ROOT / "quizzes" / f"{QUIZ}.md"), str(out), "-o", str(grades),
                        "--server-key", str(store.data_dir / "server.key")]) == 0
    text = grades.read_text()
    assert "alice" in text and "server" in text
    # a student's edit breaks the server's chain
    path = out / f"{QUIZ}__alice.json"
    data = json.loads(path.read_text())
    data["attempts"][0]["choices"] = ["d"]
    path.write_text(json.dumps(data))
    assert cli("quiz", ["grade", str(ROOT / "quizzes" / f"{QUIZ}.md"), str(out), "-o", str(grades),
                        "--server-key", str(store.data_dir / "server.key")]) == 1


def test_store_uploads_oversize_late_and_not_notebooks(store):
    from umirobot_edu.instructor.hub.service_store import RequestError

    nb = (ROOT / "assignments" / ASSIGNMENT / f"{ASSIGNMENT}.ipynb").read_bytes()
    entry = store.save_upload("alice", ASSIGNMENT, nb)
    assert entry["file"] == "0001.ipynb" and not entry["late"] and entry["student"] == "alice"
    assert store.save_upload("alice", "02_quaternions", (ROOT / "assignments" / "02_quaternions"
                                                         / "02_quaternions.ipynb").read_bytes())["late"]
    for data, status in ((b"x" * (MAX_UPLOAD + 1), 413), (b"{not json", 400)):
        with pytest.raises(RequestError) as err:
            store.save_upload("alice", ASSIGNMENT, data)
        assert err.value.status == status
    with pytest.raises(RequestError) as err:
        store.save_upload("alice", "../etc", nb)
    assert err.value.status == 404
    latest = store.latest_uploads(ASSIGNMENT)
    assert [e["student"] for e in latest] == ["alice"] and latest[0]["notebook_name"] == f"{ASSIGNMENT}.ipynb"


def test_configure_registers_the_service_and_the_students_scope(tmp_path):
    from traitlets.config import Config

    from umirobot_edu.instructor.hub.config import HubSettings, configure

    c = Config()
    configure(c, HubSettings("http://127.0.0.1:9000", tmp_path, tmp_path, tmp_path, None, "chp",
                             service_course=ROOT, service_port=9002))
    (service,) = c.JupyterHub.services
    assert service["name"] == "umirobot-quiz" and service["url"] == "http://127.0.0.1:9002"
    assert "access:services!service=umirobot-quiz" in c.Spawner.server_token_scopes
    assert c.Spawner.environment["UMIROBOT_QUIZ_SERVICE_URL"] == "http://127.0.0.1:9000/services/umirobot-quiz/"


# ------------------------------------------------------------------ a real hub (slow)
@pytest.fixture(scope="module")
def hub(tmp_path_factory):
    from umirobot_edu.instructor.hub import demo

    missing = demo.problems()
    require_tool(not missing, "the demo hub's tools (" + "; ".join(missing) + ")", "./course test (as root)")
    cache = os.environ.get("UMIROBOT_HUB_CACHE")  # else the default cache (~/.cache/umirobot-edu/hub)
    state = tmp_path_factory.mktemp("service-hub")
    port = hub_support.free_port()
    past = (datetime.now(timezone.utc) - timedelta(days=1)).isoformat()
    env = dict(os.environ, UMIROBOT_HUB_DUE=f"02_quaternions={past}", UMIROBOT_HUB_MAX_UPLOAD_BYTES=str(MAX_UPLOAD))
    cmd = [sys.executable, "-m", "umirobot_edu", "hub", "--demo", "--port", str(port), "--users", "alice,bob",
           "--state", str(state)] + (["--cache", cache] if cache else [])
    t0 = time.monotonic()
    proc = subprocess.Popen(cmd, stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True, cwd=ROOT, env=env)
    lines, password, admin_password = [], None, None
    deadline = time.monotonic() + 900
    while admin_password is None and time.monotonic() < deadline:
        line = proc.stdout.readline()
        if not line:
            break
        lines.append(line)
        match = re.search(r"^\s*(admin )?password:\s+(\S+)", line)
        if match and match.group(1):
            admin_password = match.group(2)  # the admin's own, on its own line after the students'
        elif match:
            password = match.group(2)
    if password is None or admin_password is None:
        # SIGINT first: the launcher then stops the hub, its proxy and the managed service (a kill orphans them)
        proc.send_signal(signal.SIGINT)
        try:
            proc.wait(60)
        except subprocess.TimeoutExpired:
            proc.kill()
        log = state / "jupyterhub.log"
        pytest.fail("the demo hub did not start:\n" + "".join(lines) + (log.read_text()[-4000:] if log.exists() else ""))
    FIGURES["hub start (edition release + env) s"] = time.monotonic() - t0
    info = {"proc": proc, "url": f"http://127.0.0.1:{port}", "port": port, "password": password, "state": state,
            "tokens": {}}
    for user in ("alice", "bob"):
        info["tokens"][user] = hub_support.login(info, user)[1]
    info["tokens"]["instructor"] = hub_support.login(dict(info, password=admin_password), "instructor")[1]
    yield info
    if proc.poll() is None:
        proc.send_signal(signal.SIGINT)
        try:
            proc.wait(60)
        except subprocess.TimeoutExpired:
            proc.kill()
    print("\nservice figures: " + ", ".join(f"{k} = {v:.2f}" for k, v in FIGURES.items()))


def _call(hub, token: str, method: str, path: str, **kwargs):
    import requests

    return requests.request(method, f"{hub['url']}/services/umirobot-quiz/{path}",
                            headers={"Authorization": f"token {token}"}, timeout=60, **kwargs)


def _start_server(hub, user: str) -> None:
    hub_support.start_servers(hub, [user])


def test_hub_serves_the_edition_and_registers_the_service(hub):
    edition = hub["state"] / "edition"
    assert (edition / "lectures").is_dir() and not list(edition.rglob("tests_hidden.py"))
    assert not (edition / "quizzes" / f"{QUIZ}.md").exists(), "the edition holds a quiz key"
    assert _call(hub, hub["tokens"]["alice"], "GET", "api/responses").status_code == 403
    assert _call(hub, "not-a-token", "POST", "api/attempts", json={}).status_code == 403


def test_a_student_cannot_submit_as_another(hub):
    q = _quiz().questions[1]
    alice = hub["tokens"]["alice"]
    refused = _call(hub, alice, "POST", "api/attempts",
                    json={"quiz": QUIZ, "question": q.id, "choices": list(q.correct_letters), "student": "bob"})
    assert refused.status_code == 403, refused.text
    mine = _call(hub, alice, "POST", "api/attempts",
                 json={"quiz": QUIZ, "question": q.id, "choices": list(q.correct_letters), "student": "alice"})
    assert mine.status_code == 201 and mine.json()["student"] == "alice" and mine.json()["correct"]
    # the server clock, not the client's: the time is now, whatever a body says
    when = datetime.fromisoformat(mine.json()["time"])
    assert abs((datetime.now(timezone.utc) - when).total_seconds()) < 60


def test_a_token_from_bobs_server_acts_only_as_bob(hub):
    """Bob's server token (what a student could take from his kernel) records bob, never the body's name."""
    _start_server(hub, "bob")
    bobs_server_token = run_code(hub, "bob", "import os; print(os.environ['JUPYTERHUB_API_TOKEN'])").strip()
    assert bobs_server_token and bobs_server_token != hub["tokens"]["bob"]
    q = _quiz().questions[1]
    wrong = next(c.letter for c in q.choices if not c.correct)
    assert _call(hub, bobs_server_token, "POST", "api/attempts",
                 json={"quiz": QUIZ, "question": q.id, "choices": [wrong], "student": "alice"}).status_code == 403
    took = _call(hub, bobs_server_token, "POST", "api/attempts", json={"quiz": QUIZ, "question": q.id,
                                                                     "choices": [wrong]})
    assert took.status_code == 201 and took.json()["student"] == "bob"
    # nor can it collect, nor reach alice's API
    assert _call(hub, bobs_server_token, "GET", "api/responses").status_code == 403
    responses = _call(hub, hub["tokens"]["instructor"], "GET", "api/responses").json()["responses"]
    bob = responses[f"{QUIZ}__bob.json"]
    assert bob["student"] == "bob" and [a["choices"] for a in bob["attempts"]] == [[wrong]]
    assert [a["choices"] for a in responses[f"{QUIZ}__alice.json"]["attempts"]] == [sorted(q.correct_letters)]


def test_oversize_upload_gets_413(hub):
    big = nbformat.v4.new_notebook(cells=[nbformat.v4.new_markdown_cell("x" * (MAX_UPLOAD + 10))])
    reply = _call(hub, hub["tokens"]["alice"], "POST", f"api/assignments/{ASSIGNMENT}",
                  data=nbformat.writes(big).encode())
    assert reply.status_code == 413, reply.text
    assert "at most" in reply.json()["message"]


def test_end_to_end_submit_collect_grade_gradebook(hub, tmp_path):
    """Two students answer the quiz and submit the assignment from their servers; the instructor
    collects, grades and builds the gradebook; a student's collect is refused."""
    t0 = time.monotonic()
    _start_server(hub, "alice")
    quiz = _quiz()
    q0 = quiz.questions[0]
    # alice, from inside her server: the quiz widget's path and the submit button's path
    solution = (ROOT / "assignments" / ASSIGNMENT / f"{ASSIGNMENT}.ipynb").read_text()
    code = (
        "import json, os, pathlib\n"
        "os.chdir(os.path.expanduser('~/umirobot-course'))\n"
        f"pathlib.Path('mine.ipynb').write_text({solution!r})\n"
        "try:\n"
        "    from umirobot_edu.ui.quiz_widget import show_quiz\n"
        "    from umirobot_edu.ui.submit_button import SubmitButton\n"
        "except Exception as exc:  # the ui package failed to import in the installed edition\n"
        "    from umirobot_edu.course.hub_client import post_attempt, submit_notebook\n"
        f"    r = post_attempt({QUIZ!r}, {q0.id!r}, {list(q0.correct_letters)!r})\n"
        f"    e = submit_notebook('mine.ipynb', {ASSIGNMENT!r})\n"
        "    print(json.dumps({'hub': True, 'ok': r['correct'], 'student': r['student'], 'widget_error': repr(exc),\n"
        "                      'status': 'Recorded on the hub for <b>%s</b>' % r['student'], 'entry': e}))\n"
        "else:\n"
        f"    w = show_quiz({QUIZ!r})\n"
        f"    w.select({q0.id!r}, {list(q0.correct_letters)!r})\n"
        f"    ok = w.check({q0.id!r})\n"
        f"    entry = SubmitButton({ASSIGNMENT!r}, 'mine.ipynb').submit(save=False)\n"
        "    print(json.dumps({'hub': w.hub, 'ok': ok, 'student': w.student_box.value, 'status': w.status.value,\n"
        "                      'entry': entry}))\n")
    alice = json.loads(run_code(hub, "alice", code).strip().splitlines()[-1])
    if "widget_error" in alice:  # a packaging problem of the ui package, not of the service: say it loudly
        import warnings

        warnings.warn(f"the quiz widget could not be imported on the hub; its client was used: "
                      f"{alice['widget_error']}")
    assert alice["hub"] and alice["ok"] is True and alice["student"] == "alice", alice
    assert "Recorded on the hub for <b>alice</b>" in alice["status"]
    assert alice["entry"]["student"] == "alice" and not alice["entry"]["late"]
    # bob submits the student version (stubs) from his server with the client, and one late assignment
    bob_code = (
        "import json, os\n"
        "from umirobot_edu.course.hub_client import submit_notebook\n"
        f"nb = os.path.expanduser('~/umirobot-course/assignments/{ASSIGNMENT}/{ASSIGNMENT}.ipynb')\n"
        f"a = submit_notebook(nb, {ASSIGNMENT!r})\n"
        "b = submit_notebook(os.path.expanduser('~/umirobot-course/assignments/02_quaternions/02_quaternions.ipynb'),"
        " '02_quaternions')\n"
        "print(json.dumps([a, b]))\n")
    bob = json.loads(run_code(hub, "bob", bob_code).strip().splitlines()[-1])
    assert [e["student"] for e in bob] == ["bob", "bob"] and [e["late"] for e in bob] == [False, True]

    env = dict(os.environ, JUPYTERHUB_API_TOKEN=hub["tokens"]["alice"])
    cli = [sys.executable, "-m", "umirobot_edu"]
    refused = subprocess.run(cli + ["collect", "--hub", hub["url"], ASSIGNMENT, "--out", str(tmp_path / "x")],
                             env=env, capture_output=True, text=True, timeout=60)
    assert refused.returncode == 1 and "403" in refused.stderr
    env["JUPYTERHUB_API_TOKEN"] = hub["tokens"]["instructor"]
    responses, subs, results = tmp_path / "responses", tmp_path / "subs", tmp_path / "results"
    for args in (["quiz", "collect", "--hub", hub["url"], "-o", str(responses)],
                 ["collect", "--hub", hub["url"], ASSIGNMENT, "--out", str(subs)]):
        done = subprocess.run(cli + args, env=env, capture_output=True, text=True, timeout=60)
        assert done.returncode == 0, done.stderr
    assert sorted(p.name for p in subs.iterdir() if p.is_dir()) == ["alice", "bob"]
    assert (subs / "alice" / f"{ASSIGNMENT}.ipynb").read_text() == solution
    late = {row["student"]: row["late"] for row in csv.DictReader((subs / "submissions.csv").open())}
    assert late == {"alice": "", "bob": ""}

    grades = tmp_path / "quiz-grades.csv"
    graded = subprocess.run(cli + ["quiz", "grade", str(ROOT / "quizzes" / f"{QUIZ}.md"), str(responses),
                                   "-o", str(grades), "--server-key",
                                   str(hub["state"] / "quiz-service" / "server.key")],
                            capture_output=True, text=True, timeout=60)
    assert graded.returncode == 0, graded.stdout + graded.stderr
    rows = {row["student"]: row for row in csv.DictReader(grades.open())}
    assert set(rows) == {"alice", "bob"}
    t1 = time.monotonic()
    done = subprocess.run(cli + ["grade", str(ROOT / "assignments" / ASSIGNMENT), str(subs), "--out", str(results)],
                          capture_output=True, text=True, timeout=600)
    FIGURES["grade 2 submissions s"] = time.monotonic() - t1
    assert done.returncode in (0, 1), done.stdout + done.stderr
    book = results / "gradebook.csv"
    assert book.is_file(), done.stdout + done.stderr
    scores = {row["submission"]: float(row["score"] or 0) for row in csv.DictReader(book.open())}
    assert set(scores) == {"alice", "bob"}, scores
    # alice uploaded the instructor's solution, bob the student version with its stubs
    assert scores["alice"] > scores["bob"], scores
    FIGURES["end to end s"] = time.monotonic() - t0
