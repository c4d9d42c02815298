"""Grade each submission of a batch in a worker process of its own.

Everything the grader does with a submission's messages (reading them,
checking their size and shape, parsing the JSON, decoding arrays) costs CPU,
and in one Python process that CPU is shared under the GIL: a submission that
sent 8 MB "cell start" messages held the GIL for seconds per message while the
other submission of ``grade --jobs 2`` waited for its answers and timed out.
So each job slot of a batch is a worker process (:class:`GradingWorker`), and a
submission's sandbox is started, read, parsed and timed by the worker that
grades it; what one submission costs the grader is that worker's own CPU.

The batch's process hands out submissions, serves the reference (the
instructor notebook, one sandbox and one cache for the whole batch, so each
reference value is still computed once) and writes the results. Between it and
a worker only our own code speaks, over a socket pair (a
``multiprocessing.connection.Connection``: pickles, so never an end a sandbox
can reach): the worker asks ``("ref", fn, args, kwargs)`` and gets
``("value", v)`` or ``("failed", why)``; it answers a job with ``("done",
SubmissionResult)``.

A worker is a plain ``python -c`` process, not a ``multiprocessing`` child: a
spawned child re-imports the caller's ``__main__``, which would run an
instructor's unguarded grading script again inside every worker. It runs in a
session of its own, so a Ctrl-C at the terminal reaches the batch only (which
stops the workers) and never turns the submissions being graded into zeros.

A worker that dies, or does not answer within its job's limit (the
submission's total time plus start-up, not counting the time the batch spent
on its reference calls), costs the submission it was grading (a zero with a
note that it is not the student's fault) and is started afresh for the next.
Its sandboxes die with it (``bwrap --die-with-parent``); without the namespace
sandbox (``--unsafe-no-sandbox``) an orphaned child ends when it next reads its
closed command pipe: one still running student code runs on until that code
returns or uses up its CPU-time limit.
"""
from __future__ import annotations

import signal
import socket
import subprocess
import sys
import threading
import time
from multiprocessing.connection import Connection
from pathlib import Path

from umirobot_edu.instructor.grading.checks import Proxy, ReferenceFailure
from umirobot_edu.instructor.grading.runner import Assignment, Reference, SubmissionResult, grade_notebook

__all__ = ["GradingWorker", "WorkerDied", "START_SECONDS"]

#: seconds a job may take beyond the submission's total time limit: the worker's start (imports numpy and
#: nbformat, loads the hidden tests), closing sandboxes, and what the grader does between calls
START_SECONDS = 120.0
#: seconds a worker that was asked to stop gets to end by itself before it is killed
STOP_SECONDS = 5.0

#: the worker's first lines: make the channel private, take the batch's import path, then serve
_BOOT = """\
import os, sys
from multiprocessing.connection import Connection
fd = int(sys.argv[1])
os.set_inheritable(fd, False)  # never passed on to a sandbox
conn = Connection(fd)
sys.path[:] = conn.recv()
from umirobot_edu.instructor.grading.workers import _serve
_serve(conn, sys.argv[2])
"""


class WorkerDied(RuntimeError):
    """The worker process ended, or stopped answering, while grading; ``str()`` says how (not the student's doing)."""


