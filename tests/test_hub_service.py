"""The ``umirobot-quiz`` hub service: attempts and uploads under the hub's identity.

Fast part: the store on its own (:mod:`umirobot_edu.instructor.hub.service.store`):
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

import challenge_support as cs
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
    from umirobot_edu.instructor.hub.service.store import Store

    past = (datetime.now(timezone.utc) - timedelta(days=1)).isoformat()
    return Store.from_course(tmp_path / "data", ROOT, due=f"02_quaternions={past}", max_upload_bytes=MAX_UPLOAD)


def _quiz():
    from umirobot_edu.course.quiz.format import parse_quiz

    return parse_quiz(ROOT / "quizzes" / f"{QUIZ}.md", min_questions=1)


def test_store_records_under_the_callers_name_and_refuses_another(store):
    from umirobot_edu.instructor.hub.service.store import RequestError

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
    from umirobot_edu.instructor.hub.service.store import RequestError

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
    # the challenge's class (tests/challenge_support.py): its course file, which the service re-reads when it changes
    env["UMIROBOT_HUB_COURSE_FILE"] = str(cs.course_toml(state / "course-file", semester=cs.PREVIOUS))
    users = ",".join(["alice", "bob"] + cs.STUDENTS + cs.OTHER_SEMESTER)
    cmd = [sys.executable, "-m", "umirobot_edu", "hub", "--demo", "--port", str(port), "--users", users,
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
            "tokens": {}, "cmd": cmd, "env": env}
    for user in ("alice", "bob"):
        info["tokens"][user] = hub_support.login(info, user)[1]
    info["tokens"]["instructor"] = hub_support.login(dict(info, password=admin_password), "instructor")[1]
    # the hub does not wait for its managed service: on a loaded machine the proxy answered 503 to the first test
    import requests

    deadline = time.monotonic() + 120
    while requests.get(f"{info['url']}/services/umirobot-quiz/api/responses", timeout=30,
                       headers={"Authorization": f"token {info['tokens']['instructor']}"}).status_code == 503:
        assert time.monotonic() < deadline, "the quiz service did not answer in 120 s:\n" + (
            state / "jupyterhub.log").read_text()[-4000:]
        time.sleep(0.5)
    yield info
    proc = info["proc"]  # the last test restarts the hub: stop the one running now
    if proc.poll() is None:
        hub_support.stop_demo(proc, state, 90)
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


# ------------------------------------------------------------------ feedback returned (the same hub)
def test_feedback_published_reaches_each_student_and_no_other(hub, tmp_path):
    """The instructor publishes a batch's feedback; alice's server saves hers and never bob's; a student cannot publish."""
    from umirobot_edu.course.hub_client import HubServiceError
    from umirobot_edu.instructor.hub.feedback import FeedbackPublishError, publish_feedback

    out = tmp_path / "results"
    (out / "feedback").mkdir(parents=True)
    (out / "feedback" / "alice.md").write_text("# feedback for alice\n\nalice-only-marker\n")
    (out / "feedback" / "bob.md").write_text("# feedback for bob\n\nbob-only-marker\n")
    with pytest.raises((HubServiceError, FeedbackPublishError)):  # a student's token lists no users / 403
        publish_feedback(out, ASSIGNMENT, hub["url"], hub["tokens"]["alice"])
    assert _call(hub, hub["tokens"]["alice"], "POST", f"api/feedback/{ASSIGNMENT}/bob", data=b"x").status_code == 403
    assert publish_feedback(out, ASSIGNMENT, hub["url"], hub["tokens"]["instructor"]) == ["alice", "bob"]
    _start_server(hub, "alice")
    got = json.loads(run_code(hub, "alice", (
        "import json, os\n"
        "from umirobot_edu.course.hub_client import fetch_feedback\n"
        "written, items = fetch_feedback()\n"
        "print(json.dumps({'written': [str(p) for p in written], 'items': items,\n"
        "                  'files': {n: open(os.path.expanduser('~/umirobot-course/feedback/' + n)).read()\n"
        "                            for n in os.listdir(os.path.expanduser('~/umirobot-course/feedback'))}}))\n"
    )).strip().splitlines()[-1])
    assert list(got["files"]) == [f"{ASSIGNMENT}.md"] and "alice-only-marker" in got["files"][f"{ASSIGNMENT}.md"]
    assert "bob-only-marker" not in json.dumps(got) and {i["student"] for i in got["items"]} == {"alice"}
    bob = _call(hub, hub["tokens"]["bob"], "GET", "api/feedback").json()
    assert [f["text"] for f in bob["feedback"]] == ["# feedback for bob\n\nbob-only-marker\n"]
    assert "alice-only-marker" not in json.dumps(bob)


