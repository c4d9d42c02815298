"""Masters (joint and task space), filtering, limits, and the teleoperation loop for every pairing of arms."""
from __future__ import annotations

import math
import threading
import types

import numpy as np
import pytest
from fake_board import PtyBoard

from umirobot_edu.arms import connect
from umirobot_edu.arms.base import Arm, ArmError, ArmState, Inputs, Stepping
from umirobot_edu.arms.sim import SimulatedArm
from umirobot_edu.maths.umirobot import UMIRobot
from umirobot_edu.teleop.calibration import Calibration, ChannelCalibration
from umirobot_edu.teleop.limits import commandable_gripper, commandable_joints
from umirobot_edu.teleop.loop import Teleoperation, TeleoperationError
from umirobot_edu.teleop.masters import InputFilter, JointSpaceMaster, Master, TaskSpaceMaster

HALF_PI = math.pi / 2
FULL = Calibration(tuple(ChannelCalibration(0.0, 5.0) for _ in range(6)))
#: the flange at q = 0 (docs/robot-facts.md#dh-table)
FLANGE_AT_ZERO = np.array([0.16519, 0.0, 0.1058])


class SpyArm(SimulatedArm):
    """A stepped simulated arm that remembers every target it was given."""

    def __init__(self):
        super().__init__(realtime=False)
        self.sent = []

    def set_targets(self, q, gripper=None):
        self.sent.append((np.array(q, dtype=float), gripper))
        super().set_targets(q, gripper)


def expected_degrees(volts, cal=FULL):
    """Independent of the library: q = q_min + (v - v_min)/(v_max - v_min) (q_max - q_min), in degrees."""
    out = []
    for v, c in zip(volts, cal.channels):
        f = min(max((v - c.v_min) / (c.v_max - c.v_min), 0.0), 1.0)
        f = 1 - f if c.inverted else f
        out.append(round(math.degrees(c.q_min + f * (c.q_max - c.q_min))))
    return out


# -- filtering ---------------------------------------------------------------------------
def test_low_pass_step_response_matches_first_order_system():
    f = InputFilter(1, cutoff_hz=2.0, deadband=0.0)
    f([0.0], 0.01)
    dt, out = 0.01, None
    for _ in range(50):
        out = f([1.0], dt)
    expected = 1 - math.exp(-2 * math.pi * 2.0 * 50 * dt)
    assert out[0] == pytest.approx(expected, rel=1e-12)


def test_deadband_holds_jitter_and_follows_larger_moves_continuously():
    f = InputFilter(1, cutoff_hz=None, deadband=0.02)
    f([0.5], 0.01)
    rng = np.random.default_rng(0)
    for x in 0.5 + rng.uniform(-0.019, 0.019, 200):
        assert f([x], 0.01)[0] == 0.5
    assert f([0.6], 0.01)[0] == pytest.approx(0.58)  # follows, lagging by the deadband
    assert f([0.59], 0.01)[0] == pytest.approx(0.58)  # reversal inside the band: holds
    assert f([0.55], 0.01)[0] == pytest.approx(0.57)


def test_filter_rejects_bad_parameters():
    with pytest.raises(ValueError, match="cutoff_hz"):
        InputFilter(6, cutoff_hz=-1)
    with pytest.raises(ValueError, match="deadband"):
        InputFilter(6, deadband=0.7)


# -- joint-space master --------------------------------------------------------------------
def test_joint_space_master_drives_each_servo_from_its_knob():
    master_arm, follower = SimulatedArm(realtime=False), SpyArm()
    volts = [3.75, 2.5, 1.25, 0.0, 5.0, 4.0]
    master_arm.set_potentiometers(volts)
    teleop = Teleoperation(master_arm, follower, JointSpaceMaster(FULL, deadband=0.0), rate_hz=50)
    teleop.run_steps(200)  # 4 s: filter settled, servos slewed (1 degree per loop)
    assert follower.read().servo_degrees.tolist() == expected_degrees(volts)
    assert master_arm.read().servo_degrees.tolist() == [0] * 6  # the master arm is only read
    assert teleop.steps == 200


def test_inverted_channel_and_narrow_sweep():
    cal = FULL.with_inverted(1)
    cal = Calibration(tuple(ChannelCalibration(1.0, 3.0, inverted=c.inverted) if i == 0 else c
                            for i, c in enumerate(cal.channels)))
    master_arm, follower = SimulatedArm(realtime=False), SimulatedArm(realtime=False)
    volts = [2.5, 1.25, 2.5, 2.5, 2.5, 2.5]
    master_arm.set_potentiometers(volts)
    Teleoperation(master_arm, follower, JointSpaceMaster(cal, deadband=0.0)).run_steps(200)
    got = follower.read().servo_degrees.tolist()
    assert got == expected_degrees(master_arm.read().potentiometers, cal)
    assert got[0] == 45 and got[1] == 45


