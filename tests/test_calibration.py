"""Potentiometer calibration: robust sweep, the corrected map, files, the widget."""
from __future__ import annotations

import json
import math
import time

import numpy as np
import pytest

from umirobot_edu.teleop.calibration import Calibration, CalibrationError, ChannelCalibration, load_calibration
from umirobot_edu.teleop.sweep import CalibrationSweep, running_median
from umirobot_edu.arms.sim import SimulatedArm

HALF_PI = math.pi / 2


def sweep_samples(lows, highs, n=400, noise=0.01, spikes=0, seed=0):
    """Triangle sweeps of every channel between lows and highs, with noise and spikes."""
    rng = np.random.default_rng(seed)
    phase = np.linspace(0, 2, n)
    tri = 1 - np.abs(1 - phase)  # 0 -> 1 -> 0
    tri = np.clip(tri * 1.1 - 0.05, 0, 1)  # dwell briefly at both ends, like a student
    data = np.asarray(lows) + tri[:, None] * (np.asarray(highs) - np.asarray(lows))
    data = data + rng.normal(0, noise, data.shape)
    for _ in range(spikes):
        i, c = rng.integers(0, n), rng.integers(0, 6)
        data[i, c] = rng.choice([0.0, 5.0])  # a loose wiper: single-sample spike to a rail
    return np.clip(data, 0, 5)


LOWS = [0.8, 1.0, 0.5, 2.0, 0.3, 1.2]
HIGHS = [4.1, 3.5, 4.8, 3.0, 2.9, 4.0]


def make_sweep(samples, **kw):
    s = CalibrationSweep(**kw)
    for row in samples:
        s.add(row)
    return s


def test_sweep_ignores_noise_and_spikes():
    cal = make_sweep(sweep_samples(LOWS, HIGHS, noise=0.01, spikes=25)).result()
    for c, lo, hi in zip(cal.channels, LOWS, HIGHS):
        assert c.v_min == pytest.approx(lo, abs=0.05)
        assert c.v_max == pytest.approx(hi, abs=0.05)
    # raw min/max would have been stretched to the rails by the spikes
    raw = sweep_samples(LOWS, HIGHS, noise=0.01, spikes=25)
    assert (raw.min(axis=0) < np.array(LOWS) - 0.2).any() or (raw.max(axis=0) > np.array(HIGHS) + 0.2).any()


def test_running_median_removes_short_spikes():
    x = np.zeros((11, 1))
    x[5] = 5.0
    x[7:9] = -3.0
    assert np.array_equal(running_median(x, 5), np.zeros((11, 1)))
    with pytest.raises(ValueError, match="odd"):
        running_median(x, 4)


def test_small_span_refused_with_channel_span_and_minimum():
    highs = list(HIGHS)
    highs[3] = LOWS[3] + 0.1  # knob 3 barely turned
    with pytest.raises(CalibrationError) as err:
        make_sweep(sweep_samples(LOWS, highs, noise=0.002)).result()
    msg = str(err.value)
    assert "channel 3 (q3)" in msg and "0.500 V" in msg
    span = float(msg.split("spans only ")[1].split(" V")[0])
    assert span == pytest.approx(0.1, abs=0.03)
    assert "channel 0" not in msg


def test_too_few_samples_refused():
    with pytest.raises(CalibrationError, match="only 3 readings"):
        make_sweep(sweep_samples(LOWS, HIGHS, n=3)).result()


def test_map_subtracts_minimum_clamps_and_inverts():
    c = ChannelCalibration(1.0, 3.0, -HALF_PI, HALF_PI)
    # the defect of the original GUI: v / (max - min) without subtracting min
    assert c.angle(1.0) == pytest.approx(-HALF_PI)
    assert c.angle(2.0) == pytest.approx(0.0)
    assert c.angle(3.0) == pytest.approx(HALF_PI)
    assert c.angle(2.5) == pytest.approx(-HALF_PI + 0.75 * math.pi)
    assert c.angle(0.0) == pytest.approx(-HALF_PI) and c.angle(5.0) == pytest.approx(HALF_PI)  # clamped
    inv = ChannelCalibration(1.0, 3.0, -0.5, 1.0, inverted=True)
    assert inv.angle(1.0) == pytest.approx(1.0) and inv.angle(3.0) == pytest.approx(-0.5)
    assert inv.angle(2.5) == pytest.approx(1.0 - 0.75 * 1.5)


