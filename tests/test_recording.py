"""Recording a session, saving/loading it, replaying it, and the judges' figures."""
from __future__ import annotations

import math

import numpy as np
import pytest

from umirobot_edu.teleop.calibration import Calibration, ChannelCalibration
from umirobot_edu.teleop.recording import (
    Recorder, Recording, RecordingError, load_recording, mean_squared_jerk, replay, resample, session_figures,
)
from umirobot_edu.arms.sim import SimulatedArm
from umirobot_edu.teleop.loop import JointSpaceMaster, Teleoperation

FULL = Calibration(tuple(ChannelCalibration(0.0, 5.0) for _ in range(6)))
#: distance of the flange from the base z axis at q = 0 (facts page: flange at (0.16519, 0, 0.1058))
RADIUS_AT_ZERO = 0.16519


def make_recording(n=50, seed=0):
    rng = np.random.default_rng(seed)
    t = np.cumsum(rng.uniform(0.008, 0.014, n))
    q = np.clip(np.cumsum(rng.normal(0, 0.01, (n, 5)), axis=0), -1.5, 1.5)
    return Recording(time=t, q=q, gripper=rng.uniform(0, 1, n), potentiometers=rng.uniform(0, 5, (n, 6)),
                     target_q=q + 0.01, target_gripper=rng.uniform(0, 1, n), metadata={"team": "A"})


@pytest.mark.parametrize("suffix", [".npz", ".csv"])
def test_save_load_round_trip(tmp_path, suffix):
    rec = make_recording()
    path = tmp_path / f"session{suffix}"
    assert rec.save(path) is None
    back = load_recording(path)
    for name in ("time", "q", "gripper", "potentiometers", "target_q", "target_gripper"):
        assert np.array_equal(getattr(back, name), getattr(rec, name)), name
    assert back.metadata == {"team": "A"}


def test_never_overwrites_silently(tmp_path):
    path = tmp_path / "s.npz"
    make_recording(seed=1).save(path)
    before = path.read_bytes()
    with pytest.raises(FileExistsError, match="already exists.*overwrite=True"):
        make_recording(seed=2).save(path)
    assert path.read_bytes() == before
    backup = make_recording(seed=2).save(path, overwrite=True)
    assert backup.read_bytes() == before
    assert np.array_equal(load_recording(path).q, make_recording(seed=2).q)
    with pytest.raises(ValueError, match=".npz or .csv"):
        make_recording().save(tmp_path / "s.txt")


def test_load_says_what_is_wrong(tmp_path):
    bad = tmp_path / "bad.npz"
    np.savez(bad, time=np.arange(3.0))
    with pytest.raises(RecordingError, match="not a teleoperation recording"):
        load_recording(bad)
    csv_path = tmp_path / "s.csv"
    make_recording().save(csv_path)
    lines = csv_path.read_text().splitlines()
    lines[5] = lines[5].replace(lines[5].split(",")[0], "nan", 1)
    (tmp_path / "nan.csv").write_text("\n".join(lines))
    with pytest.raises(RecordingError, match="time has a non-finite value at sample 3"):
        load_recording(tmp_path / "nan.csv")
    lines = csv_path.read_text().splitlines()
    lines[3], lines[4] = lines[4], lines[3]
    (tmp_path / "back.csv").write_text("\n".join(lines))
    with pytest.raises(RecordingError, match="time goes backwards at sample 2"):
        load_recording(tmp_path / "back.csv")
    with pytest.raises(FileNotFoundError):
        load_recording(tmp_path / "none.npz")
    with pytest.raises(RecordingError, match=r"q must have shape \(N, 5\)"):
        Recording(np.zeros(3), np.zeros((3, 4)), np.zeros(3), np.zeros((3, 6)), np.zeros((3, 5)), np.zeros(3))


def test_minimum_jerk_motion_has_the_analytic_jerk():
    # x(t) = L (10 s^3 - 15 s^4 + 6 s^5), s = t / D: integral of jerk^2 = 720 L^2 / D^5
    L, D = 0.1, 2.0
    t = np.linspace(0, D, 4001)
    s = t / D
    x = L * (10 * s**3 - 15 * s**4 + 6 * s**5)
    path = np.column_stack([x, np.zeros_like(x), np.zeros_like(x)])
    msj, integral, h = mean_squared_jerk(t, path)
    assert h == pytest.approx(D / 4000)
    assert integral == pytest.approx(720 * L**2 / D**5, rel=2e-3)
    assert msj == pytest.approx(720 * L**2 / D**6, rel=2e-3)


