"""Student-facing quiz files and the students' response files.

Student file (``NN_name.quiz.json``)
    The quiz without its key: per question a salted hash of the correct
    selection, ``sha256("{salt}:{question id}:{letters sorted, comma-joined}")``,
    so the notebook can say right or wrong at once, and the explanation sealed
    (XOR with a SHA-256 keystream) under a key derived from the correct
    selection, so it opens once the student has found the answer. Reading the
    file gives neither the letters nor the explanation; recovering the key
    means hashing candidate selections with the salt, which is what answering
    is. That is enough for an attendance quiz, and it is not exam security:
    anyone can recover every answer from the file (at most 2^n - 1 selections
    per question), so local quizzes are formative.

Hub student file (the same name, ``"mode": "hub"``)
    What a student's workspace on a hub holds (:func:`hub_version`): ids,
    stems, choices and the digest, and nothing that depends on the answers or
    the explanations (no salt, no hash, nothing sealed). The hub's quiz
    service checks each answer and returns the explanation.

Response file (``responses/NN_name__STUDENT.json``)
    Every attempt the student made, each with a unique id and an ISO 8601
    time with its UTC offset. ``STUDENT`` is the normalised id, escaped
    injectively (:func:`.keys.file_stem`). Saving keeps the attempts on disk
    in their order and appends the new ones (union by attempt id), each
    chained to the one before with an HMAC under the student's key when one
    is installed (:mod:`.keys`); it writes a temporary file in the same
    directory and ``os.replace``-s it, so a crash leaves the old or the new
    file, never half of one. A double submit appends a second attempt: nothing
    is lost, and grading uses the *first* attempt per question by default
    (``--policy last`` for the last).
"""
from __future__ import annotations

import base64
import hashlib
import json
import os
import uuid
from dataclasses import dataclass, field
from datetime import datetime, timezone
from pathlib import Path

from umirobot_edu.course.quiz.format import Quiz, load_quizzes
from umirobot_edu.course.quiz.keys import file_stem, normalise_id, sign_new
from umirobot_edu.course.safe_files import write_atomic

STUDENT_FORMAT = "umirobot-edu-quiz-student"
RESPONSE_FORMAT = "umirobot-edu-quiz-responses"
FORMAT_VERSION = 1
STUDENT_SUFFIX = ".quiz.json"


# ------------------------------------------------------------------ hashing
def selection_key(letters) -> str:
    """Canonical form of a selection: sorted, de-duplicated, comma-joined."""
    return ",".join(sorted({str(x).strip().lower() for x in letters}))


def answer_hash(salt: str, question_id: str, letters) -> str:
    """``sha256(f"{salt}:{question_id}:{selection_key(letters)}")`` in hex."""
    return hashlib.sha256(f"{salt}:{question_id}:{selection_key(letters)}".encode()).hexdigest()


