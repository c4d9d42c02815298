"""The challenge's peer scoring, contribution statements and hand-ins, and the end-of-course survey.

Fast, no hub: the rating question type of the quiz format; the results against hand-computed means
and winners (a tie named as a tie); the hub service's store refusing each kind of bad input with
nothing recorded lost, crossing the deadline on its own clock; the survey stored anonymously; the
chart's segments against a hand computation; the local, signed ballot files end to end; and the real
service (tornado, a fake of the hub's token check) showing that a teammate's token reads neither
another's statement nor their ballots. The demo hub's run is in tests/test_hub_service.py.
"""
from __future__ import annotations

import json
import os
import re
import shutil
from datetime import datetime, timedelta, timezone
from pathlib import Path

import challenge_support as cs
import pytest

ROOT = Path(__file__).resolve().parents[1]


# ------------------------------------------------------------------ the rating question type
def test_the_survey_file_is_five_rating_questions_of_the_papers_components():
    from umirobot_edu.course.quiz.format import parse_quiz

    survey = parse_quiz(ROOT / "quizzes" / "survey.md")
    assert survey.is_survey and [q.id for q in survey.questions] == ["groupwork", "lectures", "umirobot",
                                                                      "challenge", "slack"]
    assert all(q.rating and q.values == (1, 2, 3, 4, 5) and not q.correct_letters for q in survey.questions)


@pytest.mark.parametrize("body, message", [
    ("## q [rating]\nHow?\n\n- [x] good\n- [ ] bad\n", "has no correct answer; write '- [ ] good'"),
    ("## q [rating]\nHow?\n\nscale: 5-1\n", "expected LOW-HIGH with LOW < HIGH"),
    ("## q [rating]\nHow?\n", "neither a scale"),
    ("## q [rating]\nHow?\n\nscale: 1-5\n- [ ] a\n- [ ] b\n", "listed choices after a scale line"),
    ("## q\nHow?\n\n- [x] a\n- [ ] b\n\n> because\n", "a survey's questions are rating questions"),
])
def test_a_broken_survey_is_refused_naming_the_rule(body, message):
    from umirobot_edu.course.quiz.format import QuizFormatError, parse_quiz_text

    with pytest.raises(QuizFormatError, match=re.escape(message)):
        parse_quiz_text("# S\nsurvey: Rate it\n\n" + body, path="survey.md")


def test_a_weekly_quiz_holds_no_rating_question_and_listed_choices_rate_by_number_or_letter():
    from umirobot_edu.course.quiz.format import QuizFormatError, parse_quiz_text

    with pytest.raises(QuizFormatError, match="would count for nothing"):
        parse_quiz_text("# Q\nlecture: 02 Servo\n\n## q [rating]\nHow?\n\nscale: 1-5\n", path="02_servo.md",
                        min_questions=1)
    q = parse_quiz_text("# S\nsurvey: Rate\n\n## pace [rating]\nThe pace?\n\n- [ ] slow\n- [ ] right\n- [ ] fast\n",
                        path="survey.md").questions[0]
    assert q.values == (1, 2, 3) and q.rating_value("b") == 2 and q.rating_value(3) == 3
    for bad in (0, 4, 2.0, "d", True):
        with pytest.raises(ValueError, match="expected one of the letters a, b, c or the numbers 1..3"):
            q.rating_value(bad)
    with pytest.raises(ValueError, match="no correct answer to score"):
        q.score(["a"])


def test_quiz_check_takes_the_survey_and_export_and_grade_refuse_it(tmp_path, capsys):
    from umirobot_edu.instructor.quiz.cli import cli

    assert cli("quiz", ["check", str(ROOT / "quizzes")]) == 0
    assert cli("quiz", ["export", str(ROOT / "quizzes" / "survey.md"), "--format", "moodle-xml",
                        "-o", str(tmp_path / "x.xml")]) == 1
    assert "rating questions cannot be exported" in capsys.readouterr().err and not (tmp_path / "x.xml").exists()
    assert cli("quiz", ["grade", str(ROOT / "quizzes" / "survey.md"), str(tmp_path), "-o",
                        str(tmp_path / "g.csv")]) == 1
    assert "is a survey: nothing to grade" in capsys.readouterr().err
    # the weekly quizzes' export is unchanged: a directory leaves the survey out
    assert cli("quiz", ["export", str(ROOT / "quizzes"), "--format", "gift", "-o", str(tmp_path / "q.gift")]) == 0


