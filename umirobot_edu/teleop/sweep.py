"""The calibration sweep: collect potentiometer readings while the knobs are turned.

:class:`CalibrationSweep` gathers arm readings (or raw voltages) and computes
a :class:`~umirobot_edu.teleop.calibration.Calibration` from them, robust to
noise and spikes: every channel's samples go through a running median
(:func:`running_median`; a spike of up to ``(window - 1) / 2`` samples
disappears), and the span is taken between low and high *percentiles* of the
filtered samples, not the raw min and max. A channel whose span is smaller
than ``min_span_v`` (a knob not turned, not wired, or a dead potentiometer) is
refused with an error naming the channel.

Example
-------
>>> sweep = CalibrationSweep()
>>> for state in states:              # arm.read() while the knobs are turned
...     sweep.add_state(state)
>>> cal = sweep.result()              # raises CalibrationError for a bad channel
"""
from __future__ import annotations

import threading

import numpy as np

from umirobot_edu.arms.base import ArmState
from umirobot_edu.arms.firmware.board import ADC_REFERENCE_V, N_POTENTIOMETERS

from .calibration import CHANNEL_LIMITS_RAD, CHANNEL_NAMES, Calibration, CalibrationError, ChannelCalibration

__all__ = ["CalibrationSweep", "running_median", "DEFAULT_MIN_SPAN_V", "DEFAULT_WINDOW", "DEFAULT_PERCENTILE",
           "MIN_SAMPLES"]

DEFAULT_MIN_SPAN_V = 0.5
DEFAULT_WINDOW = 5
DEFAULT_PERCENTILE = 1.0
MIN_SAMPLES = 20


def running_median(x, window: int = DEFAULT_WINDOW) -> np.ndarray:
    """Centred running median along axis 0 (edges padded by repeating the end samples).

    A spike lasting at most ``(window - 1) // 2`` samples is removed entirely.
    """
    arr = np.asarray(x, dtype=float)
    if window < 1 or window % 2 == 0:
        raise ValueError(f"window must be a positive odd number of samples, got {window}")
    if window == 1 or arr.shape[0] == 0:
        return arr.copy()
    half = window // 2
    padded = np.concatenate([np.repeat(arr[:1], half, axis=0), arr, np.repeat(arr[-1:], half, axis=0)])
    windows = np.lib.stride_tricks.sliding_window_view(padded, window, axis=0)
    return np.median(windows, axis=-1)