def test_session_figures_of_a_constant_speed_base_rotation():
    # only q0 turns, at omega: the flange runs on a circle of radius r, |jerk| = r omega^3
    omega, rate = 0.5, 100.0
    still = np.zeros(50)
    ramp = np.arange(300) / rate * omega
    q0 = np.concatenate([still, ramp, np.full(50, ramp[-1])])
    n = q0.size
    t = 10.0 + np.arange(n) / rate
    q = np.zeros((n, 5))
    q[:, 0] = q0
    rec = Recording(t, q, np.zeros(n), np.zeros((n, 6)), q, np.zeros(n))
    fig = session_figures(rec, smoothing_s=0.0)
    assert fig.completion_time_s == pytest.approx(299 / rate, abs=1.5 / rate)
    assert fig.duration_s == pytest.approx((n - 1) / rate)
    assert fig.path_length_m == pytest.approx(RADIUS_AT_ZERO * ramp[-1], rel=0.02)
    assert fig.mean_squared_jerk == pytest.approx(RADIUS_AT_ZERO**2 * omega**6, rel=0.05)
    # closest to a limit: joints 1..4 sit at 0 (margin pi/2); q0 ends at ramp[-1]
    assert fig.min_joint_margin_rad == pytest.approx(math.pi / 2 - ramp[-1])
    assert fig.min_margin_joint == 0
    assert "completion time" in fig.table()


def test_smoother_session_scores_lower_jerk():
    rate = 90.0
    t = np.arange(400) / rate
    smooth = 0.5 * np.sin(2 * np.pi * 0.3 * t)
    shaky = smooth + 0.02 * np.sign(np.sin(2 * np.pi * 4 * t))
    figs = []
    for q0 in (smooth, shaky):
        q = np.zeros((t.size, 5))
        q[:, 0] = q0
        figs.append(session_figures(Recording(t, q, np.zeros(t.size), np.zeros((t.size, 6)), q, np.zeros(t.size))))
    assert figs[0].mean_squared_jerk < figs[1].mean_squared_jerk
    assert figs[0].dimensionless_jerk < figs[1].dimensionless_jerk


class FakeViewer:
    def __init__(self):
        self.played = None

    def play(self, trajectory, fps, gripper=None):
        self.played = (np.asarray(trajectory), fps, np.asarray(gripper))
        return "played"


def test_replay_resamples_for_the_viewer():
    t = np.array([0.0, 0.5, 1.0])
    q = np.array([[0.0] * 5, [0.5] * 5, [1.0] * 5])
    rec = Recording(t, q, np.array([0.0, 1.0, 0.0]), np.zeros((3, 6)), q, np.zeros(3))
    viewer = FakeViewer()
    assert replay(rec, viewer, fps=10) == "played"
    traj, fps, gripper = viewer.played
    assert fps == 10 and traj.shape == (11, 5) and gripper.shape == (11,)
    assert np.allclose(traj[:, 0], np.linspace(0, 1, 11))
    assert np.allclose(gripper[[0, 2, 5, 8, 10]], [0, 0.4, 1.0, 0.4, 0])
    grid, values = resample(t, q[:, :1], 4)
    assert np.allclose(grid, [0, 0.25, 0.5, 0.75, 1.0]) and np.allclose(values[:, 0], grid)


def test_replay_in_the_real_viewer():
    viz = pytest.importorskip("umirobot_edu.viz.viewer")
    t = np.linspace(0, 1, 20)
    q = np.zeros((20, 5))
    q[:, 1] = np.linspace(0, 0.5, 20)
    rec = Recording(t, q, np.zeros(20), np.zeros((20, 6)), q, np.zeros(20))
    viewer = viz.Viewer(new_server=True)
    try:
        replay(rec, viewer, fps=20)  # the viewer's own checks accept the frames and gripper angles
    finally:
        viewer.close()


def test_teleoperation_records_every_step(tmp_path):
    master_arm, follower = SimulatedArm(realtime=False), SimulatedArm(realtime=False)
    teleop = Teleoperation(master_arm, follower, JointSpaceMaster(FULL), record=True)
    master_arm.set_potentiometers([3.0, 2.0, 2.5, 2.5, 2.5, 4.0])
    teleop.run_steps(100)
    rec = teleop.recorder.recording()
    assert len(rec) == 100
    assert np.allclose(rec.potentiometers[-1], master_arm.read().potentiometers)
    assert np.allclose(rec.q[-1], follower.read().q) and np.allclose(rec.target_q[-1], teleop.last_target[0])
    assert np.all(np.diff(rec.time) > 0)
    rec.save(tmp_path / "run.npz")
    fig = session_figures(load_recording(tmp_path / "run.npz"))
    assert fig.completion_time_s > 0 and fig.min_joint_margin_rad > 0
    empty = Recorder().recording()
    assert len(empty) == 0
