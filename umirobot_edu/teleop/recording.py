"""Recording a teleoperation session, saving, loading and replaying it.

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

The judges' figures of a recording (completion time, jerk, margin to the
limits) are :func:`umirobot_edu.teleop.figures.session_figures`.
"""
from __future__ import annotations

import csv
import io
import json
import math
import os
import threading
import time as _time
import zipfile
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from umirobot_edu.arms.base import ArmState
from umirobot_edu.arms.firmware.board import N_JOINTS, N_POTENTIOMETERS
from umirobot_edu.course.safe_files import write_bytes_safely

__all__ = ["Recording", "Recorder", "load_recording", "resample", "replay", "RecordingError"]

FORMAT = "umirobot-edu teleoperation recording"
FORMAT_VERSION = 1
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


#: A recording holds at most this many bytes of arrays (hours at 100 Hz); more is not one of ours.
MAX_RECORDING_BYTES = 1 << 30


def _check_npz(p: Path) -> None:
    """Read every member's ``.npy`` header before numpy allocates anything: absurd shapes are refused."""
    try:
        with zipfile.ZipFile(p) as archive:
            members = archive.infolist()
            if not members:
                raise RecordingError(f"{p}: an empty .npz archive (no arrays); expected a saved recording")
            total = 0
            for info in members:
                with archive.open(info) as fh:
                    version = np.lib.format.read_magic(fh)
                    shape, _, dtype = (np.lib.format.read_array_header_1_0(fh) if version == (1, 0)
                                       else np.lib.format.read_array_header_2_0(fh))
                declared = math.prod(shape) * dtype.itemsize
                total += declared
                if declared > info.file_size or total > MAX_RECORDING_BYTES:
                    raise RecordingError(
                        f"{p}: array {info.filename!r} claims shape {shape} of {dtype} ({declared:,} bytes), "
                        f"more than the file holds ({info.file_size:,} bytes) or than a recording may "
                        f"({MAX_RECORDING_BYTES:,}); the file is damaged or not a recording")
    except (zipfile.BadZipFile, EOFError, ValueError, OSError) as exc:
        if isinstance(exc, RecordingError):
            raise
        raise RecordingError(f"{p}: not a readable .npz file ({type(exc).__name__}: {exc or 'empty'})") from None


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
    if p.is_dir():
        raise RecordingError(f"{p} is a folder; expected a recording file (.npz or .csv) saved by Recording.save")
    if not p.is_file():
        raise FileNotFoundError(f"no recording at {p}")
    if p.stat().st_size > MAX_RECORDING_BYTES:
        raise RecordingError(f"{p}: {p.stat().st_size:,} bytes, more than a recording may hold "
                             f"({MAX_RECORDING_BYTES:,}); not a recording")
    if p.suffix.lower() == ".npz":
        _check_npz(p)
        try:
            with np.load(p, allow_pickle=False) as data:
                arrays = {k: data[k] for k in data.files}
        except (OSError, ValueError, EOFError, zipfile.BadZipFile) as exc:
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
    except RecursionError:  # a header nested thousands of levels deep
        raise RecordingError(f"{p}: the header is JSON nested too deeply to be a recording's") from None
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
