"""Scoring a recorded teleoperation session from data: the judges' figures.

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

**The smoothness score** (:func:`smoothness`), for "smoothest teleoperation".
The mean squared jerk of the reported path hardly separates a smooth from a
jerky session: it is dominated by the firmware's whole-degree steps, which
every session shares. What separates them is how often the operator corrects
back and forth. The score counts **joint reversals of the commanded targets**
``target_q`` (floats, before the whole degrees): a reversal is counted only when
a joint, having moved one way, goes back by more than ``threshold_rad`` (1 degree)
from its furthest point (a hysteresis, or "zigzag", count). Movements smaller
than the threshold never count, so potentiometer noise that a filtered master
lets through as sub-degree jitter, and the reported ``q``'s +/- 1 degree
flicker at rest (``source="q"``, threshold 2.5 degrees, more than that flicker's
2 degrees peak to peak), are not reversals. The score is the reversals per
minute of the completion window (fewer is smoother); the mean squared jerk of
the commanded flange path (smoothed over 0.1 s like the reported one) is
reported beside it, to break ties.
"""
from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from .recording import Recording, RecordingError, resample

__all__ = ["session_figures", "SessionFigures", "mean_squared_jerk", "DEFAULT_SMOOTHING_S", "reversals",
           "smoothness", "Smoothness", "REVERSAL_THRESHOLD_RAD", "REVERSAL_THRESHOLD_Q_RAD"]

#: Moving-average window (s) of the flange path before jerk is computed (see session_figures).
DEFAULT_SMOOTHING_S = 0.1
#: A commanded joint must go back by more than this (rad) for a reversal to count (1 degree).
REVERSAL_THRESHOLD_RAD = math.radians(1.0)
#: The same for the reported whole-degree ``q``: more than its +/- 1 degree flicker (2.5 degrees).
REVERSAL_THRESHOLD_Q_RAD = math.radians(2.5)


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
            # what the number means, beside it: students read this table in lecture 13
            f"dimensionless jerk   {self.dimensionless_jerk:8.3g}        (D^5/L^2 * integral of |jerk|^2 dt, no "
            f"unit: one smooth minimum-jerk reach scores 720; a whole run of stops, starts and 1-degree "
            f"steps scores far more; compare runs of one route only)",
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
        from umirobot_edu.maths.umirobot import UMIRobot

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


# -- the smoothness score ----------------------------------------------------------------------
def _zigzag_reversals(values, threshold: float) -> int:
    """Direction changes of one signal, each counted once it has gone back by more than ``threshold``."""
    values = [float(v) for v in values]
    if not values:
        return 0
    extreme, direction, count = values[0], 0, 0   # direction 0: not yet moved by more than the threshold
    for v in values[1:]:
        if direction == 0:
            if abs(v - extreme) > threshold:
                extreme, direction = v, (1 if v > extreme else -1)
        elif direction * (v - extreme) > 0:          # further the same way: a new furthest point
            extreme = v
        elif direction * (extreme - v) > threshold:  # back by more than the threshold: a reversal
            extreme, direction, count = v, -direction, count + 1
    return count


def reversals(recording: Recording, threshold_rad: float | None = None, source: str = "target_q") -> int:
    """Joint reversals of a session, summed over the joints (see the module docstring).

    Parameters
    ----------
    recording : Recording
    threshold_rad : float, optional
        How far (rad) a joint must go back from its furthest point for a reversal to
        count; default ``REVERSAL_THRESHOLD_RAD`` (1 degree) for ``"target_q"``,
        ``REVERSAL_THRESHOLD_Q_RAD`` (2.5 degrees) for ``"q"``.
    source : {"target_q", "q"}
        The commanded targets (floats), or the follower's reported whole-degree ``q``.
    """
    if source not in ("target_q", "q"):
        raise ValueError(f"source must be 'target_q' (the commanded targets) or 'q' (the reported angles), got {source!r}")
    if threshold_rad is None:
        threshold_rad = REVERSAL_THRESHOLD_RAD if source == "target_q" else REVERSAL_THRESHOLD_Q_RAD
    if not (math.isfinite(threshold_rad) and threshold_rad > 0):
        raise ValueError(f"threshold_rad must be a positive angle (rad), got {threshold_rad}")
    signal = np.asarray(getattr(recording, source), dtype=float)
    return sum(_zigzag_reversals(signal[:, i], threshold_rad) for i in range(signal.shape[1]))


