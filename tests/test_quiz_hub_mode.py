"""Hub quiz files (``"mode": "hub"``) hold nothing answer-derived; on a hub only the quiz service checks answers.

A *local* student file (:func:`umirobot_edu.course.quiz.student.student_version`)
gives every answer to whoever hashes the candidate selections with its salt:
the offline "crack" below does it for all 100 questions. A *hub* file
(:func:`~umirobot_edu.course.quiz.student.hub_version`) keeps only ids, stems,
choices, titles and the digest, so the same crack finds nothing, and a quiz
with other correct letters and explanations gives the same bytes. The launcher
installs hub files for ``quiz_mode="hub"`` (the image's ``postBuild`` by
default, and so the demo hub's environment), and the widget on a hub file asks
the service, shows its verdict and explanation, and never mentions a key.
"""
from __future__ import annotations

import itertools
import json
import os
import socket
import subprocess
import sys
from pathlib import Path

import pytest

from umirobot_edu.course import launcher
from umirobot_edu.course.hub_client import HubServiceError
from umirobot_edu.course.quiz import format as qz
from umirobot_edu.course.quiz import keys as qk
from umirobot_edu.course.quiz import student as qs
from umirobot_edu.course.quiz.markdown import markdown_to_html

REPO = Path(__file__).resolve().parents[1]
QUIZ_DIR = REPO / "quizzes"
POSTBUILD = REPO / "deploy" / "jupyterhub" / "image" / "postBuild"
QUIZ = "02_servo_motors"

#: everything a hub file may hold (the allow-list of student.hub_version, written out again here)
HUB_TOP = {"format", "version", "quiz", "title", "lecture", "digest", "mode", "questions"}
HUB_QUESTION = {"id", "multiple", "text", "choices"}
HUB_CHOICE = {"letter", "text"}
#: the environment that makes :func:`umirobot_edu.course.hub_client.on_hub` true
HUB_ENV = ("JUPYTERHUB_API_TOKEN", "JUPYTERHUB_SERVICE_PREFIX", "UMIROBOT_QUIZ_SERVICE_URL", "JUPYTERHUB_USER")


@pytest.fixture(autouse=True)
def private_key_dir(tmp_path, monkeypatch):
    """Never read the real ~/.config quiz keys; never inherit a hub's environment."""
    monkeypatch.setenv(qk.ENV_KEY_DIR, str(tmp_path / "installed-keys"))
    for name in HUB_ENV:
        monkeypatch.delenv(name, raising=False)


@pytest.fixture(scope="module")
def quizzes():
    found = qz.load_quizzes([QUIZ_DIR])
    assert len(found) == 15 and sum(len(q.questions) for q in found) == 100  # 13 weekly + 2 on-demand
    return found


def all_selections(letters):
    """Every non-empty selection of ``letters``: what a student (or a cracker) can submit."""
    for n in range(1, len(letters) + 1):
        yield from itertools.combinations(letters, n)


def strings_in(value) -> list[str]:
    """Every string in a JSON value (keys and values)."""
    if isinstance(value, str):
        return [value]
    if isinstance(value, dict):
        return [s for k, v in value.items() for s in [k, *strings_in(v)]]
    if isinstance(value, list):
        return [s for v in value for s in strings_in(v)]
    return []


def crack(data: dict) -> dict[str, tuple[str, ...]]:
    """Recover answers offline from a student file, as :meth:`QuizWidget.is_correct` checks them.

    For every question, every non-empty selection is hashed with every string
    of the file taken as the salt and looked for among the file's strings: it
    needs neither the field names nor the server. Returns ``{question id: selection}``.
    """
    strings = set(strings_in(data))
    found = {}
    for q in data["questions"]:
        letters = [c["letter"] for c in q["choices"]]
        for sel in all_selections(letters):
            if any(qs.answer_hash(salt, q["id"], sel) in strings for salt in strings):
                found[q["id"]] = sel
                break
    return found


