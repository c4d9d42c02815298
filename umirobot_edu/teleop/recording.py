"""Recording a teleoperation session, replaying it, and scoring it from data.

A :class:`Recording` holds, per sample: the time (s), the follower's joint
angles ``q`` (5, rad) and gripper (rad), the master's six potentiometers (V),
and the target sent (5 joints + gripper, rad). :class:`Recorder` collects
them (:class:`~umirobot_edu.teleop.loop.Teleoperation` feeds one with
``record=True``); :meth:`Recording.save` writes ``.npz`` (NumPy) or ``.csv``
(spreadsheets) atomically and never over an existing file unless told
``overwrite=True`` (the old one is kept as a ``.bak`` copy);
:func:`load_recording` checks what it reads.

Replay: :func:`replay` resamples ``q`` at a fixed frame rate and hands it to
the viewer's ``play(trajectory, fps)``.

Figures for the judges (:func:`session_figures`), so "smoothest
teleoperation" can be scored from data as well as by vote:

* **completion time**: from the first to the last sample in which the arm
  moves (joint speed above ``motion_threshold``), so waiting before the start
  or after the end does not count;
* **mean squared jerk** of the flange path over that window. The path
  ``p(t)`` is ``robot.fkine(q).translation`` on the recorded ``q`` (batched),
  resampled on a uniform grid of step ``h`` and smoothed by a 0.1 s moving
  average (the servos' inertia does the same to the firmware's 1-degree
  steps); the jerk is the third finite
  difference ``j_k = (p_{k+3} - 3 p_{k+2} + 3 p_{k+1} - p_k) / h^3`` and
  ``MSJ = mean ||j_k||^2`` (m^2/s^6, smaller is smoother);
* **dimensionless jerk** ``DJ = (D^5 / L^2) * integral ||j||^2 dt`` with ``D``
  the duration and ``L`` the path length: independent of speed and size
  (a minimum-jerk point-to-point motion scores 720);
* **smallest margin to the joint limits**: ``min_k,i min(q_i - q_min,i,
  q_max,i - q_i)`` (rad), with the joint and the time where it happened.

The arm's reported ``q`` is the firmware's slewed command in whole degrees;
jerk figures therefore compare sessions recorded on the same kind of arm.
"""
from __future__ import annotations

import csv
import io
import json
import math
import os
import threading
import time as _time
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from umirobot_edu.arms.base import N_JOINTS, N_POTENTIOMETERS, ArmState
from umirobot_edu.course.safe_files import write_bytes_safely

__all__ = ["Recording", "Recorder", "load_recording", "session_figures", "SessionFigures",
           "mean_squared_jerk", "resample", "replay", "RecordingError"]

FORMAT = "umirobot-edu teleoperation recording"
FORMAT_VERSION = 1
#: Moving-average window (s) of the flange path before jerk is computed (see session_figures).
DEFAULT_SMOOTHING_S = 0.1
_COLUMNS = {  # name -> width per sample
    "time": 1, "q": N_JOINTS, "gripper": 1, "potentiometers": N_POTENTIOMETERS,
    "target_q": N_JOINTS, "target_gripper": 1,
}


class RecordingError(ValueError):
    """A recording that cannot be used; the message says what is wrong."""


