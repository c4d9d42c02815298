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

__all__ = ["issue_keys", "load_keys", "verify_chain", "find_signer", "Verification", "SERVER_SIGNER"]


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
    #: the normalised id whose key signed an attempt that names someone else (a forgery), if found
    signer: str | None = None


#: the name :func:`verify_chain` gives the quiz server's key when it finds it signed a file
SERVER_SIGNER = "the quiz server"


def find_signer(attempt: dict, quiz: str, student: str, prev: str, keys: dict[str, bytes]) -> str | None:
    """Whose key made ``attempt``'s MAC: the id in ``keys`` (``{id: key}``) or None (no key given did).

    Tried both as the file's student (a forgery naming them) and as the key's own
    holder (a file of theirs renamed): one HMAC per key, so a class is checked at once.
    """
    mac = attempt.get("mac")
    if not isinstance(mac, str):
        return None
    for sid, k in keys.items():
        for name in (student, sid):
            if hmac.compare_digest(mac, attempt_mac(k, quiz, name, attempt, prev)):
                return sid
    return None


def verify_chain(data: dict, quiz: str, key: bytes | None, server_key: bytes | None = None,
                 all_keys: dict[str, bytes] | None = None) -> Verification:
    """Check a response file's chain; count attempts up to the first that fails.

    A file signed by the server is checked with ``server_key``; any other with
    the student's ``key``. Each failure is named: a missing key, an edited
    attempt, a removed or reordered one, a cut-off end. An attempt whose MAC
    fails is tried against ``all_keys`` (every student's, ``{id: key}``) and the
    server's key: when one of them made it, the note and ``signer`` name that key's holder.
    """
    student, attempts = data.get("student", ""), data.get("attempts") or []
    by_server = data.get("signer") == "server"
    use = server_key if by_server else key
    if use is None:
        why = ("signed by the server, but no --server-key was given" if by_server
               else f"no key was issued for {student!r} (not in keys.csv)")
        return Verification(0, "FAILED", [f"not counted: {why}"])
    candidates = dict(all_keys or {})
    if server_key is not None:
        candidates[SERVER_SIGNER] = server_key
    head = ""
    for i, a in enumerate(attempts):
        if not isinstance(a, dict) or not isinstance(a.get("mac"), str):
            return _broken(i, len(attempts), "is not signed")
        if a.get("prev") != head:
            what = ("the first attempt was removed, or the attempts reordered" if i == 0
                    else "an attempt was removed or reordered before it")
            return _broken(i, len(attempts), f"does not follow the one before ({what})")
        if not hmac.compare_digest(a["mac"], attempt_mac(use, quiz, student, a, head)):
            own = SERVER_SIGNER if by_server else normalise_id(student)
            signer = find_signer(a, quiz, student, head, {k: v for k, v in candidates.items() if k != own})
            if signer == SERVER_SIGNER:
                # the server's own record of this student with its "signer" edited: not another student's
                # forgery, so ``signer`` stays None (no row is made for the server) and the file is not counted
                return _broken(i, len(attempts), f"was signed by {SERVER_SIGNER}, but the file says signer "
                                                 f"{data.get('signer', 'none')!r} (a server record edited)")
            if signer is not None:
                whose = signer if signer == SERVER_SIGNER else f"{signer!r}"
                broken = _broken(i, len(attempts), f"names {student!r} but was signed with the key of {whose}, "
                                                   f"not {'the server' if by_server else 'theirs'} (forged "
                                                   f"by the holder of that key)")
                broken.signer = signer
                return broken
            what = ("was edited, or signed with another key than this server's (a file of another hub, "
                    "or forged)" if by_server else "was edited, or signed with a key not in keys.csv (forged)")
            return _broken(i, len(attempts), what)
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
