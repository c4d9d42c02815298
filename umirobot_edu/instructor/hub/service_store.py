"""What the ``umirobot-quiz`` hub service keeps: quiz attempts and assignment uploads, on disk.

No HTTP here (:mod:`.service` is the web app): every method takes the
caller's hub user name as the hub vouched for it, never a name from a request
body, and stamps with this machine's clock.

Layout of ``data_dir`` (0700)::

    server.key                              the server's quiz key (0600; ``quiz grade --server-key``)
    responses/NN_name__STUDENT.json         every attempt, signed by the server (``signer: server``)
    submissions/ASSIGNMENT/STUDENT/log.jsonl   one line per upload: time, late, size, sha256, file
    submissions/ASSIGNMENT/STUDENT/NNNN.ipynb  each upload, under a name the service chooses

``STUDENT`` is :func:`umirobot_edu.course.quiz.keys.file_stem` of the hub name
(injective), so no name reaches a path unescaped.
"""
from __future__ import annotations

import hashlib
import json
import os
import secrets
from dataclasses import dataclass, field
from datetime import datetime, timezone
from pathlib import Path

from umirobot_edu.course.hub_client import SERVICE_NAME
from umirobot_edu.course.quiz.format import Quiz, load_quizzes
from umirobot_edu.course.quiz.keys import file_stem, key_token, parse_token
from umirobot_edu.course.quiz.student import new_attempt, read_attempts, response_path, save_responses
from umirobot_edu.course.safe_files import write_atomic

#: The default upload limit: a course notebook with a few plots is well under 1 MB.
DEFAULT_MAX_UPLOAD_BYTES = 5_000_000
#: the service's name on the hub (its URL is ``/services/umirobot-quiz/``) and the id its key is issued to
SERVER_ID = SERVICE_NAME


class RequestError(ValueError):
    """A request the store refuses; ``status`` is the HTTP status, ``str()`` says what was expected."""

    def __init__(self, status: int, message: str):
        super().__init__(message)
        self.status = status


def parse_due(text: str) -> dict[str, datetime]:
    """Due dates from ``"01_servo_maths=2026-12-20T23:59+01:00,02_quaternions=..."``.

    A time without a UTC offset is refused: a due date must say which clock it means.
    """
    due: dict[str, datetime] = {}
    for item in filter(None, (part.strip() for part in text.split(","))):
        name, sep, when = item.partition("=")
        try:
            moment = datetime.fromisoformat(when.strip()) if sep else None
        except ValueError:
            moment = None
        if moment is None or moment.tzinfo is None:
            raise ValueError(f"due date {item!r}: expected ASSIGNMENT=ISO-8601 time with a UTC offset, "
                             "e.g. 01_servo_maths=2026-12-20T23:59+01:00")
        due[name.strip()] = moment
    return due


def find_assignments(assignments_dir: Path | None) -> dict[str, str]:
    """``{assignment: its notebook's file name}`` for each ``assignments/NAME/NAME.ipynb``."""
    found = {}
    if assignments_dir and Path(assignments_dir).is_dir():
        for folder in sorted(Path(assignments_dir).iterdir()):
            if (folder / f"{folder.name}.ipynb").is_file():
                found[folder.name] = f"{folder.name}.ipynb"
    return found


def load_server_key(path: Path) -> bytes:
    """The server's key at ``path``, made (0600) on first use, in the token form ``quiz grade`` reads."""
    if not path.exists():
        fd = os.open(path, os.O_WRONLY | os.O_CREAT | os.O_EXCL, 0o600)
        with os.fdopen(fd, "w") as fh:
            fh.write(key_token(SERVER_ID, secrets.token_bytes(32)) + "\n")
    return parse_token(path.read_text(encoding="utf-8"))[1]


def _now() -> datetime:
    return datetime.now(timezone.utc)


