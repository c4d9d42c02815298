"""What the ``umirobot-quiz`` hub service keeps: quiz attempts and assignment uploads, on disk.

No HTTP here (:mod:`.app` is the web app): every method takes the
caller's hub user name as the hub vouched for it, never a name from a request
body, and stamps with this machine's clock.

Layout of ``data_dir`` (0700)::

    server.key                              the server's quiz key (0600; ``quiz grade --server-key``)
    responses/NN_name__STUDENT.jsonl        a header line, then one line per attempt, chained and signed
                                            by the server; only ever appended to
    submissions/ASSIGNMENT/STUDENT/log.jsonl   one line per upload: time, late, size, sha256, file
    submissions/ASSIGNMENT/STUDENT/NNNN.ipynb  each upload, under a name the service chooses

``STUDENT`` is :func:`umirobot_edu.course.quiz.keys.file_stem` of the hub name
(injective), so no name reaches a path unescaped.

**Attempts are appended**, one ``write`` of one line each (then ``fdatasync``):
recording an attempt costs the same whatever the student answered before, and
a crash during the write can tear only that line. The torn tail is found when
the file is next opened, kept aside as ``*.torn-TIMESTAMP`` and cut off, so
the chain goes on from the last whole attempt; earlier lines are never
rewritten. :meth:`Store.all_responses` turns each log into the response file
``quiz grade --server-key`` reads, sealed with the server's key at that moment.
A failed or short write (a full disk) is cut back at once and answered 500.
A ``.json`` response file of an older service is converted once (kept as
``*.json.converted``; an unreadable one as ``*.json.unreadable-TIMESTAMP``). The store is thread-safe: one lock per response log and
one per student's uploads, so students never wait for each other here.
"""
from __future__ import annotations

import errno
import hashlib
import json
import logging
import os
import secrets
import threading
from collections import defaultdict
from dataclasses import dataclass, field
from datetime import datetime, timezone
from pathlib import Path

from umirobot_edu.course.hub_client import SERVICE_NAME
from umirobot_edu.course.quiz.format import Quiz, load_quizzes
from umirobot_edu.course.quiz.keys import file_stem, key_token, parse_token, seal_mac, sign_new
from umirobot_edu.course.quiz.student import FORMAT_VERSION, RESPONSE_FORMAT, new_attempt, response_path
from umirobot_edu.course.safe_files import write_atomic
from umirobot_edu.instructor.hub.quotas import Quotas

#: the first line of an attempt log
LOG_FORMAT = "umirobot-edu-quiz-attempt-log"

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


def prepare_notebook_check() -> None:
    """Import nbformat and compile its notebook schema, the first upload's check's one-off cost.

    That import holds the interpreter for a few hundred ms even in a worker thread: done by the
    first upload, it stalled every other student's request (the benchmark's upload flood). The
    service runs this in a worker thread when it starts (the import stays out of the module's top:
    the hub gives a managed service about ten seconds to answer at start).
    """
    import nbformat

    nbformat.validate(nbformat.v4.new_notebook())