# ------------------------------------------------------------------ results by hand
def _teams():
    from umirobot_edu.course.challenge import Teams, TeamInfo

    return Teams(tuple(TeamInfo(t, tuple(m), t.title()) for t, m in cs.TEAMS.items()))


def test_team_scores_means_ballot_counts_and_winners_against_the_hand_computation():
    from umirobot_edu.instructor.challenge.results import Ballot, team_scores

    ballots = [Ballot(v, t, s, "2027-05-20T10:00:00+00:00") for v, t, s in cs.ballots()]
    # s01 changed their mind about green: the earlier ballot is replaced by the later, not averaged in
    ballots.append(Ballot("s01", "green", dict(gripper=1, master=1, smoothness=1, presentation=1),
                          "2027-05-19T10:00:00+00:00"))
    # what must not count: one's own team, an unknown team, a score out of range, a non-integer
    ballots += [Ballot("s02", "red", dict(gripper=5, master=5, smoothness=5, presentation=5), "2027-05-20T11:00"),
                Ballot("s02", "purple", dict(gripper=5, master=5, smoothness=5, presentation=5), "2027-05-20T11:00"),
                Ballot("s03", "blue", dict(gripper=6, master=5, smoothness=5, presentation=5), "2027-05-20T11:00"),
                Ballot("s03", "blue", dict(gripper=4.5, master=5, smoothness=5, presentation=5), "2027-05-20T11:00")]
    results = team_scores(_teams(), ballots)
    cs.check_results(results)
    assert len(results["left_out"]) == 4
    assert any("own team" in w for w in results["left_out"]) and any("no team 'purple'" in w
                                                                     for w in results["left_out"])
    assert not results["graded"]


# ------------------------------------------------------------------ the service's store
@pytest.fixture
def store(tmp_path):
    from umirobot_edu.instructor.hub.service.challenge import ChallengeStore

    return ChallengeStore(tmp_path / "data", cs.course_toml(tmp_path / "course"), ROOT)


def _ballot(team: str, **scores) -> dict:
    return {"team": team, "scores": {**dict(gripper=3, master=3, smoothness=3, presentation=3), **scores}}


def test_the_store_refuses_bad_ballots_with_a_message_and_loses_nothing(store):
    from umirobot_edu.instructor.hub.service.store import RequestError

    first = store.record_ballot("s01", _ballot("green", gripper=4))
    assert first["team"] == "green" and not first["replaced"]
    path = store._ballots_path("s01")
    before = path.read_bytes()
    refusals = [(_ballot("red"), 403, "your own team"), (_ballot("purple"), 404, "no team 'purple'"),
                (_ballot("green", master=0), 400, "master = 0: a score is a whole number from 1 to 5"),
                (_ballot("green", master=2.5), 400, "master = 2.5"),
                (_ballot("green", master="4"), 400, "master = '4'"),
                ({"team": "green", "scores": {"gripper": 3}}, 400, "missing ['master', 'smoothness', 'presentation']")]
    for body, status, message in refusals:
        with pytest.raises(RequestError) as err:
            store.record_ballot("s01", body)
        assert err.value.status == status and message in str(err.value), (body, str(err.value))
    assert path.read_bytes() == before  # nothing recorded lost, nothing half-written
    again = store.record_ballot("s01", _ballot("green", gripper=5))
    assert again["replaced"] and store.own_ballots("s01") == {"green": _ballot("green", gripper=5)["scores"]}
    kept = json.loads(path.read_text())["ballots"]["green"]
    assert [p["scores"]["gripper"] for p in kept["previous"]] == [4]  # the instructor keeps the history
    # the deadline, on the store's own clock: a ballot after it is refused, the last one stands
    store.now = lambda: datetime.now(timezone.utc) + timedelta(days=31)
    with pytest.raises(RequestError) as err:
        store.record_ballot("s01", _ballot("green", gripper=1))
    assert err.value.status == 409 and "closed" in str(err.value) and "stand" in str(err.value)
    assert store.own_ballots("s01")["green"]["gripper"] == 5
    assert (path.stat().st_mode & 0o777) == 0o600


