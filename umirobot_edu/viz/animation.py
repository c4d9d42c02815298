"""Recordings of what a viewer drew, and trajectories as meshcat animations.

:class:`Recording` holds configurations with their times; :class:`Recorder`
collects them while a viewer draws; :func:`animation_command` turns a
trajectory into one ``meshcat.commands.SetAnimation`` that the browser plays
(and that a static export keeps).
"""
from __future__ import annotations

import math
import threading
import time
import warnings
from dataclasses import dataclass
from typing import Callable

import numpy as np

with warnings.catch_warnings():  # meshcat imports zmq.eventloop.ioloop, deprecated in pyzmq 17+
    warnings.simplefilter("ignore", DeprecationWarning)
    from meshcat.animation import Animation, AnimationClip, AnimationTrack
    from meshcat.commands import SetAnimation
    from meshcat.transformations import quaternion_from_matrix

from . import drawing
from .scene import ArmModel


@dataclass
class Recording:
    """Configurations drawn while recording: ``times`` (N,) s from the start, ``q`` (N, 5), ``gripper`` (N,)."""

    times: np.ndarray
    q: np.ndarray
    gripper: np.ndarray

    def __len__(self) -> int:
        return len(self.times)

    @classmethod
    def empty(cls, n_joints: int) -> "Recording":
        return cls(np.zeros(0), np.zeros((0, n_joints)), np.zeros(0))


class Recorder:
    """Collects ``(time, q, gripper)`` rows from the drawing thread(s) until :meth:`finish`."""

    def __init__(self, n_joints: int):
        self.n_joints = n_joints
        self._rows: list[tuple[float, np.ndarray, float]] = []
        self._lock = threading.Lock()

    def add(self, q: np.ndarray, gripper: float) -> None:
        with self._lock:
            self._rows.append((time.monotonic(), q.copy(), gripper))

    def finish(self) -> Recording:
        with self._lock:
            rows, self._rows = self._rows, []
        if not rows:
            return Recording.empty(self.n_joints)
        t = np.array([r[0] for r in rows])
        return Recording(t - t[0], np.array([r[1] for r in rows]), np.array([r[2] for r in rows]))


def _tracks(mats: list[np.ndarray], times: list[float]) -> dict[str, AnimationTrack]:
    positions = [m[:3, 3].tolist() for m in mats]
    wxyz = [quaternion_from_matrix(m) for m in mats]
    xyzw = [[float(w[1]), float(w[2]), float(w[3]), float(w[0])] for w in wxyz]  # three.js order
    return {"position": AnimationTrack("position", "vector3", list(times), positions),
            "quaternion": AnimationTrack("quaternion", "quaternion", list(times), xyzw)}


def animation_command(robot, model: ArmModel, trajectory, gripper, fps: float = 30.0,
                      repetitions: int = 1, prefix: str = f"{drawing.ROOT}/arm",
                      gripper_parts: Callable[[float], dict[str, np.ndarray]] | None = None) -> SetAnimation:
    """The meshcat animation of ``trajectory`` for the arm drawn under ``prefix``.

    Parameters
    ----------
    robot : SerialManipulator
        Gives the DH frames of every configuration.
    model : ArmModel
        Gives the fingers' poses for each gripper angle.
    trajectory : (N, 5) array_like or Recording
        Configurations, one per frame (a Recording keeps its own timing).
    gripper : float or (N,) array_like or None
        Servo 5's angle per frame; ``None`` takes a Recording's own.
    fps : float
        Frames per second; keyframe k of an array trajectory is at k / fps s.
    repetitions : int
        How many times the browser plays it.
    gripper_parts : callable, optional
        ``gripper_parts(angle)`` -> {sub-path under frame 5: 4x4 pose} of a gripper's
        moving parts (:meth:`~umirobot_edu.viz.gripper.GripperMounting.gripper_part_poses`).
    """
    if not (fps > 0 and math.isfinite(fps)):
        raise ValueError(f"fps must be a positive number, got {fps}")
    if isinstance(trajectory, Recording):
        Q, frames_at = trajectory.q, trajectory.times * fps
        gripper = trajectory.gripper if gripper is None else gripper
    else:
        from umirobot_edu.maths.dh import check_q

        Q = check_q(trajectory, robot.n, allow_batch=True)
        if Q.ndim == 1:
            Q = Q[None, :]
        frames_at = np.arange(len(Q), dtype=float)
    if len(Q) == 0:
        raise ValueError("the trajectory is empty; give at least one configuration")
    if gripper is None:
        raise ValueError("give the gripper angle(s) for an array trajectory")
    G = np.broadcast_to(np.asarray(gripper, dtype=float), (len(Q),))
    if not np.all(np.isfinite(G)):
        raise ValueError("gripper angles must be finite")
    F = np.asarray(robot.frames(Q))  # (N, 6, 4, 4)
    nodes = {f"f{i}": [F[k, i] for k in range(len(Q))] for i in range(6)}
    fingers = [model.finger_transforms(gk) for gk in G]
    nodes["f5/finger_l"] = [f[0] for f in fingers]
    nodes["f5/finger_r"] = [f[1] for f in fingers]
    if gripper_parts is not None:
        poses = [gripper_parts(float(gk)) for gk in G]
        for sub in poses[0]:
            nodes[f"f5/{sub}"] = [pk[sub] for pk in poses]
    times = frames_at.tolist()
    clips = {drawing.node(f"{prefix}/{sub}"): AnimationClip(tracks=_tracks(mats, times), fps=fps)
             for sub, mats in nodes.items()}
    return SetAnimation(Animation(clips=clips, default_framerate=fps), play=True, repetitions=int(repetitions))