def test_one_board_as_master_and_follower():
    arm = SimulatedArm(realtime=False)
    arm.set_potentiometers([0.0, 5.0, 2.5, 2.5, 2.5, 2.5])
    Teleoperation(arm, arm, JointSpaceMaster(FULL, deadband=0.0)).run_steps(200)
    assert arm.read().servo_degrees.tolist()[:2] == [-90, 90]


class WildMaster(Master):
    """A broken master: targets far outside the limits, then NaN."""

    def __init__(self):
        super().__init__(FULL)
        self.calls = 0

    def update(self, state, dt):
        self.calls += 1
        if self.calls > 3:
            return np.full(5, np.nan), 0.0
        return np.array([5.0, -5.0, 2.0, -2.0, 1.6]), 9.0


def test_follower_never_receives_a_target_outside_its_limits():
    follower = SpyArm()
    teleop = Teleoperation(SimulatedArm(realtime=False), follower, WildMaster())
    teleop.run_steps(3)
    robot = UMIRobot()
    for q, g in follower.sent:
        assert np.all(q >= robot.q_min) and np.all(q <= robot.q_max) and abs(g) <= HALF_PI
    assert follower.sent[-1][0].tolist() == [HALF_PI, -HALF_PI, HALF_PI, -HALF_PI, HALF_PI]
    with pytest.raises(TeleoperationError, match="unusable target"):
        teleop.step()
    assert len(follower.sent) == 3  # the NaN target was not sent


def test_background_loop_surfaces_the_error_that_stopped_it():
    follower = SpyArm()
    teleop = Teleoperation(SimulatedArm(realtime=False), follower, WildMaster(), rate_hz=200)
    teleop.start()
    teleop._thread.join(30)
    assert not teleop.running
    assert "unusable target" in teleop.last_error
    assert "last error" in teleop.status()
    with pytest.raises(TeleoperationError, match="loop stopped.*unusable target"):
        teleop.stop()
    assert "unusable target" in teleop.last_error  # still shown after stop


def test_background_loop_with_two_realtime_simulated_arms():
    master_arm, follower = SimulatedArm(), SimulatedArm()
    master_arm.set_potentiometers([3.75, 2.5, 2.5, 2.5, 2.5, 2.5])
    teleop = Teleoperation(master_arm, follower, JointSpaceMaster(FULL, deadband=0.0), rate_hz=50)
    teleop.start()
    try:
        deadline_lines = 90 * 60
        for _ in range(deadline_lines):
            if follower.read().servo_degrees[0] == 45:
                break
            follower.wait_for_lines(1, timeout=1)
        assert follower.read().servo_degrees[0] == 45
        assert teleop.running and teleop.rate > 0 and teleop.latency is None
        assert "running" in repr(teleop) and "local follower" in repr(teleop)
    finally:
        teleop.stop()
    assert not teleop.running
    with pytest.raises(TeleoperationError, match="already running"):
        teleop.start()
        teleop.start()
    teleop.stop()
    master_arm.close()
    follower.close()


class BlockingArm(SimulatedArm):
    """A stepped simulated arm whose set_targets blocks until released: a stalled link, seen from the loop."""

    def __init__(self):
        super().__init__(realtime=False)
        self.entered, self.release = threading.Event(), threading.Event()

    def set_targets(self, q, gripper=None):
        self.entered.set()
        self.release.wait()
        super().set_targets(q, gripper)


def test_stop_keeps_a_loop_that_did_not_stop_and_a_second_loop_on_its_arm_is_refused():
    master_arm, follower = SimulatedArm(realtime=False), BlockingArm()
    first = Teleoperation(master_arm, follower, JointSpaceMaster(FULL), rate_hz=50)
    second = Teleoperation(master_arm, follower, JointSpaceMaster(FULL), rate_hz=50)
    first.start()
    assert follower.entered.wait(30), "the loop never reached the follower"
    with pytest.raises(TeleoperationError, match="did not stop within 0.05 s"):
        first.stop(timeout_s=0.05)  # its thread is blocked in set_targets: kept, not forgotten
    assert first.running
    with pytest.raises(TeleoperationError, match="already driven by another teleoperation loop"):
        second.start()
    follower.release.set()
    first.stop()  # now it stops, and gives the arm up
    assert not first.running
    second.start()
    second.stop()
    other_follower = SimulatedArm(realtime=False)  # a loop on another arm was never refused
    third = Teleoperation(master_arm, other_follower, JointSpaceMaster(FULL), rate_hz=50).start()
    third.stop()
    for arm in (master_arm, follower, other_follower):
        arm.close()