def test_statements_only_for_ones_own_team_and_handins_for_the_team(store, tmp_path):
    import base64

    from umirobot_edu.instructor.hub.service.store import RequestError

    store.record_statement("s01", {"team": "red", "text": "I built the gripper; s03 did not come."})
    for body, status, message in (({"team": "green", "text": "x"}, 403, "not in team 'green'"),
                                  ({"team": "nope", "text": "x"}, 404, "no team 'nope'"),
                                  ({"team": "red", "text": "  "}, 403, "empty")):
        with pytest.raises(RequestError) as err:
            store.record_statement("s01", body)
        assert err.value.status == status and message in str(err.value)
    assert store.own_statement("s01")["text"].startswith("I built")
    assert store.own_statement("s02") is None  # a teammate sees no one's statement but their own
    rec = cs.recording(tmp_path / "run.npz")
    files = [{"kind": "design", "name": "gripper.stl", "data": base64.b64encode(b"solid g\nendsolid g\n").decode()},
             {"kind": "recording", "name": "run.npz", "data": base64.b64encode(rec.read_bytes()).decode()}]
    with pytest.raises(RequestError, match="one recording and at least one design file"):
        store.record_handin("s02", {"video": "https://v.example/red", "files": files[:1]})
    with pytest.raises(RequestError, match="plain file name"):
        store.record_handin("s02", {"video": "https://v.example/red",
                                    "files": [dict(files[0], name="../x.stl"), files[1]]})
    entry = store.record_handin("s02", {"video": "https://v.example/red", "files": files})
    assert entry["team"] == "red" and entry["number"] == 1 and entry["by"] == "s02"
    seen = store.team_handin("s03")["handin"]  # a teammate sees the team's hand-in, files and all
    assert seen["video"] == "https://v.example/red" and base64.b64decode(seen["files"][1]["data"]) == rec.read_bytes()
    assert store.view("s04")["handin"] is None  # another team's member does not


def test_the_survey_is_stored_anonymously_once_per_student_and_shown_from_five(store):
    from umirobot_edu.instructor.hub.service.store import RequestError

    with pytest.raises(RequestError) as err:
        store.record_survey("s01", {"answers": {"groupwork": 6}})
    assert err.value.status == 400 and "expected a whole number from 1 to 5" in str(err.value)
    with pytest.raises(RequestError, match="no question"):
        store.record_survey("s01", {"answers": {"food": 3}})
    for user, answers in zip(cs.STUDENTS[:4], cs.SURVEY_NOW):
        store.record_survey(user, {"answers": answers})
    with pytest.raises(RequestError) as err:
        store.record_survey("s01", {"answers": cs.SURVEY_NOW[0]})
    assert err.value.status == 409 and "answered this semester's survey already" in str(err.value)
    with pytest.raises(RequestError) as err:  # four responses: nothing is shown, not even to the instructor
        store.survey_responses()
    assert err.value.status == 403 and "none is shown before 5" in str(err.value)
    store.record_survey("s05", {"answers": cs.SURVEY_NOW[4]})
    raw = store._survey_path(cs.SEMESTER).read_text()
    data = json.loads(raw)
    assert data["answered"] == ["s01", "s02", "s03", "s04", "s05"]
    assert all(set(r) == set(cs.SURVEY_NOW[0]) for r in data["responses"])  # answers only: no user, no time
    assert sorted(map(json.dumps, data["responses"])) == sorted(map(json.dumps, cs.SURVEY_NOW[:5]))
    assert "time" not in raw and "T" not in "".join(str(v) for r in data["responses"] for v in r.values())
    assert store.survey_responses()["semesters"][cs.SEMESTER]["responses"] == data["responses"]


# ------------------------------------------------------------------ the survey's chart, by hand
def _collections():
    questions = [{"id": q} for q in ("groupwork", "lectures", "umirobot", "challenge", "slack")]
    return [{"format": "umirobot-edu-survey-responses", "semester": cs.PREVIOUS, "questions": questions,
             "responses": cs.SURVEY_BEFORE},
            {"format": "umirobot-edu-survey-responses", "semester": cs.SEMESTER, "questions": questions,
             "responses": cs.SURVEY_NOW}]


def test_survey_segments_are_each_semesters_share_of_the_mean_by_hand(tmp_path):
    from umirobot_edu.instructor.challenge.survey import SurveyError, survey_stats, write_report

    cs.check_segments(*survey_stats(_collections()))
    written = write_report(_collections(), tmp_path)
    assert written["png"].stat().st_size > 10_000
    assert "| Groupwork | 3.00 (4) | 4.22 (9) | 3.85 (13) |" in written["md"].read_text()
    with pytest.raises(SurveyError, match="4 response.* in all; no report"):
        survey_stats(_collections()[:1])


