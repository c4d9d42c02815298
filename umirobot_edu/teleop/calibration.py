"""Potentiometer calibration for a master device: sweep, map, save, load.

A master device is six potentiometers read by the UNO (volts, 0..5 V). Each
knob turns through only part of its travel, so its voltages span some
``[v_min, v_max]``. Calibration finds that span with a *sweep* (turn every
knob from one end to the other while the arm's readings are recorded) and
maps it onto a joint range ``[q_min, q_max]``:

.. math::

    f = \\operatorname{clip}\\left(\\frac{v - v_{min}}{v_{max} - v_{min}}, 0, 1\\right),
    \\qquad f \\leftarrow 1 - f \\text{ if the channel is inverted},
    \\qquad q = q_{min} + f\\,(q_{max} - q_{min})

so a knob at either end of its sweep commands exactly the end of its joint
range, and a reading outside the sweep (a knob turned further, noise) is
clamped instead of commanding a joint beyond its limit. (The original GUI
computed ``v / (max - min)`` without subtracting the minimum and did not
clamp; this is the corrected map.)

The sweep is robust to noise and spikes: every channel's samples go through
a running median (a spike of up to ``(window - 1) / 2`` samples disappears),
and the span is taken between low and high *percentiles* of the filtered
samples, not the raw min and max. A channel whose span is smaller than
``min_span_v`` (a knob not turned, not wired, or a dead potentiometer) is
refused with an error naming the channel.

Channels 0..4 drive joints q0..q4, channel 5 the gripper (the joint-space
master); the task-space master uses only the fraction ``f`` of each channel.

Files: :meth:`Calibration.save` writes JSON atomically and never replaces an
existing calibration unless told ``overwrite=True`` (the old one is then kept
as a ``.bak`` copy); :func:`load_calibration` checks everything and says what
is wrong.

Example
-------
>>> from umirobot_edu.teleop.calibration import CalibrationSweep
>>> sweep = CalibrationSweep()
>>> for state in states:              # arm.read() while the knobs are turned
...     sweep.add_state(state)
>>> cal = sweep.result()              # raises CalibrationError for a bad channel
>>> cal.save("my-master.json")
>>> q, gripper = cal.joint_targets(arm.read().potentiometers)
"""
from __future__ import annotations

import json
import math
import os
import threading
import time
from dataclasses import dataclass, field, replace
from pathlib import Path

import numpy as np

from umirobot_edu.arms.base import ADC_REFERENCE_V, N_JOINTS, N_POTENTIOMETERS, ArmState
from umirobot_edu.course.safe_files import write_bytes_safely

__all__ = [
    "CalibrationError", "ChannelCalibration", "Calibration", "CalibrationSweep",
    "load_calibration", "running_median", "DEFAULT_FILENAME", "CHANNEL_NAMES",
]  # CalibrationWidget (ipywidgets) is importable from here too, loaded on first use

FORMAT = "umirobot-edu potentiometer calibration"
FORMAT_VERSION = 1
#: The file name used when a notebook does not give one (in the current folder,
#: which for course notebooks is the student's workspace).
DEFAULT_FILENAME = "umirobot-calibration.json"
CHANNEL_NAMES = ("q0", "q1", "q2", "q3", "q4", "gripper")
#: Joints and gripper are limited to +/- pi/2 (facts page).
LIMIT_RAD = math.pi / 2
DEFAULT_MIN_SPAN_V = 0.5
DEFAULT_WINDOW = 5
DEFAULT_PERCENTILE = 1.0
MIN_SAMPLES = 20
_TOL = 1e-9


class CalibrationError(ValueError):
    """A sweep or a calibration file that cannot be used; the message says why."""