def other_selection(q: qz.Question) -> tuple[str, ...]:
    """A valid correct selection for ``q`` that is not its own (one letter, or at least two for [multiple])."""
    if not q.multiple:
        return (q.letters[(q.letters.index(q.correct_letters[0]) + 1) % len(q.letters)],)
    return next(s for s in all_selections(q.letters) if len(s) >= 2 and s != q.correct_letters)


def with_other_key(quiz: qz.Quiz) -> qz.Quiz:
    """The same quiz (stems, choices, ids) with other correct letters and other explanations."""
    lines = quiz.source.splitlines()
    starts = [q.line for q in quiz.questions[1:]] + [len(lines) + 1]
    for q, next_start in zip(quiz.questions, starts):
        right = set(other_selection(q))
        for c in q.choices:
            lines[c.line - 1] = f"- [{'x' if c.letter in right else ' '}] {c.text}"
        for i in range(q.choices[-1].line, next_start - 1):  # the '>' lines after the last choice
            if lines[i].startswith(">"):
                lines[i] = f"> Another explanation of {q.id}, line {i + 1}: nothing like the real one."
    other = qz.parse_quiz_text("\n".join(lines) + "\n", path=f"{quiz.name}-other.md", name=quiz.name)
    for q, o in zip(quiz.questions, other.questions):  # what the rewrite must have done
        assert (o.id, o.text, o.multiple, [c.text for c in o.choices]) == \
            (q.id, q.text, q.multiple, [c.text for c in q.choices])
        assert o.correct_letters != q.correct_letters and o.explanation != q.explanation
    return other


def local_secrets(quiz: qz.Quiz) -> list[str]:
    """What of a local file depends on the answers: its salt, hashes and sealed explanations."""
    local = qs.student_version(quiz)
    return [local["salt"]] + [q[k] for q in local["questions"] for k in ("answer_hash", "explanation_sealed")]


# ------------------------------------------------------------------ the hub file
def test_hub_files_hold_only_the_allow_listed_fields_and_no_secret_of_the_local_file(quizzes, tmp_path):
    for quiz in quizzes:
        local = qs.student_version(quiz)
        text = qs.hub_text(local)
        data = json.loads(text)
        assert set(data) <= HUB_TOP and data["mode"] == "hub", (quiz.name, set(data) - HUB_TOP)
        for q, lq in zip(data["questions"], local["questions"]):
            assert set(q) == HUB_QUESTION, (quiz.name, q["id"], set(q))
            assert all(set(c) == HUB_CHOICE for c in q["choices"])
            assert (q["id"], q["text"], q["choices"]) == (lq["id"], lq["text"], lq["choices"])
        assert data["digest"] == quiz.digest  # graded against the same quiz version as the service's
        for secret in local_secrets(quiz):
            assert secret not in text, (quiz.name, secret)
        for q in quiz.questions:
            assert q.explanation[:20] not in text and q.explanation[-20:] not in text, (quiz.name, q.id)
        # the widget's reader takes it (no salt needed), and a hub file made again from one is the same
        path = tmp_path / f"{quiz.name}{qs.STUDENT_SUFFIX}"
        path.write_text(text, encoding="utf-8")
        assert qs.load_student_quiz(path) == data
        assert qs.hub_text(data) == text


def test_a_hub_file_does_not_change_when_only_the_answers_and_explanations_do(quizzes):
    """The proof that nothing answer-derived is in it: another key, the same bytes."""
    for quiz in quizzes:
        other = with_other_key(quiz)
        assert qs.student_text(other) != qs.student_text(quiz)  # the local file does change (salt, hashes)
        assert qs.hub_text(qs.student_version(other)) == qs.hub_text(qs.student_version(quiz)), quiz.name


def test_the_offline_crack_recovers_every_answer_from_local_files_and_none_from_hub_files(quizzes):
    recovered = 0
    for quiz in quizzes:
        local = qs.student_version(quiz)
        found = crack(local)
        assert found == {q.id: q.correct_letters for q in quiz.questions}, quiz.name
        for q, lq in zip(quiz.questions, local["questions"]):  # and every explanation with it
            assert qs.unseal(lq["explanation_sealed"], local["salt"], q.id, found[q.id]) == q.explanation
        recovered += len(found)
        assert crack(json.loads(qs.hub_text(local))) == {}, quiz.name
    assert recovered == 100  # every question of the 15 quizzes


