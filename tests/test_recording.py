"""Recording a session, saving/loading it, replaying it, and the judges' figures."""
from __future__ import annotations

import math

import numpy as np
import pytest

from umirobot_edu.arms.sim import SimulatedArm
from umirobot_edu.teleop.calibration import Calibration, ChannelCalibration
from umirobot_edu.teleop.figures import mean_squared_jerk, reversals, session_figures, smoothness
from umirobot_edu.teleop.loop import Teleoperation
from umirobot_edu.teleop.masters import JointSpaceMaster
from umirobot_edu.teleop.recording import Recorder, Recording, RecordingError, load_recording, replay, resample

FULL = Calibration(tuple(ChannelCalibration(0.0, 5.0) for _ in range(6)))
#: distance of the flange from the base z axis at q = 0 (docs/robot-facts.md#dh-table: flange at (0.16519, 0, 0.1058))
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


def session(target_deg, q_deg=None, rate_hz=50.0):
    """A recording with joint q0's commanded targets (and reported q) given in degrees."""
    target_deg = np.asarray(target_deg, dtype=float)
    t = np.arange(target_deg.size) / rate_hz
    target = np.zeros((t.size, 5))
    target[:, 0] = np.radians(target_deg)
    q = target.copy() if q_deg is None else np.zeros((t.size, 5))
    if q_deg is not None:
        q[:, 0] = np.radians(q_deg)
    return Recording(t, q, np.zeros(t.size), np.zeros((t.size, 6)), target, np.zeros(t.size))


def test_reversals_count_each_back_and_forth_once_despite_noise():
    rng = np.random.default_rng(3)
    legs = [np.linspace(a, b, 40) for a, b in ((0, 20), (20, 5), (5, 25), (25, 10), (10, 30))]   # 4 reversals
    path = np.concatenate(legs + [np.full(100, 30.0)])             # then holding still
    noisy = path + rng.normal(0, 0.1, path.size)               # sub-degree jitter of a noisy knob
    reported = np.round(path + rng.choice([-1, 0, 1], path.size))   # whole degrees, flickering by one
    rec = session(noisy, reported)
    assert reversals(rec) == 4
    assert reversals(rec, source="q") == 4
    # counted without a hysteresis, the jitter would be hundreds of "reversals"
    assert np.count_nonzero(np.diff(np.sign(np.diff(noisy)))) > 50
    with pytest.raises(ValueError, match="source"):
        reversals(rec, source="gripper")


def test_a_one_degree_flicker_at_rest_is_not_a_reversal():
    flicker = 10 + np.tile([0, 1, 0, -1], 100)                 # ADC quantisation at rest: 9, 10, 11 degrees
    rec = session(np.full(flicker.size, 10.0), flicker)
    assert reversals(rec, source="q") == 0
    assert reversals(rec, source="q", threshold_rad=math.radians(0.5)) > 100   # a too small threshold counts it


def test_potentiometer_noise_through_a_filtered_master_makes_no_reversals():
    # a real recording: knobs held still with 2 ADC counts of noise, through the filtered and an unfiltered master
    rng = np.random.default_rng(7)
    for options in ({}, {"cutoff_hz": None, "deadband": 0.0}):
        master_arm, follower = SimulatedArm(realtime=False), SimulatedArm(realtime=False)
        teleop = Teleoperation(master_arm, follower, JointSpaceMaster(FULL, **options), rate_hz=50.0, record=True)
        for _ in range(300):
            master_arm.set_potentiometers(np.clip(2.0 + rng.normal(0, 2 * 5 / 1023, 6), 0, 5))
            teleop.step()
        rec = teleop.recorder.recording()
        if options:  # unfiltered, the noise reaches the servos as degree-sized jitter: that is jerky
            assert reversals(rec) > 10
        else:
            assert reversals(rec) == 0 and reversals(rec, source="q") == 0


def test_smoothness_separates_a_jerky_session_from_a_smooth_one():
    rng = np.random.default_rng(11)
    t = np.arange(1500) / 50.0
    smooth = 30 * np.sin(2 * np.pi * t / 15)                             # two slow sweeps in 30 s
    jerky = smooth + 3 * np.sin(2 * np.pi * 1.5 * t) * (np.sin(2 * np.pi * t / 5) > 0)   # corrections, half the time
    scores = [smoothness(session(x + rng.normal(0, 0.2, t.size), np.round(x))) for x in (smooth, jerky)]
    assert scores[0].reversals <= 4                                      # the sweeps' own turning points
    assert scores[1].score > 10 * scores[0].score
    assert scores[1].target_jerk > scores[0].target_jerk
    assert scores[0].completion_time_s == pytest.approx(t[-1], abs=0.1)
    assert "per minute" in scores[0].table()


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


def test_hostile_files_are_named_and_refused_without_allocating(tmp_path):
    """Deep JSON, an empty .npz, an absurd array shape, a folder: a RecordingError naming the file."""
    import io
    import zipfile

    good = tmp_path / "good.npz"
    make_recording().save(good)

    empty = tmp_path / "empty.npz"
    empty.write_bytes(b"")
    no_members = tmp_path / "no_members.npz"
    with zipfile.ZipFile(no_members, "w"):
        pass
    # a member whose .npy header claims ~745 GiB: refused from the header, before any allocation
    huge = tmp_path / "huge.npz"
    buffer = io.BytesIO()
    np.lib.format.write_array_header_1_0(buffer, {"descr": "<f8", "fortran_order": False,
                                                  "shape": (10 ** 11,)})
    with zipfile.ZipFile(good) as src, zipfile.ZipFile(huge, "w") as dst:
        for info in src.infolist():
            data = src.read(info) if info.filename != "q.npy" else buffer.getvalue() + b"\0" * 64
            dst.writestr(info.filename, data)
    deep = tmp_path / "deep.csv"
    deep.write_text("# " + "[" * 100_000 + "]" * 100_000 + "\n")
    folder = tmp_path / "folder.npz"
    folder.mkdir()
    for path, problem in ((empty, "not a readable .npz"), (no_members, "empty .npz archive"),
                          (huge, r"claims shape \(100000000000,\)"), (deep, "nested too deeply"),
                          (folder, "is a folder")):
        with pytest.raises(RecordingError, match=problem) as info:
            load_recording(path)
        assert str(path) in str(info.value)
    assert len(load_recording(good).time) == 50