@dataclass(frozen=True)
class ChannelCalibration:
    """One potentiometer's sweep and the range it drives.

    Attributes
    ----------
    v_min, v_max : float
        The knob's calibrated voltage span (volts), ``v_min < v_max``.
    q_min, q_max : float
        The joint (or gripper) range it drives, radians, within +/- pi/2.
    inverted : bool
        ``True`` if turning the knob up should move the joint down.
    """

    v_min: float
    v_max: float
    q_min: float = -LIMIT_RAD
    q_max: float = LIMIT_RAD
    inverted: bool = False

    def __post_init__(self) -> None:
        for name in ("v_min", "v_max", "q_min", "q_max"):
            value = getattr(self, name)
            if isinstance(value, bool) or not isinstance(value, (int, float, np.floating, np.integer)):
                raise CalibrationError(f"{name} must be a number, got {value!r}")
            if not math.isfinite(float(value)):
                raise CalibrationError(f"{name} must be finite, got {value!r}")
            object.__setattr__(self, name, float(value))
        if not isinstance(self.inverted, (bool, np.bool_)):
            raise CalibrationError(f"inverted must be true or false, got {self.inverted!r}")
        object.__setattr__(self, "inverted", bool(self.inverted))
        if not self.v_min < self.v_max:
            raise CalibrationError(f"need v_min < v_max, got v_min={self.v_min} V, v_max={self.v_max} V")
        if self.v_min < -_TOL or self.v_max > ADC_REFERENCE_V + _TOL:
            raise CalibrationError(
                f"voltages must lie within the ADC range 0..{ADC_REFERENCE_V} V, "
                f"got v_min={self.v_min} V, v_max={self.v_max} V"
            )
        if not self.q_min < self.q_max:
            raise CalibrationError(f"need q_min < q_max, got q_min={self.q_min}, q_max={self.q_max} rad")
        if self.q_min < -LIMIT_RAD - _TOL or self.q_max > LIMIT_RAD + _TOL:
            raise CalibrationError(
                f"the range [{self.q_min:.4f}, {self.q_max:.4f}] rad goes beyond the joint limits "
                f"+/-pi/2 = +/-{LIMIT_RAD:.4f} rad"
            )

    @property
    def span_v(self) -> float:
        return self.v_max - self.v_min

    def fraction(self, volts):
        """``f = clip((v - v_min) / (v_max - v_min), 0, 1)``, then ``1 - f`` if inverted."""
        f = np.clip((np.asarray(volts, dtype=float) - self.v_min) / self.span_v, 0.0, 1.0)
        return 1.0 - f if self.inverted else f

    def angle(self, volts):
        """``q = q_min + f (q_max - q_min)`` (radians, always inside ``[q_min, q_max]``)."""
        q = self.q_min + self.fraction(volts) * (self.q_max - self.q_min)
        return np.clip(q, self.q_min, self.q_max)


@dataclass(frozen=True)
class Calibration:
    """The six channels of a master device (0..4: joints q0..q4, 5: gripper)."""

    channels: tuple[ChannelCalibration, ...]
    created: str = field(default_factory=lambda: time.strftime("%Y-%m-%dT%H:%M:%S%z"))
    note: str = ""

    def __post_init__(self) -> None:
        chans = tuple(self.channels)
        if len(chans) != N_POTENTIOMETERS or not all(isinstance(c, ChannelCalibration) for c in chans):
            raise CalibrationError(
                f"a calibration needs {N_POTENTIOMETERS} ChannelCalibration entries "
                f"(q0..q4, gripper), got {len(chans)}"
            )
        object.__setattr__(self, "channels", chans)

    # -- mapping -------------------------------------------------------------
    def _volts(self, volts) -> np.ndarray:
        v = np.asarray(volts, dtype=float)
        if v.shape != (N_POTENTIOMETERS,):
            raise ValueError(
                f"potentiometer readings must have shape ({N_POTENTIOMETERS},) (volts), got shape {v.shape}"
            )
        if not np.all(np.isfinite(v)):
            raise ValueError(f"potentiometer readings must be finite, got {v.tolist()}")
        return v

    def fractions(self, volts) -> np.ndarray:
        """Each channel's position within its sweep, (6,) in [0, 1] (inversion applied)."""
        v = self._volts(volts)
        return np.array([c.fraction(x) for c, x in zip(self.channels, v)], dtype=float)

    def angles(self, volts) -> np.ndarray:
        """All six mapped angles (radians): ``[q0..q4, gripper]``, each clamped to its range."""
        v = self._volts(volts)
        return np.array([c.angle(x) for c, x in zip(self.channels, v)], dtype=float)

    def joint_targets(self, volts) -> tuple[np.ndarray, float]:
        """``(q (5,), gripper)`` in radians from six potentiometer voltages."""
        a = self.angles(volts)
        return a[:N_JOINTS], float(a[N_JOINTS])

    def with_inverted(self, channel: int, inverted: bool = True) -> "Calibration":
        """A copy with one channel's inversion set."""
        chans = list(self.channels)
        chans[_channel_index(channel)] = replace(chans[_channel_index(channel)], inverted=bool(inverted))
        return replace(self, channels=tuple(chans))

    def with_range(self, channel: int, q_min: float, q_max: float) -> "Calibration":
        """A copy in which one channel drives ``[q_min, q_max]`` rad instead."""
        chans = list(self.channels)
        i = _channel_index(channel)
        chans[i] = replace(chans[i], q_min=q_min, q_max=q_max)
        return replace(self, channels=tuple(chans))

    # -- files ---------------------------------------------------------------
    def to_dict(self) -> dict:
        return {
            "format": FORMAT,
            "version": FORMAT_VERSION,
            "created": self.created,
            "note": self.note,
            "channels": [
                {
                    "channel": i, "name": CHANNEL_NAMES[i],
                    "v_min": c.v_min, "v_max": c.v_max, "q_min": c.q_min, "q_max": c.q_max,
                    "inverted": c.inverted,
                }
                for i, c in enumerate(self.channels)
            ],
        }

    @classmethod
    def from_dict(cls, data, source: str = "calibration") -> "Calibration":
        """Build and check a calibration from :meth:`to_dict`'s form; errors start with ``source``."""
        if not isinstance(data, dict):
            raise CalibrationError(f"{source}: expected a JSON object, got {type(data).__name__}")
        if data.get("format") != FORMAT:
            raise CalibrationError(
                f"{source}: not a potentiometer calibration (format is {data.get('format')!r}, "
                f"expected {FORMAT!r})"
            )
        if data.get("version") != FORMAT_VERSION:
            raise CalibrationError(
                f"{source}: calibration format version {data.get('version')!r} is not supported "
                f"(this library reads version {FORMAT_VERSION}); run the calibration again"
            )
        chans = data.get("channels")
        if not isinstance(chans, list) or len(chans) != N_POTENTIOMETERS:
            n = len(chans) if isinstance(chans, list) else "no"
            raise CalibrationError(f"{source}: needs a list of {N_POTENTIOMETERS} channels, found {n}")
        out = []
        for i, entry in enumerate(chans):
            where = f"{source}: channel {i} ({CHANNEL_NAMES[i]})"
            if not isinstance(entry, dict):
                raise CalibrationError(f"{where}: expected an object, got {entry!r}")
            if entry.get("channel", i) != i:
                raise CalibrationError(f"{where}: entry says channel {entry.get('channel')!r}; channels must be in order 0..5")
            missing = [k for k in ("v_min", "v_max", "q_min", "q_max", "inverted") if k not in entry]
            if missing:
                raise CalibrationError(f"{where}: missing {', '.join(missing)}")
            try:
                out.append(ChannelCalibration(
                    entry["v_min"], entry["v_max"], entry["q_min"], entry["q_max"], entry["inverted"]
                ))
            except CalibrationError as exc:
                raise CalibrationError(f"{where}: {exc}") from None
        created = data.get("created", "")
        note = data.get("note", "")
        return cls(tuple(out), created=str(created), note=str(note))

    def save(self, path: str | os.PathLike = DEFAULT_FILENAME, overwrite: bool = False) -> Path | None:
        """Write the calibration as JSON, atomically.

        Raises :class:`FileExistsError` if ``path`` exists and ``overwrite`` is
        false; with ``overwrite=True`` the old file is kept as a ``.bak`` copy,
        whose path is returned (``None`` when nothing was replaced).
        """
        text = json.dumps(self.to_dict(), indent=2) + "\n"
        return write_bytes_safely(path, text.encode("utf-8"), overwrite=overwrite, what="calibration")

    def summary(self) -> str:
        """One line per channel: span and range, for printing in a notebook."""
        lines = []
        for name, c in zip(CHANNEL_NAMES, self.channels):
            lines.append(
                f"{name:>7}: {c.v_min:5.3f} .. {c.v_max:5.3f} V (span {c.span_v:5.3f} V) -> "
                f"{c.q_min:+.3f} .. {c.q_max:+.3f} rad{'  inverted' if c.inverted else ''}"
            )
        return "\n".join(lines)


