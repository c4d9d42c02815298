"""The ``umirobot-quiz`` service's challenge and survey: peer ballots, contribution statements, hand-ins, the survey.

API (below ``/services/umirobot-quiz``), registered by one line of :func:`.app.make_app`
(:func:`challenge_routes`). The caller is always the token's hub user, never a name in the body.

``GET /api/challenge``
    the caller's view: their team, the teams they score, the ballots' window, their own ballots
    and statement, their team's latest hand-in (without the files).
``POST /api/challenge/ballots``
    ``{"team": "red", "scores": {"gripper": 4, "master": 3, "smoothness": 5, "presentation": 4}}``:
    one ballot per student and team, changed by posting again until the challenge's ``due``
    (the course file); one's own team, an unknown team, a score not an integer 1..5, or a ballot
    after the deadline is refused (400, 403, 409) and nothing recorded changes.
``POST /api/challenge/statement``  ``{"team": "red", "text": "..."}``
    the caller's contribution statement about their own team (403 for another team).
``POST /api/challenge/handin``  ``{"video": URL, "files": [{"kind": "design"|"recording", "name", "data": base64}]}``
    the team's hand-in, by any member; ``GET /api/challenge/handin`` gives the caller's team's
    latest, files included.
``GET /api/challenge/collect``  (hub admins only)
    everything: the teams, every ballot (with its history), every statement, each team's hand-ins.
``GET /api/survey``, ``POST /api/survey``  ``{"answers": {"groupwork": 4, ...}}``
    the end-of-course survey's questions; one answer per student and semester (409 for a second).
``GET /api/survey/responses``  (hub admins only)
    every semester's responses kept (the course file's ``semester`` names the current one),
    anonymous, and only once there are :data:`MIN_SURVEY_RESPONSES` in all.

**Confidential.** Ballots and statements are kept in files of the service's own (``0600`` in the
``0700`` data folder), and no route gives them to anyone but the hub's admins: a student reads
their own ballots and statement, never another's, and the results page
(``umirobot-edu challenge results``) shows only each team's means.

**Anonymous.** A survey response is stored without its user and without a time: one file per
semester holds the sorted list of who answered (to refuse a second answer) and the responses in
a random order (each new one at a random place), written together in one atomic replace, so
nothing in the file links a response to a name. (An admin who reads the file after each single
answer could still tell them apart; the report waits for :data:`MIN_SURVEY_RESPONSES`.) A local
survey file cannot be anonymous (it is the student's own, named file), so the survey is hub-only.

Layout under ``data_dir/challenge``::

    ballots/STUDENT.json      {team: {"scores", "time", "previous": [earlier ballots]}}
    statements/STUDENT.json   {"team", "text", "time", "previous": [...]}
    handins/TEAM/NNNN/        each hand-in's files, and manifest.json (video, files, sha256, by, time)
    survey/SEMESTER.json      {"answered": [sorted users], "responses": [{question: value}, ...]}
"""
from __future__ import annotations

import base64
import binascii
import hashlib
import json
import secrets
import threading
from collections import defaultdict
from datetime import datetime, timezone
from pathlib import Path

from tornado import web

from umirobot_edu.course.challenge import (DIMENSIONS, ChallengeError, Teams, TeamInfo, check_ballot_team,
                                           check_open, check_scores, check_statement)
from umirobot_edu.course.quiz.format import Quiz, QuizFormatError, parse_quiz
from umirobot_edu.course.quiz.keys import file_stem
from umirobot_edu.course.safe_files import write_atomic
from umirobot_edu.instructor.course_file import Course, CourseFileError, parse_course
from umirobot_edu.instructor.hub.service.handlers import BoundedBody, ServiceHandler
from umirobot_edu.instructor.hub.service.store import RequestError

__all__ = ["ChallengeStore", "challenge_routes", "MIN_SURVEY_RESPONSES"]

#: no survey result is shown for fewer responses than this (a small group's answers are recognisable)
MIN_SURVEY_RESPONSES = 5
#: a ballot, statement or survey answer is a small JSON object
MAX_SMALL_BODY = 64_000
SURVEY_FORMAT = "umirobot-edu-survey-responses"


def _now() -> datetime:
    return datetime.now(timezone.utc)


def _read_json(path: Path, default):
    return json.loads(path.read_text(encoding="utf-8")) if path.is_file() else default


def _write_json(path: Path, data) -> None:
    write_atomic(path, json.dumps(data, indent=1, ensure_ascii=False) + "\n")  # mkstemp makes it 0600


