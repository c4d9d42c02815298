"""The process that runs one notebook's code for the grader (student or reference).

Started as a fresh interpreter by :mod:`umirobot_edu.instructor.grading.sandbox`
(inside a bubblewrap sandbox, see :mod:`umirobot_edu.instructor.grading.isolation`)::

    python -I child.py CMD_FD RESULT_FD

Its arguments are not on that command line, which a sandboxed process can read
in ``/proc``: the first line on ``CMD_FD`` is ``{"op": "config", "limits":
{...}}``. It limits itself (CPU seconds, address space, processes, file size,
open files, no core dumps), drops to an unprivileged uid where it starts as
root, refuses to run untrusted code as root, then serves JSON lines on the two
inherited pipe file descriptors:

* ``{"op": "cells", "cells": [[index, source], ...]}`` executes the cells in
  one namespace, answering ``{"op": "cell", "index": i, "status": ...}`` before
  and after each (so the parent knows which cell hung or killed the process),
  then ``{"op": "ready", "defined": [...]}``;
* ``{"op": "call", "fn": name, "args": [...], "kwargs": {...}}`` calls a
  function and answers ``{"ok": true, "value": ...}`` or the exception.

Only plain data crosses the pipe (JSON; arrays as nested lists with dtype and
shape), never pickles, so nothing the notebook returns can run code in the
grader. This file imports only the standard library and numpy, and holds no
expected answers: the grader compares in its own process.
"""
from __future__ import annotations

import json
import math
import os
import sys
import traceback

#: The largest message (one JSON line) either side accepts.
MAX_MESSAGE_BYTES = 8 * 1024 * 1024


# -- the codec (shared with the parent) ---------------------------------------------
_NUMPY: dict = {}


def _np():
    """numpy's functions as they were when the codec first ran.

    Bound once, before any notebook code runs, so a notebook that reassigns
    ``np.array`` or ``np.asarray`` cannot break the grader's own conversions.
    """
    if not _NUMPY:
        import numpy

        _NUMPY.update(array=numpy.array, asarray=numpy.asarray, dtype=numpy.dtype,
                      generic=numpy.generic, ndarray=numpy.ndarray,
                      tolist=numpy.ndarray.tolist, reshape=numpy.ndarray.reshape,
                      item=numpy.generic.item)
    return _NUMPY
def encode(value, _depth: int = 0):
    """Turn a value into JSON-ready data: numbers, strings, lists, dicts, arrays.

    Arrays become ``{"__ndarray__": nested list, "dtype": str, "shape": list}``
    and tuples ``{"__tuple__": [...]}``; anything else raises ``TypeError``
    saying what came back.
    """
    np = _np()
    if _depth > 20:
        raise TypeError("return value is nested more than 20 levels deep")
    if value is None or isinstance(value, (bool, str)):
        return value
    if isinstance(value, (int, float)) and not isinstance(value, bool):
        return value if isinstance(value, int) else float(value)
    if isinstance(value, np["generic"]):
        return encode(np["item"](value), _depth + 1)
    if isinstance(value, np["ndarray"]):
        if value.dtype.kind not in "biuf":
            raise TypeError(f"an array of dtype {value.dtype} cannot be graded (expected numbers)")
        return {"__ndarray__": np["tolist"](value), "dtype": str(value.dtype),
                "shape": list(value.shape)}
    if isinstance(value, tuple):
        return {"__tuple__": [encode(v, _depth + 1) for v in value]}
    if isinstance(value, list):
        return [encode(v, _depth + 1) for v in value]
    if isinstance(value, dict):
        if not all(isinstance(k, str) for k in value):
            raise TypeError("a returned dict must have string keys")
        return {k: encode(v, _depth + 1) for k, v in value.items()}
    if isinstance(value, complex):
        raise TypeError(f"a complex number ({value!r}) cannot be graded (expected a real number)")
    try:  # objects that behave like arrays (a Pose with __array__, a matrix, ...)
        arr = np["asarray"](value)
    except Exception:
        arr = None
    if arr is not None and arr.dtype.kind in "biuf":
        return encode(arr, _depth + 1)
    raise TypeError(f"a value of type {type(value).__name__} cannot be sent to the grader "
                    "(return numbers, arrays, tuples or lists)")


#: deepest nesting :func:`decode` accepts (what :func:`encode` writes is at most 21 deep)
MAX_DEPTH = 64