def test_a_hub_file_names_a_bad_mode_and_a_local_file_still_needs_its_salt(tmp_path, quizzes):
    bad = json.loads(qs.hub_text(qs.student_version(quizzes[0])))
    path = tmp_path / "x.quiz.json"
    path.write_text(json.dumps(dict(bad, mode="exam")))
    with pytest.raises(ValueError, match=r"unknown quiz mode 'exam'; expected one of \['local', 'hub'\]"):
        qs.load_student_quiz(path)
    local = qs.student_version(quizzes[0])
    del local["salt"]
    path.write_text(json.dumps(local))
    with pytest.raises(ValueError, match="lacks 'salt'"):
        qs.load_student_quiz(path)


# ------------------------------------------------------------------ installing them
def test_sync_installs_hub_files_and_a_later_local_sync_keeps_a_students_change(tmp_path, quizzes):
    ws = tmp_path / "ws"
    launcher.sync_workspace(ws, root=REPO, quiz_mode="hub")
    installed = sorted((ws / "quizzes").glob(f"*{qs.STUDENT_SUFFIX}"))
    assert [p.name for p in installed] == sorted(f"{q.name}{qs.STUDENT_SUFFIX}" for q in quizzes)
    for quiz in quizzes:
        path = ws / "quizzes" / f"{quiz.name}{qs.STUDENT_SUFFIX}"
        assert path.read_text(encoding="utf-8") == qs.hub_text(qs.student_version(quiz))
        assert qs.load_student_quiz(path)["mode"] == "hub"
    # no file of the workspace holds anything answer-derived of any quiz
    secrets = [s for quiz in quizzes for s in local_secrets(quiz)]
    for f in (p for p in ws.rglob("*") if p.is_file()):
        text = f.read_bytes().decode("utf-8", errors="replace")
        assert not [s for s in secrets if s in text], f

    # the student changes one quiz file; a later local sync updates the others and keeps theirs
    mine = ws / "quizzes" / f"{QUIZ}{qs.STUDENT_SUFFIX}"
    changed = mine.read_text(encoding="utf-8").replace('"mode": "hub"', '"mode": "hub", "note": "mine"')
    mine.write_text(changed, encoding="utf-8")
    report = launcher.sync_workspace(ws, root=REPO, quiz_mode="local")
    assert f"quizzes/{mine.name}" in report.kept
    assert mine.read_text(encoding="utf-8") == changed
    for quiz in quizzes:
        if quiz.name != QUIZ:
            rel = f"quizzes/{quiz.name}{qs.STUDENT_SUFFIX}"
            assert rel in report.updated
            assert (ws / rel).read_text(encoding="utf-8") == qs.student_text(quiz)


def test_a_bad_quiz_mode_is_refused_before_anything_is_written(tmp_path):
    ws = tmp_path / "ws"
    with pytest.raises(ValueError, match=r"quiz_mode must be 'local' or 'hub', not 'exam'"):
        launcher.sync_workspace(ws, root=REPO, quiz_mode="exam")
    assert not ws.exists()


def _edition_quizzes(root: Path) -> Path:
    """A course folder as the edition ships its quizzes: the local student files, nothing else."""
    qs.write_student_quizzes(QUIZ_DIR, root / "quizzes")
    return root


def _post_build(root: Path, template: Path, **env) -> subprocess.CompletedProcess:
    run_env = {k: v for k, v in os.environ.items() if k != "UMIROBOT_QUIZ_MODE"}
    run_env.update(PATH=f"{Path(sys.executable).parent}{os.pathsep}{os.environ.get('PATH', '')}",
                   UMIROBOT_COURSE_TEMPLATE=str(template), **env)
    return subprocess.run(["bash", str(POSTBUILD)], cwd=root, env=run_env, capture_output=True, text=True,
                          timeout=300)