class ChallengeStore:
    """Ballots, statements, hand-ins and survey responses under ``data_dir/challenge`` (see the module doc).

    Parameters
    ----------
    data_dir : Path
        The service's data folder (``0700``).
    course_file : Path
        ``course.toml``: the teams, the ``challenge`` assessment (its ``due`` closes the ballots),
        the ``survey`` assessment and the ``semester``; read again whenever it changes.
    course_dir : Path
        The instructor's course folder, whose ``quizzes/<survey id>.md`` holds the survey.
    max_upload_bytes : int
        The largest hand-in (its files' bytes).
    now : callable
        The clock (a test's own, to cross a deadline).
    """

    def __init__(self, data_dir: Path, course_file: Path | None, course_dir: Path | None,
                 max_upload_bytes: int = 5_000_000, now=_now):
        self.root = Path(data_dir) / "challenge"
        self.course_file = Path(course_file) if course_file else None
        self.course_dir = Path(course_dir) if course_dir else None
        self.max_upload_bytes = max_upload_bytes
        self.now = now
        self._locks: dict[str, threading.Lock] = defaultdict(threading.Lock)
        self._locks_lock = threading.Lock()
        self._course: tuple[float, Course] | None = None

    @classmethod
    def of(cls, store) -> "ChallengeStore":
        """The one challenge store beside the quiz service's ``store`` (shared locks across requests)."""
        with _OPEN_LOCK:
            key = id(store)
            if key not in _OPEN:
                _OPEN[key] = (store, cls(store.data_dir, getattr(store, "course_file", None),
                                         getattr(store, "course_dir", None), store.max_upload_bytes))
            return _OPEN[key][1]

    def _lock(self, key: str) -> threading.Lock:
        with self._locks_lock:
            return self._locks[key]

    # -- the course file ------------------------------------------------------------------------------
    def course(self) -> Course:
        """The course file, parsed again when it changed (the instructor may fix a team mid-term)."""
        if self.course_file is None or not self.course_file.is_file():
            raise RequestError(404, f"this hub has no course file ({self.course_file}); the challenge needs its "
                                    "[[team]] tables")
        mtime = self.course_file.stat().st_mtime
        if self._course is None or self._course[0] != mtime:
            try:
                course = parse_course(self.course_file.read_text(encoding="utf-8"), self.course_file)
            except CourseFileError as exc:
                raise RequestError(500, f"the course file is broken: {exc}") from None
            self._course = (mtime, course)
        return self._course[1]

    def teams(self) -> Teams:
        course = self.course()
        challenge = course.of_kind("challenge")
        if not course.teams or not challenge:
            raise RequestError(404, "the course file has no challenge yet (a 'challenge' assessment and its "
                                    "[[team]] tables)")
        return Teams(tuple(TeamInfo(t.id, t.members, t.name) for t in course.teams), challenge[0].release,
                     challenge[0].due)

    def _teams_of(self, user: str) -> tuple[Teams, TeamInfo | None]:
        teams = self.teams()
        return teams, teams.of(user)

    # -- ballots --------------------------------------------------------------------------------------
    def _ballots_path(self, user: str) -> Path:
        return self.root / "ballots" / f"{file_stem(user)}.json"

    def record_ballot(self, user: str, body: dict) -> dict:
        """Record or change ``user``'s ballot for ``body["team"]``; every check comes before the write."""
        teams = self.teams()
        when = self.now()
        try:
            scores = check_scores(body.get("scores"))
        except ChallengeError as exc:
            raise RequestError(400, str(exc)) from None
        try:
            team = check_ballot_team(user, str(body.get("team")), teams)
        except ChallengeError as exc:
            raise RequestError(404 if teams.get(str(body.get("team"))) is None else 403, str(exc)) from None
        try:
            check_open(teams, when)
        except ChallengeError as exc:
            raise RequestError(409, str(exc)) from None
        path = self._ballots_path(user)
        with self._lock(str(path)):
            data = _read_json(path, {"student": user, "ballots": {}})
            earlier = data["ballots"].get(team.id)
            entry = {"scores": scores, "time": when.isoformat(timespec="seconds"),
                     "previous": (earlier.get("previous", []) + [{k: earlier[k] for k in ("scores", "time")}])
                     if earlier else []}
            data["ballots"][team.id] = entry
            _write_json(path, data)
        return {"student": user, "team": team.id, "scores": scores, "time": entry["time"],
                "replaced": earlier is not None, "closes": teams.closes.isoformat() if teams.closes else None}

    def own_ballots(self, user: str) -> dict:
        """``{team: scores}`` of the caller's own ballots (only ever their own)."""
        data = _read_json(self._ballots_path(user), {"ballots": {}})
        return {team: b["scores"] for team, b in data["ballots"].items()}

    # -- statements -----------------------------------------------------------------------------------
    def _statement_path(self, user: str) -> Path:
        return self.root / "statements" / f"{file_stem(user)}.json"

    def record_statement(self, user: str, body: dict) -> dict:
        """Keep ``user``'s contribution statement about their own team (earlier versions kept)."""
        teams = self.teams()
        try:
            text = check_statement(user, str(body.get("team")), body.get("text"), teams)
        except ChallengeError as exc:
            raise RequestError(404 if teams.get(str(body.get("team"))) is None else 403, str(exc)) from None
        path = self._statement_path(user)
        when = self.now().isoformat(timespec="seconds")
        with self._lock(str(path)):
            old = _read_json(path, None)
            previous = (old.get("previous", []) + [{k: old[k] for k in ("team", "text", "time")}]) if old else []
            _write_json(path, {"student": user, "team": str(body["team"]), "text": text, "time": when,
                               "previous": previous})
        return {"student": user, "team": str(body["team"]), "time": when, "characters": len(text)}

    def own_statement(self, user: str) -> dict | None:
        data = _read_json(self._statement_path(user), None)
        return {k: data[k] for k in ("team", "text", "time")} if data else None

    # -- hand-ins -------------------------------------------------------------------------------------
    def record_handin(self, user: str, body: dict) -> dict:
        """Keep one hand-in of ``user``'s team: the video link and the files, under names the service chooses."""
        teams, team = self._teams_of(user)
        if team is None:
            raise RequestError(403, f"{user!r} is in no team of the course file; ask your instructor")
        video, files = body.get("video"), body.get("files")
        if not isinstance(video, str) or not video.startswith(("https://", "http://")) or len(video) > 2000:
            raise RequestError(400, f"'video' must be the video's link (https://...), got {video!r}")
        if not isinstance(files, list) or not files:
            raise RequestError(400, "'files' must list the design files and the recording")
        decoded, kinds = [], []
        for f in files:
            if not isinstance(f, dict) or f.get("kind") not in ("design", "recording") \
                    or not isinstance(f.get("name"), str):
                raise RequestError(400, 'each file is {"kind": "design" or "recording", "name": ..., "data": base64}')
            name = Path(f["name"]).name
            if not name or name in (".", "..") or name != f["name"] or len(name) > 200:
                raise RequestError(400, f"file name {f['name']!r}: a plain file name is expected")
            try:
                data = base64.b64decode(str(f.get("data", "")), validate=True)
            except (binascii.Error, ValueError):
                raise RequestError(400, f"{name}: 'data' is not base64") from None
            decoded.append((f["kind"], name, data))
            kinds.append(f["kind"])
        if kinds.count("recording") != 1 or "design" not in kinds:
            raise RequestError(400, "a hand-in has one recording and at least one design file")
        size = sum(len(d) for _, _, d in decoded)
        if size > self.max_upload_bytes:
            raise RequestError(413, f"the hand-in's files are {size} bytes; at most {self.max_upload_bytes}")
        folder = self.root / "handins" / team.id
        with self._lock(f"handin:{team.id}"):
            number = 1 + len([p for p in folder.iterdir() if p.is_dir()]) if folder.is_dir() else 1
            where = folder / f"{number:04d}"
            manifest = {"team": team.id, "number": number, "by": user, "video": video,
                        "time": self.now().isoformat(timespec="seconds"), "files": []}
            for kind, name, data in decoded:
                write_atomic(where / kind / name, data)
                manifest["files"].append({"kind": kind, "name": name, "bytes": len(data),
                                          "sha256": hashlib.sha256(data).hexdigest()})
            _write_json(where / "manifest.json", manifest)  # last: a hand-in counts once its files are whole
        return manifest

    def handins(self, team_id: str, with_files: bool = False) -> list[dict]:
        """Every hand-in of ``team_id`` in order (files as base64 when ``with_files``)."""
        folder = self.root / "handins" / team_id
        found = []
        for where in sorted(p for p in folder.iterdir() if p.is_dir()) if folder.is_dir() else []:
            manifest = _read_json(where / "manifest.json", None)
            if manifest is None:
                continue  # cut short before its manifest: not a hand-in
            if with_files:
                for f in manifest["files"]:
                    f["data"] = base64.b64encode((where / f["kind"] / f["name"]).read_bytes()).decode()
            found.append(manifest)
        return found

    def team_handin(self, user: str) -> dict:
        """The caller's team's latest hand-in, files included (any member may read it)."""
        _, team = self._teams_of(user)
        if team is None:
            raise RequestError(403, f"{user!r} is in no team")
        latest = self.handins(team.id, with_files=True)
        return {"team": team.id, "handin": latest[-1] if latest else None, "handins": len(latest)}

    # -- views ----------------------------------------------------------------------------------------
    def view(self, user: str) -> dict:
        """What the caller may see: the teams, their own ballots and statement, their team's latest hand-in."""
        teams, team = self._teams_of(user)
        latest = self.handins(team.id) if team else []
        return {"student": user, "team": team.id if team else None, "dimensions": list(DIMENSIONS),
                "teams": [{"id": t.id, "name": t.name, "members": list(t.members)} for t in teams.teams],
                "to_score": [t.id for t in teams.teams if not t.has(user)],
                "opens": teams.opens.isoformat() if teams.opens else None,
                "closes": teams.closes.isoformat() if teams.closes else None,
                "open": (teams.opens is None or teams.opens <= self.now())
                and (teams.closes is None or self.now() < teams.closes),
                "ballots": self.own_ballots(user), "statement": self.own_statement(user),
                "handin": latest[-1] if latest else None}

    def collect(self) -> dict:
        """Everything, for the instructor: teams, every ballot with its history, statements, hand-ins."""
        teams = self.teams()
        ballots, statements = [], []
        for path in sorted((self.root / "ballots").glob("*.json")):
            data = _read_json(path, {})
            for team, b in data.get("ballots", {}).items():
                ballots.append({"student": data["student"], "team": team, **b})
        for path in sorted((self.root / "statements").glob("*.json")):
            statements.append(_read_json(path, {}))
        return {"teams": [{"id": t.id, "name": t.name, "members": list(t.members)} for t in teams.teams],
                "opens": teams.opens.isoformat() if teams.opens else None,
                "closes": teams.closes.isoformat() if teams.closes else None,
                "ballots": ballots, "statements": statements,
                "handins": {t.id: self.handins(t.id, with_files=True) for t in teams.teams}}

    # -- the survey -----------------------------------------------------------------------------------
    def survey(self) -> tuple[Quiz, str, object]:
        """``(the survey, this semester, its assessment)`` from the course file and ``quizzes/<id>.md``."""
        course = self.course()
        found = course.of_kind("survey")
        if not found:
            raise RequestError(404, "the course file has no survey assessment")
        if not course.semester:
            raise RequestError(500, "the course file names no semester (semester = \"2027-spring\"); the survey "
                                    "is collected per semester")
        folder = self.course_dir or self.course_file.parent
        try:
            quiz = parse_quiz(folder / "quizzes" / f"{found[0].id}.md", min_questions=1)
        except (QuizFormatError, OSError) as exc:
            raise RequestError(500, f"the survey file is broken or missing: {exc}") from None
        if not quiz.is_survey:
            raise RequestError(500, f"quizzes/{found[0].id}.md is not a survey (its header needs 'survey: ...')")
        return quiz, course.semester, found[0]

    def _survey_path(self, semester: str) -> Path:
        return self.root / "survey" / f"{file_stem(semester)}.json"

    def survey_view(self, user: str) -> dict:
        quiz, semester, a = self.survey()
        answered = _read_json(self._survey_path(semester), {"answered": []})["answered"]
        return {"survey": quiz.name, "semester": semester, "title": quiz.title, "intro": quiz.intro,
                "opens": a.release.isoformat(), "closes": a.due.isoformat(), "answered": user in answered,
                "questions": [{"id": q.id, "text": q.text, "values": list(q.values),
                               "choices": [c.text for c in q.choices]} for q in quiz.questions]}

    def record_survey(self, user: str, body: dict) -> dict:
        """One anonymous response of ``user`` (see the module doc); a second is refused (409)."""
        quiz, semester, a = self.survey()
        when = self.now()
        if when < a.release or when >= a.due:
            raise RequestError(409, f"the survey is open from {a.release.isoformat()} until {a.due.isoformat()}")
        answers = body.get("answers")
        if not isinstance(answers, dict) or not answers:
            raise RequestError(400, 'the body must be {"answers": {question: value, ...}} with at least one answer; '
                                    f"the questions are {[q.id for q in quiz.questions]}")
        unknown = sorted(set(answers) - {q.id for q in quiz.questions})
        if unknown:
            raise RequestError(400, f"no question {unknown} in the survey; its questions are "
                                    f"{[q.id for q in quiz.questions]}")
        try:
            values = {q.id: q.rating_value(answers[q.id]) for q in quiz.questions if q.id in answers}
        except ValueError as exc:
            raise RequestError(400, str(exc)) from None
        path = self._survey_path(semester)
        with self._lock(str(path)):
            data = _read_json(path, {"format": SURVEY_FORMAT, "semester": semester, "survey": quiz.name,
                                     "answered": [], "responses": []})
            if user in data["answered"]:
                raise RequestError(409, f"{user!r} has answered this semester's survey already; one answer each "
                                        "(it is anonymous, so it cannot be changed)")
            data["answered"] = sorted(data["answered"] + [user])
            # a random place: the order of the responses says nothing about who answered when
            data["responses"].insert(secrets.randbelow(len(data["responses"]) + 1), values)
            _write_json(path, data)
        return {"survey": quiz.name, "semester": semester, "recorded": True, "responses": len(data["responses"])}

    def survey_responses(self) -> dict:
        """Every semester's anonymous responses kept here, for the instructor, once there are enough (else 403).

        The threshold is on all of them together (the report's ``N``): a report is drawn over the
        semesters, and the paper's chart has one segment per semester.
        """
        quiz, semester, _ = self.survey()
        semesters = {}
        for path in sorted((self.root / "survey").glob("*.json")):
            data = _read_json(path, {})
            semesters[data["semester"]] = {"survey": data.get("survey"), "answered": data["answered"],
                                           "responses": data["responses"]}
        n = sum(len(v["responses"]) for v in semesters.values())
        if n < MIN_SURVEY_RESPONSES:
            raise RequestError(403, f"{n} survey response(s) so far; none is shown before {MIN_SURVEY_RESPONSES} "
                                    "(a small group's answers are recognisable)")
        return {"format": SURVEY_FORMAT, "survey": quiz.name, "current": semester, "digest": quiz.digest,
                "questions": [{"id": q.id, "text": q.text, "values": list(q.values)} for q in quiz.questions],
                "semesters": semesters}


