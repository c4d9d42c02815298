"""Binding quiz responses to their student: ids, file names, keys, and the HMAC chain (the students' side).

* **Ids and file names.** A student id is compared once normalised (NFKC, case
  and whitespace folded: ``" Alice  B "`` is ``"alice b"``). The response file
  name encodes the normalised id injectively (letters, digits and ``-`` kept,
  every other character as ``_`` and its UTF-8 hex), so ``"a l"`` and ``"a_l"``
  get different files and no two ids collide on a case-insensitive disk.
* **Keys.** ``quiz keys --roster roster.csv -o keys.csv`` gives each student a
  random 256-bit key; ``keys.csv`` (0600) holds them with the one command each
  student runs to install theirs (``umirobot-edu quiz install-key TOKEN``, sent
  through the LMS). Issuing again keeps every key already issued.
* **The chain.** Every attempt carries ``prev`` (the MAC of the attempt before
  it, ``""`` for the first) and ``mac`` = HMAC-SHA256 under the student's key of
  the quiz, the normalised id, the attempt and ``prev``; the file ends with a
  seal (count and last MAC, also under the key). ``quiz grade --keys keys.csv``
  counts the attempts up to the first one that fails, and names what failed
  (issuing and verifying are the instructor's: :mod:`umirobot_edu.instructor.quiz.keys`).

What this proves, and what not: another student cannot write a file that
verifies under your key, and a hand edit, a removed or reordered attempt is
detected. But a student holds their own key and this code, so they can rewrite
their *own* chain. Attempts that count for grades need a server that holds the
key and the clock: its files say ``"signer": "server"`` and are checked with
the server's key (``--server-key``), which students never see.
"""
from __future__ import annotations

import base64
import binascii
import hashlib
import hmac
import json
import os
import unicodedata
from pathlib import Path

from umirobot_edu.course.safe_files import write_atomic

__all__ = ["normalise_id", "file_stem", "install_key", "find_key", "installed_ids", "key_token",
           "parse_token", "sign_new", "attempt_mac", "seal_mac", "KeyFileError", "ENV_KEY_DIR"]

TOKEN_PREFIX = "uqk1"
ENV_KEY_DIR = "UMIROBOT_EDU_QUIZ_KEYS"
MAX_ID_LENGTH = 64
_KEEP = set("abcdefghijklmnopqrstuvwxyz0123456789-")


class KeyFileError(ValueError):
    """A key token or keys file is malformed; ``str()`` says what was expected."""


def normalise_id(student_id: str) -> str:
    """A student id with case and whitespace folded: NFKC, casefold, runs of spaces to one."""
    text = unicodedata.normalize("NFKC", str(student_id))
    return " ".join(text.casefold().split())


def file_stem(student_id: str) -> str:
    """The response file's part for a student: the normalised id, injectively escaped."""
    norm = normalise_id(student_id)
    if not norm:
        raise ValueError("the student id is empty; type your student id")
    if len(norm) > MAX_ID_LENGTH:
        raise ValueError(f"the student id is {len(norm)} characters long; at most {MAX_ID_LENGTH} expected")
    return "".join(c if c in _KEEP else "_" + c.encode().hex() for c in norm)


# -- keys -------------------------------------------------------------------------------------
def key_token(student_id: str, key: bytes) -> str:
    """``uqk1.<id, base64url>.<key, hex>``: what a student pastes into ``quiz install-key``."""
    sid = base64.urlsafe_b64encode(normalise_id(student_id).encode()).decode().rstrip("=")
    return f"{TOKEN_PREFIX}.{sid}.{key.hex()}"


def parse_token(token: str) -> tuple[str, bytes]:
    """``(normalised id, key)`` of a token; raise :class:`KeyFileError` if it is not one."""
    parts = token.strip().split(".")
    try:
        if len(parts) != 3 or parts[0] != TOKEN_PREFIX:
            raise ValueError
        sid = base64.urlsafe_b64decode(parts[1] + "=" * (-len(parts[1]) % 4)).decode()
        key = bytes.fromhex(parts[2])
        if len(key) < 16 or not sid:
            raise ValueError
    except (ValueError, binascii.Error, UnicodeDecodeError):
        raise KeyFileError(f"not a quiz key: expected '{TOKEN_PREFIX}.<id>.<hex key>' as your instructor "
                           "sent it (copy the whole line)") from None
    return sid, key


def _key_dir(key_dir: str | Path | None) -> Path:
    return Path(key_dir or os.environ.get(ENV_KEY_DIR) or Path.home() / ".config" / "umirobot-edu" / "quiz-keys")


def install_key(token: str, key_dir: str | Path | None = None) -> Path:
    """Install a student's key (0600 in a 0700 folder); returns the key file's path."""
    sid, key = parse_token(token)
    folder = _key_dir(key_dir)
    folder.mkdir(parents=True, exist_ok=True)
    folder.chmod(0o700)
    path = folder / f"{file_stem(sid)}.key"
    write_atomic(path, key_token(sid, key) + "\n")
    return path


def find_key(student_id: str, key_dir: str | Path | None = None) -> bytes | None:
    """The installed key of ``student_id``, or None (no key installed)."""
    try:
        path = _key_dir(key_dir) / f"{file_stem(student_id)}.key"
        sid, key = parse_token(path.read_text(encoding="utf-8"))
    except (OSError, ValueError):
        return None
    return key if sid == normalise_id(student_id) else None


def installed_ids(key_dir: str | Path | None = None) -> list[str]:
    """The (normalised) student ids whose keys are installed in ``key_dir`` (default: the key folder), sorted.

    ``umirobot-edu handin`` names its zip after the one installed key; a file that
    is no key token (a stray file, a damaged key) is left out, never an error.
    """
    folder = _key_dir(key_dir)
    found = set()
    for path in sorted(folder.glob("*.key")) if folder.is_dir() else []:
        try:
            sid = parse_token(path.read_text(encoding="utf-8"))[0]
            if path.stem == file_stem(sid):  # a key copied under another student's name is not theirs
                found.add(sid)
        except (OSError, ValueError, UnicodeDecodeError):
            continue
    return sorted(found)


# -- the chain --------------------------------------------------------------------------------
SIGNED = ("id", "question", "choices", "time", "seq")


def _mac(key: bytes, *parts) -> str:
    message = json.dumps(parts, sort_keys=True, separators=(",", ":"), ensure_ascii=True)
    return hmac.new(key, message.encode(), hashlib.sha256).hexdigest()


def attempt_mac(key: bytes, quiz: str, student_id: str, attempt: dict, prev: str) -> str:
    body = {k: attempt.get(k) for k in SIGNED}
    return _mac(key, "attempt", quiz, normalise_id(student_id), body, prev)


def seal_mac(key: bytes, quiz: str, student_id: str, count: int, head: str) -> str:
    return _mac(key, "seal", quiz, normalise_id(student_id), count, head)


def sign_new(key: bytes, quiz: str, student_id: str, on_disk: list[dict], new: list[dict]) -> tuple[list, dict]:
    """Append ``new`` attempts (copies, signed) after ``on_disk``; returns (all attempts, seal)."""
    head = on_disk[-1].get("mac", "") if on_disk else ""
    signed = list(on_disk)
    for a in new:
        a = dict(a, prev=head)
        a["mac"] = head = attempt_mac(key, quiz, student_id, a, head)
        signed.append(a)
    return signed, {"count": len(signed), "head": head, "mac": seal_mac(key, quiz, student_id, len(signed), head)}