def test_the_images_postbuild_installs_hub_files_unless_told_local(tmp_path, quizzes):
    root = _edition_quizzes(tmp_path / "edition")
    done = _post_build(root, tmp_path / "hub-template")
    assert done.returncode == 0, done.stderr
    name = f"{QUIZ}{qs.STUDENT_SUFFIX}"
    quiz = next(q for q in quizzes if q.name == QUIZ)
    assert (tmp_path / "hub-template" / "quizzes" / name).read_text() == qs.hub_text(qs.student_version(quiz))
    done = _post_build(root, tmp_path / "local-template", UMIROBOT_QUIZ_MODE="local")
    assert done.returncode == 0, done.stderr
    assert (tmp_path / "local-template" / "quizzes" / name).read_text() == qs.student_text(quiz)
    done = _post_build(root, tmp_path / "bad-template", UMIROBOT_QUIZ_MODE="exam")
    assert done.returncode != 0 and "UMIROBOT_QUIZ_MODE" in done.stderr and "'local' or 'hub'" in done.stderr
    assert not (tmp_path / "bad-template").exists()


def test_the_hub_environment_checks_its_template_holds_hub_quiz_files(tmp_path, quizzes):
    """The demo hub runs the quiz service: its workspace template must not ship local quiz files."""
    from umirobot_edu.instructor.hub import environment as he

    template = tmp_path / "template"
    launcher.sync_workspace(template, root=_edition_quizzes(tmp_path / "edition"), quiz_mode="hub")
    he.check_template_quizzes(template, "hub")  # what postBuild wrote for the hub: accepted
    with pytest.raises(he.BuildError, match="holds hub quiz files"):
        he.check_template_quizzes(template, "local")
    local = template / "quizzes" / f"{QUIZ}{qs.STUDENT_SUFFIX}"
    local.write_text(qs.student_text(next(q for q in quizzes if q.name == QUIZ)), encoding="utf-8")
    with pytest.raises(he.BuildError, match=rf"{QUIZ}.quiz.json.*local.*answers"):
        he.check_template_quizzes(template, "hub")
    with pytest.raises(he.BuildError, match=r"quiz_mode must be 'local' or 'hub', not 'exam'"):
        he.build_environment(tmp_path / "nowhere", tmp_path / "cache", quiz_mode="exam", log=lambda line: None)
    assert not (tmp_path / "cache").exists()  # refused before anything was built


# ------------------------------------------------------------------ the widget on a hub file
@pytest.fixture()
def hub_quiz(tmp_path, quizzes):
    """A workspace's quizzes folder holding the hub files, and the quiz itself."""
    folder = tmp_path / "quizzes"
    folder.mkdir()
    for quiz in quizzes:
        (folder / f"{quiz.name}{qs.STUDENT_SUFFIX}").write_text(qs.hub_text(qs.student_version(quiz)))
    return folder, next(q for q in quizzes if q.name == QUIZ)


def _on_hub(monkeypatch, service_url: str = "http://127.0.0.1:9/services/umirobot-quiz/") -> None:
    monkeypatch.setenv("JUPYTERHUB_API_TOKEN", "alices-server-token")
    monkeypatch.setenv("JUPYTERHUB_SERVICE_PREFIX", "/user/alice/")
    monkeypatch.setenv("JUPYTERHUB_USER", "alice")
    monkeypatch.setenv("UMIROBOT_QUIZ_SERVICE_URL", service_url)
    for proxy in ("http_proxy", "HTTP_PROXY", "https_proxy", "HTTPS_PROXY", "all_proxy", "ALL_PROXY"):
        monkeypatch.delenv(proxy, raising=False)  # loopback only: never through a proxy of the machine


def _widget(folder: Path, tmp_path: Path, student: str | None = None):
    from umirobot_edu.ui import quiz_widget

    return quiz_widget.show_quiz(QUIZ, student=student, quizzes_dir=folder, responses_dir=tmp_path / "responses")