@dataclass(frozen=True)
class Recording:
    """A teleoperation session, one row per sample (see the module docstring)."""

    time: np.ndarray
    q: np.ndarray
    gripper: np.ndarray
    potentiometers: np.ndarray
    target_q: np.ndarray
    target_gripper: np.ndarray
    metadata: dict = field(default_factory=dict)

    def __post_init__(self) -> None:
        n = None
        for name, width in _COLUMNS.items():
            arr = np.asarray(getattr(self, name), dtype=float)
            if width == 1 and arr.ndim == 2 and arr.shape[1] == 1:
                arr = arr[:, 0]
            if (width == 1 and arr.ndim != 1) or (width > 1 and (arr.ndim != 2 or arr.shape[1] != width)):
                expected = "(N,)" if width == 1 else f"(N, {width})"
                raise RecordingError(f"{name} must have shape {expected}, got {arr.shape}")
            if n is None:
                n = arr.shape[0]
            elif arr.shape[0] != n:
                raise RecordingError(f"{name} has {arr.shape[0]} samples but time has {n}")
            if not np.all(np.isfinite(arr)):
                bad = np.argwhere(~np.isfinite(arr))[0]
                raise RecordingError(f"{name} has a non-finite value at sample {bad[0]}")
            arr.setflags(write=False)
            object.__setattr__(self, name, arr)
        if n and np.any(np.diff(self.time) < 0):
            k = int(np.argmax(np.diff(self.time) < 0))
            raise RecordingError(f"time goes backwards at sample {k + 1} ({self.time[k]} -> {self.time[k + 1]} s)")
        object.__setattr__(self, "metadata", dict(self.metadata))

    def __len__(self) -> int:
        return int(self.time.shape[0])

    @property
    def duration(self) -> float:
        return float(self.time[-1] - self.time[0]) if len(self) else 0.0

    # -- files -----------------------------------------------------------------
    def save(self, path: str | os.PathLike, overwrite: bool = False) -> Path | None:
        """Write ``.npz`` or ``.csv`` (by the suffix), atomically; returns the backup of a replaced file.

        Raises :class:`FileExistsError` if ``path`` exists and ``overwrite`` is false.
        """
        p = Path(path)
        suffix = p.suffix.lower()
        if suffix == ".npz":
            buffer = io.BytesIO()
            arrays = {name: getattr(self, name) for name in _COLUMNS}
            np.savez_compressed(buffer, **arrays, header=np.array(json.dumps(self._header())))
            data = buffer.getvalue()
        elif suffix == ".csv":
            data = self._csv().encode("utf-8")
        else:
            raise ValueError(f"save a recording as .npz or .csv, got {p.name!r}")
        return write_bytes_safely(p, data, overwrite=overwrite, what="recording")

    def _header(self) -> dict:
        return {"format": FORMAT, "version": FORMAT_VERSION, "metadata": self.metadata}

    def _csv(self) -> str:
        out = io.StringIO()
        out.write("# " + json.dumps(self._header()) + "\n")
        writer = csv.writer(out, lineterminator="\n")
        writer.writerow(_csv_header())
        table = np.column_stack([getattr(self, name).reshape(len(self), -1) for name in _COLUMNS])
        for row in table:
            writer.writerow([repr(float(v)) for v in row])
        return out.getvalue()


def _csv_header() -> list[str]:
    names = []
    for name, width in _COLUMNS.items():
        names += [name] if width == 1 else [f"{name}{i}" for i in range(width)]
    return names


def load_recording(path: str | os.PathLike) -> Recording:
    """Read a recording written by :meth:`Recording.save` (``.npz`` or ``.csv``).

    Raises
    ------
    FileNotFoundError
        If there is no such file.
    RecordingError
        If it is not a recording of this format, or a column is missing,
        misshapen, non-finite or out of order; the message says which.
    """
    p = Path(path)
    if not p.is_file():
        raise FileNotFoundError(f"no recording at {p}")
    if p.suffix.lower() == ".npz":
        try:
            with np.load(p, allow_pickle=False) as data:
                arrays = {k: data[k] for k in data.files}
        except (OSError, ValueError) as exc:
            raise RecordingError(f"{p}: not a readable .npz file ({exc})") from None
        header = _parse_header(str(arrays.pop("header", "")), p)
        missing = [k for k in _COLUMNS if k not in arrays]
        if missing:
            raise RecordingError(f"{p}: missing {', '.join(missing)}")
    elif p.suffix.lower() == ".csv":
        lines = p.read_text(encoding="utf-8").splitlines()
        if not lines or not lines[0].startswith("# "):
            raise RecordingError(f"{p}: no recording header line (expected '# {{\"format\": ...}}')")
        header = _parse_header(lines[0][2:], p)
        rows = list(csv.reader(lines[1:]))
        if not rows or rows[0] != _csv_header():
            raise RecordingError(f"{p}: expected the columns {', '.join(_csv_header())}")
        try:
            table = np.array([[float(v) for v in r] for r in rows[1:]], dtype=float).reshape(-1, len(rows[0]))
        except ValueError as exc:
            raise RecordingError(f"{p}: a value is not a number ({exc})") from None
        arrays, col = {}, 0
        for name, width in _COLUMNS.items():
            arrays[name] = table[:, col] if width == 1 else table[:, col : col + width]
            col += width
    else:
        raise RecordingError(f"{p}: a recording is a .npz or .csv file")
    try:
        return Recording(**{k: arrays[k] for k in _COLUMNS}, metadata=header.get("metadata", {}))
    except RecordingError as exc:
        raise RecordingError(f"{p}: {exc}") from None


def _parse_header(text: str, p: Path) -> dict:
    try:
        header = json.loads(text)
    except json.JSONDecodeError:
        header = None
    if not isinstance(header, dict) or header.get("format") != FORMAT:
        raise RecordingError(f"{p}: not a teleoperation recording (expected format {FORMAT!r})")
    if header.get("version") != FORMAT_VERSION:
        raise RecordingError(f"{p}: recording version {header.get('version')!r} is not supported "
                             f"(this library reads version {FORMAT_VERSION})")
    return header


