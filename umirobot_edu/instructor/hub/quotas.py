"""Per-user quotas of the ``umirobot-quiz`` service: what one student may ask of it, so no student slows another.

Every limit is per hub user, and a request over one is answered **429** with a
message saying which limit, its value and when to try again (``Retry-After``).
The defaults (:class:`Quotas`) are far above what a student answering a quiz
or submitting a notebook does, and far below what a script can send:

``attempts_per_minute``     quiz attempts in any 60 s (default 30)
``uploads_per_hour``        notebook uploads in any hour (default 12)
``upload_bytes_per_hour``   bytes uploaded in any hour (default 30 MB)
``stored_bytes``            bytes of uploads kept per student, all assignments (default 200 MB)
``in_flight``               requests of one user being handled at once (default 4; keep it below the
                            service's ``--workers``, else one user can hold every thread)

They are set with ``--quotas attempts_per_minute=60,uploads_per_hour=20`` on the
service, ``UMIROBOT_HUB_QUOTAS`` for the hub configurations (names not given
keep their default; ``0`` turns a limit off). The windows are kept in memory:
a restarted service starts them afresh (the stored bytes are read from disk).
"""
from __future__ import annotations

import math
import threading
import time
from collections import defaultdict, deque
from dataclasses import dataclass, fields, replace
from typing import Callable


@dataclass(frozen=True)
class Quotas:
    """The per-user limits (see the module docstring); 0 means no limit."""

    attempts_per_minute: int = 30
    uploads_per_hour: int = 12
    upload_bytes_per_hour: int = 30_000_000
    stored_bytes: int = 200_000_000
    in_flight: int = 4

    @classmethod
    def parse(cls, text: str) -> "Quotas":
        """Quotas from ``"name=value,..."`` (``""``: the defaults).

        Raises
        ------
        ValueError
            Naming the item that is wrong and what is expected: an unknown name (with the known
            ones), a value that is not a whole number >= 0, or a name given twice.
        """
        known = [f.name for f in fields(cls)]
        values: dict[str, int] = {}
        for item in filter(None, (part.strip() for part in (text or "").split(","))):
            name, sep, value = item.partition("=")
            name = name.strip()
            if name not in known:
                raise ValueError(f"unknown quota {name!r} in {text!r}; known: {', '.join(known)}")
            if name in values:
                raise ValueError(f"quota {name!r} is given twice in {text!r}; give each once")
            try:
                number = int(value.strip()) if sep else -1
            except ValueError:
                number = -1
            if number < 0:
                raise ValueError(f"quota {item!r}: expected {name}=N, a whole number >= 0 (0: no limit)")
            values[name] = number
        return replace(cls(), **values)

    def describe(self) -> str:
        """``name=value,...``: what :meth:`parse` reads back."""
        return ",".join(f"{f.name}={getattr(self, f.name)}" for f in fields(self))


class QuotaExceeded(Exception):
    """A request over a quota: ``str()`` says which and its value, ``retry_after_s`` when to try again."""

    def __init__(self, message: str, retry_after_s: float):
        super().__init__(message)
        self.retry_after_s = max(1, math.ceil(retry_after_s))


class SlidingWindow:
    """At most ``limit`` units per user in any ``window_s`` seconds (thread-safe; 0: no limit).

    :meth:`take` counts a request when it is admitted, so a burst sent at once
    cannot pass the limit before the first of it is answered. ``name`` is the
    quota's name in :class:`Quotas`, said in the refusal so an instructor knows
    what to raise.
    """

    def __init__(self, limit: int, window_s: float, what: str, name: str = "",
                 clock: Callable[[], float] = time.monotonic):
        self.limit, self.window_s, self.what, self.name, self.clock = limit, window_s, what, name, clock
        self._events: dict[str, deque] = defaultdict(deque)
        self._lock = threading.Lock()

    def _quota(self) -> str:
        return f" (quota {self.name})" if self.name else ""

    def take(self, user: str, amount: int = 1) -> list | None:
        """Count ``amount`` for ``user``, or raise :class:`QuotaExceeded` (nothing counted then).

        Returns the event counted (for :meth:`give_back`), None when there is no limit.
        """
        if not self.limit:
            return None
        if amount > self.limit:
            # waiting never helps a request larger than the whole window's allowance
            raise QuotaExceeded(f"{self.what}: this request alone is {amount}, over the limit of {self.limit} "
                                f"in any {self.window_s:g} s per student{self._quota()}", self.window_s)
        now = self.clock()
        with self._lock:
            events = self._events[user]
            while events and events[0][0] <= now - self.window_s:
                events.popleft()
            used = sum(n for _, n in events)
            if used + amount > self.limit:
                # when enough of the window has passed for this request to fit
                freed, wait = used + amount - self.limit, self.window_s
                for when, n in events:
                    freed -= n
                    if freed <= 0:
                        wait = when + self.window_s - now
                        break
                raise QuotaExceeded(f"{self.what}: {used} in the last {self.window_s:g} s, at most {self.limit} "
                                    f"per student{self._quota()}; try again in {math.ceil(max(wait, 1))} s", wait)
            event = [now, amount]
            events.append(event)
            return event

    def give_back(self, user: str, event: list | None) -> None:
        """Forget ``event``, a :meth:`take` of ``user`` that a later check refused."""
        if event is None:
            return
        with self._lock:
            events = self._events[user]
            for i, e in enumerate(events):
                if e is event:  # this very request's, not whichever came last
                    del events[i]
                    break

class InFlight:
    """At most ``limit`` requests of one user handled at once (0: no limit); :meth:`enter` / :meth:`leave`."""

    def __init__(self, limit: int):
        self.limit = limit
        self._count: dict[str, int] = defaultdict(int)
        self._lock = threading.Lock()

    def enter(self, user: str) -> None:
        """Count one more request of ``user`` being handled, or raise :class:`QuotaExceeded`."""
        with self._lock:
            if self.limit and self._count[user] >= self.limit:
                raise QuotaExceeded(f"{self._count[user]} of your requests are being handled already, at most "
                                    f"{self.limit} at once per student (quota in_flight); wait for their "
                                    "answers", 1)
            self._count[user] += 1

    def leave(self, user: str) -> None:
        """One request of ``user`` is answered (or its connection gone)."""
        with self._lock:
            self._count[user] = max(0, self._count[user] - 1)

    def current(self, user: str) -> int:
        """How many requests of ``user`` are being handled now."""
        with self._lock:
            return self._count[user]
