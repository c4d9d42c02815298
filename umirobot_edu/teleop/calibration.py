"""Potentiometer calibration for a master device: the map, and its file.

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

The sweep itself (robust to noise and spikes) is
:class:`umirobot_edu.teleop.sweep.CalibrationSweep`; the widget that runs it
from a notebook is :class:`umirobot_edu.ui.CalibrationWidget`.

Channels 0..4 drive joints q0..q4, channel 5 the gripper (the joint-space
master); the task-space master uses only the fraction ``f`` of each channel.

Files: :meth:`Calibration.save` writes JSON atomically and never replaces an
existing calibration unless told ``overwrite=True`` (the old one is then kept
as a ``.bak`` copy); :func:`load_calibration` checks everything and says what
is wrong.

Example
-------
>>> from umirobot_edu.teleop.sweep import CalibrationSweep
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
import time
from dataclasses import dataclass, field, replace
from pathlib import Path

import numpy as np

from umirobot_edu.arms.firmware.board import ADC_REFERENCE_V, N_JOINTS, N_POTENTIOMETERS
from umirobot_edu.course.safe_files import write_bytes_safely
from umirobot_edu.maths.description import GRIPPER_LIMIT_RAD, JOINT_LIMIT_RAD

__all__ = [
    "CalibrationError", "ChannelCalibration", "Calibration", "load_calibration", "DEFAULT_FILENAME",
    "CHANNEL_NAMES", "CHANNEL_LIMITS_RAD",
]

FORMAT = "umirobot-edu potentiometer calibration"
FORMAT_VERSION = 1
#: The file name used when a notebook does not give one (in the current folder,
#: which for course notebooks is the student's workspace).
DEFAULT_FILENAME = "umirobot-calibration.json"
CHANNEL_NAMES = ("q0", "q1", "q2", "q3", "q4", "gripper")
#: The largest angle each channel may drive, radians: the joints' and the gripper's
#: servo limits (+/- pi/2, docs/robot-facts.md).
CHANNEL_LIMITS_RAD = (JOINT_LIMIT_RAD,) * N_JOINTS + (GRIPPER_LIMIT_RAD,)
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
        The joint (or gripper) range it drives, radians, within +/- pi/2
        (``JOINT_LIMIT_RAD``; :class:`Calibration` checks the gripper channel
        against ``GRIPPER_LIMIT_RAD``).
    inverted : bool
        ``True`` if turning the knob up should move the joint down.
    """

    v_min: float
    v_max: float
    q_min: float = -JOINT_LIMIT_RAD
    q_max: float = JOINT_LIMIT_RAD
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
        limit = max(CHANNEL_LIMITS_RAD)
        if self.q_min < -limit - _TOL or self.q_max > limit + _TOL:
            raise CalibrationError(
                f"the range [{self.q_min:.4f}, {self.q_max:.4f}] rad goes beyond the joint limits "
                f"+/-pi/2 = +/-{limit:.4f} rad"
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
        for i, (c, limit) in enumerate(zip(chans, CHANNEL_LIMITS_RAD)):
            if c.q_min < -limit - _TOL or c.q_max > limit + _TOL:
                raise CalibrationError(
                    f"channel {i} ({CHANNEL_NAMES[i]}) drives [{c.q_min:.4f}, {c.q_max:.4f}] rad, beyond its "
                    f"limits +/-{limit:.4f} rad"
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


#: A calibration file is a few kB; anything this large is not one (and is not read into memory).
MAX_CALIBRATION_BYTES = 1 << 20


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
    if p.is_dir():
        raise CalibrationError(f"{p} is a folder; expected a calibration file (JSON) saved by Calibration.save")
    if not p.is_file():
        raise FileNotFoundError(
            f"no calibration file at {p}; run a calibration sweep (CalibrationWidget or "
            "CalibrationSweep) and save it there first"
        )
    if p.stat().st_size > MAX_CALIBRATION_BYTES:
        raise CalibrationError(f"{p}: {p.stat().st_size:,} bytes; a calibration is a few kB (at most "
                               f"{MAX_CALIBRATION_BYTES:,}), so this is not one")
    try:
        text = p.read_text(encoding="utf-8")
    except UnicodeDecodeError as exc:
        raise CalibrationError(f"{p}: not a text file ({exc})") from None
    try:
        data = json.loads(text)
    except json.JSONDecodeError as exc:
        raise CalibrationError(f"{p}: not valid JSON at line {exc.lineno} column {exc.colno}: {exc.msg}") from None
    except RecursionError:  # thousands of nested brackets
        raise CalibrationError(f"{p}: JSON nested too deeply to be a calibration") from None
    return Calibration.from_dict(data, source=str(p))


def _channel_index(channel) -> int:
    if isinstance(channel, str) and channel in CHANNEL_NAMES:
        return CHANNEL_NAMES.index(channel)
    if isinstance(channel, bool) or not isinstance(channel, (int, np.integer)) or not 0 <= channel < N_POTENTIOMETERS:
        raise ValueError(f"channel must be 0..5 or one of {CHANNEL_NAMES}, got {channel!r}")
    return int(channel)

