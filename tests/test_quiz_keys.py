"""Quiz responses bound to their student: normalised ids, keys, the HMAC chain, server vouching."""
from __future__ import annotations

import csv
import io
import json
import os
import stat
from datetime import datetime, timedelta, timezone
from pathlib import Path

import pytest

from umirobot_edu.course.quiz import format as qz
from umirobot_edu.course.quiz import keys as qk
from umirobot_edu.course.quiz import student as qs
from umirobot_edu.instructor.quiz import cli as quiz_cli
from umirobot_edu.instructor.quiz import grade as qg
from umirobot_edu.instructor.quiz import keys as ik

REPO = Path(__file__).resolve().parents[1]
QUIZ_PATH = REPO / "quizzes" / "02_servo_motors.md"
T0 = datetime(2026, 12, 1, 9, 0, tzinfo=timezone.utc)


@pytest.fixture(autouse=True)
def private_key_dir(tmp_path, monkeypatch):
    """Never read or write the real ~/.config: keys go to a folder of this test."""
    monkeypatch.setenv(qk.ENV_KEY_DIR, str(tmp_path / "installed-keys"))


@pytest.fixture(scope="module")
def quiz():
    return qz.parse_quiz(QUIZ_PATH)


@pytest.fixture()
def issued(tmp_path):
    roster = tmp_path / "roster.csv"
    roster.write_text("student_id,email,name\nalice,a@x.org,Alice\nBob,b@x.org,Bob\ncarol,c@x.org,Carol\n",
                      encoding="utf-8")
    keys_csv = tmp_path / "keys.csv"
    assert ik.issue_keys(roster, keys_csv) == (3, 0)
    return {"roster": roster, "csv": keys_csv, "keys": ik.load_keys(keys_csv)}


def wrong_of(q):
    return next(x for x in q.letters if x not in q.correct_letters)


def answer(path, quiz, student, answers, key=None, start=T0, signer="student"):
    attempts = [qs.new_attempt(qid, letters, when=start + timedelta(seconds=i), seq=i)
                for i, (qid, letters) in enumerate(answers)]
    return qs.save_responses(path, quiz.name, quiz.digest, student, attempts, key=key, signer=signer)


def edit(path, change):
    data = json.loads(path.read_text(encoding="utf-8"))
    change(data)
    path.write_text(json.dumps(data, indent=1), encoding="utf-8")


def grade_of(report, student):
    return next(g for g in report.grades if g.student.lower() == student.lower())


# -- ids and file names --------------------------------------------------------------------
def test_file_names_fold_case_and_spaces_and_never_collide():
    assert qk.file_stem("Alice") == qk.file_stem(" alice ") == qk.file_stem("ALICE") == "alice"
    assert qk.file_stem("Ada  Lovelace") == qk.file_stem("ada lovelace")
    names = {qk.file_stem(s) for s in ("a l", "a_l", "a-l", "a.l", "a/l", "al", "aé")}
    assert len(names) == 7  # injective: every distinct normalised id gets its own file
    assert all(n == n.lower() for n in names)  # nothing differs only in case (case-insensitive disks)
    with pytest.raises(ValueError, match="empty"):
        qk.file_stem("   ")
    with pytest.raises(ValueError, match="at most 64"):
        qk.file_stem("x" * 65)


def test_saving_into_another_students_file_is_refused(tmp_path, quiz):
    path = qs.response_path(tmp_path, quiz.name, "alice")
    answer(path, quiz, "alice", [("period", ["b"])])
    answer(path, quiz, "ALICE ", [("period", ["a"])])  # the same student, typed differently
    assert len(json.loads(path.read_text())["attempts"]) == 2
    with pytest.raises(ValueError, match="holds the answers of 'alice'"):
        answer(path, quiz, "carol", [("period", ["b"])])


def test_times_are_ordered_by_their_offsets(tmp_path, quiz):
    period = quiz.question("period")
    # 10:00+02:00 is 08:00 UTC: before 08:30Z, although it sorts after it as text
    early = dict(qs.new_attempt("period", [wrong_of(period)]), time="2026-12-01T10:00:00+02:00")
    late = dict(qs.new_attempt("period", period.correct_letters), time="2026-12-01T08:30:00Z")
    assert qs.attempt_order(early) < qs.attempt_order(late)
    path = tmp_path / "r.json"
    qs.save_responses(path, quiz.name, quiz.digest, "dan", [late, early])
    assert grade_of(qg.grade_responses(quiz, [path]), "dan").scores["period"] == 0.0  # the earlier one
    edit(path, lambda d: d["attempts"][0].update(time="yesterday"))
    report = qg.grade_responses(quiz, [path])
    assert any("not ISO 8601" in p.message for p in report.problems)


