"""The serial driver's supervision of its link: pacing, desynchronisation repair, restarts.

:class:`LinkSupervisor` is pure logic (no port, no thread, no clock of its
own): the driver's reader thread hands it every valid status line and writes
what it returns. Per line (``docs/robot-facts.md#original-firmware-quirks``):

1. a board that restarted (an angle jumped further than the slew allows) ends
   the command: the servos are back at the boot pose, and an old target must
   not be resumed silently; the student sets a new one from ``arm.read()``;
2. angles that stop following the command (:class:`~umirobot_edu.arms.serial.pacing.FollowMonitor`)
   mean the original firmware's parser is out of step with the lines: the
   driver sends nothing for :data:`~umirobot_edu.arms.serial.pacing.RESYNC_PAUSE_S`
   after its last write (longer than six ``parseInt`` timeouts, so any parse in
   progress ends and the next line starts clean), then resumes at the first
   status line after the pause -- the firmware prints none while it is stalled,
   so a line arriving is the sign it realigned;
3. otherwise the latest command goes out if the pacing rule allows
   (:class:`~umirobot_edu.arms.serial.pacing.CommandPacer`).
"""
from __future__ import annotations

import collections
from dataclasses import dataclass

from umirobot_edu.arms.protocol import VERSION_CURRENT, VERSION_OLD, Status
from umirobot_edu.arms.serial.pacing import BACKLOG_GAP_S, RESYNC_PAUSE_S, CommandPacer, FollowMonitor

__all__ = [
    "ArmWarning", "LinkSupervisor", "LinkEvent", "SerialStats", "Notices", "LINK_OK", "LINK_RESYNCING", "LINK_RESTARTED",
]

LINK_OK = "ok"
LINK_RESYNCING = "resynchronising"
LINK_RESTARTED = "board restarted"
#: The status-line rate is measured over the lines of this last stretch of time.
RATE_WINDOW_S = 2.0


class ArmWarning(UserWarning):
    """Something about the arm a student should know, that is not an error (yet)."""


@dataclass(frozen=True)
class LinkEvent:
    """Something the driver tells the student once: ``kind`` (``"desync"``, ``"resynced"``, ``"restarted"``) and words."""

    kind: str
    message: str


@dataclass(frozen=True)
class SerialStats:
    """What the control panel's status line shows about a serial arm.

    Attributes
    ----------
    port : str
        The device or URL.
    connected : bool
        The reader thread is running and no error has been recorded.
    version : str or None
        Status-line format seen, ``"22.4"`` or ``"21.4"``.
    line_rate_hz : float
        Valid status lines per second over the last ~2 s,
        ``(n - 1) / (t_n - t_1)`` over the arrival times ``t_1..t_n`` of
        those lines (0 with fewer than two).
    lines : int
        Valid status lines since the port was (re)opened.
    garbage_lines : int
        Lines that were not valid status lines (boot noise, corruption).
    commands_sent : int
        Commands written since the port was (re)opened.
    last_line_age_s : float or None
        Seconds since the last valid status line.
    last_error : str or None
        The recorded failure, if any.
    link_state : str
        ``"ok"``, ``"resynchronising"`` (commands paused while the original
        firmware realigns) or ``"board restarted"`` (nothing is sent until a new target).
    skipped_writes : int
        Status lines not answered because the previous write was less than
        ~one status period before (a backlog read at once).
    resyncs : int
        Desynchronisations detected (and repaired) since the port was (re)opened.
    last_resync_s : float or None
        How long the last repair took, from detection to the first command after it.
    """

    port: str
    connected: bool
    version: str | None
    line_rate_hz: float
    lines: int
    garbage_lines: int
    commands_sent: int
    last_line_age_s: float | None
    last_error: str | None
    link_state: str = LINK_OK
    skipped_writes: int = 0
    resyncs: int = 0
    last_resync_s: float | None = None


class Notices:
    """Messages for the student, each kind told once per arm; taken (and warned) in the student's thread."""

    def __init__(self) -> None:
        self._told: set[str] = set()
        self._pending: list[str] = []

    def tell(self, kind: str, message: str) -> None:
        if kind not in self._told:
            self._told.add(kind)
            self._pending.append(message)

    def take(self) -> list[str]:
        pending, self._pending = self._pending, []
        return pending