class CalibrationSweep:
    """Collects potentiometer readings while the knobs are turned, then computes a :class:`Calibration`.

    Parameters
    ----------
    min_span_v : float
        Smallest acceptable span per channel, volts (default 0.5 V, a tenth of
        the ADC range; an untouched knob spans a few hundredths).
    window : int
        Running-median window (odd number of samples) against spikes.
    percentile : float
        The span is taken from the ``percentile``-th to the ``(100 -
        percentile)``-th percentile of the filtered samples, so noise at the
        ends does not stretch it. Hold each knob at each end briefly (at
        least ``percentile`` % of the sweep's samples).
    q_ranges : sequence of 6 (q_min, q_max), optional
        Range each channel drives; default each channel's limits (+/- pi/2,
        ``CHANNEL_LIMITS_RAD``).
    inverted : sequence of 6 bool, optional
        Channels to invert.
    """

    def __init__(
        self,
        min_span_v: float = DEFAULT_MIN_SPAN_V,
        window: int = DEFAULT_WINDOW,
        percentile: float = DEFAULT_PERCENTILE,
        q_ranges=None,
        inverted=None,
    ) -> None:
        if not 0 < float(min_span_v) < ADC_REFERENCE_V:
            raise ValueError(f"min_span_v must be between 0 and {ADC_REFERENCE_V} V, got {min_span_v}")
        if not 0 <= float(percentile) < 50:
            raise ValueError(f"percentile must be in [0, 50), got {percentile}")
        running_median(np.zeros((1, 1)), window)  # validates the window
        self.min_span_v = float(min_span_v)
        self.window = int(window)
        self.percentile = float(percentile)
        self.q_ranges = [(-lim, lim) for lim in CHANNEL_LIMITS_RAD] if q_ranges is None else list(q_ranges)
        self.inverted = [False] * N_POTENTIOMETERS if inverted is None else [bool(v) for v in inverted]
        if len(self.q_ranges) != N_POTENTIOMETERS or len(self.inverted) != N_POTENTIOMETERS:
            raise ValueError("q_ranges and inverted need one entry per channel (6)")
        self._samples: list[np.ndarray] = []
        self._last_time: float | None = None
        self._lock = threading.Lock()

    def add(self, volts) -> None:
        """Add one reading of the six potentiometers (volts)."""
        v = np.asarray(volts, dtype=float)
        if v.shape != (N_POTENTIOMETERS,) or not np.all(np.isfinite(v)):
            raise ValueError(f"a sample must be six finite voltages, got {np.asarray(volts).tolist()!r}")
        with self._lock:
            self._samples.append(v.copy())

    def add_state(self, state: ArmState) -> bool:
        """Add an arm reading unless it is the same status line as the last one (same time).

        Returns ``True`` if the sample was new.
        """
        with self._lock:
            if self._last_time is not None and state.time == self._last_time:
                return False
            self._last_time = state.time
        self.add(state.potentiometers)
        return True

    @property
    def samples(self) -> np.ndarray:
        """All readings so far, (N, 6) volts."""
        with self._lock:
            return np.array(self._samples, dtype=float).reshape(-1, N_POTENTIOMETERS)

    def __len__(self) -> int:
        with self._lock:
            return len(self._samples)

    def clear(self) -> None:
        with self._lock:
            self._samples.clear()
            self._last_time = None

    def spans(self) -> tuple[np.ndarray, np.ndarray]:
        """Robust ``(v_low, v_high)`` per channel so far (the same statistic as :meth:`result`)."""
        data = self.samples
        if data.shape[0] == 0:
            return np.full(N_POTENTIOMETERS, np.nan), np.full(N_POTENTIOMETERS, np.nan)
        filtered = running_median(data, min(self.window, _largest_odd(data.shape[0])))
        low = np.percentile(filtered, self.percentile, axis=0)
        high = np.percentile(filtered, 100.0 - self.percentile, axis=0)
        return low, high

    def result(self, note: str = "") -> Calibration:
        """The calibration of every channel.

        Raises
        ------
        CalibrationError
            If there are fewer than 20 samples, or a channel's robust span is
            below ``min_span_v``; the message lists every such channel, its
            span and the minimum needed.
        """
        n = len(self)
        if n < MIN_SAMPLES:
            raise CalibrationError(
                f"the sweep recorded only {n} readings; at least {MIN_SAMPLES} are needed. "
                "Sweep for longer (a few seconds), turning every knob from end to end."
            )
        low, high = self.spans()
        problems = [
            f"channel {i} ({CHANNEL_NAMES[i]}) spans only {high[i] - low[i]:.3f} V "
            f"({low[i]:.3f}..{high[i]:.3f} V); at least {self.min_span_v:.3f} V is needed"
            for i in range(N_POTENTIOMETERS)
            if not high[i] - low[i] >= self.min_span_v
        ]
        if problems:
            raise CalibrationError(
                "calibration refused: " + "; ".join(problems)
                + ". Turn each of these knobs from one end to the other during the sweep, "
                "and check its wiring (5 V, ground, wiper to A0..A5)."
            )
        chans = tuple(
            ChannelCalibration(float(low[i]), float(high[i]), *self.q_ranges[i], inverted=self.inverted[i])
            for i in range(N_POTENTIOMETERS)
        )
        return Calibration(chans, note=note)


def _largest_odd(n: int) -> int:
    return n if n % 2 else max(1, n - 1)

