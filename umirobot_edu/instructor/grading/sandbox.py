"""Run a notebook's code in a separate, limited process and call its functions.

The grader never executes student code in its own process. A :class:`Sandbox`
starts a fresh interpreter (:mod:`umirobot_edu.instructor.grading.child`), sends it the
notebook's code cells, then calls named functions with arguments and reads
plain-data results back over a pipe, each call with a time limit counted in
the process's own time (:class:`.channel.OwnTime`: what it waited for a CPU
that the machine gave to another submission is not counted), capped by wall
time and the submission's total time.

Each process runs in its own Linux namespaces (:mod:`.isolation`, bubblewrap):
it sees no network, no other process and none of the grader's files, runs as an
unprivileged uid with a process cap, and everything it starts dies with it.
Every message it sends is bounded in size (:class:`.channel.LineReader`; 64 KiB
while the cells run) and checked (:mod:`.messages`) before use. What goes
wrong in student code stays there:

* a cell that raises costs that cell only; a cell that hangs or kills the
  process is skipped and the process restarted without it;
* a call that loops forever is killed at its time limit, a call that exits
  (``sys.exit`` is an ordinary error; ``os._exit`` or a segfault ends the
  process) is reported, and the process is restarted for the next call;
* output is drained continuously and only the first ``output_bytes`` kept, so
  a huge print can neither fill memory nor block the process.
"""
from __future__ import annotations

import os
import select
import shutil
import signal
import subprocess
import sys
import tempfile
import threading
import time
from dataclasses import asdict, dataclass, field
from pathlib import Path

from umirobot_edu.instructor.grading import isolation
from umirobot_edu.instructor.grading.child import MAX_MESSAGE_BYTES, decode, dumps, encode
from umirobot_edu.instructor.grading.channel import ChannelClosed, LineReader, Oversized, OwnTime, TimeUp
from umirobot_edu.instructor.grading.messages import (
    CELL_MESSAGE_BYTES,
    BadMessage,
    call_reply,
    cell_message,
    check_bounds,
    parse,
)

CHILD_SCRIPT = Path(__file__).with_name("child.py")
#: where the sandbox sees the harness folder (``child.py`` and ``provided/``)
HARNESS_MOUNT = "/harness"


class SandboxFailure(Exception):
    """A call into the sandbox did not return a value; ``str()`` says why, for feedback."""


class StudentError(SandboxFailure):
    """The called function raised. ``error`` holds type, message and traceback."""

    def __init__(self, error: dict):
        self.error = error
        text = f"{error.get('type', 'Exception')}: {error.get('message', '')}"
        if error.get("traceback"):
            text += "\n" + error["traceback"].rstrip()
        super().__init__(text)


class StudentTimeout(SandboxFailure):
    """The call did not answer within its time limit (the process was killed)."""


class StudentCrash(SandboxFailure):
    """The process died during the call (``os._exit``, a segfault, a resource limit)."""


