"""The grader's end of a sandbox's result pipe: bounded lines, and the time a wait is charged.

Two things a hostile submission must not be able to do to the grader:

* make it parse something huge: :class:`LineReader` finds each line's end
  *before* checking its size (a legal line followed by the start of the next
  in one read is a legal line), and refuses a line over its cap as soon as the
  buffer passes the cap without a newline, before anything is parsed;
* make another submission time out: :class:`OwnTime` charges a wait the wall
  time *less* the time the sandboxed process, and the grader's thread serving
  it, spent runnable but waiting for a CPU that the machine gave to others
  (``/proc/<pid>/schedstat``), so a neighbour's load never uses up a
  submission's time limit. A wall-clock cap (``wall_factor`` times the limit)
  still stops everything in the end.
"""
from __future__ import annotations

import os
import select
import time

__all__ = ["THREAD_SELF", "ChannelClosed", "LineReader", "Oversized", "OwnTime", "TimeUp", "runqueue_wait"]


class ChannelClosed(Exception):
    """The other end closed the pipe (the process died)."""


class Oversized(Exception):
    """A line longer than the cap; ``size`` is how much was seen (at least), ``cap`` the limit."""

    def __init__(self, size: int, cap: int, complete: bool):
        self.size, self.cap = size, cap
        super().__init__(f"a message of {size}{'' if complete else ' or more'} bytes, over the {cap}-byte limit")


class TimeUp(Exception):
    """An :class:`OwnTime` ran out; ``clock`` says how (see :meth:`OwnTime.describe`)."""

    def __init__(self, clock: "OwnTime"):
        self.clock = clock
        super().__init__(clock.describe())
        #: True when the process's own time ran out (not a wall-clock cap): its code was too slow
        self.own = not clock.by_wall_clock


def runqueue_wait(path: str) -> float | None:
    """Seconds the task of ``/proc/.../schedstat`` at ``path`` has been runnable but not running (None: unknown).

    The file's second field is the task's run delay in nanoseconds, since the
    task started (``Documentation/scheduler/sched-stats.rst``). Read on each
    call, never at import: elsewhere than Linux there is no such file and this
    answers None.
    """
    try:
        with open(path, "rb") as fh:
            fields = fh.read().split()
        return int(fields[1]) / 1e9
    except (OSError, ValueError, IndexError):  # not Linux, no schedstat, or the task has ended
        return None


#: the calling thread's schedstat: the grader's own thread that reads and parses the messages
THREAD_SELF = "/proc/thread-self/schedstat"


