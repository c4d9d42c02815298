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