# -- task-space master -------------------------------------------------------------------
class CountingController:
    """Wraps the QP controller and counts its steps."""

    def __init__(self, inner):
        self.inner, self.calls = inner, 0
        self.sampling_time = inner.sampling_time

    def step(self, q, t_d, r_d):
        self.calls += 1
        return self.inner.step(q, t_d, r_d)

    def __getattr__(self, name):  # constraints, keep_above_table (the table guard): the inner controller's
        return getattr(self.inner, name)


def test_task_space_master_moves_the_flange_by_the_knob_offsets():
    from umirobot_edu.control.qp import QPController

    robot = UMIRobot()
    ctrl = CountingController(QPController(robot))
    master = TaskSpaceMaster(FULL, robot=robot, controller=ctrl, translation_range=0.04, deadband=0.0,
                             gripper_button=2, gripper_closed=0.8)
    assert np.allclose(master.t_home, FLANGE_AT_ZERO, atol=1e-6)
    master_arm, follower = SimulatedArm(realtime=False), SimulatedArm(realtime=False)
    # knob 0 at 3/4 -> s = +0.5 -> +2 cm in x; knob 2 at 1/4 -> -2 cm in z; rotation knobs centred
    master_arm.set_potentiometers([3.75, 2.5, 1.25, 2.5, 2.5, 2.5])
    master_arm.set_digital_input(2, 0)  # gripper button pressed
    teleop = Teleoperation(master_arm, follower, master, rate_hz=50)
    teleop.run_steps(250)  # 5 s
    goal = FLANGE_AT_ZERO + [0.02, 0.0, -0.02]
    assert np.allclose(master.t_d, goal, atol=1e-4)
    # alpha = 0.999 favours translation: the integrated target reaches it
    assert np.allclose(robot.fkine(master.q_d).translation, goal, atol=1e-3)
    # the follower drives the same joints, in whole degrees
    assert np.allclose(follower.read().servo_degrees[:5], np.degrees(master.q_d), atol=1.0)
    assert follower.read().servo_degrees[5] == round(math.degrees(0.8))
    # the QP ran once per control period T = 0.008 s of elapsed time (5 s -> 625 steps)
    assert abs(ctrl.calls - 5.0 / 0.008) <= 1
    assert master.controller_steps == ctrl.calls


def test_task_space_rotation_knob_turns_the_orientation():
    from umirobot_edu.maths import quaternion as quat

    master = TaskSpaceMaster(FULL, rotation_range=0.4, deadband=0.0, gripper_button=None)
    z = np.array([0.5, 0.5, 0.5, 0.5, 0.5, 1.0])  # knob 5 full: +0.4 rad about the base z axis
    t_d, r_d = master.desired_pose(z)
    assert np.allclose(t_d, master.t_home)
    expected = quat.hamilton_product(np.array([math.cos(0.2), 0, 0, math.sin(0.2)]), master.r_home)
    assert np.allclose(r_d, expected)


def test_task_space_master_starts_from_the_follower():
    master = TaskSpaceMaster(FULL, deadband=0.0)
    follower = SimulatedArm(realtime=False)
    follower.set_targets([0.2, 0.1, 0, 0, 0])
    follower.step(20)
    teleop = Teleoperation(SimulatedArm(realtime=False), follower, master)
    teleop.step()
    # after one step q_d moved from the follower's pose, not from the home pose
    assert np.allclose(master.q_d[0], follower.read().q[0], atol=0.05)


# -- real boards (fake firmware on a pty) --------------------------------------------------
@pytest.fixture
def board():
    b = PtyBoard(pots=(767, 512, 256, 512, 512, 1023))
    yield b
    b.close()


def test_real_board_as_master_only_with_simulated_follower(board):
    master_arm = connect(board.port, reset_wait=5.0)
    follower = SimulatedArm(realtime=False)
    try:
        teleop = Teleoperation(master_arm, follower, JointSpaceMaster(FULL, deadband=0.0))
        for _ in range(200):
            master_arm.wait_for_lines(1, timeout=5)
            teleop.step(0.02)
        volts = master_arm.read().potentiometers
        assert follower.read().servo_degrees.tolist() == expected_degrees(volts)
        assert board.commands == []  # master only: the board was never commanded
    finally:
        master_arm.close()