def shown_text(widget) -> str:
    """Every text the widget shows (HTML values, labels, placeholders), in one string."""
    parts, todo = [], [widget.widget]
    while todo:
        node = todo.pop()
        todo += list(getattr(node, "children", ()))
        for attr in ("value", "description", "placeholder"):
            value = getattr(node, attr, None)
            if isinstance(value, str):
                parts.append(value)
    return "\n".join(parts)


@pytest.fixture()
def service(tmp_path, monkeypatch):
    """The hub's quiz service for alice, without HTTP: the real store behind the widget's client call."""
    from umirobot_edu.instructor.hub.service.store import RequestError, Store
    from umirobot_edu.ui import quiz_widget

    store = Store.from_course(tmp_path / "service-data", REPO)
    sent = []

    def post_attempt(quiz, question, choices, **kwargs):
        sent.append((quiz, question, sorted(choices)))
        try:  # the service's answer, or its refusal as the client reports it
            return store.record_attempt("alice", {"quiz": quiz, "question": question, "choices": sorted(choices)})
        except RequestError as exc:
            raise HubServiceError(exc.status, str(exc)) from None

    monkeypatch.setattr(quiz_widget, "post_attempt", post_attempt)
    return store, sent


def test_off_the_hub_a_hub_file_cannot_be_checked_and_nothing_is_recorded(hub_quiz, tmp_path):
    folder, quiz = hub_quiz
    widget = _widget(folder, tmp_path, student="s042")
    assert widget.hub is False and widget.hub_mode is True
    period = quiz.question("period")
    widget.select("period", period.correct_letters)
    assert widget.check("period") is None
    shown = widget.feedback["period"].value
    assert "cannot reach" in shown and "course hub" in shown and "Correct" not in shown
    assert widget.attempts == [] and not (tmp_path / "responses").exists()
    with pytest.raises(ValueError, match="hub quiz file.*quiz service"):
        widget.is_correct("period", period.correct_letters)
    assert "key" not in shown_text(widget).lower()


def test_on_a_hub_the_service_checks_explains_and_records_and_no_key_is_mentioned(hub_quiz, tmp_path,
                                                                                  monkeypatch, service):
    folder, quiz = hub_quiz
    store, sent = service
    _on_hub(monkeypatch)
    qk.install_key(qk.key_token("alice", os.urandom(32)))  # a key installed anyway: the hub copy is not signed
    widget = _widget(folder, tmp_path)
    assert widget.hub and widget.student_box.value == "alice"
    period, multi = quiz.question("period"), quiz.question("why-slew")
    wrong = next(x for x in period.letters if x not in period.correct_letters)
    widget.select("period", [wrong])
    assert widget.check("period") is False
    assert "Not quite" in widget.feedback["period"].value and "hub recorded your answer" in widget.feedback["period"].value
    assert period.explanation[:15] not in shown_text(widget)
    assert "Recorded on the hub for <b>alice</b>" in widget.status.value
    widget.select("period", period.correct_letters)
    assert widget.check("period") is True
    assert "Correct" in widget.feedback["period"].value and "first answer is the one graded" in widget.feedback["period"].value
    assert markdown_to_html(period.explanation) in widget.feedback["period"].value  # the service's explanation
    widget.select("why-slew", multi.correct_letters)
    assert widget.check("why-slew") is True
    assert markdown_to_html(multi.explanation) in widget.feedback["why-slew"].value
    assert sent == [(QUIZ, "period", [wrong]), (QUIZ, "period", list(period.correct_letters)),
                    (QUIZ, "why-slew", sorted(multi.correct_letters))]
    # the hub's record (the one graded): three attempts, signed by the server
    record = store.all_responses()[f"{QUIZ}__alice.json"]
    assert record["signer"] == "server" and len(record["attempts"]) == 3
    # the student's own copy: the same attempts at the service's times, unsigned, and said where it is
    mine = json.loads((tmp_path / "responses" / f"{QUIZ}__alice.json").read_text(encoding="utf-8"))
    assert "signer" not in mine and "chain" not in mine and not any("mac" in a for a in mine["attempts"])
    assert [(a["question"], a["choices"], a["time"], a["id"]) for a in mine["attempts"]] == \
        [(a["question"], a["choices"], a["time"], a["id"]) for a in record["attempts"]]
    assert "Saved 3 attempt(s)" in widget.status.value and "attempt 3" in widget.status.value
    # nothing shown speaks of a key (the explanations are the course's text, taken out first)
    text = shown_text(widget)
    for q in (period, multi):
        text = text.replace(markdown_to_html(q.explanation), "")
    assert "key" not in text.lower(), text