def _set_aside(path: Path, why: Exception) -> None:
    """Rename an unreadable ``path`` to ``*.unreadable-TIMESTAMP`` (never deleted) and say so in the log."""
    stamp = datetime.now(timezone.utc).strftime("%Y%m%dT%H%M%S%f")
    aside = path.with_name(f"{path.name}.unreadable-{stamp}")
    os.replace(path, aside)
    logging.getLogger(SERVICE_NAME).warning("%s is not a response file (%s: %s); kept as %s", path,
                                            type(why).__name__, why, aside)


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
    quotas: Quotas = field(default_factory=Quotas)
    #: the instructor's course folder and its course file (the challenge's teams and the survey:
    #: :mod:`.challenge`); None when the store was made without a course
    course_dir: Path | None = None
    course_file: Path | None = None

    def __post_init__(self):
        self._locks: dict[str, threading.Lock] = defaultdict(threading.Lock)
        self._locks_lock = threading.Lock()
        self._heads: dict[Path, tuple[int, str]] = {}  # log -> (attempts, last MAC), read once per log
        self.data_dir = Path(self.data_dir)
        self.data_dir.mkdir(parents=True, exist_ok=True)
        self.data_dir.chmod(0o700)
        self.server_key = load_server_key(self.data_dir / "server.key")
        unknown = sorted(set(self.due) - set(self.assignments)) if self.assignments else []
        if unknown:
            raise ValueError(f"due dates for unknown assignment(s) {unknown}; known: {sorted(self.assignments)}")

    @classmethod
    def from_course(cls, data_dir: Path, course: Path, due: str = "",
                    max_upload_bytes: int = DEFAULT_MAX_UPLOAD_BYTES, quotas: Quotas | None = None,
                    course_file: Path | None = None) -> "Store":
        """A store with the answer keys of ``course/quizzes`` and the names in ``course/assignments``.

        ``course_file`` is the course file the challenge and the survey read (default ``course/course.toml``).
        """
        quiz_dir = Path(course) / "quizzes"
        quizzes = {q.name: q for q in load_quizzes([quiz_dir], min_questions=1)} if quiz_dir.is_dir() else {}
        return cls(Path(data_dir), quizzes, find_assignments(Path(course) / "assignments"), parse_due(due),
                   max_upload_bytes, quotas or Quotas(), Path(course),
                   Path(course_file) if course_file else Path(course) / "course.toml")

    def _lock(self, name: str) -> threading.Lock:
        with self._locks_lock:
            return self._locks[name]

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
        log = self._log_path(quiz.name, user)
        with self._lock(str(log)):
            count, head = self._head(log, quiz.name, user)
            attempt = new_attempt(question.id, picked, when=_now(), seq=count)
            # the chain goes on from the last MAC: only the new attempt is signed and written
            chained, _ = sign_new(self.server_key, quiz.name, user, [{"mac": head}] if head else [], [attempt])
            signed = chained[-1]
            try:
                self._append(log, dict(signed, digest=quiz.digest))
            except BaseException:
                self._heads.pop(log, None)  # the file says what was kept: read it again next time
                raise
            self._heads[log] = (count + 1, signed["mac"])
        correct = picked == set(question.correct_letters)
        return {"student": user, "quiz": quiz.name, "question": question.id, "correct": correct,
                "explanation": question.explanation if correct else None, "time": attempt["time"],
                "attempt": attempt["id"], "attempts": count + 1}

    # the attempt logs ---------------------------------------------------------------------------
    def _log_path(self, quiz: str, user: str) -> Path:
        return response_path(self.responses_dir, quiz, user).with_suffix(".jsonl")

    def _head(self, log: Path, quiz: str, user: str) -> tuple[int, str]:
        """``(attempts, last MAC)`` of ``log`` (made, or converted from an old ``.json``, if missing)."""
        if log not in self._heads:
            if not log.exists():
                self._create_log(log, quiz, user)
            attempts = self._read_log(log)[1]
            self._heads[log] = (len(attempts), attempts[-1]["mac"] if attempts else "")
        return self._heads[log]

    def _create_log(self, log: Path, quiz: str, user: str) -> None:
        header = {"format": LOG_FORMAT, "version": FORMAT_VERSION, "quiz": quiz, "student": user}
        lines = [header]
        old = log.with_suffix(".json")  # a response file of the service before logs: converted once
        if old.exists():
            try:
                data = json.loads(old.read_text(encoding="utf-8"))
                attempts = data["attempts"]
                if not all(isinstance(a, dict) and isinstance(a.get("mac"), str) for a in attempts):
                    raise ValueError("an attempt without the server's signature")
                lines += [dict(a, digest=data.get("digest")) for a in attempts]
            except (ValueError, KeyError, TypeError, AttributeError) as exc:
                _set_aside(old, exc)  # the log starts afresh
        write_atomic(log, "".join(json.dumps(line, ensure_ascii=False) + "\n" for line in lines))
        if old.exists():
            os.replace(old, old.with_name(old.name + ".converted"))

    @staticmethod
    def _append(log: Path, attempt: dict) -> None:
        """Append ``attempt`` as one line; on any failure the file is cut back to where it was.

        One write of one whole line: a crash can tear this line only, never one before it. A
        failed or short write (a full disk) is undone at once, so the next attempt starts on a
        line of its own instead of after half of this one.
        """
        data = (json.dumps(attempt, ensure_ascii=False) + "\n").encode()
        fd = os.open(log, os.O_WRONLY | os.O_APPEND)
        try:
            end = os.fstat(fd).st_size  # under the log's lock: nobody else appends meanwhile
            try:
                written = os.write(fd, data)
                if written != len(data):
                    raise OSError(errno.ENOSPC, f"only {written} of {len(data)} bytes of an attempt were "
                                                f"written to {log}")
                os.fdatasync(fd)  # answered 201 only once the attempt is on the disk
            except BaseException:
                os.ftruncate(fd, end)
                raise
        finally:
            os.close(fd)

    def _read_log(self, log: Path) -> tuple[dict, list[dict]]:
        """The header and the attempts of ``log``; a torn or unreadable tail is kept aside and cut off."""
        raw = log.read_bytes()
        header, attempts, good = None, [], 0
        for line in raw.splitlines(keepends=True):
            try:
                if not line.endswith(b"\n"):
                    raise ValueError("torn line")
                item = json.loads(line)
                if not isinstance(item, dict) or (header is None) != (item.get("format") == LOG_FORMAT) \
                        or header is not None and not isinstance(item.get("mac"), str):
                    raise ValueError("not a log line")
            except ValueError:
                break
            if header is None:
                header = item
            else:
                attempts.append(item)
            good += len(line)
        if good < len(raw):
            stamp = datetime.now(timezone.utc).strftime("%Y%m%dT%H%M%S%f")
            write_atomic(log.with_name(f"{log.name}.torn-{stamp}"), raw[good:])
            with open(log, "r+b") as fh:
                fh.truncate(good)
                os.fsync(fh.fileno())
        if header is None:
            raise ValueError(f"{log} has no header line; expected a {LOG_FORMAT} file")
        return header, attempts

    def all_responses(self) -> dict[str, dict]:
        """``{file name: response file}``: what ``quiz grade --server-key`` reads, sealed now."""
        if not self.responses_dir.is_dir():
            return {}
        for old in sorted(self.responses_dir.glob("*__*.json")):  # an older service's files
            try:
                data = json.loads(old.read_text(encoding="utf-8"))
                quiz, student = str(data["quiz"]), str(data["student"])
            except FileNotFoundError:
                continue  # converted meanwhile by an attempt
            except (ValueError, KeyError, TypeError, AttributeError) as exc:
                with self._lock(str(old.with_suffix(".jsonl"))):
                    if old.exists():
                        _set_aside(old, exc)
                continue
            log = old.with_suffix(".jsonl")
            with self._lock(str(log)):
                if old.exists() and not log.exists():
                    self._create_log(log, quiz, student)
        found = {}
        for log in sorted(self.responses_dir.glob("*__*.jsonl")):
            with self._lock(str(log)):
                header, attempts = self._read_log(log)
            quiz, student = header["quiz"], header["student"]
            head = attempts[-1]["mac"] if attempts else ""
            found[log.with_suffix(".json").name] = {
                "format": RESPONSE_FORMAT, "version": FORMAT_VERSION, "quiz": quiz,
                "digest": attempts[-1].get("digest") if attempts else getattr(self.quizzes.get(quiz), "digest", None),
                "student": student,
                "signer": "server", "attempts": [{k: v for k, v in a.items() if k != "digest"} for a in attempts],
                "chain": {"count": len(attempts), "head": head,
                          "mac": seal_mac(self.server_key, quiz, student, len(attempts), head)}}
        return found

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
        import nbformat  # here, not at the top: see prepare_notebook_check

        try:
            nbformat.validate(nbformat.reads(data.decode("utf-8"), as_version=4))
        except Exception as exc:  # nbformat raises several kinds; all mean "not a notebook"
            raise RequestError(400, f"the upload is not a Jupyter notebook ({type(exc).__name__}: "
                                    f"{str(exc)[:200]})") from None
        with self._lock(f"uploads:{user}"):
            return self._keep_upload(user, assignment, data)

    def stored_bytes(self, user: str) -> int:
        """Bytes of ``user``'s uploads kept, over every assignment (from the upload logs)."""
        total = 0
        for log in (self.data_dir / "submissions").glob(f"*/{file_stem(user)}/log.jsonl"):
            total += sum(json.loads(line).get("bytes", 0) for line in log.read_text(encoding="utf-8").splitlines())
        return total

    def _keep_upload(self, user: str, assignment: str, data: bytes) -> dict:
        limit = self.quotas.stored_bytes
        kept = self.stored_bytes(user) if limit else 0
        if limit and kept + len(data) > limit:
            raise RequestError(429, f"you keep {kept} bytes of uploads on this hub; this one ({len(data)} bytes) "
                                    f"would pass the limit of {limit} per student. Ask your instructor.")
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