# ------------------------------------------------------------------ a small term on the hub, end to end
TERM_QUIZZES = ("01_welcome_and_the_kit", "02_servo_motors")


def test_a_small_term_on_the_hub_ends_in_the_course_gradebook(hub, tmp_path):
    """Six students of the hub answer two quizzes and hand in two assignments through the service (02 after
    its due date); the instructor collects, grades, runs ``quiz term`` with the server's key and the course
    gradebook, publishes 01's feedback to the hub and writes Moodle's feedback zip."""
    import shutil
    import zipfile

    from umirobot_edu.course.quiz.format import parse_quiz
    from umirobot_edu.instructor.grading.commands import grade
    from grading_submissions.cases import FAST

    t0 = time.monotonic()
    students = cs.STUDENTS[:6]
    for user in students:
        hub["tokens"].setdefault(user, hub_support.login(hub, user)[1])
    tok = hub["tokens"]
    quizzes = {q: parse_quiz(ROOT / "quizzes" / f"{q}.md", min_questions=1) for q in TERM_QUIZZES}
    right = dict(zip(students, (None, None, 1, 2, 0, "absent")))  # None: all right; n: the first n right
    for user in students:
        if right[user] == "absent":
            continue
        for quiz in quizzes.values():
            for i, q in enumerate(quiz.questions):
                ok = right[user] is None or i < right[user]
                choices = sorted(q.correct_letters) if ok else [next(c.letter for c in q.choices if not c.correct)]
                reply = _call(hub, tok[user], "POST", "api/attempts",
                              json={"quiz": quiz.name, "question": q.id, "choices": choices[:1] if not q.multiple
                                    else choices})
                assert reply.status_code == 201, reply.text
    stranger = cs.STUDENTS[6]  # a hub user on no row of this term's roster
    tok.setdefault(stranger, hub_support.login(hub, stranger)[1])
    q0 = quizzes[TERM_QUIZZES[0]].questions[0]
    assert _call(hub, tok[stranger], "POST", "api/attempts", json={"quiz": TERM_QUIZZES[0], "question": q0.id,
                 "choices": sorted(q0.correct_letters)[:1]}).status_code == 201
    solution = {a: (ROOT / "assignments" / a / f"{a}.ipynb").read_bytes() for a in ("01_servo_maths", "02_quaternions")}
    for user in students[:4]:
        assert _call(hub, tok[user], "POST", "api/assignments/01_servo_maths", data=solution["01_servo_maths"]
                     ).status_code == 201
    for user in students[:2]:  # after 02's due date (the fixture's UMIROBOT_HUB_DUE): late
        assert _call(hub, tok[user], "POST", "api/assignments/02_quaternions", data=solution["02_quaternions"]
                     ).status_code == 201

    # the instructor's course tree: the two assignments and quizzes, the roster of hub names, the course file
    root = tmp_path / "course"
    for a in solution:
        shutil.copytree(ROOT / "assignments" / a, root / "assignments" / a)
    (root / "quizzes").mkdir()
    for q in TERM_QUIZZES:
        shutil.copy(ROOT / "quizzes" / f"{q}.md", root / "quizzes")
    (root / "roster.csv").write_text("student_id,email,name,submission\n" + "".join(
        f"{u},{u}@uni.example,Student {u.upper()},{u}\n" for u in students))
    (root / "course.toml").write_text(
        'roster = "roster.csv"\n[categories]\nassignments = 50\nquizzes = 50\n'
        + "".join(f'[[assessment]]\nid = "{a}"\nkind = "assignment"\nrelease = 2027-02-01\ndue = 2027-02-14\n'
                  for a in solution)
        + "".join(f'[[assessment]]\nid = "{q}"\nkind = "quiz"\nrelease = 2027-02-01\ndue = 2027-02-07\n'
                  for q in TERM_QUIZZES))
    env = dict(os.environ, JUPYTERHUB_API_TOKEN=tok["instructor"])
    cli = [sys.executable, "-m", "umirobot_edu"]

    def instructor(*args) -> subprocess.CompletedProcess:
        return subprocess.run(cli + [str(a) for a in args], env=env, capture_output=True, text=True, timeout=300)

    assert instructor("quiz", "collect", "--hub", hub["url"], "-o", tmp_path / "responses").returncode == 0
    for a in solution:
        done = instructor("collect", "--hub", hub["url"], a, "--out", root / "grading" / a / "submissions")
        assert done.returncode == 0, done.stderr
        for folder in (root / "grading" / a / "submissions").iterdir():  # this shared hub's other tests' uploads
            if folder.is_dir() and folder.name not in students:
                shutil.rmtree(folder)
        grade(root / "assignments" / a, [root / "grading" / a / "submissions"], root / "grading" / a,
              roster=root / "roster.csv", **FAST)
    term = instructor("quiz", "term", tmp_path / "responses", "--course", root / "course.toml", "--server-key",
                      hub["state"] / "quiz-service" / "server.key", "-o", root / "grading")
    assert term.returncode in (0, 1), term.stdout + term.stderr  # 1: other tests' hub users are not on this roster
    book = instructor("gradebook", "--course", root / "course.toml")
    assert book.returncode in (0, 1), book.stdout + book.stderr
    rows = {r["student_id"]: r for r in csv.DictReader((root / "grading" / "course" / "gradebook.csv").open())}
    assert list(rows) == students
    first, third, sixth = rows[students[0]], rows[students[2]], rows[students[5]]
    assert first["01_servo_maths"] == first["02_quaternions"] == first["quizzes"] == first["total"] == "100.0"
    assert "02_quaternions: late" in first["notes"]
    n1, n2 = (len(quizzes[q].questions) for q in TERM_QUIZZES)
    assert third["quizzes"] == f"{(100 / n1 + 100 / n2) / 2:.1f}" and third["02_quaternions"] == "0.0"
    assert sixth["total"] == "0.0" and "01_welcome_and_the_kit: absent" in sixth["notes"]
    moodle = list(csv.DictReader((root / "grading" / "course" / "gradebook-moodle.csv").open()))
    assert [r["ID number"] for r in moodle] == students
    stray = {r["name"] for r in csv.DictReader((root / "grading" / "course" / "unmatched.csv").open())}
    assert stranger in stray  # on the hub, not on the roster: unmatched, in no LMS file
    assert not any(stranger in json.dumps(r) for r in moodle)

    # feedback: to each student on the hub (only their own), and as Moodle's zip
    published = instructor("feedback", root / "grading" / "01_servo_maths", "--hub", hub["url"])
    assert published.returncode == 0, published.stderr
    mine = _call(hub, tok[students[1]], "GET", "api/feedback").json()["feedback"]
    assert {f["assignment"] for f in mine} == {"01_servo_maths"} and all(f["student"] == students[1] for f in mine)
    assert f"Student {students[0].upper()}" not in json.dumps(mine)
    worksheet = tmp_path / "worksheet.csv"
    worksheet.write_text("Identifier,Full name,Email address\n" + "".join(
        f"Participant {700 + i},Student {u.upper()},{u}@uni.example\n" for i, u in enumerate(students)))
    assert instructor("feedback", root / "grading" / "01_servo_maths", "--moodle", worksheet).returncode == 0
    with zipfile.ZipFile(root / "grading" / "01_servo_maths" / "feedback-moodle.zip") as zf:
        assert sorted(zf.namelist()) == sorted(f"Student {u.upper()}_{700 + i}_assignsubmission_file_/feedback.md"
                                               for i, u in enumerate(students))
    FIGURES["small term on the hub s"] = time.monotonic() - t0