def decode(data, _depth: int = 0):
    """Inverse of :func:`encode` (``float('nan')`` and infinities survive as JSON NaN).

    Raises ``ValueError`` for data nested deeper than :data:`MAX_DEPTH` or an
    array that is not numbers: what comes back from a sandbox is untrusted.
    """
    np = _np()
    if _depth > MAX_DEPTH:
        raise ValueError(f"refusing data nested more than {MAX_DEPTH} levels deep")
    if isinstance(data, list):
        return [decode(v, _depth + 1) for v in data]
    if isinstance(data, dict):
        if "__ndarray__" in data:
            dtype = data.get("dtype", "float64")
            if np["dtype"](dtype).kind not in "biuf":
                raise ValueError(f"refusing array of dtype {dtype!r}")
            arr = np["array"](data["__ndarray__"], dtype=dtype)
            shape = data.get("shape", list(arr.shape))
            if not isinstance(shape, list) or not all(isinstance(n, int) for n in shape):
                raise ValueError("refusing an array whose shape is not a list of integers")
            return np["reshape"](arr, shape)
        if "__tuple__" in data:
            items = data["__tuple__"]
            if not isinstance(items, list):
                raise ValueError("refusing a tuple that is not a list of items")
            return tuple(decode(v, _depth + 1) for v in items)
        return {k: decode(v, _depth + 1) for k, v in data.items()}
    return data


def dumps(message) -> bytes:
    return (json.dumps(message, allow_nan=True, separators=(",", ":")) + "\n").encode()


# -- the child's side -------------------------------------------------------------------
def not_posix_message(platform: str | None = None) -> str:
    """Why grading needs a POSIX system (Linux, macOS) and where to grade on another one (Windows)."""
    return (f"grading needs a POSIX system (Linux or macOS), and this is {platform or sys.platform}: even without "
            "the sandbox (--unsafe-no-sandbox), each submission runs in a child process limited with POSIX-only "
            "calls (resource limits, a process group of its own, select() on its pipes, a check of its uid), "
            "which Windows does not have. Grade on Linux instead: WSL or a Linux virtual machine on Windows, a "
            "Linux container, or the Gradescope autograder (umirobot-edu assign writes it)")


def _apply_limits(limits: dict) -> None:
    if not hasattr(os, "geteuid"):  # no uids, no rlimits (Windows): student code would run unlimited
        sys.stderr.write(f"grading child: refusing to run: {not_posix_message()}\n")
        os._exit(97)
    import resource

    def cap(which, soft, hard=None):
        hard = soft if hard is None else hard
        _, old_hard = resource.getrlimit(which)
        if old_hard != resource.RLIM_INFINITY:
            soft, hard = min(soft, old_hard), min(hard, old_hard)
        resource.setrlimit(which, (soft, hard))

    cap(resource.RLIMIT_CORE, 0)
    if limits.get("cpu_seconds"):
        cpu = int(math.ceil(limits["cpu_seconds"]))
        cap(resource.RLIMIT_CPU, cpu, cpu + 2)  # SIGXCPU first, SIGKILL 2 s later
    if limits.get("memory_bytes"):
        cap(resource.RLIMIT_AS, int(limits["memory_bytes"]))
    if limits.get("file_bytes"):
        cap(resource.RLIMIT_FSIZE, int(limits["file_bytes"]))
    if limits.get("nofile"):
        cap(resource.RLIMIT_NOFILE, int(limits["nofile"]))
    if limits.get("processes"):
        # counts every task of this uid in the sandbox's user namespace: a fork bomb stops here
        cap(resource.RLIMIT_NPROC, int(limits["processes"]))
    drop_to = limits.get("drop_to")
    if drop_to is not None and os.geteuid() == 0:
        # root inside the namespace only for bwrap's set-up: become the real 'nobody' now
        os.setgroups([])
        os.setgid(int(drop_to))
        os.setuid(int(drop_to))
    user = limits.get("user")
    if user and os.geteuid() == 0:
        import pwd

        entry = pwd.getpwnam(user)
        os.setgroups([])
        os.setgid(entry.pw_gid)
        os.setuid(entry.pw_uid)
    if limits.get("untrusted") and _outside_uid() == 0:
        # never run a student's code as root (root also ignores RLIMIT_NPROC)
        sys.stderr.write("grading child: refusing to run untrusted code as root\n")
        os._exit(97)
    if limits.get("nondumpable"):
        # no same-user process may read this one's memory (reference solutions live here)
        try:
            import ctypes

            ctypes.CDLL(None).prctl(4, 0, 0, 0, 0)  # PR_SET_DUMPABLE = 4
        except Exception:
            pass


def _outside_uid() -> int:
    """This process's uid outside every user namespace, read from ``/proc/self/uid_map``."""
    uid = os.getuid()
    try:
        with open("/proc/self/uid_map") as fh:
            for line in fh:
                inside, outside, count = (int(x) for x in line.split())
                if inside <= uid < inside + count:
                    return outside + uid - inside
    except (OSError, ValueError):
        pass
    return uid


def _forbid_imports(prefixes: list[str]) -> None:
    """Make ``import X`` fail for each listed package (and its submodules).

    An assignment that asks for forward kinematics should not be passed by
    importing a library that computes it. A determined student can remove the
    hook, but only in code the instructor can read in the submission.
    """
    import importlib.abc

    prefixes = [p for p in prefixes if p]
    if not prefixes:
        return

    def forbidden(name: str) -> bool:
        return any(name == p or name.startswith(p + ".") for p in prefixes)

    class _Forbidden(importlib.abc.MetaPathFinder):
        def find_spec(self, name, path=None, target=None):
            if forbidden(name):
                raise ImportError(f"importing {name} is not allowed in this assignment: "
                                  "write the code yourself (allowed: numpy and the standard library"
                                  " unless the notebook says otherwise)", name=name)
            return None

    for name in [m for m in sys.modules if forbidden(m)]:
        del sys.modules[name]
    sys.meta_path.insert(0, _Forbidden())


