"""SimulatedArm against the firmware's behaviour in docs/robot-facts.md#firmware-loop-and-line-rate.

The reference here is written independently of the simulator: a plain Python
loop over integer degrees ("move each servo at most 1 degree toward its
clamped target"). No assertion depends on timing: the real-time tests wait
on conditions (loop counters) with generous deadlines.
"""
from __future__ import annotations

import gc
import math
import threading
import weakref

import numpy as np
import pytest
from waiting import wait_until

from umirobot_edu.arms import connect
from umirobot_edu.arms.base import ArmError, ArmState, Inputs, Stepping
from umirobot_edu.arms.firmware.board import FIRMWARE_RATE_HZ
from umirobot_edu.arms.sim import SimulatedArm

DEADLINE_S = 15.0


def reference_slew(position: list[int], target: list[int], loops: int) -> list[int]:
    """The firmware's update, one loop at a time, from docs/robot-facts.md#firmware-loop-and-line-rate."""
    pos = list(position)
    tgt = [max(-90, min(90, t)) for t in target]
    for _ in range(loops):
        pos = [p + (1 if t > p else -1 if t < p else 0) for p, t in zip(pos, tgt)]
    return pos


@pytest.fixture
def arm():
    a = SimulatedArm(realtime=False)
    yield a
    a.close()


def test_starts_at_zero_with_centred_pots_and_open_inputs(arm):
    s = arm.read()
    assert isinstance(s, ArmState)
    assert s.servo_degrees.tolist() == [0] * 6
    np.testing.assert_array_equal(s.q, np.zeros(5))
    assert s.gripper == 0.0 and s.time == 0.0
    assert s.q.shape == (5,) and s.potentiometers.shape == (6,) and s.digital_inputs.shape == (5,)
    np.testing.assert_allclose(s.potentiometers, 2.5, atol=5.0 / 1023)
    assert s.digital_inputs.tolist() == [1] * 5
    assert arm.target_degrees is None


def test_slews_one_degree_per_loop_toward_the_target(arm):
    target = [10, -20, 3, 0, 45, -90]
    arm.set_targets(np.deg2rad(target[:5]), gripper=np.deg2rad(target[5]))
    assert arm.target_degrees.tolist() == target
    assert arm.read().servo_degrees.tolist() == [0] * 6  # nothing moves before a loop
    previous = [0] * 6
    for k in range(1, 100):
        s = arm.step()
        now = s.servo_degrees.tolist()
        assert now == reference_slew([0] * 6, target, k)
        assert max(abs(a - b) for a, b in zip(now, previous)) <= 1
        previous = now
    assert previous == target
    np.testing.assert_allclose(arm.read().q, np.deg2rad(target[:5]))
    assert arm.read().gripper == pytest.approx(math.radians(-90))


def test_step_advances_simulated_time_by_n_over_rate(arm):
    assert arm.step(0).time == 0.0
    assert arm.step(42).time == pytest.approx(0.5)  # 84 loops a second (our firmware)
    assert arm.step(42).time == pytest.approx(1.0)
    assert arm.loops == 84
    fast = SimulatedArm(realtime=False, rate_hz=100.0)
    assert fast.step(10).time == pytest.approx(0.1)
    fast.close()


def test_reverses_toward_a_new_target_mid_slew(arm):
    arm.set_targets(np.deg2rad([30, 0, 0, 0, 0]))
    arm.step(10)
    arm.set_targets(np.deg2rad([-5, 0, 0, 0, 0]))
    assert arm.step(3).servo_degrees[0] == 7
    assert arm.step(100).servo_degrees[0] == -5


def test_targets_become_integer_degrees(arm):
    q = np.array([0.1, -0.2, 0.3001, 0.0087, -0.0088])  # 5.73, -11.46, 17.19, 0.498, -0.504 deg
    arm.set_targets(q, gripper=0.5)  # 28.65 deg
    expected = [round(math.degrees(v)) for v in [*q, 0.5]]
    assert arm.target_degrees.tolist() == expected == [6, -11, 17, 0, -1, 29]
    s = arm.step(200)
    assert s.servo_degrees.dtype.kind == "i"
    assert s.servo_degrees.tolist() == expected
    np.testing.assert_allclose(s.q, np.deg2rad(expected[:5]))  # whole degrees, in radians


def test_clamped_to_plus_minus_ninety(arm):
    tiny = 1e-10  # within the interface's tolerance: accepted, then clamped like the firmware
    arm.set_targets([math.pi / 2 + tiny, -math.pi / 2 - tiny, 0, 0, 0], gripper=math.pi / 2)
    assert arm.step(500).servo_degrees.tolist() == [90, -90, 0, 0, 0, 90]
    arm._send_degrees(np.array([120, -300, 5, 0, 0, 91]))  # what the firmware does with a raw command
    assert arm.step(500).servo_degrees.tolist() == [90, -90, 5, 0, 0, 90]


def test_gripper_none_keeps_the_previous_gripper_target(arm):
    arm.set_targets([0, 0, 0, 0, 0], gripper=0.2)
    arm.set_targets([0.1, 0, 0, 0, 0])
    assert arm.target_degrees.tolist() == [6, 0, 0, 0, 0, 11]


