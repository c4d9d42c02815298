"""The arm interface: units, checks and dispatch shared by every backend.

References are written from docs/robot-facts.md#joint-limits: ``deg = round(180/pi * q)``,
``V = 5 * counts / 1023``, limits +/-pi/2, servo index 5 = gripper.
"""
from __future__ import annotations

import math
import threading

import numpy as np
import pytest

from umirobot_edu import Arm, ArmError, ArmState, connect
from umirobot_edu.arms.base import counts_to_volts, targets_to_degrees, volts_to_counts
from umirobot_edu.arms.sim import SimulatedArm
from state_checks import assert_states_cannot_be_corrupted


class RecordingArm(Arm):
    """The smallest backend: records what the interface sends."""

    def __init__(self):
        super().__init__()
        self.sent = []
        self.closes = 0

    def _send_degrees(self, degrees):
        self.sent.append(np.asarray(degrees).tolist())

    def read(self):
        self._check_open()
        return ArmState.from_firmware([0] * 6, [0] * 6, [1] * 5, 0.0)

    def _close(self):
        self.closes += 1


def test_counts_and_volts():
    np.testing.assert_allclose(counts_to_volts([0, 1023, 512]), [0.0, 5.0, 5.0 * 512 / 1023])
    assert volts_to_counts([0.0, 5.0, 2.5, 1.0]).tolist() == [0, 1023, 512, 205]  # round(1.0 * 1023 / 5) = 205
    assert volts_to_counts([-1.0, 7.0]).tolist() == [0, 1023]  # the ADC saturates
    counts = np.arange(1024)
    assert volts_to_counts(counts_to_volts(counts)).tolist() == counts.tolist()
    with pytest.raises(ValueError, match="finite"):
        volts_to_counts([np.nan])


def test_targets_to_degrees_rounds_and_puts_the_gripper_last():
    q = [0.1, -0.2, math.pi / 2, -math.pi / 2, 0.0]
    deg = targets_to_degrees(q, 0.5)
    assert deg.dtype.kind == "i"
    assert deg.tolist() == [round(math.degrees(v)) for v in [*q, 0.5]] == [6, -11, 90, -90, 0, 29]


@pytest.mark.parametrize(
    "q, gripper, message",
    [
        ([0] * 4, 0.0, r"shape \(5,\)"),
        ([0] * 6, 0.0, r"shape \(5,\)"),
        ([0, 0, float("nan"), 0, 0], 0.0, "finite"),
        ([0] * 5, float("-inf"), "finite"),
        ([0, 0, 0, 1.58, 0], 0.0, "q3=1.5800"),
        ([0] * 5, 2.0, "gripper=2.0000"),
        (["1", 0, 0, 0, 0], 0.0, r"real numbers.*'1'"),  # never converted from text
        ([True, 0, 0, 0, 0], 0.0, "real numbers.*True"),  # nor from a bool
        ([0, 0, 0, 0, np.bool_(False)], 0.0, "real numbers"),
        (np.array([True] * 5), 0.0, "dtype bool"),
        (np.array(["0"] * 5), 0.0, "dtype <U1"),
        ([0] * 5, "0.5", "gripper target must be real numbers"),
        ([0] * 5, True, "gripper target must be real numbers"),
        ([0, None, 0, 0, 0], 0.0, "None"),
    ],
)
def test_targets_to_degrees_refuses_bad_targets(q, gripper, message):
    with pytest.raises(ValueError, match=message):
        targets_to_degrees(q, gripper)


def test_arm_state_from_firmware_units():
    s = ArmState.from_firmware([10, -20, 30, -40, 50, 90], [0, 1023, 512, 1, 2, 3], [1, 0, 1, 0, 1], 12.5)
    np.testing.assert_allclose(s.q, np.deg2rad([10, -20, 30, -40, 50]))
    assert s.gripper == pytest.approx(math.pi / 2)
    np.testing.assert_allclose(s.potentiometers[:3], [0.0, 5.0, 5.0 * 512 / 1023])
    assert s.digital_inputs.tolist() == [1, 0, 1, 0, 1] and s.time == 12.5
    assert s.servo_degrees.tolist() == [10, -20, 30, -40, 50, 90]


def test_set_targets_sends_checked_degrees_and_remembers_them():
    arm = RecordingArm()
    assert arm.target_degrees is None and arm.line_rate_hz is None and arm.last_error is None
    arm.set_targets([0.1, 0, 0, 0, 0], gripper=0.2)
    arm.set_targets([0, 0.1, 0, 0, 0])  # gripper None: keep 0.2 rad
    assert arm.sent == [[6, 0, 0, 0, 0, 11], [0, 6, 0, 0, 0, 11]]
    assert arm.target_degrees.tolist() == [0, 6, 0, 0, 0, 11]
    copy = arm.target_degrees
    copy[0] = 77
    assert arm.target_degrees[0] == 0  # a copy: the caller cannot change the record
    with pytest.raises(ValueError):
        arm.set_targets([0, 0, 0, 0, 9])
    assert len(arm.sent) == 2 and arm.target_degrees.tolist() == [0, 6, 0, 0, 0, 11]