class Recorder:
    """Collects samples (thread-safe); :meth:`recording` gives a :class:`Recording` of them so far."""

    def __init__(self, metadata: dict | None = None) -> None:
        self._rows: list[np.ndarray] = []
        self._lock = threading.Lock()
        self.metadata = dict(metadata or {})
        self.metadata.setdefault("created", _time.strftime("%Y-%m-%dT%H:%M:%S%z"))

    def add(self, state: ArmState, target_q, target_gripper: float, potentiometers=None,
            time: float | None = None) -> None:
        """One sample: the follower's ``state``, the target sent, the master's potentiometers."""
        pots = state.potentiometers if potentiometers is None else potentiometers
        row = np.concatenate([
            [state.time if time is None else time], np.asarray(state.q, dtype=float).reshape(N_JOINTS),
            [state.gripper], np.asarray(pots, dtype=float).reshape(N_POTENTIOMETERS),
            np.asarray(target_q, dtype=float).reshape(N_JOINTS), [float(target_gripper)],
        ])
        with self._lock:
            self._rows.append(row)

    def __len__(self) -> int:
        with self._lock:
            return len(self._rows)

    def clear(self) -> None:
        with self._lock:
            self._rows.clear()

    def recording(self) -> Recording:
        with self._lock:
            table = np.array(self._rows, dtype=float).reshape(-1, sum(_COLUMNS.values()))
        arrays, col = {}, 0
        for name, width in _COLUMNS.items():
            arrays[name] = table[:, col] if width == 1 else table[:, col : col + width]
            col += width
        return Recording(**arrays, metadata=self.metadata)


# -- replay ---------------------------------------------------------------------------------
def resample(t, values, fps: float) -> tuple[np.ndarray, np.ndarray]:
    """Linear interpolation of ``values`` (N, k) at times ``t`` onto a grid of step ``1/fps``."""
    t = np.asarray(t, dtype=float)
    v = np.asarray(values, dtype=float).reshape(t.shape[0], -1)
    if t.shape[0] < 2 or t[-1] <= t[0]:
        return t.copy(), v.copy()
    if not (math.isfinite(fps) and fps > 0):
        raise ValueError(f"fps must be a positive number of frames per second, got {fps}")
    grid = t[0] + np.arange(int(math.floor((t[-1] - t[0]) * fps)) + 1) / fps
    return grid, np.column_stack([np.interp(grid, t, v[:, i]) for i in range(v.shape[1])])


def replay(recording: Recording, viewer, fps: float = 30.0):
    """Play the session in a viewer (:class:`umirobot_edu.viz.viewer.Viewer`) at its recorded speed.

    ``q`` and the gripper are resampled at ``fps`` and passed as
    ``viewer.play(q_frames, fps=fps, gripper=gripper_frames)``.
    """
    _, q = resample(recording.time, recording.q, fps)
    _, g = resample(recording.time, recording.gripper, fps)
    return viewer.play(q, fps=fps, gripper=g[:, 0])


# -- figures for the judges -----------------------------------------------------------------
def _smooth(values: np.ndarray, n: int) -> np.ndarray:
    """Centred moving average over ``n`` (odd) samples, 'valid' part only."""
    if n <= 1 or values.shape[0] < n:
        return values
    kernel = np.ones(n) / n
    return np.column_stack([np.convolve(values[:, i], kernel, mode="valid") for i in range(values.shape[1])])


def mean_squared_jerk(t, positions, step: float | None = None, smoothing_s: float = 0.0) -> tuple[float, float, float]:
    """``(MSJ, integral of ||j||^2 dt, h)`` of a path ``positions`` (N, 3) sampled at times ``t``.

    The path is resampled on a uniform grid of step ``h`` (default: the median
    sampling interval), optionally smoothed by a centred moving average of
    ``smoothing_s`` seconds, and differentiated three times by finite
    differences: ``j_k = (p_{k+3} - 3 p_{k+2} + 3 p_{k+1} - p_k) / h^3``.
    """
    grid_p, h = _uniform_path(t, positions, step, smoothing_s)
    if grid_p.shape[0] < 4:
        raise RecordingError("the recording is too short to compute a jerk (fewer than 4 grid points)")
    jerk = np.diff(grid_p, n=3, axis=0) / h**3
    msj = float(np.mean(np.sum(jerk**2, axis=1)))
    return msj, msj * (grid_p.shape[0] - 1) * h, h  # integral = mean value x duration


