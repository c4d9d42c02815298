"""What the serial driver sends when, and how it notices the board stopped obeying.

Two small pieces of pure logic (no port, no thread), used by
:class:`~umirobot_edu.arms.serial.driver.SerialArm` and testable on their own:

* :class:`CommandPacer`, the pacing rule: at most one command per status line
  received, always the latest target, and never a write less than
  :data:`MIN_WRITE_INTERVAL_S` (0.9 of our firmware's status period, 10.7 ms)
  after the previous one. A host that
  was held up (a busy notebook, a garbage collection) and then reads a backlog
  of status lines must not answer each of them: a burst overflows the original
  firmware's 64-byte receive buffer and its parser falls out of step with the
  command lines (``docs/robot-facts.md#original-firmware-quirks``).
* :class:`FollowMonitor`: the reported angles must follow the commanded target
  as the firmware's slew of one degree per loop explains. Angles that jump are
  a board that restarted; angles that stop following are a parser out of step.
"""
from __future__ import annotations

from dataclasses import dataclass

from umirobot_edu.arms.firmware.board import FIRMWARE_RATE_HZ
from umirobot_edu.arms.firmware.parsers import PARSE_INT_TIMEOUT_S

__all__ = [
    "PACING_FRACTION", "MIN_WRITE_INTERVAL_S", "CommandPacer", "FollowMonitor", "FollowVerdict",
    "RESYNC_PAUSE_S", "DESYNC_LINES", "FOLLOW_SLACK_DEG", "BACKLOG_GAP_S",
]

#: A write is skipped if the previous one went out less than this fraction of a status period ago.
#: Below 1 so that ordinary jitter of the line arrivals skips few lines; a backlog read at once
#: gets one write, not one per line.
PACING_FRACTION = 0.9
#: The shortest gap between two writes: the fraction of the FASTER firmware's period (ours, 84
#: lines/s), so a steady stream of status lines is answered line by line on either firmware. It is
#: not taken from the measured line rate: a board that paused (the original stalls in parseInt)
#: would make that estimate throttle the next seconds, and a backlog would make it race.
MIN_WRITE_INTERVAL_S = PACING_FRACTION / FIRMWARE_RATE_HZ

#: How long the driver stays silent to let the original firmware realign: a parse that started in
#: the middle of a command ends, at the latest, six ``parseInt`` timeouts after the last byte it got
#: (one per number), then reads nothing and starts the next line clean. Plus one second of margin.
RESYNC_PAUSE_S = 6 * PARSE_INT_TIMEOUT_S + 1.0
#: Consecutive status lines whose angles the slew cannot explain before a desync is declared: a
#: command takes one or two lines to arrive, and a target reversing its direction near an angle
#: leaves a few lines moving the old way, so a handful is normal; this many (~0.15 s) is not.
DESYNC_LINES = 12
#: A joint within this many degrees of its command is "there" (the command may have just moved).
FOLLOW_SLACK_DEG = 2
#: A status line arriving sooner than this after the previous one belongs to a backlog (lines
#: queued while the host was held up, read at once): half the shortest gap between writes.
BACKLOG_GAP_S = 0.5 * MIN_WRITE_INTERVAL_S


class CommandPacer:
    """The pacing rule: one write per status line at most, never two within ``min_interval_s``.

    The caller asks once per status line received, so "one per line" is its
    part; this keeps a backlog of lines read at once from becoming a burst.

    Parameters
    ----------
    min_interval_s : float
        The shortest gap between two writes, seconds.

    Examples
    --------
    >>> pacer = CommandPacer()
    >>> pacer.may_write(now=0.0)
    True
    >>> pacer.wrote(0.0)
    >>> pacer.may_write(now=0.002)   # a backlog of lines read at once
    False
    >>> pacer.may_write(now=0.0119)  # the next line of a board at 84 lines/s
    True
    """

    def __init__(self, min_interval_s: float = MIN_WRITE_INTERVAL_S) -> None:
        if not 0 < min_interval_s < 1:
            raise ValueError(f"min_interval_s must be a positive fraction of a second, got {min_interval_s!r}")
        self.min_interval_s = float(min_interval_s)
        self.last_write: float | None = None

    def may_write(self, now: float) -> bool:
        """Whether a status line that arrived at ``now`` may be answered with a command."""
        return self.last_write is None or now - self.last_write >= self.min_interval_s

    def wrote(self, now: float) -> None:
        """Record a write at ``now`` (``time.monotonic()``)."""
        self.last_write = now

    def reset(self) -> None:
        """Forget the last write (a new connection)."""
        self.last_write = None


@dataclass(frozen=True)
class FollowVerdict:
    """What :meth:`FollowMonitor.observe` concluded from one status line.

    ``kind`` is ``"ok"``, ``"restarted"`` (an angle jumped more than the slew
    allows: the board restarted at its boot pose) or ``"desync"`` (the angles
    stopped following the commands); ``detail`` says which joint and how, in words.
    """

    kind: str
    detail: str = ""


class FollowMonitor:
    """Checks each status line's angles against the previous line and the command being sent.

    The firmware moves every servo at most one degree per loop toward the
    last command it applied. So between two status lines an angle changes by
    at most ``1 + lost`` degrees (``lost``: lines lost to noise in between),
    and a joint away from its command steps toward it.

    Parameters
    ----------
    desync_lines : int
        Consecutive lines not explained by the slew before ``"desync"``.
    slack_deg : int
        A joint within this of its command counts as following.
    """

    def __init__(self, desync_lines: int = DESYNC_LINES, slack_deg: int = FOLLOW_SLACK_DEG) -> None:
        self.desync_lines = int(desync_lines)
        self.slack_deg = int(slack_deg)
        self.reset()

    def reset(self) -> None:
        """Start over (a new connection, the end of a resynchronisation)."""
        self._previous: tuple[int, ...] | None = None
        self._unexplained = 0

    def observe(self, reported, commanded, lost_lines: int = 0, judge: bool = True) -> FollowVerdict:
        """Judge one status line.

        Parameters
        ----------
        reported : sequence of 6 int
            The line's servo angles (degrees).
        commanded : sequence of 6 int or None
            The last command written, ``None`` if none.
        lost_lines : int
            Lines lost since the previous valid one (garbage lines in between).
        judge : bool
            ``False`` for a line of a backlog (read at once after a host hiccup):
            it was printed before the last write, so it can only be checked for
            jumps, not against the command; it neither counts nor clears.
        """
        reported = tuple(int(v) for v in reported)
        previous, self._previous = self._previous, reported
        if previous is None:
            return FollowVerdict("ok")
        allowed = 1 + max(0, int(lost_lines))
        for i, (a, b) in enumerate(zip(previous, reported)):
            if abs(b - a) > allowed:
                self._unexplained = 0
                return FollowVerdict(
                    "restarted", f"servo {i} jumped from {a} to {b} degrees in one status line")
        if commanded is None:
            self._unexplained = 0
            return FollowVerdict("ok")
        if not judge:
            return FollowVerdict("ok")
        wrong = [
            i for i, (a, b, c) in enumerate(zip(previous, reported, commanded))
            if abs(c - a) > self.slack_deg and (b - a) != (1 if c > a else -1)
        ]
        self._unexplained = self._unexplained + 1 if wrong else 0
        if self._unexplained < self.desync_lines:
            return FollowVerdict("ok")
        self._unexplained = 0
        i = wrong[0]
        return FollowVerdict(
            "desync",
            f"servo {i} stayed at or moved away to {reported[i]} degrees while commanded {commanded[i]} "
            f"for {self.desync_lines} status lines",
        )