def test_close_once_and_closed_errors_and_context_manager():
    with RecordingArm() as arm:
        pass
    assert arm.closed and arm.closes == 1
    arm.close()
    assert arm.closes == 1
    with pytest.raises(ArmError, match="closed"):
        arm.set_targets([0] * 5)
    with pytest.raises(ArmError, match="closed"):
        arm.read()


def test_connect_dispatch():
    arm = connect("sim", realtime=False)
    assert isinstance(arm, SimulatedArm)
    arm.close()
    for bad in ("", None, 3):
        with pytest.raises(ValueError, match="target string"):
            connect(bad)
    with pytest.raises(ArmError, match="cannot open the serial port"):
        connect("/dev/umirobot-no-such-port")


def test_capabilities_default_to_none_and_inputs_set_all_one_by_one():
    from umirobot_edu.arms.base import Inputs

    arm = RecordingArm()
    assert arm.inputs is None and arm.stepping is None and arm.round_trip_s() is None
    assert arm.description == "RecordingArm"

    class Pins(Inputs):
        def __init__(self):
            self.calls = []

        def set_potentiometer(self, index, volts):
            self.calls.append(("pot", index, volts))

        def set_digital_input(self, index, value):
            if value not in (0, 1):
                raise ValueError(f"digital input must be 0 or 1, got {value!r}")
            self.calls.append(("din", index, value))

    pins = Pins()
    pins.set_potentiometers([0, 1, 2, 3, 4, 5])
    pins.set_digital_inputs([1, 0, 1, 0, 1])
    assert pins.calls == [("pot", i, float(i)) for i in range(6)] + [("din", i, (i + 1) % 2) for i in range(5)]
    with pytest.raises(ValueError, match="expected 6 potentiometer"):
        pins.set_potentiometers([1.0] * 5)
    with pytest.raises(ValueError, match="0 or 1, got 0.5"):  # not truncated to 0 on the way
        pins.set_digital_inputs([1, 1, 0.5, 1, 1])


@pytest.mark.parametrize("realtime", [False, True])
def test_a_simulated_reading_cannot_be_changed_under_another_caller(realtime):
    """The simulator hands every caller its cached last reading: it must be read-only, as the hardware's are."""
    with SimulatedArm(realtime=realtime) as arm:
        assert_states_cannot_be_corrupted(arm)
        shared = arm.read()
        if arm.read() is shared:  # the same object: a write through it would reach the other caller
            assert not shared.q.flags.writeable
        assert arm.read().q.tolist() == [0.0] * 5 and arm.read().servo_degrees.tolist() == [0] * 6


def test_a_state_built_from_writable_arrays_keeps_its_own_read_only_copies():
    q = np.zeros(5)
    state = ArmState(q=q, gripper=0.0, potentiometers=np.zeros(6), digital_inputs=np.ones(5, dtype=int),
                     time=0.0, servo_degrees=np.zeros(6, dtype=int))
    q[0] = 0.5  # the caller's array changes later: the state does not
    assert state.q[0] == 0.0 and not state.q.flags.writeable


class TracedLock:
    """An RLock that records who asked for it while another held it."""

    def __init__(self):
        self._lock, self.events = threading.RLock(), []

    def __enter__(self):
        if not self._lock.acquire(blocking=False):
            self.events.append(("waited", threading.current_thread().name))
            self._lock.acquire()
        return self

    def __exit__(self, *exc):
        self._lock.release()


def test_set_targets_from_two_threads_is_one_command_at_a_time():
    """The loop, the panel and the e-stop call set_targets from their own threads: the check, the send and
    the record of the last target happen under one lock, so target_degrees is always the last one sent."""
    entered, release = threading.Event(), threading.Event()

    class SlowSend(RecordingArm):
        def _send_degrees(self, degrees):
            super()._send_degrees(degrees)
            if len(self.sent) == 1:  # the first send stalls (a slow serial write) until released
                entered.set()
                release.wait(30)

    arm = SlowSend()
    arm._command_lock = traced = TracedLock()
    first = threading.Thread(target=arm.set_targets, args=([0.1, 0, 0, 0, 0],), name="loop")
    first.start()
    assert entered.wait(30)
    second = threading.Thread(target=arm.set_targets, args=([0.2, 0, 0, 0, 0], 0.3), name="panel")
    second.start()
    while not traced.events and second.is_alive():  # wait for the panel to reach the lock (a condition)
        second.join(0.001)
    assert traced.events == [("waited", "panel")] and len(arm.sent) == 1  # it waited; nothing interleaved
    release.set()
    first.join(30)
    second.join(30)
    assert arm.sent == [[6, 0, 0, 0, 0, 0], [11, 0, 0, 0, 0, 17]]
    assert arm.target_degrees.tolist() == arm.sent[-1]