# ------------------------------------------------------------------ docs/deploy.md's one machine, as written
def _one_machine_blocks() -> list[str]:
    """The fenced bash blocks of docs/deploy.md's "One machine, for a class", in order (steps 1, 2, 4)."""
    import textwrap

    text = (ROOT / "docs" / "deploy.md").read_text()
    section = text[text.index("## One machine, for a class"):text.index("## Kubernetes")]
    return [textwrap.dedent(m.group(2)) for m in re.finditer(r"^( *)```bash\n(.*?)^\1```", section, re.M | re.S)]


def test_one_machine_steps_as_written(hub, tmp_path):
    """docs/deploy.md's one-machine steps, read from the page and run in a temporary folder.

    Stands in for /srv/umirobot-hub: ``tmp_path``. COURSE_URL: a git repository of the working tree;
    EDITION_URL: the edition the demo hub released (a git history, as students clone it); the students'
    environment cache: the one the demo hub used (so the build is found up to date); free loopback
    ports. Skipped lines: apt-get (bubblewrap is checked instead). Not run: systemd, TLS, OAuth/LTI.
    """
    import secrets
    import shutil

    from umirobot_edu.instructor.hub import processes
    from umirobot_edu.instructor.hub.environment import copy_source, default_cache_dir

    blocks = _one_machine_blocks()
    assert len(blocks) == 3, blocks
    root = tmp_path / "srv"
    root.mkdir()
    course = copy_source(ROOT, tmp_path / "course-src")  # the working tree, as a repository to clone
    git = ["git", "-c", "user.name=test", "-c", "user.email=test@example.invalid"]
    for cmd in (["init", "-q"], ["add", "-A"], ["commit", "-q", "-m", "snapshot"]):
        subprocess.run(git + cmd, cwd=course, check=True, capture_output=True)
    cache = Path(os.environ.get("UMIROBOT_HUB_CACHE") or default_cache_dir())
    assert shutil.which("bwrap"), "bubblewrap (the skipped apt-get line) is missing"

    def as_here(block: str) -> str:
        block = block.replace("/srv/umirobot-hub/env", str(cache)).replace("/srv/umirobot-hub", str(root))
        block = block.replace("COURSE_URL", str(course)).replace("EDITION_URL", str(hub["state"] / "edition"))
        lines = [line for line in block.splitlines() if not line.startswith("apt-get ")]
        return "\n".join(sys.executable + line[len("python3"):] if line.startswith("python3 ") else line
                         for line in lines) + "\n"

    def run(block: str, step: str, timeout_s: float) -> str:
        t0 = time.monotonic()
        # pip's own settings, not the page's commands: no byte-compiling (a third of an install's time; Python
        # compiles what it imports) and no version check (offline here)
        env = dict(os.environ, PIP_NO_COMPILE="1", PIP_DISABLE_PIP_VERSION_CHECK="1")
        done = subprocess.run(["bash", "-euo", "pipefail", "-c", as_here(block)], cwd=tmp_path, text=True,
                              capture_output=True, timeout=timeout_s, env=env)
        assert done.returncode == 0, f"{as_here(block)}\n{done.stdout[-3000:]}\n{done.stderr[-3000:]}"
        FIGURES[f"one machine: {step} s"] = time.monotonic() - t0
        return done.stdout

    run(blocks[0], "step 1", 900)  # clones, venv, pip install of the course's [hub], npm install of the proxy
    assert (root / "course").stat().st_mode & 0o077 == 0 and (root / "edition" / ".git").is_dir()
    assert (root / "venv" / "node_modules" / ".bin" / "configurable-http-proxy").is_file()
    env_prefix = run(blocks[1], "step 2", 900).strip().splitlines()[-1]  # prints ENV
    assert (Path(env_prefix) / "bin" / "jupyterhub-singleuser").is_file(), env_prefix
    start = re.sub(r"(?<==)ENV\b", env_prefix, as_here(blocks[2]))
    ports = {name: hub_support.free_port() for name in ("url", "hub", "proxy", "service")}
    env = dict(os.environ, UMIROBOT_HUB_URL=f"http://127.0.0.1:{ports['url']}",
               UMIROBOT_HUB_HUB_PORT=str(ports["hub"]), UMIROBOT_HUB_PROXY_API_PORT=str(ports["proxy"]),
               UMIROBOT_HUB_SERVICE_PORT=str(ports["service"]))
    log = (root / "jupyterhub.log").open("w")
    proc = subprocess.Popen(["bash", "-c", start], cwd=root, env=env, stdout=log, stderr=subprocess.STDOUT,
                            start_new_session=True)
    url = env["UMIROBOT_HUB_URL"]
    info = {"url": url, "port": ports["url"], "state": root, "tokens": {}, "password": secrets.token_urlsafe(16)}
    try:
        import requests

        deadline = time.monotonic() + 120
        while True:
            assert proc.poll() is None, "the hub exited:\n" + (root / "jupyterhub.log").read_text()[-4000:]
            try:
                if requests.get(f"{url}/hub/api", timeout=5).status_code == 200:
                    break
            except requests.RequestException:
                pass
            assert time.monotonic() < deadline, (root / "jupyterhub.log").read_text()[-4000:]
            time.sleep(0.5)
        # step 3's default, NativeAuthenticator: the admin named in UMIROBOT_HUB_ADMINS signs up, approved at once
        session = requests.Session()
        page = session.get(f"{url}/hub/signup", timeout=10)
        xsrf = session.cookies.get("_xsrf") or re.search(r'name="_xsrf" value="([^"]+)"', page.text).group(1)
        signed = session.post(f"{url}/hub/signup", timeout=30, data={
            "username": "instructor", "signup_password": info["password"],
            "signup_password_confirmation": info["password"], "_xsrf": xsrf})
        assert signed.status_code == 200, signed.text[:500]
        info["tokens"]["instructor"] = hub_support.login(info, "instructor")[1]
        admin = {"Authorization": f"token {info['tokens']['instructor']}"}
        service = f"{url}/services/umirobot-quiz/api/responses"
        assert requests.get(service, timeout=30).status_code == 403
        assert requests.get(service, headers=admin, timeout=30).json() == {"signer": "server", "responses": {}}
        took = hub_support.start_servers(info, ["instructor"])
        FIGURES["one machine: server start s"] = took["instructor"]
        assert (root / "homes").is_dir() and (root / "quiz-service" / "server.key").is_file()
    finally:
        tree = processes.descendants(proc.pid)
        proc.send_signal(signal.SIGINT)  # the hub (bash runs it in its place) stops its proxy, services and servers
        try:
            proc.wait(60)
        except subprocess.TimeoutExpired:
            os.killpg(proc.pid, signal.SIGKILL)
        processes.kill_all(tree)
        log.close()
        # the hub's log stays for a look after a failure; the venv and the clones (~1 GB) go now
        shutil.copy2(root / "jupyterhub.log", tmp_path / "one-machine-jupyterhub.log")
        shutil.rmtree(root, ignore_errors=True)
        shutil.rmtree(course, ignore_errors=True)