# ------------------------------------------------------------------ local, signed ballot files
def _ballot_args(team: str, **scores) -> list[str]:
    scores = {**dict(gripper=3, master=3, smoothness=3, presentation=3), **scores}
    return ["ballot", team] + sum(([f"--{d}", str(v)] for d, v in scores.items()), [])


def _keys(tmp_path) -> tuple[Path, dict]:
    import csv

    from umirobot_edu.course.quiz.keys import install_key
    from umirobot_edu.instructor.quiz.keys import issue_keys, load_keys

    roster = tmp_path / "roster.csv"
    roster.write_text("student_id,name\n" + "".join(f"{s},{s}\n" for s in cs.STUDENTS))
    keys_csv = tmp_path / "keys.csv"
    issue_keys(roster, keys_csv)
    key_dir = tmp_path / "student-keys"
    for row in csv.DictReader(keys_csv.open()):
        install_key(row["token"], key_dir)
    return key_dir, load_keys(keys_csv)


def test_local_ballots_signed_end_to_end_to_the_results_page(tmp_path, monkeypatch, capsys):
    from umirobot_edu.course.challenge import cli as student_cli
    from umirobot_edu.course.quiz.keys import ENV_KEY_DIR
    from umirobot_edu.instructor.challenge.cli import cli

    course = cs.course_toml(tmp_path / "course")
    key_dir, _ = _keys(tmp_path)
    monkeypatch.setenv(ENV_KEY_DIR, str(key_dir))
    monkeypatch.delenv("JUPYTERHUB_API_TOKEN", raising=False)
    teams = tmp_path / "teams.json"
    assert cli("challenge", ["teams", "--course", str(course), "-o", str(teams)]) == 0
    files = tmp_path / "handed-in"
    for voter, team, scores in cs.ballots():
        args = ["ballot", team, "--student", voter, "--teams", str(teams), "--out", str(files)]
        assert student_cli("challenge", args + sum(([f"--{d}", str(v)] for d, v in scores.items()), [])) == 0
    for s in cs.STUDENTS:
        assert student_cli("challenge", ["statement", cs.team_of(s), "--text", f"{s} wired the master.",
                                         "--student", s, "--teams", str(teams), "--out", str(files)]) == 0
    capsys.readouterr()
    # refused locally too, each with its message, and the file as it was
    before = (files / "challenge__s01.json").read_bytes()
    for args, message in ((_ballot_args("red"), "your own team"), (_ballot_args("purple"), "no team 'purple'"),
                          (_ballot_args("green", gripper=9), "gripper = 9: a score is a whole number from 1 to 5"),
                          (["statement", "green", "--text", "x"], "not in team 'green'")):
        assert student_cli("challenge", args + ["--student", "s01", "--teams", str(teams), "--out", str(files)]) == 1
        assert message in capsys.readouterr().err
    assert (files / "challenge__s01.json").read_bytes() == before
    # a forged file (s09's, edited by hand) counts for nothing, and is named
    genuine = (files / "challenge__s09.json").read_bytes()
    forged = json.loads(genuine)
    forged["ballots"]["red"]["scores"]["gripper"] = 1
    (files / "challenge__s09.json").write_text(json.dumps(forged))
    out, private = tmp_path / "posted", tmp_path / "private"
    results_args = ["results", "--course", str(course), "--local", str(files), "--keys", str(tmp_path / "keys.csv"),
                    "-o", str(out), "--private", str(private)]
    assert cli("challenge", results_args) == 0
    results = json.loads((private / "results.json").read_text())
    assert any("challenge__s09.json: not counted (its signature does not verify" in w for w in results["left_out"])
    assert results["ballots"] == 16
    # the genuine file back: the hand computation exactly
    (files / "challenge__s09.json").write_bytes(genuine)
    assert cli("challenge", results_args) == 0
    results = json.loads((private / "results.json").read_text())
    cs.check_results(results)
    cs.check_page(out, private)
    if os.environ.get("UMIROBOT_TEST_ARTIFACTS"):  # for a look at the page and the chart
        keep = Path(os.environ["UMIROBOT_TEST_ARTIFACTS"]) / "local"
        keep.mkdir(parents=True, exist_ok=True)
        for f in out.iterdir():
            shutil.copy(f, keep / f.name)