def load_calibration(path: str | os.PathLike = DEFAULT_FILENAME) -> Calibration:
    """Read and check a calibration written by :meth:`Calibration.save`.

    Raises
    ------
    FileNotFoundError
        If there is no such file (the message says how to make one).
    CalibrationError
        If the file is not valid JSON or any value is wrong; the message names
        the file, the channel and the problem.
    """
    p = Path(path)
    if not p.is_file():
        raise FileNotFoundError(
            f"no calibration file at {p}; run a calibration sweep (CalibrationWidget or "
            "CalibrationSweep) and save it there first"
        )
    try:
        text = p.read_text(encoding="utf-8")
    except UnicodeDecodeError as exc:
        raise CalibrationError(f"{p}: not a text file ({exc})") from None
    try:
        data = json.loads(text)
    except json.JSONDecodeError as exc:
        raise CalibrationError(f"{p}: not valid JSON at line {exc.lineno} column {exc.colno}: {exc.msg}") from None
    return Calibration.from_dict(data, source=str(p))


def _channel_index(channel) -> int:
    if isinstance(channel, str) and channel in CHANNEL_NAMES:
        return CHANNEL_NAMES.index(channel)
    if isinstance(channel, bool) or not isinstance(channel, (int, np.integer)) or not 0 <= channel < N_POTENTIOMETERS:
        raise ValueError(f"channel must be 0..5 or one of {CHANNEL_NAMES}, got {channel!r}")
    return int(channel)


# -- the sweep ------------------------------------------------------------------------------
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
        Range each channel drives; default +/- pi/2 for all.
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
        self.q_ranges = [(-LIMIT_RAD, LIMIT_RAD)] * N_POTENTIOMETERS if q_ranges is None else list(q_ranges)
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


def __getattr__(name):
    # the widget needs ipywidgets; import it only when asked for
    if name == "CalibrationWidget":
        from umirobot_edu.ui.calibration_widget import CalibrationWidget

        return CalibrationWidget
    raise AttributeError(f"module {__name__!r} has no attribute {name!r}")