@dataclass
class Limits:
    """Resource limits of one sandboxed process.

    ``cpu_seconds``/``memory_bytes``/``file_bytes``/``nofile``/``processes`` are
    ``setrlimit`` caps (RLIMIT_CPU, RLIMIT_AS, RLIMIT_FSIZE, RLIMIT_NOFILE,
    RLIMIT_NPROC); ``processes * memory_bytes`` is what one sandbox can hold
    (:meth:`fitted` keeps it within the machine's memory). ``tmp_bytes`` sizes
    its private ``/tmp``. ``cell_timeout`` is the limit for each notebook
    cell while the process starts, in its own time (as a call's); ``output_bytes`` is how much of its
    stdout/stderr is kept. ``isolate`` runs it in namespaces (bubblewrap);
    ``untrusted`` makes the child refuse to run as root. ``user`` (root without
    namespaces only, the Gradescope fall-back) is the account the code runs as.
    ``forbidden_imports`` are packages the notebook may not import.
    """

    cpu_seconds: float = 120.0
    memory_bytes: int = 3 << 30
    file_bytes: int = 16 << 20
    nofile: int = 64
    processes: int = 4
    tmp_bytes: int = 64 << 20
    output_bytes: int = 32 << 10
    cell_timeout: float = 30.0
    max_restarts: int = 12
    isolate: bool = True
    untrusted: bool = True
    user: str | None = None
    nondumpable: bool = False
    forbidden_imports: tuple[str, ...] = ()

    def fitted(self, share: int = 1) -> "Limits":
        """A copy whose ``memory_bytes * processes`` fits ``1/share`` of this machine's memory.

        ``share`` is how many sandboxes run at once (the jobs of a batch).
        """
        from dataclasses import replace

        try:
            total = os.sysconf("SC_PAGE_SIZE") * os.sysconf("SC_PHYS_PAGES")
        except (ValueError, OSError, AttributeError):
            return self
        room = total // max(1, share)
        if self.memory_bytes * max(1, self.processes) <= room:
            return self
        return replace(self, memory_bytes=max(256 << 20, room // max(1, self.processes)))


@dataclass
class CellReport:
    index: int
    status: str  # "ok", "error", "skipped"
    detail: str = ""


@dataclass
class SetupReport:
    cells: list[CellReport] = field(default_factory=list)
    defined: list[str] = field(default_factory=list)

    def problems(self) -> list[str]:
        return [f"cell {c.index}: {c.status}: {c.detail}" for c in self.cells if c.status != "ok"]


def _describe_exit(code: int | None) -> str:
    if code is None:
        return "the process stopped answering"
    if code < 0:
        try:
            name = signal.Signals(-code).name
        except ValueError:
            name = f"signal {-code}"
        hint = {"SIGSEGV": " (a segmentation fault)", "SIGXCPU": " (CPU time limit)",
                "SIGKILL": " (killed: memory or CPU limit)", "SIGXFSZ": " (file size limit)"}
        return f"the process was killed by {name}{hint.get(name, '')}"
    return f"the process exited with code {code} (os._exit or a fatal error)"


def _in_turn(kind: str, index: int | None, expected: list[tuple[int, str]]) -> None:
    """Check that a cell message is the next step of the protocol, and consume that step."""
    if kind == "ready":
        if expected:
            raise BadMessage(f"'ready' before cell {expected[0][0]} had finished")
        return
    if not expected:
        raise BadMessage(f"a cell message after the last cell (cell {index}, {kind})")
    want_index, want_phase = expected[0]
    phase = "start" if kind == "start" else "end"
    if (index, phase) != (want_index, want_phase):
        wanted = f"the {'start' if want_phase == 'start' else 'result'} of cell {want_index}"
        raise BadMessage(f"a cell message out of turn ({kind} of cell {index} where {wanted} was due)")
    expected.pop(0)


class _OutputDrain(threading.Thread):
    """Read a pipe to its end, keeping only the first ``limit`` bytes."""

    def __init__(self, stream, limit: int):
        super().__init__(daemon=True)
        self.stream, self.limit = stream, limit
        self.kept = bytearray()
        self.dropped = 0

    def run(self) -> None:
        while True:
            chunk = self.stream.read1(1 << 16) if hasattr(self.stream, "read1") else self.stream.read(1 << 16)
            if not chunk:
                break
            room = self.limit - len(self.kept)
            if room > 0:
                self.kept += chunk[:room]
            self.dropped += max(0, len(chunk) - max(room, 0))
        self.stream.close()

    def text(self) -> str:
        out = self.kept.decode("utf-8", "replace")
        if self.dropped:
            out += f"\n[... {self.dropped} more bytes of output not kept]"
        return out


class Sandbox:
    """One notebook's code running in its own process; see the module docstring.

    Parameters
    ----------
    cells : list of (index, source)
        The code cells to run, in order (index = position in the notebook).
    functions : list of str
        Names the grader will call; the start-up report says which exist.
    limits : Limits
        Resource limits and timeouts.
    """

    #: seconds charged to the last :meth:`call`: its own time (see :class:`.channel.OwnTime`)
    last_charged: float = 0.0

    def __init__(self, cells: list[tuple[int, str]], functions: list[str],
                 limits: Limits | None = None, python: str | None = None,
                 provided: list[str | Path] | None = None):
        self.cells = list(cells)
        #: modules handed out with the assignment (``provided_NN.py``): importable inside, nothing else is
        self.provided = [Path(p) for p in provided or ()]
        self._harness: str | None = None
        self.functions = list(functions)
        self.limits = limits or Limits()
        self.python = python or sys.executable
        self.skipped: dict[int, str] = {}
        self.report = SetupReport()
        self.restarts = 0
        self.outputs: list[str] = []
        self._proc: subprocess.Popen | None = None
        self._started = False
        #: optional monotonic time after which no (re)start may run cells any more
        self.deadline: float | None = None
        self._workdir: str | None = None
        self._isolated: isolation.IsolatedProcess | None = None

    # -- lifetime -----------------------------------------------------------------
    def __enter__(self) -> "Sandbox":
        return self

    def __exit__(self, *exc) -> None:
        self.close()

    @property
    def alive(self) -> bool:
        return self._proc is not None and self._proc.poll() is None

    def start(self) -> SetupReport:
        """Start the process and run the cells, skipping any that hang or crash it."""
        self._started = True
        while True:
            if self.deadline is not None and time.monotonic() >= self.deadline:
                raise StudentCrash("not run: the submission's total time limit was used up")
            self._spawn()
            failed = self._run_cells()
            if failed is None:
                return self.report
            index, why = failed
            self.skipped[index] = why
            self._kill()
            self.restarts += 1
            if self.restarts > self.limits.max_restarts:
                raise StudentCrash(f"gave up after {self.restarts} restarts while running the notebook's cells")

    def close(self) -> None:
        self._kill()
        for attr in ("_workdir", "_harness"):
            if getattr(self, attr):
                shutil.rmtree(getattr(self, attr), ignore_errors=True)
                setattr(self, attr, None)

    def _harness_dir(self) -> str:
        """A folder holding a copy of ``child.py`` and the provided modules: all the sandbox sees of the course.

        The child is a standalone module (standard library and numpy); the
        course library itself, the repository and the grading bundle are never
        bound, so nothing a submission does can import or read them.
        """
        if self._harness is None:
            self._harness = tempfile.mkdtemp(prefix="umirobot-harness-")
            os.chmod(self._harness, 0o755)  # read by the sandbox's uid 65534 when grading as root
            shutil.copyfile(CHILD_SCRIPT, Path(self._harness, CHILD_SCRIPT.name))
            provided = Path(self._harness, "provided")
            provided.mkdir(mode=0o755)
            for module in self.provided:
                shutil.copyfile(module, provided / module.name)
            for path in Path(self._harness).rglob("*"):
                os.chmod(path, 0o755 if path.is_dir() else 0o644)
        return self._harness

    def output(self) -> str:
        """Everything the notebook printed that was kept, across restarts."""
        return "\n".join(o for o in self.outputs if o)

    # -- calls --------------------------------------------------------------------
    def call(self, fn: str, args: tuple = (), kwargs: dict | None = None, timeout: float = 5.0):
        """Call ``fn(*args, **kwargs)`` in the sandbox and return the decoded value.

        Raises
        ------
        StudentError, StudentTimeout, StudentCrash
            With a message naming what happened, for the student's feedback.
        """
        if not self.alive:
            self._kill()
            if self._started:
                self.restarts += 1
                if self.restarts > self.limits.max_restarts:
                    raise StudentCrash(f"not run: the process was restarted {self.restarts - 1} times already")
            self.start()
        self.last_charged = 0.0  # a call that fails before its clock starts is charged nothing
        clock = self._clock(timeout, self.deadline)
        message = {"op": "call", "fn": fn, "args": encode(list(args)), "kwargs": encode(kwargs or {})}
        try:
            self._send(message, clock.wall_deadline)
            reply = self._receive(clock)
        except TimeUp as exc:
            # the guess at a cause only when its own time ran out: never for a busy machine's wait
            text = exc.clock.describe("no answer") + (" (an infinite loop, or far too slow?)" if exc.own else "")
            self._kill()
            raise StudentTimeout(f"{text}; the process was stopped") from None
        except StudentTimeout:  # the process stopped reading what the grader sent
            self._kill()
            raise StudentTimeout(f"it stopped reading the call's arguments (waited {clock.wall():.1f} s); "
                                 "the process was stopped") from None
        except StudentCrash as exc:
            self._kill()
            raise StudentCrash(str(exc)) from None
        finally:
            self.last_charged = clock.charged()
        try:
            ok, payload = call_reply(reply)
        except BadMessage as exc:
            self._kill()
            raise StudentCrash(f"the process sent {exc}") from None
        if ok:
            try:
                return decode(payload)
            except Exception as exc:  # ValueError, TypeError, RecursionError...: still the student's value
                raise StudentError({"type": "BadReturnValue", "message": str(exc)[:500]}) from None
        raise StudentError(payload)

    # -- internals ----------------------------------------------------------------
    def _environment(self, home: str) -> dict[str, str]:
        return {"PATH": "/usr/bin:/bin" if self.limits.isolate else os.environ.get("PATH", "/usr/bin:/bin"),
                "HOME": home, "TMPDIR": home, "MPLBACKEND": "Agg", "MPLCONFIGDIR": home,
                "OPENBLAS_NUM_THREADS": "1", "OMP_NUM_THREADS": "1", "MKL_NUM_THREADS": "1",
                "PYTHONHASHSEED": "0", "PYTHONDONTWRITEBYTECODE": "1", "LANG": "C.UTF-8"}

    def _child_limits(self) -> dict:
        lim = self.limits
        config = {k: v for k, v in asdict(lim).items()
                  if k in ("cpu_seconds", "memory_bytes", "file_bytes", "nofile", "nondumpable",
                           "forbidden_imports", "untrusted")}
        if lim.isolate:
            # RLIMIT_NPROC counts the uid's tasks in the sandbox's own user namespace only;
            # outside one it would count all of the grader's user's processes
            config["processes"] = lim.processes
            config["drop_to"] = isolation.SANDBOX_ID if os.geteuid() == 0 else None
        else:
            # never run untrusted code as root: without namespaces, become 'nobody'
            config["user"] = lim.user or ("nobody" if lim.untrusted and os.geteuid() == 0 else None)
        return config

    def _spawn(self) -> None:
        cmd_r, cmd_w = os.pipe()
        res_r, res_w = os.pipe()
        harness = self._harness_dir()
        inside = HARNESS_MOUNT if self.limits.isolate else harness
        child = [self.python, "-I", f"{inside}/{CHILD_SCRIPT.name}", str(cmd_r), str(res_w)]
        config = self._child_limits()
        config["path"] = [f"{inside}/provided"]
        self._isolated = None
        try:
            if self.limits.isolate:
                self._isolated = isolation.spawn(child, (cmd_r, res_w), self._environment("/tmp"),
                                                 self.limits.tmp_bytes, ro_binds={harness: HARNESS_MOUNT})
                self._proc = self._isolated.proc
            else:
                if self._workdir is None:
                    self._workdir = tempfile.mkdtemp(prefix="umirobot-grade-")
                    if config.get("user") and os.geteuid() == 0:
                        import pwd

                        entry = pwd.getpwnam(config["user"])
                        os.chown(self._workdir, entry.pw_uid, entry.pw_gid)
                self._proc = subprocess.Popen(
                    child, pass_fds=(cmd_r, res_w), stdin=subprocess.DEVNULL, stdout=subprocess.PIPE,
                    stderr=subprocess.STDOUT, cwd=self._workdir, env=self._environment(self._workdir),
                    start_new_session=True)
        except BaseException:
            for fd in (cmd_w, res_r):
                os.close(fd)
            raise
        finally:
            os.close(cmd_r)
            os.close(res_w)
        os.set_blocking(cmd_w, False)
        self._cmd_w, self._res_r = cmd_w, res_r
        self._reader, self._child_pid = LineReader(res_r), None
        self._drain = _OutputDrain(self._proc.stdout, self.limits.output_bytes)
        self._drain.start()
        # the child's arguments travel here, not on a command line the sandbox can read
        self._send({"op": "config", "limits": config}, time.monotonic() + 10.0)

    def _run_cells(self) -> tuple[int, str] | None:
        """Run the cells; return (index, reason) of a cell that hung or crashed, else None.

        The child must answer in order: ``start`` then ``ok``/``error`` of each
        cell it was sent, then ``ready``. Anything else (a second ``start``, a
        cell out of turn) is refused, so a flood of messages cannot restart a
        cell's clock: each step of that fixed sequence gets ``cell_timeout`` of
        the process's own time, and ``self.deadline`` bounds them all.
        """
        cells = [[i, src] for i, src in self.cells if i not in self.skipped]
        indices = {i for i, _ in cells}
        self.report = SetupReport(cells=[CellReport(i, "skipped", why) for i, why in self.skipped.items()])
        current = None
        expected = [(i, phase) for i, _ in cells for phase in ("start", "end")]
        try:
            clock = self._clock(self.limits.cell_timeout, self.deadline)
            self._send({"op": "cells", "cells": cells, "functions": self.functions}, clock.wall_deadline)
            while True:
                try:
                    kind, index, extra = cell_message(self._receive(clock, CELL_MESSAGE_BYTES), indices)
                    _in_turn(kind, index, expected)
                except BadMessage as exc:
                    raise StudentCrash(f"the process sent {exc}") from None
                clock = self._clock(self.limits.cell_timeout, self.deadline)  # the next step's
                if kind == "ready":
                    self.report.defined = [n for n in extra["defined"] if n in self.functions]
                    self.report.cells.sort(key=lambda c: c.index)
                    return None
                if kind == "start":
                    current = index
                    continue
                detail = f"{extra['type']}: {extra['message']}" if extra else ""
                self.report.cells.append(CellReport(index, kind, detail))
                current = None
        except TimeUp as exc:
            why = exc.clock.describe("did not finish")
        except StudentTimeout:  # it stopped reading the pipe: blocked in its own code, not by the load
            why = f"did not read the cells sent to it (waited {clock.wall():.1f} s)"
        except StudentCrash as exc:
            why = str(exc)
        if current is None:  # died between cells: blame the first not yet reported
            done = {c.index for c in self.report.cells}
            pending = [i for i, _ in cells if i not in done]
            if not pending:
                raise StudentCrash(why)
            current = pending[0]
        return int(current), why

    def _clock(self, seconds: float, hard_deadline: float | None) -> OwnTime:
        """A time limit charged to this sandbox's own time (see :class:`.channel.OwnTime`)."""
        return OwnTime(seconds, self._child_pids, hard_deadline)

    def _child_pids(self) -> list[int]:
        """The pid (outside) of the process running ``child.py``: bwrap's init's child, or the process itself."""
        if self._proc is None:
            return []
        if self._isolated is None:
            return [self._proc.pid]
        if self._child_pid is None and self._isolated.init_pid:
            init = self._isolated.init_pid
            try:
                with open(f"/proc/{init}/task/{init}/children") as fh:
                    found = fh.read().split()
            except OSError:
                found = []
            self._child_pid = int(found[0]) if found else None
        return [self._child_pid] if self._child_pid else []

    def _send(self, message: dict, deadline: float) -> None:
        view = memoryview(dumps(message))
        while view:
            remaining = deadline - time.monotonic()
            if remaining <= 0:
                raise StudentTimeout("timed out sending")
            _, writable, _ = select.select([], [self._cmd_w], [], remaining)
            if writable:
                try:
                    view = view[os.write(self._cmd_w, view):]
                except (BrokenPipeError, OSError):
                    raise StudentCrash(self._death()) from None

    def _receive(self, clock: OwnTime, cap: int = MAX_MESSAGE_BYTES) -> dict:
        """The next message, at most ``cap`` bytes, checked for size and shape before it is parsed."""
        try:
            line = self._reader.read_line(clock, cap)
        except ChannelClosed:
            raise StudentCrash(self._death()) from None
        except Oversized as exc:
            what = " while its cells ran (a cell's report is small)" if cap < MAX_MESSAGE_BYTES else ""
            raise StudentCrash(f"the process sent an oversized message: {exc}{what}") from None
        try:
            check_bounds(line)
            return parse(line)
        except BadMessage as exc:
            raise StudentCrash(f"the process sent {exc}") from None

    def _death(self) -> str:
        try:
            code = self._proc.wait(timeout=2.0)
        except subprocess.TimeoutExpired:
            code = None
        if self._isolated is not None and code is not None and 128 < code < 160:
            code = 128 - code  # bwrap reports a child killed by signal N as exit status 128 + N
        return _describe_exit(code)

    def _kill(self) -> None:
        proc, self._proc = self._proc, None
        if proc is None:
            return
        if self._isolated is not None:
            self._isolated.kill()  # the namespace's init: every process in it, setsid or not
        else:
            try:
                os.killpg(proc.pid, signal.SIGKILL)  # the whole group: forked helpers too
            except (ProcessLookupError, PermissionError):
                pass
            try:
                proc.kill()
            except ProcessLookupError:
                pass
            proc.wait()
        self._drain.join(timeout=2.0)
        self.outputs.append(self._drain.text())
        for fd in (self._cmd_w, self._res_r):
            try:
                os.close(fd)
            except OSError:
                pass