# -- keys ------------------------------------------------------------------------------------
def test_keys_are_private_kept_on_reissue_and_installed_with_one_command(tmp_path, issued, capsys):
    assert stat.S_IMODE(issued["csv"].stat().st_mode) == 0o600
    assert set(issued["keys"]) == {"alice", "bob", "carol"}
    assert len(set(issued["keys"].values())) == 3
    with issued["roster"].open("a", encoding="utf-8") as fh:
        fh.write("dan,d@x.org,Dan\n")
    assert ik.issue_keys(issued["roster"], issued["csv"]) == (1, 3)
    again = ik.load_keys(issued["csv"])
    assert {k: again[k] for k in issued["keys"]} == issued["keys"]  # nobody's key changed
    row = next(r for r in csv.DictReader(io.StringIO(issued["csv"].read_text())) if r["student_id"] == "Bob")
    command = row["install_command"].split()
    assert command[:3] == ["umirobot-edu", "quiz", "install-key"]
    assert quiz_cli.cli("quiz", command[2:]) == 0
    assert "key installed" in capsys.readouterr().out
    assert qk.find_key("bob") == qk.find_key(" BOB") == issued["keys"]["bob"]
    installed = next((tmp_path / "installed-keys").iterdir())
    assert stat.S_IMODE(installed.stat().st_mode) == 0o600
    assert qk.find_key("alice") is None
    assert quiz_cli.cli("quiz", ["install-key", "not-a-key"]) == 1
    assert "expected 'uqk1." in capsys.readouterr().err


def test_roster_ids_that_fold_together_are_refused(tmp_path):
    roster = tmp_path / "roster.csv"
    roster.write_text("student_id\nAlice\n alice\n", encoding="utf-8")
    with pytest.raises(ValueError, match="same as 'Alice'"):
        ik.issue_keys(roster, tmp_path / "keys.csv")
    assert not (tmp_path / "keys.csv").exists()


# -- the chain -------------------------------------------------------------------------------
@pytest.fixture()
def signed_class(tmp_path, quiz, issued):
    """alice and bob answer with their keys; bob's first answer to 'period' is wrong."""
    d = tmp_path / "responses"
    keys = issued["keys"]
    period = quiz.question("period")
    every = [(q.id, q.correct_letters) for q in quiz.questions]
    answer(qs.response_path(d, quiz.name, "alice"), quiz, "alice", every, key=keys["alice"])
    bob = qs.response_path(d, quiz.name, "Bob")
    answer(bob, quiz, "Bob", [("period", [wrong_of(period)]), ("period", period.correct_letters),
                              ("why-slew", quiz.question("why-slew").correct_letters)], key=keys["bob"])
    return {"dir": d, "keys": keys, "bob": bob, "n": len(quiz.questions)}


def test_honest_signed_files_verify_and_score_as_before(signed_class, quiz):
    report = qg.grade_responses(quiz, [signed_class["dir"]], keys=signed_class["keys"])
    assert not report.problems
    alice, bob = grade_of(report, "alice"), grade_of(report, "bob")
    assert alice.verified == bob.verified == "key"
    assert alice.total == signed_class["n"]
    assert bob.scores["period"] == 0.0 and bob.scores["why-slew"] == 1.0


def test_another_students_forged_file_is_detected_and_not_counted(signed_class, quiz):
    d, keys = signed_class["dir"], signed_class["keys"]
    every = [(q.id, q.correct_letters) for q in quiz.questions]
    # carol writes a perfect file in bob's name, signed with her own key, and one unsigned
    answer(d / "zz_from_carol.json", quiz, "Bob", every, key=keys["carol"])
    answer(d / "zz_unsigned.json", quiz, "bob", every)
    report = qg.grade_responses(quiz, [d], keys=keys)
    bob = grade_of(report, "bob")
    assert bob.verified == "FAILED"
    assert bob.scores["period"] == 0.0  # still his own first, wrong, answer
    assert bob.total == 1.0  # only his own why-slew: nothing of the forged files counts
    notes = " | ".join(bob.notes)
    assert "zz_from_carol.json: attempt 1 names 'Bob' but was signed with the key of 'carol'" in notes
    assert "not counted: zz_unsigned.json is unsigned (no quiz key was installed" in notes  # beside signed: FAILED
    row = next(r for r in csv.DictReader(io.StringIO(report.grades_csv())) if r["student"].lower() == "bob")
    assert "zz_from_carol.json" in row["notes"] and row["verified"] == "FAILED"
    assert grade_of(report, "alice").verified == "key"