def test_joint_targets_stay_inside_ranges_for_any_voltage():
    cal = make_sweep(sweep_samples(LOWS, HIGHS)).result().with_range(5, 0.0, 1.2)
    rng = np.random.default_rng(1)
    for v in rng.uniform(0, 5, (200, 6)):
        q, g = cal.joint_targets(v)
        assert np.all(np.abs(q) <= HALF_PI) and 0.0 <= g <= 1.2
    with pytest.raises(ValueError, match="shape"):
        cal.joint_targets([1, 2, 3])


def test_channel_range_beyond_limits_refused():
    with pytest.raises(CalibrationError, match="beyond the joint limits"):
        ChannelCalibration(0.0, 5.0, -2.0, 0.0)


def test_save_load_round_trip_and_no_silent_overwrite(tmp_path):
    cal = make_sweep(sweep_samples(LOWS, HIGHS)).result().with_inverted(2)
    path = tmp_path / "ws" / "cal.json"
    assert cal.save(path) is None
    loaded = load_calibration(path)
    assert loaded.channels == cal.channels and loaded.channels[2].inverted
    other = cal.with_inverted(0)
    before = path.read_text()
    with pytest.raises(FileExistsError, match="overwrite=True"):
        other.save(path)
    assert path.read_text() == before  # untouched
    backup = other.save(path, overwrite=True)
    assert backup is not None and backup.read_text() == before
    assert load_calibration(path).channels[0].inverted
    assert not list(tmp_path.glob("ws/.*.tmp"))  # no temporary files left


@pytest.mark.parametrize(
    "mutate, message",
    [
        (lambda d: d.update(format="something else"), "not a potentiometer calibration"),
        (lambda d: d.update(version=99), "version 99"),
        (lambda d: d["channels"].pop(), "6 channels"),
        (lambda d: d["channels"][4].pop("v_max"), "channel 4 \\(q4\\): missing v_max"),
        (lambda d: d["channels"][1].update(v_min=4.0, v_max=2.0), "channel 1 \\(q1\\): need v_min < v_max"),
        (lambda d: d["channels"][2].update(q_max=3.0), "channel 2 \\(q2\\).*beyond the joint limits"),
        (lambda d: d["channels"][5].update(inverted="yes"), "channel 5 \\(gripper\\): inverted"),
        (lambda d: d["channels"][0].update(v_max="lots"), "channel 0 \\(q0\\): v_max must be a number"),
    ],
)
def test_load_says_what_is_wrong(tmp_path, mutate, message):
    data = make_sweep(sweep_samples(LOWS, HIGHS)).result().to_dict()
    mutate(data)
    path = tmp_path / "bad.json"
    path.write_text(json.dumps(data))
    with pytest.raises(CalibrationError, match=message):
        load_calibration(path)


def test_load_invalid_json_and_missing_file(tmp_path):
    path = tmp_path / "broken.json"
    path.write_text('{"format": ')
    with pytest.raises(CalibrationError, match="not valid JSON at line 1"):
        load_calibration(path)
    with pytest.raises(FileNotFoundError, match="run a calibration sweep"):
        load_calibration(tmp_path / "none.json")


def test_sweep_from_simulated_arm_readings():
    arm = SimulatedArm(realtime=False)
    sweep = CalibrationSweep()
    assert sweep.add_state(arm.read())
    assert not sweep.add_state(arm.read())  # the same status line is not counted twice
    for v in sweep_samples(LOWS, HIGHS, n=200, noise=0.0):
        arm.set_potentiometers(v)
        arm.step(1)
        sweep.add_state(arm.read())
    cal = sweep.result()
    # quantised to the ADC's 10 bits: within a count or two of the true ends
    for c, lo, hi in zip(cal.channels, LOWS, HIGHS):
        assert c.v_min == pytest.approx(lo, abs=0.02) and c.v_max == pytest.approx(hi, abs=0.02)
    arm.close()