# ------------------------------------------------------------------ the challenge and the survey (the same hub)
def test_challenge_and_survey_end_to_end_on_the_demo_hub(hub, tmp_path):
    """Nine students in three teams score each other, write statements and hand in, through the hub's service;
    thirteen answer the survey over two semesters; the instructor collects, posts the results and draws the chart.

    Checked against tests/challenge_support.py's hand computations; a teammate's token reads no other's
    statement or ballot; each bad input is refused on the hub with nothing lost; the deadline closes the ballots.
    """
    import shutil

    t0 = time.monotonic()
    for user in cs.STUDENTS + cs.OTHER_SEMESTER:
        hub["tokens"][user] = hub_support.login(hub, user)[1]
    tok = hub["tokens"]
    course_file = hub["state"] / "course-file" / "course.toml"
    cli = [sys.executable, "-m", "umirobot_edu"]

    def as_student(user: str, *args: str) -> subprocess.CompletedProcess:
        env = dict(os.environ, JUPYTERHUB_API_TOKEN=tok[user])
        return subprocess.run(cli + list(args) + ["--hub", hub["url"]], env=env, capture_output=True, text=True,
                              timeout=120)

    # the previous semester's four answer the survey (the course file names that semester now)
    for user, answers in zip(cs.OTHER_SEMESTER, cs.SURVEY_BEFORE):
        assert _call(hub, tok[user], "POST", "api/survey", json={"answers": answers}).status_code == 201
    cs.course_toml(course_file.parent, semester=cs.SEMESTER)  # the new term: the service reads it again
    assert _call(hub, tok["s01"], "GET", "api/survey").json()["semester"] == cs.SEMESTER

    # ballots: one with the command (a student's terminal), the rest straight to the API; s01 changes one
    first, *rest = cs.ballots()
    voter, team, scores = first
    done = as_student(voter, "challenge", "ballot", team, *sum(([f"--{d}", str(v)] for d, v in scores.items()), []))
    assert done.returncode == 0 and f"recorded on the hub for {voter}" in done.stdout, done.stderr
    assert _call(hub, tok["s01"], "POST", "api/challenge/ballots",
                 json={"team": "blue", "scores": dict(gripper=1, master=1, smoothness=1, presentation=1)}).status_code == 201
    for voter, team, scores in rest:
        reply = _call(hub, tok[voter], "POST", "api/challenge/ballots", json={"team": team, "scores": scores})
        assert reply.status_code == 201, reply.text
    # bad input, refused with its message on the hub, nothing recorded lost
    mine = _call(hub, tok["s01"], "GET", "api/challenge").json()["ballots"]
    for body, status, message in (({"team": "red", "scores": scores}, 403, "your own team"),
                                  ({"team": "purple", "scores": scores}, 404, "no team 'purple'"),
                                  ({"team": "green", "scores": dict(scores, master=7)}, 400, "master = 7"),
                                  ({"team": "green", "scores": dict(scores, master=3.5)}, 400, "master = 3.5")):
        reply = _call(hub, tok["s01"], "POST", "api/challenge/ballots", json=body)
        assert reply.status_code == status and message in reply.json()["message"], reply.text
    assert _call(hub, tok["s01"], "GET", "api/challenge").json()["ballots"] == mine
    # statements; the handin of red, by s02, with the command (its recording's figures computed on the way)
    for s in cs.STUDENTS:
        assert _call(hub, tok[s], "POST", "api/challenge/statement",
                     json={"team": cs.team_of(s), "text": f"{s} wired the master. secret-{s}"}).status_code == 201
    other = _call(hub, tok["s01"], "POST", "api/challenge/statement", json={"team": "green", "text": "x"})
    assert other.status_code == 403 and "not in team 'green'" in other.json()["message"]
    (tmp_path / "gripper.stl").write_text("solid g\nendsolid g\n")
    rec = cs.recording(tmp_path / "red-run.npz")
    done = as_student("s02", "challenge", "handin", "--video", "https://video.example/red", "--design",
                      str(tmp_path / "gripper.stl"), "--recording", str(rec))
    assert done.returncode == 0 and "reversals per minute" in done.stdout, done.stderr
    # a teammate's token: s02 sees the team's hand-in, never s01's statement or ballots
    view = _call(hub, tok["s02"], "GET", "api/challenge").json()
    assert view["handin"]["by"] == "s02" and view["statement"]["text"].endswith("secret-s02")
    assert "secret-s01" not in json.dumps(view) and set(view["ballots"]) == {"green", "blue"}
    assert view["ballots"] == {t: s for v, t, s in cs.ballots() if v == "s02"}
    for path in ("api/challenge/collect", "api/survey/responses"):
        assert _call(hub, tok["s02"], "GET", path).status_code == 403
    # the survey: the nine of this semester; a second answer and an answer off the scale are refused
    done = as_student("s01", "survey", "answer", *(f"{q}={v}" for q, v in cs.SURVEY_NOW[0].items()))
    assert done.returncode == 0 and "without your name" in done.stdout, done.stderr
    for user, answers in zip(cs.STUDENTS[1:], cs.SURVEY_NOW[1:]):
        assert _call(hub, tok[user], "POST", "api/survey", json={"answers": answers}).status_code == 201
    again = _call(hub, tok["s01"], "POST", "api/survey", json={"answers": cs.SURVEY_NOW[0]})
    assert again.status_code == 409 and "already" in again.json()["message"]
    done = as_student("p01", "survey", "answer", "groupwork=6")
    assert done.returncode == 1 and "from 1 to 5" in done.stderr

    # the instructor: collect, results, the survey's report
    env = dict(os.environ, JUPYTERHUB_API_TOKEN=tok["instructor"])
    private, posted, survey_dir, report = tmp_path / "private", tmp_path / "posted", tmp_path / "survey", tmp_path / "rep"
    for args in (["challenge", "collect", "--hub", hub["url"], "-o", str(private)],
                 ["challenge", "results", "--course", str(course_file), "--from", str(private / "collection.json"),
                  "-o", str(posted), "--private", str(private)],
                 ["survey", "collect", "--hub", hub["url"], "-o", str(survey_dir)],
                 ["survey", "report", str(survey_dir / f"survey-{cs.PREVIOUS}.json"),
                  str(survey_dir / f"survey-{cs.SEMESTER}.json"), "-o", str(report)]):
        done = subprocess.run(cli + args, env=env, capture_output=True, text=True, timeout=180)
        assert done.returncode == 0, f"{args}: {done.stdout}{done.stderr}"
    from umirobot_edu.instructor.challenge.survey import load_collection, survey_stats

    cs.check_results(json.loads((private / "results.json").read_text()))
    cs.check_page(posted, private)
    assert "smoothness" in (private / "report.md").read_text() and "reversals/min" in (private / "report.md").read_text()
    cs.check_segments(*survey_stats([load_collection(survey_dir / f"survey-{s}.json") for s in (cs.PREVIOUS, cs.SEMESTER)]))
    stored = (hub["state"] / "quiz-service" / "challenge" / "survey" / f"{cs.SEMESTER}.json").read_text()
    assert all(s not in stored.split('"responses"')[1] for s in cs.STUDENTS)  # no name among the responses
    # the deadline passes (the course file says so): a ballot is refused and the last ones stand
    cs.course_toml(course_file.parent, semester=cs.SEMESTER, closes=datetime.now(timezone.utc) - timedelta(minutes=1))
    late = _call(hub, tok["s01"], "POST", "api/challenge/ballots", json={"team": "green", "scores": scores})
    assert late.status_code == 409 and "closed" in late.json()["message"]
    assert _call(hub, tok["s01"], "GET", "api/challenge").json()["ballots"] == mine
    cs.course_toml(course_file.parent, semester=cs.SEMESTER)
    FIGURES["challenge and survey end to end s"] = time.monotonic() - t0
    if os.environ.get("UMIROBOT_TEST_ARTIFACTS"):  # for a look at the page and the charts
        out = Path(os.environ["UMIROBOT_TEST_ARTIFACTS"])
        out.mkdir(parents=True, exist_ok=True)
        for f in [*posted.iterdir(), report / "survey.png", report / "survey.md"]:
            shutil.copy(f, out / f.name)