def test_a_forged_file_names_the_key_that_signed_it(signed_class, quiz):
    """Carol signs a perfect file naming alice: the CSV names carol's key, and alice's own file still counts."""
    d, keys = signed_class["dir"], signed_class["keys"]
    every = [(q.id, q.correct_letters) for q in quiz.questions]
    bob_before = grade_of(qg.grade_responses(quiz, [d], keys=keys), "bob")
    answer(d / "zz_forged.json", quiz, "alice", every, key=keys["carol"], start=T0 - timedelta(days=1))
    report = qg.grade_responses(quiz, [d], keys=keys)
    rows = {r["student"].lower(): r for r in csv.DictReader(io.StringIO(report.grades_csv()))}
    # the signer is named, in her own row (FAILED) and in the named student's
    assert rows["carol"]["verified"] == "FAILED"
    assert "zz_forged.json: this key signed a file naming 'alice' (a forgery)" in rows["carol"]["notes"]
    assert "signed with the key of 'carol'" in rows["alice"]["notes"]
    # alice is not blamed: her own signed file still verifies and scores as before
    alice = grade_of(report, "alice")
    assert alice.verified == "key" and alice.total == signed_class["n"]
    assert grade_of(report, "carol").total == 0
    assert grade_of(report, "bob").scores == bob_before.scores
    assert any("signed with the key of 'carol' (forged)" in p.message and "zz_forged.json" in p.path
               for p in report.problems)


@pytest.mark.parametrize("tamper, words, period_counts", [
    (lambda d: d["attempts"].pop(0), "first attempt was removed", False),
    (lambda d: d["attempts"][0].update(choices=["b"]), "attempt 1 was edited", False),
    (lambda d: d["attempts"].insert(0, d["attempts"].pop(1)), "attempt 1 does not follow", False),
    (lambda d: d["attempts"].pop(), "attempts were removed from its end", True),
    (lambda d: d["attempts"][2].update(time="2026-11-30T09:00:00+00:00"), "attempt 3 was edited", True),
])
def test_edited_or_reordered_attempts_are_named_and_not_counted(signed_class, quiz, tamper, words,
                                                                  period_counts):
    edit(signed_class["bob"], tamper)
    report = qg.grade_responses(quiz, [signed_class["dir"]], keys=signed_class["keys"])
    bob = grade_of(report, "bob")
    assert bob.verified == "FAILED"
    assert words in " | ".join(bob.notes), bob.notes
    assert any(words in p.message for p in report.problems)
    # the deleted or rewritten wrong first answer never turns into full marks
    assert bob.scores["period"] == (0.0 if period_counts else None)
    assert grade_of(report, "alice").verified == "key"


def test_grading_without_keys_says_nothing_was_checked(signed_class, quiz, tmp_path, capsys):
    report = qg.grade_responses(quiz, [signed_class["dir"]])
    assert {g.verified for g in report.grades} == {"not checked"}
    out = tmp_path / "g.csv"
    assert quiz_cli.cli("quiz", ["grade", str(QUIZ_PATH), str(signed_class["dir"]), "-o", str(out)]) == 0
    assert "signatures not checked" in capsys.readouterr().out
    edit(signed_class["bob"], lambda d: d["attempts"].pop(0))
    code = quiz_cli.cli("quiz", ["grade", str(QUIZ_PATH), str(signed_class["dir"]), "-o", str(out),
                                 "--keys", str(tmp_path / "keys.csv"), "--bom"])
    assert code == 1
    text = out.read_text(encoding="utf-8")
    assert text.startswith("\ufeffstudent,") and "first attempt was removed" in text
    assert stat.S_IMODE(out.stat().st_mode) == 0o600


def test_server_signed_files_are_accepted_as_vouched_for(tmp_path, quiz, issued):
    server_key = os.urandom(32)
    path = tmp_path / "hub" / "r.json"
    answer(path, quiz, "carol", [("period", ["b"])], key=server_key, signer="server")
    token_file = tmp_path / "server.key"
    token_file.write_text(qk.key_token("quiz-server", server_key))
    code = quiz_cli.cli("quiz", ["grade", str(QUIZ_PATH), str(path), "-o", str(tmp_path / "g.csv"),
                                 "--keys", str(issued["csv"]), "--server-key", str(token_file)])
    assert code == 0
    row = next(csv.DictReader(io.StringIO((tmp_path / "g.csv").read_text())))
    assert row["verified"] == "server" and "vouched for by the server" in row["notes"]
    # the student's own key cannot pass for the server's
    report = qg.grade_responses(quiz, [path], keys=issued["keys"], server_key=issued["keys"]["carol"])
    assert grade_of(report, "carol").verified == "FAILED"
    report = qg.grade_responses(quiz, [path], keys=issued["keys"])
    assert "no --server-key" in " ".join(grade_of(report, "carol").notes)