@pytest.mark.parametrize(
    "q, gripper, message",
    [
        ([0, 0, 0, 0], None, "shape"),
        ([[0] * 5], None, "shape"),
        ([0, 0, np.nan, 0, 0], None, "finite"),
        ([0, 0, 0, 0, 0], float("inf"), "finite"),
        ([0, 2.0, 0, 0, 0], None, "limits"),
        ([0, 0, 0, 0, 0], -1.6, "limits"),
    ],
)
def test_bad_targets_raise_and_change_nothing(arm, q, gripper, message):
    arm.set_targets(np.deg2rad([5, 5, 5, 5, 5]), gripper=np.deg2rad(5))
    with pytest.raises(ValueError, match=message):
        arm.set_targets(q, gripper=gripper)
    assert arm.target_degrees.tolist() == [5] * 6
    assert arm.step(20).servo_degrees.tolist() == [5] * 6


def test_potentiometers_set_from_code_show_after_the_next_loop_quantised(arm):
    volts = [0.0, 1.0, 2.5, 3.3, 4.99, 5.0]
    arm.inputs.set_potentiometers(volts)
    np.testing.assert_allclose(arm.read().potentiometers, 2.5, atol=0.01)  # not sampled yet
    got = arm.step().potentiometers
    counts = [round(v / 5.0 * 1023) for v in volts]  # 10-bit ADC, 5 V reference
    np.testing.assert_allclose(got, [5.0 * c / 1023 for c in counts])
    np.testing.assert_allclose(got, volts, atol=5.0 / 1023 / 2 + 1e-12)
    arm.inputs.set_potentiometer(3, 1.25)
    assert arm.step().potentiometers[3] == pytest.approx(5.0 * 256 / 1023)
    arm.set_potentiometer(0, 5.0)  # the arm's own method is the same thing
    assert arm.step().potentiometers[0] == 5.0


def test_digital_inputs_set_from_code(arm):
    arm.inputs.set_digital_inputs([1, 0, 1, 0, 0])
    assert arm.step().digital_inputs.tolist() == [1, 0, 1, 0, 0]
    arm.inputs.set_digital_inputs([True, True, False, True, True])
    arm.inputs.set_digital_input(4, 0)
    assert arm.step().digital_inputs.tolist() == [1, 1, 0, 1, 0]
    arm.set_digital_inputs([0, 0, 0, 0, 0])
    arm.set_digital_input(1, 1)
    assert arm.step().digital_inputs.tolist() == [0, 1, 0, 0, 0]


def test_capabilities_of_a_stepped_simulation(arm):
    assert isinstance(arm.inputs, Inputs) and isinstance(arm.stepping, Stepping)
    assert arm.stepping.loop_period_s == pytest.approx(1 / FIRMWARE_RATE_HZ)
    assert arm.round_trip_s() is None
    assert arm.description == "simulated arm (stepped)"
    arm.set_targets(np.deg2rad([4, 0, 0, 0, 0]))
    s = arm.stepping.step(3)  # the same loops as arm.step
    assert s.servo_degrees.tolist() == [3, 0, 0, 0, 0, 0] and arm.loops == 3
    assert s.time == pytest.approx(3 * arm.stepping.loop_period_s)
    slow = SimulatedArm(realtime=False, rate_hz=10.0)
    assert slow.stepping.loop_period_s == pytest.approx(0.1)
    slow.close()


def test_capabilities_of_a_realtime_simulation():
    with SimulatedArm(realtime=True) as arm:
        assert arm.stepping is None and isinstance(arm.inputs, Inputs)
        assert arm.description == "simulated arm (real time)"


@pytest.mark.parametrize(
    "volts", [[1.0] * 5, [1.0] * 7, [1, 2, 3, 4, 5, 5.1], [1, 2, 3, 4, -0.1, 0], [0, 0, 0, np.nan, 0, 0]]
)
def test_bad_potentiometer_voltages_raise(arm, volts):
    with pytest.raises(ValueError, match="potentiometer"):
        arm.inputs.set_potentiometers(volts)
    np.testing.assert_allclose(arm.step().potentiometers, 2.5, atol=0.01)


@pytest.mark.parametrize("values", [[1, 1, 1, 1], [1, 1, 1, 1, 2], [1, 1, 0.5, 1, 1], ["a"] * 5])
def test_bad_digital_inputs_raise(arm, values):
    with pytest.raises(ValueError, match="digital inputs"):
        arm.inputs.set_digital_inputs(values)
    assert arm.step().digital_inputs.tolist() == [1] * 5


def test_bad_indices_and_step_counts_raise(arm):
    with pytest.raises(ValueError, match="potentiometer index"):
        arm.inputs.set_potentiometer(6, 1.0)
    with pytest.raises(ValueError, match="digital input index"):
        arm.inputs.set_digital_input(-1, 0)
    with pytest.raises(ValueError, match=r"each be 0 \(pressed\) or 1"):
        arm.inputs.set_digital_input(0, 3)
    for n in (-1, 1.5, True):
        with pytest.raises(ValueError, match="whole number"):
            arm.step(n)