#: the challenge stores of this process, by the quiz store they sit beside (a service has one)
_OPEN: dict[int, tuple] = {}
_OPEN_LOCK = threading.Lock()


def challenge_routes(prefix: str, args: dict) -> list[tuple]:
    """The routes of this module below the service's ``prefix``; ``args`` are the handlers' shared arguments."""

    class _Base(BoundedBody):
        def admit(self) -> None:
            if self.request.method == "POST":  # each post counts as an attempt: a flood meets 429
                self.limits.attempts.take(self.user_name)

        @property
        def challenge(self) -> ChallengeStore:
            return ChallengeStore.of(self.store)

        def body_or_413(self) -> dict:
            self.check_quota()
            if self._size > self.limit:
                raise web.HTTPError(413, f"the body is {self._size} bytes; at most {self.limit}")
            self.request.body = self.body
            return self.body_json()

    class ViewHandler(ServiceHandler):
        async def get(self):
            await self.run(ChallengeStore.of(self.store).view, self.user_name)

    class BallotHandler(_Base):
        @property
        def limit(self) -> int:
            return MAX_SMALL_BODY

        async def post(self):
            await self.run(self.challenge.record_ballot, self.user_name, self.body_or_413(), status=201)

    class StatementHandler(BallotHandler):
        async def post(self):
            await self.run(self.challenge.record_statement, self.user_name, self.body_or_413(), status=201)

    class HandinHandler(_Base):
        @property
        def limit(self) -> int:
            return self.store.max_upload_bytes * 4 // 3 + MAX_SMALL_BODY  # the files travel as base64

        async def post(self):
            await self.run(self.challenge.record_handin, self.user_name, self.body_or_413(), status=201)

        async def get(self):
            await self.run(self.challenge.team_handin, self.user_name)

    class CollectHandler(ServiceHandler):
        async def get(self):
            self.require_admin()
            await self.run(ChallengeStore.of(self.store).collect)

    class SurveyHandler(BallotHandler):
        async def get(self):
            await self.run(self.challenge.survey_view, self.user_name)

        async def post(self):
            await self.run(self.challenge.record_survey, self.user_name, self.body_or_413(), status=201)

    class SurveyResponsesHandler(ServiceHandler):
        async def get(self):
            self.require_admin()
            await self.run(ChallengeStore.of(self.store).survey_responses)

    return [(rf"{prefix}api/challenge", ViewHandler, args),
            (rf"{prefix}api/challenge/ballots", BallotHandler, args),
            (rf"{prefix}api/challenge/statement", StatementHandler, args),
            (rf"{prefix}api/challenge/handin", HandinHandler, args),
            (rf"{prefix}api/challenge/collect", CollectHandler, args),
            (rf"{prefix}api/survey", SurveyHandler, args),
            (rf"{prefix}api/survey/responses", SurveyResponsesHandler, args)]