class LinkSupervisor:
    """Decides, per status line, what the driver writes; keeps the link's state and counters.

    Not thread-safe: the driver calls it with its lock held.

    Parameters
    ----------
    resync_pause_s : float
        Silence after the last write before commands resume after a desync.
    """

    def __init__(self, resync_pause_s: float = RESYNC_PAUSE_S) -> None:
        if not resync_pause_s > 0:
            raise ValueError(f"resync_pause_s must be a positive number of seconds, got {resync_pause_s!r}")
        self.resync_pause_s = float(resync_pause_s)
        self.pacer = CommandPacer()
        self.monitor = FollowMonitor()
        self.state = LINK_OK
        self.skipped_writes = 0
        self.resyncs = 0
        self.last_resync_s: float | None = None
        self._detected_at = 0.0
        self._quiet_from = 0.0
        self.lines = 0
        self.garbage_lines = 0
        self.commands_sent = 0
        self._garbage_since_line = 0
        self._seen_current = False  # a 22.4.x line arrived on this connection
        self._written: tuple[int, ...] | None = None  # the last command written, degrees
        self._deciding: tuple[int, ...] | None = None  # the one on_line just returned
        self._last_arrival: float | None = None
        self._line_times: collections.deque[float] = collections.deque()

    def counters(self, now: float) -> dict:
        """The link's part of :class:`SerialStats`."""
        return dict(
            line_rate_hz=float(self.line_rate_hz(now)), lines=self.lines, garbage_lines=self.garbage_lines,
            commands_sent=self.commands_sent, link_state=self.state, skipped_writes=self.skipped_writes,
            resyncs=self.resyncs, last_resync_s=self.last_resync_s,
        )

    def garbage(self) -> None:
        """A line that was not a valid status line."""
        self.garbage_lines += 1
        self._garbage_since_line += 1

    def wrote(self, at: float) -> None:
        """The command :meth:`on_line` returned goes out now (``at``, taken right before the write).

        The pacing counts from here, so two writes are spaced by the pacer's
        gap even when the writing thread was delayed between decision and write.
        """
        self.pacer.wrote(at)
        self._written = self._deciding
        self.commands_sent += 1

    def line_rate_hz(self, now: float) -> float:
        """Valid status lines per second over the last ~2 s, ``(n - 1) / (t_n - t_1)``; 0 with fewer than two."""
        times = [t for t in self._line_times if now - t <= RATE_WINDOW_S]
        return (len(times) - 1) / (times[-1] - times[0]) if len(times) >= 2 and times[-1] > times[0] else 0.0

    def accept(self, status: Status, now: float) -> bool:
        """Count a decoded status line; ``False`` (and counted as garbage) if it cannot be the board's."""
        if status.version == VERSION_OLD and self._seen_current:
            # a 22.4 board never sends 21.4 lines, but the tail of a 22.4 line cut by noise parses as one
            self.garbage()
            return False
        self._seen_current = self._seen_current or status.version == VERSION_CURRENT
        self.lines += 1
        self._line_times.append(now)
        while self._line_times and now - self._line_times[0] > RATE_WINDOW_S:
            self._line_times.popleft()
        return True

    def silence_allowed_s(self, timeout_s: float) -> float:
        """How long no status line may come before the link counts as lost (longer while resynchronising)."""
        return timeout_s + (self.resync_pause_s if self.state == LINK_RESYNCING else 0.0)

    def target_set(self) -> None:
        """The student gave a target: after a restart, commands flow again."""
        if self.state == LINK_RESTARTED:
            self.state = LINK_OK
            self.monitor.reset()

    def on_line(
        self, degrees, now: float, command: bytes | None, commanded,
    ) -> tuple[bytes | None, LinkEvent | None]:
        """One accepted status line: the bytes to write now (or ``None``) and an event to report (or ``None``).

        The caller writes the bytes and calls :meth:`wrote` right before.

        Parameters
        ----------
        degrees : sequence of 6 int
            The line's servo angles.
        now : float
            Its arrival, ``time.monotonic()``.
        command, commanded : bytes or None, sequence of 6 int or None
            The latest target, encoded and as degrees (``None``: no target).
        """
        event = None
        lost_lines, self._garbage_since_line = self._garbage_since_line, 0
        # a line of a backlog was printed before the last write: judge only lines that came in their own time
        judge = self._last_arrival is None or now - self._last_arrival >= BACKLOG_GAP_S
        self._last_arrival = now
        if self.state == LINK_RESYNCING:
            if now - self._quiet_from < self.resync_pause_s:
                return None, None
            self.state = LINK_OK
            self.last_resync_s = now - self._detected_at
            self.monitor.reset()
            event = LinkEvent("resynced", f"the arm follows its commands again (repaired in {self.last_resync_s:.1f} s)")
        written = None if self.state == LINK_RESTARTED else self._written
        verdict = self.monitor.observe(degrees, written, lost_lines, judge)
        if verdict.kind == "restarted":
            self.state, self._written = LINK_RESTARTED, None
            return None, LinkEvent(
                "restarted",
                f"The arm's board restarted ({verdict.detail}): a power dip, a reset button or a loose cable. "
                "Its servos went back to their start pose, and the driver will not resume your old target by "
                "surprise: read where the arm is with arm.read() and give a new target with arm.set_targets().",
            )
        if verdict.kind == "desync":
            self.state = LINK_RESYNCING
            self.resyncs += 1
            self._detected_at = now
            self._quiet_from = now if self.pacer.last_write is None else self.pacer.last_write
            return None, LinkEvent(
                "desync",
                f"The arm stopped following its commands ({verdict.detail}). The board's firmware (most "
                "likely the original UMIRobot firmware) lost track of where one command ends and the next "
                f"begins. Commands are paused for {self.resync_pause_s:.0f} s so it can get back in step; "
                "meanwhile the arm finishes its last move (which may be a wrong one), then it moves on to your "
                "latest target by itself.",
            )
        if command is None or self.state == LINK_RESTARTED:
            return None, event
        # this line arrived after the last write began, so a write now starts >= the pacer's gap after it
        if not self.pacer.may_write(now):
            self.skipped_writes += 1
            return None, event
        self._deciding = None if commanded is None else tuple(int(d) for d in commanded)
        return command, event