class OwnTime:
    """A time limit of ``seconds`` that counts the sandboxed process's own time, not its neighbours'.

    Charged time is wall time minus the runqueue wait, since the clock
    started, of the tasks named by ``pids`` (the sandbox's main process, looked
    up on each reading since it may not exist yet) and of the calling thread.
    Code that computes or sleeps is charged in full; code that was ready but
    not given a CPU is not. ``hard_deadline`` (monotonic) and
    ``wall_factor * seconds`` of wall time end it regardless.

    A task seen at the first reading (when the clock is made) is charged from
    that reading; one first seen later was started since, so all of its wait
    falls within the clock (schedstat counts from a task's start): a sandbox's
    interpreter starting up on a busy machine is not charged what it waited.

    ``reader`` (a path to seconds, or None) and ``now`` (monotonic seconds)
    are :func:`runqueue_wait` and :func:`time.monotonic`; tests pass fakes.
    """

    def __init__(self, seconds: float, pids=lambda: [], hard_deadline: float | None = None,
                 wall_factor: float = 5.0, reader=runqueue_wait, now=time.monotonic):
        self.seconds = max(0.0, float(seconds))
        self._pids, self._read, self._now = pids, reader, now
        self.start = now()
        cap = self.start + self.seconds * max(1.0, wall_factor)
        #: True when ``hard_deadline`` (the submission's total time) comes before the wall-clock cap
        self.hard = hard_deadline is not None and hard_deadline < cap
        self.wall_deadline = hard_deadline if self.hard else cap
        self._base: dict[str, float] = {}
        self._last: dict[str, float] = {}
        self._first = True
        #: (wall, waited) when the clock ran out (:meth:`stop`): what feedback reports
        self._frozen: tuple[float, float] | None = None
        self._waited()

    def _waited(self) -> float:
        """Runqueue wait since the start, summed over the watched tasks (each from its first reading)."""
        paths = [f"/proc/{pid}/schedstat" for pid in self._pids() if pid] + [THREAD_SELF]
        for path in paths:
            now = self._read(path)
            if now is not None:
                self._base.setdefault(path, now if self._first else 0.0)
                self._last[path] = now  # a task that has ended keeps what it had waited
        self._first = False
        return sum(max(0.0, self._last[p] - self._base[p]) for p in self._base)

    def stop(self) -> None:
        """Freeze the readings: what :meth:`describe` says is what ended the wait, not a later look."""
        if self._frozen is None:
            wall = self._now() - self.start
            self._frozen = (wall, min(self._waited(), wall))

    def waited(self) -> float:
        """Seconds not charged so far: runnable, but the machine ran something else."""
        if self._frozen is not None:
            return self._frozen[1]
        return min(self._waited(), self.wall())

    def wall(self) -> float:
        if self._frozen is not None:
            return self._frozen[0]
        return self._now() - self.start

    def charged(self) -> float:
        """Seconds charged so far (wall time less :meth:`waited`)."""
        waited = self.waited()  # first: it reads the clock too, and wall time only grows
        return max(0.0, self.wall() - waited)

    def left(self) -> float:
        """Wall seconds to wait before looking again (0 once the limit is used up).

        Charged time grows no faster than wall time, so sleeping for the
        charged time left never overshoots; the next look recounts.
        """
        wall_left = self.wall_deadline - self._now()
        if wall_left <= 0:
            return 0.0
        own_left = self.seconds - self.charged()
        return max(0.0, min(own_left, wall_left))

    def check(self) -> float:
        """:meth:`left`, or (the readings frozen) raise :class:`TimeUp` when nothing is left."""
        left = self.left()
        if left <= 0:
            self.stop()
            raise TimeUp(self)
        return left

    @property
    def by_wall_clock(self) -> bool:
        """True when the wall-clock cap, not the process's own time, ended the wait."""
        return self.charged() < self.seconds - 1e-3

    def describe(self, verb: str = "no answer") -> str:
        """What happened, for feedback: ``verb`` within the limit of its own time, or stopped by the wall clock.

        Never blames the code for the machine's load: when the wall clock
        (the cap, or the submission's total time) ended it before the code had
        used its own time, it says so and that this is not the student's doing.
        """
        charged, waited, wall = self.charged(), self.waited(), self.wall()
        busy = (f"the grading machine was busy ({waited:.1f} s waiting for a CPU), which is not your doing; "
                "ask for a regrade")
        if self.hard and self.by_wall_clock:
            text = f"{verb} before the submission's total time limit was used up"
            return text + (f"; {busy}" if waited >= 0.5 else "")
        if not self.by_wall_clock:
            extra = (f" (its own time: {waited:.1f} s more spent waiting for a busy CPU was not counted)"
                     if waited >= 0.05 else "")
            return f"{verb} within {self.seconds:g} s{extra}"
        return f"{verb} within {wall:.1f} s of wall time, of which only {charged:.1f} s was its own: {busy}"


class LineReader:
    """Newline-terminated messages from a pipe, each at most ``cap`` bytes, read under an :class:`OwnTime`."""

    def __init__(self, fd: int):
        self.fd = fd
        self._buffer = bytearray()
        self._scanned = 0  # bytes of the buffer already known to hold no newline

    def read_line(self, clock: OwnTime, cap: int) -> bytes:
        """The next line (without its newline); :class:`Oversized`, :class:`TimeUp` or :class:`ChannelClosed`."""
        while True:
            end = self._buffer.find(b"\n", self._scanned)
            if end >= 0:
                if end > cap:
                    raise Oversized(end, cap, complete=True)
                line = bytes(self._buffer[:end])
                del self._buffer[:end + 1]
                self._scanned = 0
                return line
            self._scanned = len(self._buffer)
            if self._scanned > cap:  # no newline within the cap: refused before anything is parsed
                raise Oversized(self._scanned, cap, complete=False)
            readable, _, _ = select.select([self.fd], [], [], clock.check())
            if not readable:
                continue
            # never read far past the cap: at most one chunk beyond it is ever held
            chunk = os.read(self.fd, 1 << 16)
            if not chunk:
                raise ChannelClosed()
            self._buffer += chunk