def test_closed_arm_raises_arm_error():
    arm = SimulatedArm(realtime=False)
    arm.close()
    arm.close()  # twice is fine
    assert arm.closed
    for call in (
        arm.read,
        lambda: arm.set_targets([0] * 5),
        arm.step,
        lambda: arm.set_potentiometers([1.0] * 6),
        lambda: arm.set_digital_inputs([1] * 5),
        lambda: arm.inputs.set_potentiometer(0, 1.0),
        lambda: arm.inputs.set_digital_input(0, 1),
    ):
        with pytest.raises(ArmError, match="closed"):
            call()


def test_context_manager_closes():
    with connect("sim", realtime=False) as arm:
        assert isinstance(arm, SimulatedArm) and not arm.realtime
        arm.set_targets([0.2, 0, 0, 0, 0])
    assert arm.closed


def test_step_is_refused_in_realtime_mode():
    with SimulatedArm(realtime=True) as arm:
        with pytest.raises(RuntimeError, match="realtime=False"):
            arm.step()


def test_bad_rate_raises():
    for rate in (0, -5, float("nan")):
        with pytest.raises(ValueError, match="rate_hz"):
            SimulatedArm(realtime=False, rate_hz=rate)


# -- real time ------------------------------------------------------------------------------
def sim_threads() -> list[threading.Thread]:
    return [t for t in threading.enumerate() if t.name == "SimulatedArm firmware loop"]


def test_realtime_mode_runs_the_firmware_loop_by_itself():
    before = len(sim_threads())
    arm = connect("sim")  # the default: real time
    try:
        assert arm.realtime and len(sim_threads()) == before + 1
        assert all(t.daemon for t in sim_threads())
        start = arm.read()
        assert arm.wait_for_lines(5, timeout=DEADLINE_S)
        assert arm.loops >= 5 and arm.read().time > start.time
        arm.set_targets(np.deg2rad([20, -10, 0, 0, 0]), gripper=np.deg2rad(7))
        wait_until(lambda: arm.read().servo_degrees.tolist() == [20, -10, 0, 0, 0, 7], "the slew to the target")
        # every loop moved at most one degree: the slew took at least 20 loops since the command
        assert arm.loops >= 25
        arm.inputs.set_potentiometers([0.5] * 6)
        wait_until(lambda: np.allclose(arm.read().potentiometers, 5.0 * 102 / 1023), "the pots")
        assert arm.line_rate_hz > 0 and arm.last_error is None
    finally:
        arm.close()
    assert len(sim_threads()) == before


def test_close_stops_the_thread_and_the_loops():
    arm = SimulatedArm(realtime=True)
    thread = arm._thread
    assert thread.is_alive()
    assert arm.wait_for_lines(2, timeout=DEADLINE_S)
    arm.close()
    assert not thread.is_alive()
    loops = arm.loops
    assert not arm.wait_for_lines(1, timeout=0.3)  # nothing runs any more (returns at once: closed)
    assert arm.loops == loops
    with pytest.raises(ArmError, match="closed"):
        arm.read()


def test_a_dropped_realtime_arm_is_collected_and_its_thread_ends():
    arm = SimulatedArm(realtime=True)
    thread = arm._thread
    ref = weakref.ref(arm)
    del arm
    gc.collect()
    wait_until(lambda: ref() is None and not thread.is_alive(), "the dropped arm's thread to end")


def test_realtime_rate_is_the_firmware_rate_by_default():
    with SimulatedArm(realtime=True) as arm:
        assert arm.rate_hz == FIRMWARE_RATE_HZ == 84.0  # our firmware's measured rate


# -- firmware="original": a kit with the original firmware (docs/robot-facts.md#original-firmware-quirks) ----
def test_original_firmware_slews_like_ours_one_loop_later_at_its_own_rate():
    target = [10, -20, 3, 0, 45, -90]
    with SimulatedArm(realtime=False, firmware="original") as arm:
        assert arm.rate_hz == 75.0 and arm.stepping.loop_period_s == pytest.approx(1 / 75)
        arm.set_targets(np.deg2rad(target[:5]), gripper=np.deg2rad(target[5]))
        for k in range(1, 100):  # the command travels as a line, parsed after the first loop's slew
            assert arm.step().servo_degrees.tolist() == reference_slew([0] * 6, target, k - 1)
        assert arm.read().time == pytest.approx(99 / 75)
        assert "original" in arm.description


def test_original_firmware_in_real_time_reaches_the_target():
    with connect("sim", firmware="original") as arm:
        assert arm.rate_hz == 75.0 and arm.stepping is None
        arm.set_targets(np.deg2rad([30, 0, -30, 0, 0]), gripper=0.0)
        wait_until(lambda: arm.read().servo_degrees.tolist() == [30, 0, -30, 0, 0, 0], "the target", DEADLINE_S)


def test_an_unknown_firmware_is_refused():
    with pytest.raises(ValueError, match="firmware must be one of"):
        SimulatedArm(realtime=False, firmware="orignal")
