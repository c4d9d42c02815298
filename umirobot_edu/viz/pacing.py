"""Drawing at the display's rate: at most ``max_fps`` frames a second, whatever the caller's loop rate.

A control loop calls ``viewer.show(q)`` at the firmware's 84 Hz or as fast as
it can; a browser refreshes at 60 Hz at most and a person sees no difference
above ~30 Hz. So :meth:`FramePacer.mark` only notes that the drawing changed
(microseconds), and a frame goes out at most ``max_fps`` times a second,
carrying whatever changed since the last one. The last pose always reaches
the screen: a frame that is not yet due is sent when it is (the trailing
frame). Nothing is queued: a transport that is slow or stalled makes frames
merge, never pile up.

The clock is a seam. With the default (the monotonic clock) a daemon thread
sends the frames, so the caller never waits for a transport. The thread wakes
once per frame, not once per ``mark``: after a frame it sleeps until the next
one may go out, whatever is marked meanwhile, and :meth:`FramePacer.mark`
wakes it only when it is waiting with nothing to draw. (At 84 marks a second
and 30 frames, waking on every mark cost the thread about three wake-ups per
frame, each a GIL hand-over and a cold start on a shared core.) With a clock of
one's own (a simulated one, in tests) there is no thread: :meth:`mark` and
:meth:`poll` send whatever is due by that clock, in the caller, so a test
counts frames per simulated second without timing anything.
"""
from __future__ import annotations

import math
import threading
import time
from typing import Callable

#: above this a "frame rate" is a mistake (no display refreshes that fast)
MAX_FPS_LIMIT = 1000.0
#: a pacer's thread ends after this long with nothing to draw (and starts again on the next change), so an
#: abandoned viewer holds no thread
IDLE_EXIT_S = 2.0


def check_max_fps(max_fps) -> float:
    """``max_fps`` as a float in (0, 1000]; a clear :class:`ValueError` otherwise."""
    try:
        value = float(max_fps)
    except (TypeError, ValueError):
        raise ValueError(f"max_fps must be a number of frames per second, got {max_fps!r}") from None
    if not (0 < value <= MAX_FPS_LIMIT):  # also refuses NaN
        raise ValueError(f"max_fps must be in (0, {MAX_FPS_LIMIT:.0f}] frames per second, got {max_fps!r}")
    return value


class FramePacer:
    """Send frames at most ``max_fps`` times a second, only when something changed.

    Parameters
    ----------
    send : callable
        ``send() -> bool``: build the frame of what changed and deliver it;
        False when nothing had changed after all.
    max_fps : float
        The most frames a second.
    clock : callable, optional
        Seconds as a float. Given: no thread, frames go out in :meth:`mark`
        and :meth:`poll` (a simulated clock for tests). Default: the monotonic
        clock and a thread.
    on_error : callable, optional
        Called with the exception when ``send`` fails in the thread (the
        viewer raises it at its next call).
    """

    def __init__(self, send: Callable[[], bool], max_fps: float = 30.0, clock: Callable[[], float] | None = None,
                 on_error: Callable[[BaseException], None] | None = None):
        self.max_fps = check_max_fps(max_fps)
        self.period_s = 1.0 / self.max_fps
        self._send = send
        self._threaded = clock is None
        self._clock = time.monotonic if clock is None else clock
        self._on_error = on_error
        self._cond = threading.Condition()
        self._pending = False
        self._claimed = 0  # frames taken by poll() and not yet delivered
        self._next_s = -math.inf  # when the next frame may go out
        self._thread: threading.Thread | None = None
        self._idle_waiting = False  # the thread waits for a change (not for a frame to come due): mark() wakes it
        self._stopped = False
        #: frames delivered (each one message on the transport)
        self.frames_sent = 0

    @property
    def pending(self) -> bool:
        """Whether a change is waiting for its frame."""
        return self._pending

    def mark(self) -> None:
        """The drawing changed: a frame will carry it (now if one is due, else when it is)."""
        with self._cond:
            if self._stopped:
                return
            self._pending = True
            if self._threaded:
                if self._thread is None:
                    self._thread = threading.Thread(target=self._run, name="umirobot-viewer-frames", daemon=True)
                    self._thread.start()
                elif self._idle_waiting:  # else it is asleep until the next frame is due, which carries this change
                    self._idle_waiting = False
                    self._cond.notify()
                return
        self.poll()

    def poll(self) -> bool:
        """Send the pending frame if it is due by the clock; whether a frame went out."""
        return self._poll(report=False)

    def _poll(self, report: bool) -> bool:
        with self._cond:
            now = self._clock()
            if not self._pending or now < self._next_s or self._stopped:
                return False
            self._pending = False
            self._claimed += 1
            self._next_s = now + self.period_s
        try:
            return self._deliver()
        except Exception as exc:  # noqa: BLE001 - the thread hands it to the viewer, raised at its next call
            if not report or self._on_error is None:
                raise
            # reported while the frame still counts as claimed: a flush() that finds nothing claimed
            # afterwards also finds the error (else a dead server could pass a flush unnoticed)
            self._on_error(exc)
            return False
        finally:
            with self._cond:
                self._claimed -= 1

    def flush(self) -> bool:
        """Send the pending frame now, due or not (before other drawing, or to read the scene back).

        Also sends when :meth:`poll` took the frame but has not delivered it yet: ``send`` builds the
        frame from the latest state, so the caller (who serialises ``send``) gets it out first and the
        poll then finds nothing changed.
        """
        with self._cond:
            if not self._pending and not self._claimed:
                return False
            self._pending = False
            self._next_s = self._clock() + self.period_s
        return self._deliver()

    def _deliver(self) -> bool:
        sent = self._send()
        if sent:
            with self._cond:
                self.frames_sent += 1
        return sent

    def _run(self) -> None:
        while True:
            with self._cond:
                idle_since = self._clock()
                while not self._stopped:
                    now = self._clock()
                    idle = not self._pending and now - idle_since > IDLE_EXIT_S
                    if idle:
                        self._thread = None  # the next mark() starts a new thread
                        return
                    if now < self._next_s:
                        # not due yet: sleep until it is (marks meanwhile do not wake the thread), or until the
                        # idle check if the period is longer
                        self._cond.wait(min(self._next_s - now, IDLE_EXIT_S))
                    elif self._pending:
                        break
                    else:
                        self._idle_waiting = True  # nothing to draw: the next mark() wakes the thread
                        self._cond.wait(IDLE_EXIT_S)
                        self._idle_waiting = False
                if self._stopped:
                    self._thread = None
                    return
            try:
                self._poll(report=True)
            except Exception:  # noqa: BLE001 - no on_error: the caller's next flush() meets the failure itself
                pass

    def stop(self) -> None:
        """No more frames; the thread ends (the pending change, if any, is dropped)."""
        with self._cond:
            self._stopped = True
            self._pending = False
            self._cond.notify_all()
            thread = self._thread
        if thread is not None and thread is not threading.current_thread():
            thread.join(timeout=5)