def test_widget_sweeps_refuses_and_saves(tmp_path):
    pytest.importorskip("ipywidgets")
    from umirobot_edu.ui import CalibrationWidget

    arm = SimulatedArm(realtime=False)
    path = tmp_path / "cal.json"
    widget = CalibrationWidget(arm, path=path)
    widget.start()
    widget.stop_sampling()  # drive the samples by hand, deterministically
    highs = list(HIGHS)
    highs[1] = LOWS[1] + 0.05
    for v in sweep_samples(LOWS, highs, n=100, noise=0.0):
        arm.set_potentiometers(v)
        arm.step(1)
        widget.sample_once()
    assert widget.finish() is None
    assert "channel 1 (q1)" in widget.message.value and widget.save_button.disabled
    assert widget.save() is None and not path.exists()

    widget.start()
    widget.stop_sampling()
    for v in sweep_samples(LOWS, HIGHS, n=100, noise=0.0):
        arm.set_potentiometers(v)
        arm.step(1)
        widget.sample_once()
    assert isinstance(widget.finish(), Calibration)
    widget.invert_boxes[4].value = True
    assert widget.save() == path
    assert load_calibration(path).channels[4].inverted
    assert widget.save() is None and "already exists" in widget.message.value
    widget.overwrite_box.value = True
    assert widget.save() == path and ".bak" in widget.message.value
    widget.close()
    arm.close()


def test_widget_background_thread_records_a_realtime_arm(tmp_path):
    pytest.importorskip("ipywidgets")
    from umirobot_edu.ui import CalibrationWidget

    arm = SimulatedArm(realtime=True)
    widget = CalibrationWidget(arm, path=tmp_path / "c.json", sample_hz=200)
    widget.start()
    assert arm.wait_for_lines(5, timeout=30)
    deadline = time.monotonic() + 60
    while len(widget.sweep) < 25 and time.monotonic() < deadline:
        arm.wait_for_lines(1, timeout=1)
    widget.stop_sampling()
    assert len(widget.sweep) >= 25
    assert widget.finish() is None  # the knobs were never turned: refused, not a silly calibration
    assert "spans only 0.000 V" in widget.last_error
    widget.close()
    arm.close()


def test_the_widget_lives_in_ui_and_the_limits_in_the_description():
    import umirobot_edu.teleop.calibration as calibration
    from umirobot_edu.maths.description import GRIPPER_LIMIT_RAD, JOINT_LIMIT_RAD

    assert not hasattr(calibration, "CalibrationWidget")  # teleop never imports the widgets
    assert calibration.CHANNEL_LIMITS_RAD == (JOINT_LIMIT_RAD,) * 5 + (GRIPPER_LIMIT_RAD,)
    sweep_default = CalibrationSweep().q_ranges
    assert sweep_default == [(-lim, lim) for lim in calibration.CHANNEL_LIMITS_RAD]
    with pytest.raises(CalibrationError, match="beyond the joint limits"):
        ChannelCalibration(0.0, 5.0, q_min=-HALF_PI, q_max=HALF_PI + 0.01)


def test_hostile_calibration_files_are_named_and_refused(tmp_path):
    deep = tmp_path / "deep.json"
    deep.write_text("[" * 100_000 + "]" * 100_000)
    folder = tmp_path / "cal.json"
    folder.mkdir()
    big = tmp_path / "big.json"
    with open(big, "wb") as fh:
        fh.truncate(2 << 20)  # sparse: no real disk used
    for path, problem in ((deep, "nested too deeply"), (folder, "is a folder"), (big, "not one")):
        with pytest.raises(CalibrationError, match=problem) as info:
            load_calibration(path)
        assert str(path) in str(info.value)