@dataclass
class Store:
    """Attempts and uploads under ``data_dir`` (see the module's docstring)."""

    data_dir: Path
    quizzes: dict[str, Quiz] = field(default_factory=dict)
    assignments: dict[str, str] = field(default_factory=dict)
    due: dict[str, datetime] = field(default_factory=dict)
    max_upload_bytes: int = DEFAULT_MAX_UPLOAD_BYTES

    def __post_init__(self):
        self.data_dir = Path(self.data_dir)
        self.data_dir.mkdir(parents=True, exist_ok=True)
        self.data_dir.chmod(0o700)
        self.server_key = load_server_key(self.data_dir / "server.key")
        unknown = sorted(set(self.due) - set(self.assignments)) if self.assignments else []
        if unknown:
            raise ValueError(f"due dates for unknown assignment(s) {unknown}; known: {sorted(self.assignments)}")

    @classmethod
    def from_course(cls, data_dir: Path, course: Path, due: str = "",
                    max_upload_bytes: int = DEFAULT_MAX_UPLOAD_BYTES) -> "Store":
        """A store with the answer keys of ``course/quizzes`` and the names in ``course/assignments``."""
        quiz_dir = Path(course) / "quizzes"
        quizzes = {q.name: q for q in load_quizzes([quiz_dir], min_questions=1)} if quiz_dir.is_dir() else {}
        return cls(Path(data_dir), quizzes, find_assignments(Path(course) / "assignments"), parse_due(due),
                   max_upload_bytes)

    # ---------------------------------------------------------------- quizzes
    @property
    def responses_dir(self) -> Path:
        return self.data_dir / "responses"

    def record_attempt(self, user: str, body: dict) -> dict:
        """Record ``body`` (``quiz``, ``question``, ``choices``) as an attempt of hub user ``user``.

        Returns whether it is right, the explanation once it is, and the count.
        """
        claimed = body.get("student")
        if claimed not in (None, "", user):
            raise RequestError(403, f"you are logged in as {user!r}; attempts are recorded under your hub "
                                    f"name, not {claimed!r}")
        quiz = self.quizzes.get(str(body.get("quiz")))
        if quiz is None:
            raise RequestError(404, f"no quiz {body.get('quiz')!r} on this hub; known: {sorted(self.quizzes)}")
        try:
            question = quiz.question(str(body.get("question")))
        except KeyError as exc:
            raise RequestError(404, str(exc.args[0])) from None
        choices = body.get("choices")
        if not isinstance(choices, list) or not choices or not all(isinstance(c, str) for c in choices):
            raise RequestError(400, "'choices' must be a non-empty list of letters, e.g. [\"b\"]")
        picked = {c.strip().lower() for c in choices}
        if not picked <= set(question.letters) or (not question.multiple and len(picked) != 1):
            raise RequestError(400, f"question {question.id!r} takes {'letters' if question.multiple else 'one letter'}"
                                    f" of {list(question.letters)}, got {choices}")
        self.responses_dir.mkdir(exist_ok=True)
        path = response_path(self.responses_dir, quiz.name, user)
        seq = len(read_attempts(path))
        attempt = new_attempt(question.id, picked, when=_now(), seq=seq)
        saved = save_responses(path, quiz.name, quiz.digest, user, [attempt], key=self.server_key,
                               signer="server")
        correct = picked == set(question.correct_letters)
        return {"student": user, "quiz": quiz.name, "question": question.id, "correct": correct,
                "explanation": question.explanation if correct else None, "time": attempt["time"],
                "attempt": attempt["id"], "attempts": saved.attempts}

    def all_responses(self) -> dict[str, dict]:
        """``{file name: response file}``: what ``quiz grade --server-key`` reads."""
        if not self.responses_dir.is_dir():
            return {}
        return {p.name: json.loads(p.read_text(encoding="utf-8"))
                for p in sorted(self.responses_dir.glob("*__*.json"))}

    # ------------------------------------------------------------ assignments
    def _assignment(self, assignment: str) -> str:
        if assignment not in self.assignments:
            raise RequestError(404, f"no assignment {assignment!r} on this hub; known: {sorted(self.assignments)}")
        return assignment

    def save_upload(self, user: str, assignment: str, data: bytes) -> dict:
        """Store one notebook upload of ``user``; refuse oversize (413) and non-notebooks (400)."""
        self._assignment(assignment)
        if len(data) > self.max_upload_bytes:
            raise RequestError(413, f"the notebook is {len(data)} bytes; at most {self.max_upload_bytes} "
                                    "accepted (clear large outputs, then submit again)")
        import nbformat  # here, not at the top: its jsonschema import alone can take seconds, and the
        # hub gives a managed service about ten seconds to answer at start

        try:
            nbformat.validate(nbformat.reads(data.decode("utf-8"), as_version=4))
        except Exception as exc:  # nbformat raises several kinds; all mean "not a notebook"
            raise RequestError(400, f"the upload is not a Jupyter notebook ({type(exc).__name__}: "
                                    f"{str(exc)[:200]})") from None
        folder = self.data_dir / "submissions" / assignment / file_stem(user)
        folder.mkdir(parents=True, exist_ok=True)
        log = folder / "log.jsonl"
        number = len(log.read_text().splitlines()) + 1 if log.exists() else 1
        when = _now()
        due = self.due.get(assignment)
        entry = {"student": user, "assignment": assignment, "file": f"{number:04d}.ipynb",
                 "time": when.isoformat(timespec="seconds"), "due": due.isoformat() if due else None,
                 "late": bool(due and when > due), "bytes": len(data),
                 "sha256": hashlib.sha256(data).hexdigest()}
        write_atomic(folder / entry["file"], data)
        with open(log, "a", encoding="utf-8") as fh:
            fh.write(json.dumps(entry) + "\n")
        return entry

    def latest_uploads(self, assignment: str) -> list[dict]:
        """Each student's last upload of ``assignment`` (its log entry plus ``notebook``, the text)."""
        self._assignment(assignment)
        found = []
        root = self.data_dir / "submissions" / assignment
        for log in sorted(root.glob("*/log.jsonl")) if root.is_dir() else []:
            lines = log.read_text(encoding="utf-8").splitlines()
            entry = json.loads(lines[-1])
            entry["uploads"] = len(lines)
            entry["notebook_name"] = self.assignments[assignment]
            entry["notebook"] = (log.parent / entry["file"]).read_text(encoding="utf-8")
            found.append(entry)
        return found