# ------------------------------------------------------------------ the real service, a fake hub check
@pytest.fixture
def service(tmp_path):
    import hub_support

    from umirobot_edu.instructor.hub.service.store import Store

    bench = hub_support.bench("bench_hub_service")
    store = Store.from_course(tmp_path / "data", ROOT, course_file=cs.course_toml(tmp_path / "course"))
    url, stop = bench.serve_in_thread(store, bench.user_tokens(cs.STUDENTS + ["instructor"]), workers=2)
    yield url, store
    stop()


def _call(url: str, token: str, method: str, path: str, **kwargs):
    import requests

    return requests.request(method, url + path, headers={"Authorization": f"token {token}"}, timeout=30, **kwargs)


def test_through_the_service_a_teammate_reads_neither_anothers_statement_nor_ballots(service):
    url, store = service
    assert _call(url, "s01", "POST", "api/challenge/statement",
                 json={"team": "red", "text": "s02 never came to our meetings."}).status_code == 201
    assert _call(url, "s01", "POST", "api/challenge/ballots", json=_ballot("blue", gripper=2)).status_code == 201
    refused = _call(url, "s01", "POST", "api/challenge/ballots", json=_ballot("red"))
    assert refused.status_code == 403 and "your own team" in refused.json()["message"]
    # s02, s01's teammate, with their own token: their view has their own (empty) ballots and statement
    view = _call(url, "s02", "GET", "api/challenge").json()
    assert view["team"] == "red" and view["ballots"] == {} and view["statement"] is None
    assert view["to_score"] == ["green", "blue"]
    text = json.dumps(view)
    assert "never came" not in text and '"gripper": 2' not in text
    # naming s01 in a body changes nothing, and the instructor's routes refuse a student
    for path in ("api/challenge/collect", "api/survey/responses"):
        assert _call(url, "s02", "GET", path).status_code == 403
    assert _call(url, "s01", "GET", "api/challenge").json()["statement"]["text"] == "s02 never came to our meetings."
    everything = _call(url, "instructor", "GET", "api/challenge/collect").json()
    assert [s["student"] for s in everything["statements"]] == ["s01"]
    assert [(b["student"], b["team"]) for b in everything["ballots"]] == [("s01", "blue")]
    # the files on the service's disk: only the service's user can read them
    for path in (store.data_dir / "challenge").rglob("*.json"):
        assert (path.stat().st_mode & 0o077) == 0, path
    assert (store.data_dir.stat().st_mode & 0o777) == 0o700
    bad = _call(url, "s03", "POST", "api/survey", json={"answers": {"slack": 9}})
    assert bad.status_code == 400 and "from 1 to 5" in bad.json()["message"]


def test_the_handin_command_posts_the_figures_recording_to_the_team(service, tmp_path, monkeypatch, capsys):
    from umirobot_edu.course.challenge import cli as student_cli

    url, _ = service
    monkeypatch.setenv("UMIROBOT_QUIZ_SERVICE_URL", url)
    monkeypatch.setenv("JUPYTERHUB_API_TOKEN", "s04")
    monkeypatch.setenv("JUPYTERHUB_SERVICE_PREFIX", "/user/s04/")
    (tmp_path / "gripper.stl").write_text("solid g\nendsolid g\n")
    rec = cs.recording(tmp_path / "run.npz", hasty=True)
    not_a_recording = tmp_path / "run.csv"
    not_a_recording.write_text("hello\n")
    args = ["handin", "--video", "https://video.example/green", "--design", str(tmp_path / "gripper.stl")]
    assert student_cli("challenge", args + ["--recording", str(not_a_recording)]) == 1
    assert "not a recording" in capsys.readouterr().err
    assert _call(url, "s05", "GET", "api/challenge/handin").json()["handin"] is None  # nothing was sent
    assert student_cli("challenge", args + ["--recording", str(rec)]) == 0
    assert "reversals per minute" in capsys.readouterr().out
    seen = _call(url, "s05", "GET", "api/challenge/handin").json()
    assert seen["team"] == "green" and seen["handin"]["by"] == "s04"
    assert _call(url, "s07", "GET", "api/challenge").json()["handin"] is None