def test_real_master_with_real_follower(board):
    follower_board = PtyBoard()
    master_arm = connect(board.port, reset_wait=5.0)
    follower = connect(follower_board.port, reset_wait=5.0)
    try:
        teleop = Teleoperation(master_arm, follower, JointSpaceMaster(FULL, cutoff_hz=None, deadband=0.0))
        teleop.start()
        volts = master_arm.read().potentiometers
        want = expected_degrees(volts)
        follower_board.wait_for(lambda: follower_board.target == want, f"follower target {want}")
        teleop.stop()
        assert follower_board.rejected == [] and board.commands == []
    finally:
        master_arm.close()
        follower.close()
        follower_board.close()


def test_remote_follower_shows_round_trip_latency(board):
    from umirobot_edu.arms.remote.cli import ShareServer

    follower_board = PtyBoard()
    server = ShareServer(follower_board.port, tcp_port=0).start()
    follower = connect(server.url, reset_wait=5.0)
    master_arm = SimulatedArm()
    try:
        teleop = Teleoperation(master_arm, follower, JointSpaceMaster(FULL), probe_interval_s=0.05)
        assert teleop.latency is None
        teleop.start()
        follower_board.wait_for(lambda: len(follower_board.commands) > 5, "commands through the share")
        for _ in range(600):
            if teleop.latency is not None:
                break
            follower_board.wait_lines(1)
        assert teleop.latency is not None and 0 < teleop.latency < 5
        assert "round trip" in teleop.status() and "ms" in teleop.status()
        teleop.stop()
        # the loop asked the follower (the Arm capability); a local arm has no round trip
        assert follower.round_trip_s() is not None
        assert master_arm.round_trip_s() is None
    finally:
        follower.close()
        master_arm.close()
        server.stop()
        follower_board.close()


def test_bad_arguments_are_refused():
    with pytest.raises(TypeError, match="Calibration"):
        JointSpaceMaster({"v_min": 0})
    with pytest.raises(TypeError, match="JointSpaceMaster or TaskSpaceMaster"):
        Teleoperation(SimulatedArm(realtime=False), SimulatedArm(realtime=False), master="joint")
    with pytest.raises(ValueError, match="rate_hz"):
        Teleoperation(SimulatedArm(realtime=False), SimulatedArm(realtime=False), JointSpaceMaster(FULL), rate_hz=0)
    with pytest.raises(ValueError, match="gripper_button"):
        TaskSpaceMaster(FULL, gripper_button=7)
    with pytest.raises(ValueError, match="outside the joint limits"):
        TaskSpaceMaster(FULL, home_q=[3, 0, 0, 0, 0])
    closed = SimulatedArm(realtime=False)
    closed.close()
    with pytest.raises(ArmError):
        Teleoperation(closed, SimulatedArm(realtime=False), JointSpaceMaster(FULL)).step()


def test_gripper_open_and_closed_mean_the_same_to_the_master_and_the_viewer():
    from umirobot_edu.arms.firmware.board import GRIPPER_CLOSED_RAD, GRIPPER_OPEN_RAD
    from umirobot_edu.viz.scene import finger_opening

    assert finger_opening(GRIPPER_OPEN_RAD) > finger_opening(GRIPPER_CLOSED_RAD)
    import inspect

    defaults = inspect.signature(TaskSpaceMaster).parameters
    assert defaults["gripper_open"].default == GRIPPER_OPEN_RAD
    assert defaults["gripper_closed"].default == GRIPPER_CLOSED_RAD


# -- capabilities, not backends ---------------------------------------------------------------
class CountingStepping(Stepping):
    """Simulated time of a :class:`TimedArm`: counts the firmware loops run."""

    def __init__(self, arm, loop_period_s):
        self.arm, self.loop_period_s, self.loops = arm, loop_period_s, 0

    def step(self, n=1):
        self.loops += n
        return self.arm.read()


class TimedArm(Arm):
    """Not a SimulatedArm: an arm that offers only the capabilities (stepping, a round trip)."""

    def __init__(self, loop_period_s=None, round_trip_s=None):
        super().__init__()
        self._stepping = None if loop_period_s is None else CountingStepping(self, loop_period_s)
        self._rtt = round_trip_s

    def _send_degrees(self, degrees):
        pass

    def read(self):
        loops = 0 if self._stepping is None else self._stepping.loops
        period = 0.0 if self._stepping is None else self._stepping.loop_period_s
        degrees = self.target_degrees if self.target_degrees is not None else [0] * 6
        return ArmState.from_firmware(degrees, [512] * 6, [1] * 5, time=loops * period)

    @property
    def stepping(self):
        return self._stepping

    def round_trip_s(self):
        return self._rtt