@dataclass(frozen=True)
class Smoothness:
    """The smoothness score of one session (:func:`smoothness`); a smaller ``score`` is smoother."""

    reversals: int
    completion_time_s: float
    reversals_per_min: float
    target_jerk: float

    @property
    def score(self) -> float:
        """Reversals per minute of the completion window (ties: compare ``target_jerk``)."""
        return self.reversals_per_min

    def table(self) -> str:
        return "\n".join([
            f"joint reversals      {self.reversals:8d}     (commanded targets, > 1 degree back)",
            f"per minute           {self.reversals_per_min:8.1f}     (the score: fewer is smoother)",
            f"commanded-path MSJ   {self.target_jerk:8.3g} m^2/s^6  (ties)",
        ])


def smoothness(recording: Recording, robot=None, threshold_rad: float = REVERSAL_THRESHOLD_RAD,
               motion_threshold: float = 0.02, smoothing_s: float = DEFAULT_SMOOTHING_S) -> Smoothness:
    """The smoothness score: reversals of the commanded targets per minute, and their flange path's jerk.

    Parameters
    ----------
    recording : Recording
    robot : SerialManipulator, optional
        Kinematic model for the commanded flange path (default ``UMIRobot()``).
    threshold_rad : float
        A reversal counts once a commanded joint goes back by more than this (rad).
    motion_threshold, smoothing_s
        As in :func:`session_figures` (the completion window, the jerk's smoothing).
    """
    if robot is None:
        from umirobot_edu.maths.umirobot import UMIRobot

        robot = UMIRobot()
    figures = session_figures(recording, robot, motion_threshold=motion_threshold, smoothing_s=smoothing_s)
    count = reversals(recording, threshold_rad, source="target_q")
    path = np.asarray(robot.fkine(recording.target_q).translation, dtype=float)
    try:
        jerk = mean_squared_jerk(recording.time, path, smoothing_s=smoothing_s)[0]
    except RecordingError:
        jerk = 0.0
    minutes = figures.completion_time_s / 60.0
    return Smoothness(count, figures.completion_time_s, count / minutes if minutes > 0 else 0.0, jerk)


def figures_json(path) -> dict:
    """The figures of the recording at ``path`` as JSON-ready numbers (what a challenge hand-in reports)."""
    from .recording import load_recording

    run = load_recording(path)
    f, s = session_figures(run), smoothness(run)
    return {"reversals": s.reversals, "reversals_per_min": s.reversals_per_min, "target_jerk": s.target_jerk,
            "completion_time_s": f.completion_time_s, "duration_s": f.duration_s,
            "path_length_m": f.path_length_m, "min_joint_margin_rad": f.min_joint_margin_rad}


def main(argv: list[str] | None = None) -> int:
    """``python -m umirobot_edu.teleop.figures [--json] FILE...``: each recording's figures.

    The challenge's hand-in and results run this in a process of their own (the course and
    instructor layers do not import the robot layers); a file that is not a recording is
    refused with the loader's message and exit status 1.
    """
    import argparse
    import json
    import sys

    parser = argparse.ArgumentParser(prog="python -m umirobot_edu.teleop.figures",
                                     description="The judges' figures of recorded teleoperation runs.")
    parser.add_argument("--json", action="store_true", help="print {file: figures} as JSON")
    parser.add_argument("files", nargs="+")
    args = parser.parse_args(argv)
    out = {}
    for name in args.files:
        try:
            out[name] = figures_json(name)
        except (OSError, ValueError) as exc:  # RecordingError is a ValueError: the file is named with its problem
            print(f"{name}: {exc}", file=sys.stderr)
            return 1
        if not args.json:
            print(f"{name}\n{smoothness_table(out[name])}")
    if args.json:
        print(json.dumps(out))
    return 0


def smoothness_table(figures: dict) -> str:
    """:func:`figures_json`'s numbers as three lines."""
    return (f"  reversals per minute {figures['reversals_per_min']:.1f} ({figures['reversals']} in "
            f"{figures['completion_time_s']:.1f} s; fewer is smoother)\n"
            f"  commanded-path MSJ   {figures['target_jerk']:.3g} m^2/s^6 (ties)\n"
            f"  closest to a limit   {figures['min_joint_margin_rad']:.3f} rad")


if __name__ == "__main__":  # pragma: no cover
    raise SystemExit(main())