def test_with_only_the_server_key_unsigned_and_foreign_files_are_named_and_not_counted(tmp_path, quiz):
    """A hub-graded folder: a back-dated unsigned file beside the server's, and one from another hub."""
    server_key, other_hub = os.urandom(32), os.urandom(32)
    d = tmp_path / "hub-responses"
    period = quiz.question("period")
    # the server recorded carol's wrong first answer; dan answered nothing on this hub
    answer(d / "carol.json", quiz, "carol", [("period", [wrong_of(period)])], key=server_key, signer="server")
    every = [(q.id, q.correct_letters) for q in quiz.questions]
    early = T0 - timedelta(days=2)
    answer(d / "carol-extra.json", quiz, "carol", every, start=early, signer="server")  # unsigned
    edit(d / "carol-extra.json", lambda data: data.update(signer="server"))
    answer(d / "dan.json", quiz, "dan", every, start=early)  # unsigned, no signer
    answer(d / "erin.json", quiz, "erin", every, key=other_hub, signer="server")  # another hub's key
    token_file = tmp_path / "server.key"
    token_file.write_text(qk.key_token("quiz-server", server_key))
    out = tmp_path / "g.csv"
    assert quiz_cli.cli("quiz", ["grade", str(QUIZ_PATH), str(d), "-o", str(out), "--server-key",
                                 str(token_file)]) == 1
    rows = {r["student"]: r for r in csv.DictReader(io.StringIO(out.read_text()))}
    assert rows["carol"]["score"] == "0" and rows["carol"]["period"] == "0"  # the server's first answer
    assert "carol-extra.json" in rows["carol"]["notes"] and "not counted" in rows["carol"]["notes"]
    assert rows["dan"]["score"] == "0" and "dan.json is not signed by the quiz server" in rows["dan"]["notes"]
    assert rows["erin"]["score"] == "0" and "another key than this server's" in rows["erin"]["notes"]
    for who in ("carol", "dan", "erin"):
        assert rows[who]["verified"] == "FAILED", rows[who]
    # the same folder without the forgeries: carol's server file alone, verified by the server
    for name in ("carol-extra.json", "dan.json", "erin.json"):
        (d / name).unlink()
    assert quiz_cli.cli("quiz", ["grade", str(QUIZ_PATH), str(d), "-o", str(out), "--server-key",
                                 str(token_file)]) == 0
    rows = {r["student"]: r for r in csv.DictReader(io.StringIO(out.read_text()))}
    assert rows["carol"]["verified"] == "server" and rows["carol"]["score"] == "0"


def test_self_typed_formula_ids_are_escaped_in_the_csv(tmp_path, quiz):
    answer(tmp_path / "r.json", quiz, '=HYPERLINK("http://evil.example","x")', [("period", ["b"])])
    text = qg.grade_responses(quiz, [tmp_path]).grades_csv()
    row = next(csv.DictReader(io.StringIO(text)))
    assert row["student"].startswith("'=HYPERLINK")


# -- the widget signs what it saves ----------------------------------------------------------
def test_widget_signs_attempts_with_the_installed_key(tmp_path, quiz, issued):
    from umirobot_edu.ui import quiz_widget

    qs.write_student_quizzes(REPO / "quizzes", tmp_path / "quizzes")
    row = next(r for r in csv.DictReader(io.StringIO(issued["csv"].read_text())) if r["student_id"] == "alice")
    qk.install_key(row["token"])
    widget = quiz_widget.show_quiz(quiz.name, student="Alice", quizzes_dir=tmp_path / "quizzes",
                                   responses_dir=tmp_path / "responses")
    period = quiz.question("period")
    for letters in ([wrong_of(period)], period.correct_letters):
        widget.select("period", letters)
        widget.check("period")
    assert "No quiz key" not in widget.status.value
    again = quiz_widget.show_quiz(quiz.name, student="alice", quizzes_dir=tmp_path / "quizzes",
                                  responses_dir=tmp_path / "responses")  # a restarted kernel
    again.select("why-slew", quiz.question("why-slew").correct_letters)
    again.check("why-slew")
    report = qg.grade_responses(quiz, [tmp_path / "responses"], keys=issued["keys"])
    alice = grade_of(report, "alice")
    assert alice.verified == "key" and not report.problems
    assert alice.scores == {**{q.id: None for q in quiz.questions}, "period": 0.0, "why-slew": 1.0}
    unkeyed = quiz_widget.show_quiz(quiz.name, student="dan", quizzes_dir=tmp_path / "quizzes",
                                    responses_dir=tmp_path / "responses")
    unkeyed.select("period", ["b"])
    unkeyed.check("period")
    assert "No quiz key is installed" in unkeyed.status.value