def _strip_magics(source: str) -> str:
    """Comment out IPython magics and shell escapes (``%matplotlib``, ``!pip``)."""
    lines = []
    for line in source.splitlines():
        stripped = line.lstrip()
        if stripped.startswith(("%", "!")):
            line = line[: len(line) - len(stripped)] + "pass  # grader skipped: " + stripped
        lines.append(line)
    return "\n".join(lines)


def _format_exception(exc: BaseException, skip_frames: int = 1) -> dict:
    if isinstance(exc, SystemExit):
        return {"type": "SystemExit", "message": f"called sys.exit({exc.code!r})", "traceback": ""}
    tb = traceback.extract_tb(exc.__traceback__)[skip_frames:]
    lines = traceback.format_list(tb[-6:])
    message = str(exc)
    if len(message) > 2000:
        message = message[:2000] + " ..."
    return {"type": type(exc).__name__, "message": message, "traceback": "".join(lines)[-3000:]}


def _flush() -> None:
    """Flush the notebook's output; it may have replaced or closed sys.stdout."""
    for stream in (sys.stdout, sys.stderr, sys.__stdout__, sys.__stderr__):
        try:
            stream.flush()
        except Exception:
            pass


class _Channel:
    def __init__(self, read_fd: int, write_fd: int):
        self._reader = os.fdopen(read_fd, "rb", buffering=0)
        self._write_fd = write_fd
        self._buffer = b""

    def receive(self):
        while b"\n" not in self._buffer:
            chunk = self._reader.read(65536)
            if not chunk:
                raise EOFError("the grader closed the pipe")
            self._buffer += chunk
            if len(self._buffer) > MAX_MESSAGE_BYTES:
                raise ValueError("message too large")
        line, self._buffer = self._buffer.split(b"\n", 1)
        return json.loads(line)

    def send(self, message) -> None:
        data = dumps(message)
        if len(data) > MAX_MESSAGE_BYTES:
            data = dumps({"ok": False, "error": {
                "type": "GradingOutputTooLarge",
                "message": f"the return value is {len(data)} bytes as JSON, over the "
                           f"{MAX_MESSAGE_BYTES}-byte limit", "traceback": ""}})
        view = memoryview(data)
        while view:
            view = view[os.write(self._write_fd, view):]


def serve(read_fd: int, write_fd: int) -> None:
    channel = _Channel(read_fd, write_fd)
    try:
        config = channel.receive()
    except EOFError:
        return
    limits = config.get("limits", {}) if config.get("op") == "config" else {}
    _apply_limits(limits)
    # the assignment's provided modules (``from provided_04 import ...``); -I put no folder of ours on the path
    sys.path[:0] = [p for p in limits.get("path") or [] if isinstance(p, str)]
    _np()  # bind numpy's functions before any notebook code can replace them
    _forbid_imports(limits.get("forbidden_imports") or [])
    namespace: dict = {"__name__": "__main__", "__builtins__": __builtins__}
    while True:
        try:
            message = channel.receive()
        except EOFError:
            return
        op = message.get("op")
        if op == "cells":
            for index, source in message["cells"]:
                channel.send({"op": "cell", "index": index, "status": "start"})
                status, error = "ok", None
                try:
                    code = compile(_strip_magics(source), f"<cell {index}>", "exec")
                    exec(code, namespace)
                except BaseException as exc:  # a cell's error costs only that cell
                    status, error = "error", _format_exception(exc)
                _flush()
                channel.send({"op": "cell", "index": index, "status": status, "error": error})
            wanted = message.get("functions", [])
            defined = [n for n in wanted if callable(namespace.get(n))]
            channel.send({"op": "ready", "defined": defined})
        elif op == "call":
            fn = namespace.get(message["fn"])
            if not callable(fn):
                channel.send({"ok": False, "error": {
                    "type": "NameError", "traceback": "",
                    "message": f"function {message['fn']!r} is not defined (was its cell "
                               "deleted, renamed, or did it fail to run?)"}})
                continue
            try:
                args = decode(message.get("args", []))
                kwargs = decode(message.get("kwargs", {}))
                value = fn(*args, **kwargs)
                reply = {"ok": True, "value": encode(value)}
            except BaseException as exc:  # SystemExit too: it ends only this call
                reply = {"ok": False, "error": _format_exception(exc)}
            _flush()
            channel.send(reply)
        else:
            channel.send({"ok": False, "error": {"type": "ProtocolError",
                                                 "message": f"unknown op {op!r}", "traceback": ""}})


if __name__ == "__main__":
    serve(int(sys.argv[1]), int(sys.argv[2]))