def test_the_loop_steps_any_arm_with_the_stepping_capability():
    # 50 Hz teleoperation: 0.02 s per step, 2 loops of 0.01 s, 5 loops of 0.004 s
    master_arm, follower = TimedArm(loop_period_s=0.01), TimedArm(loop_period_s=0.004)
    teleop = Teleoperation(master_arm, follower, JointSpaceMaster(FULL), rate_hz=50, record=True)
    teleop.run_steps(50)  # 1 s
    assert master_arm.stepping.loops == 100
    assert follower.stepping.loops == 250  # none lost to rounding
    # a stepped follower stamps the recording with its own (simulated) clock
    assert teleop.recorder.recording().time[-1] == pytest.approx(250 * 0.004)
    Teleoperation(TimedArm(), TimedArm(), JointSpaceMaster(FULL)).run_steps(3)  # wall-clock arms: only read


def test_the_loop_shows_the_round_trip_the_follower_reports():
    follower = TimedArm(round_trip_s=0.0425)
    teleop = Teleoperation(TimedArm(), follower, JointSpaceMaster(FULL), rate_hz=100, probe_interval_s=0.01)
    assert teleop.latency is None
    teleop.start()
    try:
        for _ in range(3000):
            if teleop.latency is not None:
                break
            teleop._stop.wait(0.01)
    finally:
        teleop.stop()
    assert teleop.latency == 0.0425
    assert "round trip 42.5 ms" in teleop.status()


# -- limits -------------------------------------------------------------------------------------
def test_commandable_joints_keep_the_rounded_degrees_inside_the_limits():
    q_min, q_max = np.array([-1.5, -HALF_PI, -0.3]), np.array([1.5, HALF_PI, 0.3])
    # 1.5 rad = 85.94 deg rounds to 86 deg, beyond the limit: pulled back to 85 deg
    out = commandable_joints([2.0, 2.0, 0.2], q_min, q_max)
    assert np.rint(np.degrees(out)).tolist() == [85, 90, round(math.degrees(0.2))]
    assert out[2] == 0.2  # well inside: untouched
    out = commandable_joints([-1.499, -9.0, -0.29999], q_min, q_max)
    assert np.rint(np.degrees(out)).tolist() == [-85, -90, -17]  # -0.3 rad = -17.19 deg rounds inside
    # +/- pi/2 bounds a model with wider limits too (the servos' range)
    assert commandable_joints([3.0], [-3.0], [3.0]).tolist() == [HALF_PI]
    assert commandable_gripper(7.0) == HALF_PI and commandable_gripper(-0.5) == -0.5
    with pytest.raises(ValueError, match="finite"):
        commandable_gripper(float("nan"))


def test_the_follower_never_gets_a_whole_degree_beyond_a_models_limits():
    robot = types.SimpleNamespace(n=5, q_min=np.full(5, -1.5), q_max=np.full(5, 1.5))  # not whole degrees
    follower = SpyArm()
    master_arm = SimulatedArm(realtime=False)
    master_arm.set_potentiometers([5.0, 0.0, 5.0, 0.0, 5.0, 5.0])  # every knob at an end
    teleop = Teleoperation(master_arm, follower, JointSpaceMaster(FULL, deadband=0.0), robot=robot)
    teleop.run_steps(5)
    limit_deg = math.floor(math.degrees(1.5))
    for q, _ in follower.sent:
        assert np.all(np.abs(np.rint(np.degrees(q))) <= limit_deg)
    assert follower.target_degrees[:5].tolist() == [85, -85, 85, -85, 85]


def test_task_space_master_integrates_at_the_controllers_own_sampling_time():
    from umirobot_edu.control.qp import QPController

    robot = UMIRobot()
    ctrl = CountingController(QPController(robot, sampling_time=0.016))
    master = TaskSpaceMaster(FULL, robot=robot, controller=ctrl, deadband=0.0, gripper_button=None)
    master_arm, follower = SimulatedArm(realtime=False), SimulatedArm(realtime=False)
    master_arm.set_potentiometers([3.75, 2.5, 2.5, 2.5, 2.5, 2.5])
    Teleoperation(master_arm, follower, master, rate_hz=50).run_steps(100)  # 2 s
    assert abs(ctrl.calls - 2.0 / 0.016) <= 1
    assert robot.within_limits(master.q_d)


def test_inputs_capability_is_what_a_simulated_board_offers():
    assert isinstance(SimulatedArm(realtime=False).inputs, Inputs)
    assert TimedArm().inputs is None  # like a real kit