def test_the_same_widget_on_a_local_file_does_ask_for_a_key(tmp_path):
    """The contrast that makes the test above meaningful: locally, without a key, the widget says so."""
    from umirobot_edu.ui import quiz_widget

    qs.write_student_quizzes(QUIZ_DIR, tmp_path / "local")
    widget = quiz_widget.show_quiz(QUIZ, student="alice", quizzes_dir=tmp_path / "local",
                                   responses_dir=tmp_path / "responses")
    assert widget.hub_mode is False
    widget.select("period", ["b"])
    widget.check("period")
    assert "No quiz key is installed" in widget.status.value


def _closed_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]  # closed again when this returns: a connection to it is refused


def test_a_service_that_does_not_answer_leaves_not_recorded_and_counts_nothing(hub_quiz, tmp_path, monkeypatch):
    folder, quiz = hub_quiz
    _on_hub(monkeypatch, f"http://127.0.0.1:{_closed_port()}/services/umirobot-quiz/")
    widget = _widget(folder, tmp_path)
    period = quiz.question("period")
    widget.select("period", period.correct_letters)
    for _ in range(2):  # the real client, to a port nobody listens on; pressing again changes nothing
        assert widget.check("period") is None
        assert "Not recorded" in widget.feedback["period"].value
        assert "NOT recorded on the hub" in widget.status.value and "no answer" in widget.status.value
        assert widget.attempts == [] and not (tmp_path / "responses").exists()
    assert "key" not in shown_text(widget).lower()


def test_a_refused_or_garbled_reply_is_not_recorded_either(hub_quiz, tmp_path, monkeypatch, service):
    from umirobot_edu.ui import quiz_widget

    folder, quiz = hub_quiz
    _on_hub(monkeypatch)
    widget = _widget(folder, tmp_path)
    period = quiz.question("period")
    widget.select("period", period.correct_letters)

    def refuse(*args, **kwargs):
        raise HubServiceError(429, "POST .../api/attempts: 429 too many requests: at most 30 quiz attempts")
    monkeypatch.setattr(quiz_widget, "post_attempt", refuse)
    assert widget.check("period") is None and "429" in widget.status.value
    monkeypatch.setattr(quiz_widget, "post_attempt", lambda *args, **kwargs: {"status": "ok"})
    assert widget.check("period") is None
    assert "Not recorded" in widget.feedback["period"].value and "not understood" in widget.status.value
    assert widget.attempts == [] and not (tmp_path / "responses").exists()


# ------------------------------------------------------------------ grading what the hub collected
def test_a_server_record_relabelled_as_a_students_file_is_not_blamed_on_a_student_called_the_server(tmp_path):
    """A genuine server record with its ``signer`` edited: FAILED for its student, no row for 'the quiz server'."""
    from umirobot_edu.instructor.quiz import grade as qg

    quiz = qz.parse_quiz(QUIZ_DIR / f"{QUIZ}.md")
    server_key, keys = os.urandom(32), {"alice": os.urandom(32), "bob": os.urandom(32)}
    attempts = [qs.new_attempt(q.id, q.correct_letters, seq=i) for i, q in enumerate(quiz.questions)]
    path = tmp_path / f"{QUIZ}__alice.json"
    qs.save_responses(path, quiz.name, quiz.digest, "alice", attempts, key=server_key, signer="student")
    report = qg.grade_responses(quiz, [tmp_path], keys=keys, server_key=server_key)
    assert sorted(g.student for g in report.grades) == ["alice"]
    alice = report.grades[0]
    assert alice.verified == "FAILED" and alice.total == 0
    assert any("the quiz server" in n for n in alice.notes), alice.notes

