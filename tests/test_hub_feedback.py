"""Feedback returned through the hub's ``umirobot-quiz`` service: published by an admin, each student reads their own.

The service runs in a thread of this process with the benchmark's stand-in for
the hub's token check (``FakeHubAuth``: a token is its user's name,
``instructor`` the admin), the same as ``tests/test_hub_quotas.py``; the real
hub's path (the hub's token check, ``publish_feedback`` with the hub's user
list, a student's server fetching its own) is in ``tests/test_hub_service.py``.
"""
from __future__ import annotations

import json
from pathlib import Path

import hub_support
import pytest
import requests

from umirobot_edu.course.hub_client import fetch_feedback
from umirobot_edu.instructor.grading.roster import load_roster
from umirobot_edu.instructor.hub.feedback import FeedbackPublishError, feedback_targets
from umirobot_edu.instructor.hub.quotas import Quotas
from umirobot_edu.instructor.hub.service.store import Store

ROOT = Path(__file__).resolve().parents[1]
A = "01_servo_maths"
USERS = ("alice", "bob", "instructor")


@pytest.fixture
def service(tmp_path):
    bench = hub_support.bench("bench_hub_service")
    store = Store.from_course(tmp_path / "data", ROOT, "", 200_000, Quotas())
    url, stop = bench.serve_in_thread(store, bench.user_tokens(USERS))
    yield url, store
    stop()


def _post(url, who, assignment, user, text: str | bytes):
    data = text.encode() if isinstance(text, str) else text
    return requests.post(f"{url}api/feedback/{assignment}/{user}", data=data, timeout=30,
                         headers={"Authorization": f"token {who}", "Content-Type": "text/markdown"})


def _get(url, who):
    return requests.get(f"{url}api/feedback", headers={"Authorization": f"token {who}"}, timeout=30)


def test_each_student_reads_only_their_own_and_only_an_admin_publishes(service, tmp_path):
    url, store = service
    assert _post(url, "instructor", A, "alice", "# alice: 9 / 10\n").status_code == 201
    assert _post(url, "instructor", A, "bob", "# bob: 3 / 10\n").status_code == 201
    alice = _get(url, "alice").json()
    assert alice["student"] == "alice" and [f["text"] for f in alice["feedback"]] == ["# alice: 9 / 10\n"]
    assert "bob" not in json.dumps(alice)
    assert [f["text"] for f in _get(url, "bob").json()["feedback"]] == ["# bob: 3 / 10\n"]
    # no way to name another: a query or a path naming bob still answers alice's own, or is refused
    assert "bob" not in requests.get(f"{url}api/feedback?user=bob", headers={"Authorization": "token alice"},
                                     timeout=30).text
    assert requests.get(f"{url}api/feedback/{A}/bob", headers={"Authorization": "token alice"},
                        timeout=30).status_code == 405
    assert _get(url, "instructor").json()["feedback"] == []  # the admin's call: the admin's own, none
    # a student cannot publish, not even for themselves; no token: 403
    refused = _post(url, "alice", A, "bob", "you failed")
    assert refused.status_code == 403 and "admin" in refused.json()["message"]
    assert _post(url, "alice", A, "alice", "10 / 10").status_code == 403
    assert requests.get(f"{url}api/feedback", timeout=30).status_code == 403
    assert [f["text"] for f in _get(url, "bob").json()["feedback"]] == ["# bob: 3 / 10\n"]


def test_versions_are_kept_an_unchanged_text_stored_once_bad_input_refused(service):
    url, store = service
    assert _post(url, "instructor", A, "alice", "first").json()["version"] == 1
    again = _post(url, "instructor", A, "alice", "first")
    assert again.status_code == 200 and again.json()["unchanged"] and again.json()["version"] == 1
    assert _post(url, "instructor", A, "alice", "regraded").json()["version"] == 2
    folder = store.data_dir / "feedback" / A / "alice"
    assert (folder / "0001.md").read_text() == "first" and (folder / "0002.md").read_text() == "regraded"
    assert [f["version"] for f in _get(url, "alice").json()["feedback"]] == [1, 2]
    for assignment, user, body, status in (("99_nope", "alice", "x", 404), (A, "alice", b"\xff\xfe", 400),
                                           (A, "alice", "x" * 1_000_001, 413)):
        reply = _post(url, "instructor", assignment, user, body)
        assert reply.status_code == status, reply.text
    assert len(list(folder.glob("*.md"))) == 2  # nothing refused was stored


def test_a_students_server_saves_its_feedback_and_never_overwrites_a_file(service, tmp_path, monkeypatch):
    url, _ = service
    _post(url, "instructor", A, "alice", "v1")
    folder = tmp_path / "feedback"
    kwargs = {"token": "alice"}
    monkeypatch.setenv("UMIROBOT_QUIZ_SERVICE_URL", url)
    written, items = fetch_feedback(folder, **kwargs)
    assert written == [folder / f"{A}.md"] and (folder / f"{A}.md").read_text() == "v1"
    (folder / f"{A}.md").write_text("v1 with my notes")
    _post(url, "instructor", A, "alice", "v2")
    written, items = fetch_feedback(folder, **kwargs)
    assert written == [folder / f"{A}.v2.md"] and [i["version"] for i in items] == [1, 2]
    assert (folder / f"{A}.md").read_text() == "v1 with my notes"  # the student's copy kept


def test_who_gets_which_file_is_checked_before_anything_is_sent(tmp_path):
    fb = tmp_path / "feedback"
    fb.mkdir()
    (fb / "alice.md").write_text("a")
    (fb / "s002.md").write_text("b")
    with pytest.raises(FeedbackPublishError) as err:
        feedback_targets(fb, ["alice", "bob"])
    assert "s002.md" in str(err.value) and "nothing was published" in str(err.value)
    roster = tmp_path / "roster.csv"
    roster.write_text("student_id,submission\nalice,alice\ns002,bob\n")
    assert feedback_targets(fb, ["alice", "bob"], load_roster(roster)) == {"alice": fb / "alice.md",
                                                                          "bob": fb / "s002.md"}
    roster.write_text("student_id,submission\nalice,alice\ns002,alice\n")  # two files, one hub user
    with pytest.raises(FeedbackPublishError, match="both name the hub user 'alice'"):
        feedback_targets(fb, ["alice", "bob"], roster)
    (fb / "alice.md").unlink()
    (fb / "s002.md").unlink()
    with pytest.raises(FeedbackPublishError, match="no feedback file"):
        feedback_targets(fb, ["alice"])


def test_the_notebooks_my_feedback_button_shows_the_students_own(service, tmp_path, monkeypatch):
    from umirobot_edu.ui.submit_button import SubmitButton

    url, _ = service
    _post(url, "instructor", A, "alice", "**Score: 9 / 10**\n")
    _post(url, "instructor", A, "bob", "bob-only-marker\n")
    monkeypatch.setenv("HOME", str(tmp_path))
    for name, value in {"UMIROBOT_QUIZ_SERVICE_URL": url, "JUPYTERHUB_API_TOKEN": "alice",
                        "JUPYTERHUB_SERVICE_PREFIX": "/user/alice/"}.items():
        monkeypatch.setenv(name, value)
    button = SubmitButton(A)
    assert "umirobot-feedback" in str([c._dom_classes for c in button.widget.children[0].children])
    written = button.show_feedback()
    assert written == [tmp_path / "umirobot-course" / "feedback" / f"{A}.md"]
    assert "<strong>Score: 9 / 10</strong>" in button.feedback.value and "bob-only" not in button.feedback.value
