"""Check every message a sandboxed process sends before the grader uses it.

Student code can write anything to the grader's channel (the pipe's file
descriptor is in its process). A message of the wrong shape (wrong type, a
missing key such as ``{"op": "cell", "status": "error"}``, an index the grader
never sent, nesting 100000 deep, a line larger than the limit) raises
:class:`BadMessage`, which the sandbox turns into "the process crashed": it
costs that submission, never the batch.
"""
from __future__ import annotations

import json


class BadMessage(ValueError):
    """A message from the sandbox that is not one the protocol allows; ``str()`` says why."""


def parse(line: bytes) -> dict:
    """One JSON line as a dict (deep nesting makes the parser raise RecursionError: refused too)."""
    try:
        message = json.loads(line)
    except (ValueError, RecursionError):
        raise BadMessage("something that is not a grader message (not JSON)") from None
    if not isinstance(message, dict):
        raise BadMessage(f"a {type(message).__name__} where a grader message (an object) was expected")
    return message


def _error(value) -> dict | None:
    if value is None:
        return None
    if not isinstance(value, dict) or not all(isinstance(value.get(k, ""), str)
                                              for k in ("type", "message", "traceback")):
        raise BadMessage("an error report that is not {type, message, traceback} strings")
    return {"type": value.get("type", "Exception"), "message": value.get("message", ""),
            "traceback": value.get("traceback", "")}


def cell_message(message: dict, indices: set[int]) -> tuple[str, int | None, dict | None]:
    """``(kind, index, error)`` of a message while cells run: kind is start/ok/error/ready.

    For ``ready`` the index is ``None`` and ``error`` holds ``{"defined": [...]}``.
    """
    op = message.get("op")
    if op == "ready":
        defined = message.get("defined")
        if not isinstance(defined, list) or not all(isinstance(n, str) for n in defined):
            raise BadMessage("a 'ready' message whose 'defined' is not a list of names")
        return "ready", None, {"defined": defined}
    if op != "cell":
        raise BadMessage(f"an unexpected message while the cells ran (op {str(op)[:40]!r})")
    index, status = message.get("index"), message.get("status")
    if not isinstance(index, int) or isinstance(index, bool) or index not in indices:
        raise BadMessage(f"a cell message with an index the grader did not send ({str(index)[:40]})")
    if status not in ("start", "ok", "error"):
        raise BadMessage(f"a cell message with status {str(status)[:40]!r} (expected start, ok or error)")
    return status, index, _error(message.get("error")) if status == "error" else None


def call_reply(message: dict) -> tuple[bool, object]:
    """``(True, encoded value)`` or ``(False, error dict)`` of a call's reply."""
    ok = message.get("ok")
    if ok is True:
        if "value" not in message:
            raise BadMessage("a reply with 'ok' but no 'value'")
        return True, message["value"]
    if ok is False:
        return False, _error(message.get("error")) or {"type": "Error", "message": "unknown error",
                                                       "traceback": ""}
    raise BadMessage("a reply to a call without 'ok': true or false")


#: the largest message while cells run: a cell's report is its index and at most a short error
#: (``child.py`` cuts the message to 2000 and the traceback to 3000 characters)
CELL_MESSAGE_BYTES = 64 << 10
#: the most arrays/lists/objects one message may hold (a 1000 x 1000 array is 1001 lists)
MAX_CONTAINERS = 1_000_000
#: the deepest nesting a message may have: what ``child.encode`` writes is at most 21 levels in 2 wrappers
MAX_NESTING = 100


#: every byte but the four that open or close a JSON container: deleted to measure the nesting
_NOT_BRACKETS = bytes(b for b in range(256) if b not in b"[]{}")
#: the brackets of a line are measured in blocks of this many (about 3 MB of scratch arrays)
_BLOCK = 1 << 18


def check_bounds(line: bytes) -> None:
    """Refuse, before parsing, a line with too many containers or nested too deep (cheap: byte counts).

    A parse of 8 MB of ``[[[...]]]`` costs seconds of CPU; what is left after
    these bounds parses in a fraction of a second. Counting is a C loop over
    the bytes; the depth is measured (only when the line could be that deep)
    on its brackets alone, in blocks, so the check holds at most about the
    line's size beside it (``bytes.translate``'s result). Brackets inside
    strings count too: an opening one can only err on the side of refusing, a
    closing one on the side of parsing (where ``json`` still refuses what is
    nested beyond the interpreter's recursion limit, and
    :func:`.child.decode` what is nested beyond 64).
    """
    opens = line.count(b"[") + line.count(b"{")
    if opens > MAX_CONTAINERS:
        raise BadMessage(f"a message holding {opens} lists or objects (at most {MAX_CONTAINERS})")
    if opens <= MAX_NESTING:  # fewer containers than the limit: it cannot be nested that deep
        return
    import numpy as np

    brackets = line.translate(None, _NOT_BRACKETS)
    depth, deepest = 0, 0
    for at in range(0, len(brackets), _BLOCK):
        block = np.frombuffer(brackets, dtype=np.uint8, count=min(_BLOCK, len(brackets) - at), offset=at)
        step = np.ones(len(block), dtype=np.int32)
        step[(block == 0x5D) | (block == 0x7D)] = -1  # ] and }
        levels = np.cumsum(step, dtype=np.int32)  # int32: a line holds at most 8 M brackets
        deepest = max(deepest, depth + int(levels.max()))
        depth += int(levels[-1])
    if deepest > MAX_NESTING:
        raise BadMessage(f"a message nested {deepest} levels deep (at most {MAX_NESTING})")
