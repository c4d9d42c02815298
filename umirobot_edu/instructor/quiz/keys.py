"""The instructor's side of the quiz keys: issue one per student, read them back, verify a chain.

The students' side (ids, file names, tokens, installing a key, signing an
attempt) is :mod:`umirobot_edu.course.quiz.keys`; see its docstring for what the
chain proves and what not. ``keys.csv`` (0600) holds every student's key:
it never leaves the instructor.
"""
from __future__ import annotations

import csv
import hmac
import io
import secrets
from dataclasses import dataclass, field
from pathlib import Path

from umirobot_edu.course.quiz.keys import (
    KeyFileError,
    attempt_mac,
    file_stem,
    key_token,
    normalise_id,
    parse_token,
    seal_mac,
)
from umirobot_edu.course.safe_files import write_atomic
from umirobot_edu.instructor.grading.csv_safe import csv_text
from umirobot_edu.instructor.grading.roster import load_roster

__all__ = ["issue_keys", "load_keys", "verify_chain", "Verification"]


def issue_keys(roster_path: str | Path, keys_path: str | Path) -> tuple[int, int]:
    """Give every roster student without a key a new one; write ``keys_path`` (0600).

    Returns ``(new, kept)``. Keys already in ``keys_path`` are kept: re-issuing
    would orphan the students' chains.
    """
    roster = load_roster(roster_path)
    existing = load_keys(keys_path) if Path(keys_path).is_file() else {}
    rows = [["student_id", "email", "name", "token", "install_command"]]
    new = kept = 0
    for e in roster.entries:
        norm = normalise_id(e.student_id)
        file_stem(e.student_id)  # refuse ids that cannot name a file
        if norm in existing:
            key, kept = existing[norm], kept + 1
        else:
            key, new = secrets.token_bytes(32), new + 1
        token = key_token(e.student_id, key)
        rows.append([e.student_id, e.email, e.name, token, f"umirobot-edu quiz install-key {token}"])
    write_atomic(keys_path, csv_text(rows))
    return new, kept


def load_keys(keys_path: str | Path) -> dict[str, bytes]:
    """``{normalised id: key}`` from a ``keys.csv`` written by :func:`issue_keys`."""
    p = Path(keys_path)
    try:
        reader = csv.DictReader(io.StringIO(p.read_text(encoding="utf-8-sig")))
        keys = {}
        for row in reader:
            sid, key = parse_token((row.get("token") or "").lstrip("'"))
            keys[sid] = key
    except (OSError, UnicodeDecodeError) as exc:
        raise KeyFileError(f"{p}: cannot read the keys file ({exc})") from None
    except KeyFileError as exc:
        raise KeyFileError(f"{p}: {exc}") from None
    return keys


@dataclass
class Verification:
    counted: int  # attempts in the verified prefix
    verified: str  # "key", "server" or "FAILED"
    notes: list[str] = field(default_factory=list)


def verify_chain(data: dict, quiz: str, key: bytes | None, server_key: bytes | None = None) -> Verification:
    """Check a response file's chain; count attempts up to the first that fails.

    A file signed by the server is checked with ``server_key``; any other with
    the student's ``key``. Each failure is named: a missing key, an edited
    attempt, a removed or reordered one, a cut-off end.
    """
    student, attempts = data.get("student", ""), data.get("attempts") or []
    by_server = data.get("signer") == "server"
    use = server_key if by_server else key
    if use is None:
        why = ("signed by the server, but no --server-key was given" if by_server
               else f"no key was issued for {student!r} (not in keys.csv)")
        return Verification(0, "FAILED", [f"not counted: {why}"])
    head = ""
    for i, a in enumerate(attempts):
        if not isinstance(a, dict) or not isinstance(a.get("mac"), str):
            return _broken(i, len(attempts), "is not signed")
        if a.get("prev") != head:
            what = ("the first attempt was removed, or the attempts reordered" if i == 0
                    else "an attempt was removed or reordered before it")
            return _broken(i, len(attempts), f"does not follow the one before ({what})")
        if not hmac.compare_digest(a["mac"], attempt_mac(use, quiz, student, a, head)):
            return _broken(i, len(attempts), "was edited, or signed with another student's key (forged)")
        head = a["mac"]
    seal = data.get("chain") if isinstance(data.get("chain"), dict) else {}
    expected = seal_mac(use, quiz, student, len(attempts), head)
    if seal.get("count") != len(attempts) or not hmac.compare_digest(str(seal.get("mac", "")), expected):
        return Verification(len(attempts), "FAILED",
                            ["the file's seal does not match: attempts were removed from its end"])
    return Verification(len(attempts), "server" if by_server else "key",
                        ["vouched for by the server"] if by_server else [])


def _broken(i: int, total: int, what: str) -> Verification:
    later = total - i - 1
    rest = f"; it and {later} later attempt(s) not counted" if later else "; not counted"
    return Verification(i, "FAILED", [f"attempt {i + 1} {what}{rest}"])