# ------------------------------------------------------------------ the demo's state outlives a stop (last: restarts it)
def test_stopping_and_starting_the_demo_keeps_the_key_the_uploads_and_the_tokens(hub, tmp_path):
    """Ctrl-C, then the same command again: the quiz server's key, every upload and the tokens are still there."""
    from umirobot_edu.instructor.hub.collect import collect_assignment

    key = (hub["state"] / "quiz-service" / "server.key").read_bytes()
    before = collect_assignment(ASSIGNMENT, tmp_path / "before", hub_url=hub["url"], token=hub["tokens"]["instructor"])
    assert before, "the earlier tests uploaded nothing"
    out = hub_support.stop_demo(hub["proc"], hub["state"], 90)
    assert hub["proc"].returncode == 0, out
    assert "state (homes, quiz service's key, attempts, uploads) stays in" in out
    t0 = time.monotonic()
    hub["proc"] = proc = subprocess.Popen(hub["cmd"], stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True,
                                          cwd=ROOT, env=hub["env"])
    lines = []
    while not any("admin password:" in line for line in lines):
        line = proc.stdout.readline()
        assert line, "the demo hub did not start again:\n" + "".join(lines)
        lines.append(line)
    FIGURES["restart on the kept state s"] = time.monotonic() - t0
    assert (hub["state"] / "quiz-service" / "server.key").read_bytes() == key
    after = collect_assignment(ASSIGNMENT, tmp_path / "after", hub_url=hub["url"], token=hub["tokens"]["instructor"])
    assert [(e["student"], e["sha256"], e["uploads"]) for e in after] == \
        [(e["student"], e["sha256"], e["uploads"]) for e in before]