def _keystream(key: bytes, n: int) -> bytes:
    blocks = (hashlib.sha256(key + i.to_bytes(4, "big")).digest() for i in range((n + 31) // 32))
    return b"".join(blocks)[:n]


def _seal_key(salt: str, question_id: str, letters) -> bytes:
    return hashlib.sha256(f"{salt}:explain:{question_id}:{selection_key(letters)}".encode()).digest()


def seal(text: str, salt: str, question_id: str, letters) -> str:
    """Encrypt ``text`` under a key only the correct selection gives (base64)."""
    data = text.encode()
    stream = _keystream(_seal_key(salt, question_id, letters), len(data))
    return base64.b64encode(bytes(a ^ b for a, b in zip(data, stream))).decode()


def unseal(sealed: str, salt: str, question_id: str, letters) -> str:
    """Inverse of :func:`seal`; only meaningful with the correct selection."""
    data = base64.b64decode(sealed)
    stream = _keystream(_seal_key(salt, question_id, letters), len(data))
    return bytes(a ^ b for a, b in zip(data, stream)).decode("utf-8", errors="replace")


def quiz_salt(quiz: Quiz) -> str:
    """Deterministic per-quiz salt, so rebuilding gives the same file."""
    return hashlib.sha256(b"umirobot-edu quiz salt\0" + quiz.name.encode() + b"\0"
                          + quiz.source.encode()).hexdigest()[:32]


# ------------------------------------------------------------ student files
def student_version(quiz: Quiz) -> dict:
    """The student-facing quiz as a JSON-ready dict: no key, no explanation in clear."""
    salt = quiz_salt(quiz)
    questions = []
    for q in quiz.questions:
        questions.append({
            "id": q.id,
            "multiple": q.multiple,
            "text": q.text,
            "choices": [{"letter": c.letter, "text": c.text} for c in q.choices],
            "answer_hash": answer_hash(salt, q.id, q.correct_letters),
            "explanation_sealed": seal(q.explanation, salt, q.id, q.correct_letters),
        })
    return {"format": STUDENT_FORMAT, "version": FORMAT_VERSION, "quiz": quiz.name,
            "title": quiz.title, "lecture": quiz.lecture, "digest": quiz.digest,
            "salt": salt, "questions": questions}


def student_text(quiz: Quiz) -> str:
    return json.dumps(student_version(quiz), indent=1, ensure_ascii=False) + "\n"


#: the quiz modes: ``local`` (answers checked in the notebook from salted hashes) and ``hub``
#: (answers checked by the hub's quiz service; the file holds no trace of them)
QUIZ_MODES = ("local", "hub")
#: what a hub student file keeps: an allow-list, so a field added to the local file later never leaks
_HUB_FIELDS = ("format", "version", "quiz", "title", "lecture", "digest")
_HUB_QUESTION_FIELDS = ("id", "multiple", "text")


def hub_version(student: dict) -> dict:
    """The hub's student file made from a local one (:func:`student_version` or a loaded file).

    Only ids, stems, choices, titles and the digest (a hash of what students
    see) are kept: nothing from which an answer or an explanation follows.
    """
    questions = [{**{k: q[k] for k in _HUB_QUESTION_FIELDS},
                  "choices": [{"letter": c["letter"], "text": c["text"]} for c in q["choices"]]}
                 for q in student["questions"]]
    return {**{k: student[k] for k in _HUB_FIELDS if k in student}, "mode": "hub", "questions": questions}


def hub_text(student: dict) -> str:
    """:func:`hub_version` as the file's text."""
    return json.dumps(hub_version(student), indent=1, ensure_ascii=False) + "\n"


def load_student_quiz(path: str | Path) -> dict:
    """Read a student file; raise ``ValueError`` saying what is wrong."""
    p = Path(path)
    try:
        data = json.loads(p.read_text(encoding="utf-8"))
    except (OSError, UnicodeDecodeError, json.JSONDecodeError) as exc:
        raise ValueError(f"{p}: cannot read the student quiz file ({exc})") from None
    if not isinstance(data, dict) or data.get("format") != STUDENT_FORMAT:
        raise ValueError(f"{p}: not a student quiz file (expected format {STUDENT_FORMAT!r})")
    mode = data.get("mode", "local")
    if mode not in QUIZ_MODES:
        raise ValueError(f"{p}: unknown quiz mode {mode!r}; expected one of {list(QUIZ_MODES)}")
    for key in ("quiz", "questions", "digest") + (("salt",) if mode == "local" else ()):
        if key not in data:
            raise ValueError(f"{p}: student quiz file lacks {key!r}")
    return data


@dataclass
class WriteReport:
    """What :func:`write_student_quizzes` did, file by file."""

    written: list[Path] = field(default_factory=list)
    unchanged: list[Path] = field(default_factory=list)
    kept_modified: list[Path] = field(default_factory=list)  # differ from ours: left alone
    replaced: list[Path] = field(default_factory=list)  # only with overwrite=True

    def summary(self) -> str:
        lines = [f"wrote {len(self.written)}, already up to date {len(self.unchanged)}, "
                 f"kept {len(self.kept_modified)} changed file(s)"
                 + (f", replaced {len(self.replaced)}" if self.replaced else "")]
        lines += [f"  replaced (--force): {p}" for p in self.replaced]
        lines += [f"  kept (differs from the course version, not overwritten): {p}"
                  for p in self.kept_modified]
        return "\n".join(lines)


def write_student_quizzes(src_dir, dst_dir: str | Path, overwrite: bool = False) -> WriteReport:
    """Write the student version of every quiz in ``src_dir`` into ``dst_dir``.

    Only missing files are written. A file that exists is never overwritten:
    if it equals what we would write it is reported ``unchanged``, otherwise
    ``kept_modified`` (the student or an older course version changed it).

    Parameters
    ----------
    src_dir : path or list of paths
        Directory (or files) with the instructor's ``NN_name.md`` quizzes.
    dst_dir : path
        The workspace directory; files are ``NN_name.quiz.json``.
    overwrite : bool
        Instructor option (``quiz student --force``): replace files that
        differ, and list them in ``replaced``. The course launcher never sets it.
    """
    sources = list(src_dir) if isinstance(src_dir, (list, tuple)) else [src_dir]
    report = WriteReport()
    dst = Path(dst_dir)
    for quiz in load_quizzes(sources):
        target = dst / f"{quiz.name}{STUDENT_SUFFIX}"
        text = student_text(quiz)
        if target.exists():
            try:
                same = target.read_text(encoding="utf-8") == text
            except (OSError, UnicodeDecodeError):
                same = False
            if same or not overwrite:
                (report.unchanged if same else report.kept_modified).append(target)
                continue
            write_atomic(target, text)
            report.replaced.append(target)
            continue
        write_atomic(target, text)
        report.written.append(target)
    return report


# ----------------------------------------------------------- response files
def response_path(responses_dir: str | Path, quiz_name: str, student: str) -> Path:
    """``responses_dir/NN_name__STUDENT.json``, ``STUDENT`` from the normalised id (see
    :func:`.keys.file_stem`: ``"Ada Lovelace/1"`` -> ``ada_20lovelace_2f1``)."""
    return Path(responses_dir) / f"{quiz_name}__{file_stem(student)}.json"


def new_attempt(question_id: str, letters, when: datetime | None = None, seq: int = 0) -> dict:
    """One attempt: unique id, UTC time, and ``seq`` (order within a session,
    for clocks too coarse to tell two quick clicks apart)."""
    when = when or datetime.now(timezone.utc)
    return {"id": uuid.uuid4().hex, "question": question_id,
            "choices": sorted({str(x).lower() for x in letters}),
            "time": when.isoformat(timespec="microseconds"), "seq": seq}


_EPOCH = datetime.min.replace(tzinfo=timezone.utc)


def parse_time(text) -> datetime | None:
    """An ISO 8601 time as an aware datetime (no offset: taken as UTC); None if it is not one."""
    if not isinstance(text, str):
        return None
    try:
        when = datetime.fromisoformat(text.strip())
    except ValueError:
        return None
    return when if when.tzinfo is not None else when.replace(tzinfo=timezone.utc)


def attempt_order(attempt: dict) -> tuple:
    """Sort key: the time (parsed with its offset, so 10:00+02:00 is before 09:30Z), then the
    sequence number, then the id (total and deterministic)."""
    seq = attempt.get("seq")
    return (parse_time(attempt.get("time")) or _EPOCH, seq if isinstance(seq, int) else 0,
            str(attempt.get("id")))


def read_attempts(path: str | Path) -> list[dict]:
    """Attempts already in a response file ([] if it is missing or unreadable)."""
    try:
        data = json.loads(Path(path).read_text(encoding="utf-8"))
        return [a for a in data["attempts"] if isinstance(a, dict) and "id" in a and "question" in a]
    except (OSError, ValueError, KeyError, TypeError):
        return []


@dataclass
class SaveResult:
    path: Path
    attempts: int
    moved_aside: Path | None = None  # an unreadable old file, kept under this name
    records: list[dict] = field(default_factory=list)  # the attempts as written (signed if keyed)
    signed: bool = False


def save_responses(path: str | Path, quiz_name: str, digest: str, student: str,
                   attempts: list[dict], key: bytes | None = None, signer: str = "student") -> SaveResult:
    """Merge ``attempts`` with the file on disk and write it atomically.

    Attempts on disk keep their order; those not yet on disk (by id) follow in
    time order, so saving twice, or from two notebooks, keeps every attempt.
    With ``key`` the new attempts are chained and signed (:func:`.keys.sign_new`;
    ``signer="server"`` for a server holding its own key); attempts already on
    disk are never re-signed. An existing file that cannot be read is renamed
    ``*.unreadable-TIMESTAMP`` (never deleted) and reported. A file of another
    student (different normalised id) is refused with ``ValueError``.
    """
    p = Path(path)
    moved = None
    on_disk: list[dict] = []
    previous: dict = {}
    if p.exists():
        try:
            previous = json.loads(p.read_text(encoding="utf-8"))
            if previous.get("format") != RESPONSE_FORMAT or not isinstance(previous.get("attempts"), list):
                raise ValueError("not a response file")
            on_disk = [a for a in previous["attempts"] if isinstance(a, dict) and "id" in a]
        except (ValueError, OSError, AttributeError):
            stamp = datetime.now(timezone.utc).strftime("%Y%m%dT%H%M%S%f")
            moved = p.with_name(f"{p.name}.unreadable-{stamp}")
            os.replace(p, moved)
            previous, on_disk = {}, []
    theirs = previous.get("student")
    if isinstance(theirs, str) and normalise_id(theirs) != normalise_id(student):
        raise ValueError(f"{p} holds the answers of {theirs!r}, not {student!r}; refusing to mix two "
                         "students' answers in one file")
    known = {a["id"] for a in on_disk}
    new = sorted((a for a in {a["id"]: a for a in attempts}.values() if a["id"] not in known),
                 key=attempt_order)
    record = {"format": RESPONSE_FORMAT, "version": FORMAT_VERSION, "quiz": quiz_name,
              "digest": digest, "student": theirs if isinstance(theirs, str) else student}
    if key is not None:
        ordered, seal = sign_new(key, quiz_name, record["student"], on_disk, new)
        record.update(signer=signer, attempts=ordered, chain=seal)
    else:
        ordered = on_disk + new
        record["attempts"] = ordered
        if isinstance(previous.get("chain"), dict):
            record["chain"] = previous["chain"]  # unsigned additions will show as such when graded
    write_atomic(p, json.dumps(record, indent=1, ensure_ascii=False) + "\n")
    return SaveResult(p, len(ordered), moved, ordered, key is not None)