class GradingWorker:
    """One worker process grading submissions of ``assignment`` one at a time, asking ``reference``.

    Used by one thread at a time (the batch's thread for this job slot). The
    process starts with :meth:`start` or the first job, and again after it
    dies; ``reference`` must be set before a job is sent. ``limit`` (seconds)
    overrides how long one job may take (see :meth:`job_limit`).
    """

    def __init__(self, assignment: Assignment, reference: Reference | None = None, limit: float | None = None):
        self.assignment, self.reference, self.limit = assignment, reference, limit
        self.process: subprocess.Popen | None = None
        self._conn: Connection | None = None
        self._busy = False
        self._deadline = 0.0
        self._job_seconds = 0.0

    # -- lifetime -----------------------------------------------------------------
    def start(self) -> None:
        """Start the process now (it imports and loads the hidden tests while the batch does other work)."""
        if not self.alive:
            self.close()
            self._start()

    def _start(self) -> None:
        ours, theirs = socket.socketpair()
        try:
            self.process = subprocess.Popen(
                [sys.executable, "-c", _BOOT, str(theirs.fileno()), str(self.assignment.root)],
                pass_fds=(theirs.fileno(),), stdin=subprocess.DEVNULL, start_new_session=True)
        except BaseException:
            ours.close()
            raise
        finally:
            theirs.close()
        self._conn = Connection(ours.detach())
        self._conn.send(list(sys.path))  # the worker imports this course library, as the batch did

    @property
    def alive(self) -> bool:
        return self.process is not None and self.process.poll() is None

    def close(self) -> None:
        """Stop the worker: asked when it is idle, killed when it is grading or does not go."""
        conn, process, busy = self._conn, self.process, self._busy
        self._conn, self.process, self._busy = None, None, False
        if conn is not None:
            if not busy:
                try:
                    conn.send(("stop",))
                except (OSError, ValueError):
                    pass
            conn.close()
        if process is not None:
            try:
                process.wait(timeout=0 if busy else STOP_SECONDS)
            except subprocess.TimeoutExpired:
                pass
            if process.poll() is None:
                process.kill()  # its sandboxes die with it (bwrap --die-with-parent)
                process.wait()

    # -- jobs ---------------------------------------------------------------------
    def job_limit(self, overrides: dict) -> float:
        """Seconds one job may take, not counting the batch's reference calls: its total time and start-up."""
        if self.limit is not None:
            return float(self.limit)
        total = float(overrides.get("submission_timeout", self.assignment.submission_timeout))
        return total + START_SECONDS

    def grade(self, path: Path, name: str, overrides: dict) -> SubmissionResult:
        """Grade the notebook at ``path`` as ``name`` in the worker.

        Raises :class:`WorkerDied` if the worker ends or stops answering first;
        after any other failure here the worker is stopped too, since where it
        was in the exchange is unknown.
        """
        try:
            self.submit(path, name, overrides)
            return self.collect()
        except WorkerDied:
            raise
        except BaseException:
            self.close()
            raise

    def submit(self, path: Path, name: str, overrides: dict) -> None:
        """Send a job (starting the worker if it is not running); :meth:`collect` waits for its result."""
        if self.reference is None:
            raise RuntimeError("GradingWorker.reference must be set before a job is sent")
        self.start()
        self._job_seconds = self.job_limit(overrides)
        self._deadline = time.monotonic() + self._job_seconds
        self._busy = True
        try:
            self._conn.send(("grade", str(path), name, dict(overrides)))
        except (OSError, ValueError) as exc:
            raise self._died(exc) from None

    def collect(self) -> SubmissionResult:
        """Serve the worker's reference calls until it answers the job, or :class:`WorkerDied`."""
        while True:
            left = self._deadline - time.monotonic()
            if left <= 0 or not self._conn.poll(left):  # poll is also true at the end of the stream
                raise self._hung()
            try:
                message = self._conn.recv()
            except (EOFError, OSError) as exc:
                raise self._died(exc) from None
            kind = message[0] if isinstance(message, tuple) and message else None
            if kind == "done":
                self._busy = False
                return message[1]
            if kind == "ref":
                started = time.monotonic()
                reply = self._reference_call(*message[1:])
                self._deadline += time.monotonic() - started  # the batch's time, not the worker's
                try:
                    self._conn.send(reply)
                except (OSError, ValueError) as exc:
                    raise self._died(exc) from None
            elif kind == "broken":
                self.close()
                raise WorkerDied(f"the grader's worker process could not start ({message[1]}); this is not the "
                                 "student's doing: tell the instructor, who can regrade it")
            else:
                raise self._died(RuntimeError(f"unexpected message {str(kind)[:40]!r} from the worker"))

    def _reference_call(self, fn: str, args: tuple, kwargs: dict) -> tuple:
        """``ref.fn(*args, **kwargs)`` in the batch's reference, as the worker's reply."""
        try:
            return ("value", self.reference.proxy().call(fn, *args, **kwargs))
        except ReferenceFailure as exc:
            return ("failed", str(exc))
        except Exception as exc:  # the grader's own failure (e.g. arguments it cannot send): never the student's
            return ("failed", f"the reference solution could not be called for {fn}: {type(exc).__name__}: {exc}")

    def _died(self, exc: BaseException) -> WorkerDied:
        code = None
        if self.process is not None:
            try:
                code = self.process.wait(timeout=STOP_SECONDS)
            except subprocess.TimeoutExpired:
                code = None
        self._busy = True  # whatever it was doing: kill it, never wait for it
        self.close()
        if code is not None and code < 0:
            try:
                how = f"killed by {signal.Signals(-code).name}"
            except ValueError:
                how = f"killed by signal {-code}"
        elif code is not None:
            how = f"exit code {code}"
        else:
            how = f"{type(exc).__name__}: {exc}"
        return WorkerDied(f"the grader's worker process ended while grading this submission ({how}); this is "
                          "not the student's doing: tell the instructor, who can regrade it")

    def _hung(self) -> WorkerDied:
        self._busy = True
        self.close()
        return WorkerDied(f"the grader's worker process did not finish grading this submission within "
                          f"{self._job_seconds:g} s (its total time limit and start-up) and was stopped; this is "
                          "not the student's doing: tell the instructor, who can regrade it")


class _RemoteReference:
    """What :func:`grade_notebook` needs of a :class:`Reference`, answered by the batch's process."""

    def __init__(self, conn: Connection):
        self._conn = conn
        self._lock = threading.Lock()

    def proxy(self) -> "_RemoteProxy":
        return _RemoteProxy(self)

    def ask(self, fn: str, args: tuple, kwargs: dict):
        with self._lock:
            self._conn.send(("ref", fn, tuple(args), dict(kwargs)))
            kind, value = self._conn.recv()
        if kind == "failed":
            raise ReferenceFailure(value)
        return value


class _RemoteProxy:
    """``ref.NAME(...)`` in a hidden test, run in the batch's reference (see :class:`.checks.Proxy`)."""

    def __init__(self, remote: _RemoteReference):
        self._remote = remote

    def call(self, name: str, *args, **kwargs):
        return self._remote.ask(name, args, kwargs)

    raises = Proxy.raises

    def __getattr__(self, name: str):
        if name.startswith("_"):
            raise AttributeError(name)
        return lambda *args, **kwargs: self.call(name, *args, **kwargs)


def _serve(conn: Connection, root: str) -> None:
    """The worker process: load the assignment and its hidden tests, then grade each job sent."""
    try:
        assignment = Assignment.load(root)
        tests = assignment.load_test_functions()
    except Exception as exc:  # said to the batch, which gives each submission a zero saying so
        try:
            conn.send(("broken", f"{type(exc).__name__}: {exc}"))
        except OSError:
            pass
        return
    reference = _RemoteReference(conn)
    while True:
        try:
            job = conn.recv()
        except (EOFError, OSError):
            return  # the batch has ended
        if job[0] != "grade":
            return
        _, path, name, overrides = job
        result = grade_notebook(assignment, path, reference, tests=tests, name=name, **overrides)
        try:
            conn.send(("done", result))
        except OSError:
            return