def _uniform_path(t, positions, step, smoothing_s) -> tuple[np.ndarray, float]:
    t = np.asarray(t, dtype=float)
    p = np.asarray(positions, dtype=float).reshape(t.shape[0], -1)
    if t.shape[0] < 4 or t[-1] <= t[0]:
        raise RecordingError("need at least 4 samples spanning some time to compute a jerk")
    if step is None:
        diffs = np.diff(t)
        h = float(np.median(diffs[diffs > 0]))
    else:
        h = float(step)
    if not (math.isfinite(h) and h > 0):
        raise ValueError(f"step must be a positive time (s), got {step}")
    _, grid_p = resample(t, p, 1.0 / h)
    n = int(round(max(0.0, float(smoothing_s)) / h))
    return _smooth(grid_p, n + 1 - n % 2 if n > 1 else 1), h


@dataclass(frozen=True)
class SessionFigures:
    """Objective figures of one session (see :func:`session_figures`)."""

    duration_s: float
    completion_time_s: float
    path_length_m: float
    mean_squared_jerk: float
    dimensionless_jerk: float
    min_joint_margin_rad: float
    min_margin_joint: int
    min_margin_time_s: float

    def table(self) -> str:
        return "\n".join([
            f"completion time      {self.completion_time_s:8.2f} s   (recording {self.duration_s:.2f} s)",
            f"flange path length   {self.path_length_m:8.3f} m",
            f"mean squared jerk    {self.mean_squared_jerk:8.3g} m^2/s^6  (smaller is smoother)",
            f"dimensionless jerk   {self.dimensionless_jerk:8.3g}        (minimum-jerk motion: 720)",
            f"closest to a limit   {self.min_joint_margin_rad:8.3f} rad  (q{self.min_margin_joint} "
            f"at t = {self.min_margin_time_s:.2f} s)",
        ])


def session_figures(recording: Recording, robot=None, motion_threshold: float = 0.02,
                    smoothing_s: float = DEFAULT_SMOOTHING_S) -> SessionFigures:
    """Completion time, smoothness and joint-limit margin of a recorded session.

    Parameters
    ----------
    recording : Recording
    robot : SerialManipulator, optional
        Kinematic model for the flange path (default ``UMIRobot()``).
    motion_threshold : float
        Joint speed (rad/s, largest over the joints) above which the arm counts
        as moving; defines the completion window.
    smoothing_s : float
        Moving-average window (s) applied to the flange path before the path
        length and the jerk are computed. The firmware reports whole degrees
        slewed 1 degree per loop, a staircase whose corners would dominate any
        jerk; the servos' own inertia smooths it the same way. 0 disables it.
    """
    if robot is None:
        from umirobot_edu.maths.kinematics import UMIRobot

        robot = UMIRobot()
    if len(recording) < 4:
        raise RecordingError(f"the recording has {len(recording)} samples; at least 4 are needed")
    t, q = recording.time, recording.q
    dt = np.diff(t)
    speed = np.max(np.abs(np.diff(q, axis=0)), axis=1) / np.where(dt > 0, dt, np.inf)
    moving = np.flatnonzero(speed > motion_threshold)
    if moving.size:
        first, last = int(moving[0]), int(moving[-1]) + 1
    else:
        first, last = 0, len(recording) - 1
    window = slice(first, last + 1)
    completion = float(t[last] - t[first])
    positions = np.asarray(robot.fkine(q).translation, dtype=float)  # batched (N, 3)
    if last - first + 1 >= 4 and completion > 0:
        grid_p, h = _uniform_path(t[window], positions[window], None, smoothing_s)
        path = float(np.sum(np.linalg.norm(np.diff(grid_p, axis=0), axis=1)))
        if grid_p.shape[0] >= 4:
            msj = float(np.mean(np.sum((np.diff(grid_p, n=3, axis=0) / h**3) ** 2, axis=1)))
        else:
            msj = 0.0
        # DJ = (D^5 / L^2) * integral ||j||^2 dt, with the integral = MSJ * D
        dj = msj * completion**6 / path**2 if path > 0 else 0.0
    else:
        path, msj, dj = 0.0, 0.0, 0.0
    margins = np.minimum(q - robot.q_min, robot.q_max - q)
    k, i = np.unravel_index(int(np.argmin(margins)), margins.shape)
    return SessionFigures(
        duration_s=recording.duration, completion_time_s=completion, path_length_m=path,
        mean_squared_jerk=msj, dimensionless_jerk=float(dj),
        min_joint_margin_rad=float(margins[k, i]), min_margin_joint=int(i), min_margin_time_s=float(t[k] - t[0]),
    )
