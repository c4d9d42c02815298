"""The emergency stop and the table guard (issue 16 item 8).

The latch (``umirobot_edu.teleop.estop``) on its own; the teleoperation loop
and the control panel obeying it, from the STOP button, the keyboard stop box
and a master-device button; releasing without a jump; the flange kept above
the table by the panel's jog and the task-space master by default. Arms are
stepped simulations; the one background-loop test waits on conditions.
"""
from __future__ import annotations

import numpy as np
import pytest

from umirobot_edu import UMIRobot
from umirobot_edu.arms.sim import SimulatedArm
from umirobot_edu.maths.description import GRASP_OFFSET_M, TABLE_TOP_Z_M
from umirobot_edu.teleop.calibration import Calibration, ChannelCalibration
from umirobot_edu.teleop.estop import EmergencyStop, EmergencyStopPressed
from umirobot_edu.teleop.limits import TABLE_GUARD_Z_M, TABLE_MARGIN_M, guard_table
from umirobot_edu.teleop.loop import RESUME_RATE_RAD_S, Teleoperation
from umirobot_edu.teleop.masters import JointSpaceMaster, TaskSpaceMaster
from umirobot_edu.ui.estop import STOP_LABEL, STOPPED_LABEL
from umirobot_edu.ui.jog import whole_degrees_above
from umirobot_edu.ui.panel import ControlPanel, EmergencyStopActive
from waiting import wait_until

FULL = Calibration(tuple(ChannelCalibration(0.0, 5.0) for _ in range(6)))
#: a pose with the gripper pointing down at the table, the flange ~6 cm above the base frame
LOW_Q_DEG = [0, -6, -22, 0, -74]


class Sends:
    """Counts (and keeps) every ``set_targets`` an arm receives."""

    def __init__(self, arm):
        self.arm, self.calls = arm, []
        inner = arm.set_targets

        def set_targets(q, gripper=None):
            self.calls.append((np.array(q, dtype=float), gripper))
            return inner(q, gripper=gripper) if gripper is not None else inner(q)

        arm.set_targets = set_targets


def knob_volts(z):
    return [5.0 * v for v in z]


def flange_z(robot, q) -> float:
    return float(np.asarray(robot.fkine(np.asarray(q, dtype=float)).translation)[2])


# -- the latch ------------------------------------------------------------------------------
def test_latch_engages_once_and_stays_until_released():
    calls = []
    stop = EmergencyStop(on_engage=lambda reason: calls.append(("engage", reason)),
                         on_release=lambda: calls.append(("release",)))
    assert not stop.engaged and stop.reason is None
    assert stop.engage("test") is True
    assert stop.engage("again") is False  # already engaged: listeners not called again
    assert stop.engaged and stop.reason == "test" and stop.engage_count == 1
    stop.release()
    stop.release()  # releasing a released stop is harmless
    assert not stop.engaged and stop.reason is None
    assert calls == [("engage", "test"), ("release",)]
    assert "released" in repr(stop) and "no stop button" in repr(stop)


@pytest.mark.parametrize("bad", [5, -1, True, "1", 1.0])
def test_latch_refuses_a_digital_input_that_does_not_exist(bad):
    with pytest.raises(ValueError, match="digital input 0..4"):
        EmergencyStop(digital_input=bad)


def test_master_button_engages_the_latch_pressed_reads_zero():
    arm = SimulatedArm(realtime=False)
    stop = EmergencyStop(digital_input=3)
    assert stop.watch(arm.read()) is False  # pull-ups: released (and unconnected) inputs read 1
    arm.set_digital_input(3, 0)
    arm.step(1)
    assert stop.watch(arm.read()) is True and "digital input 3" in stop.reason
    with pytest.raises(EmergencyStopPressed, match="still pressed"):
        stop.release()  # not while the button is held
    arm.set_digital_input(3, 1)
    arm.step(1)
    assert stop.watch(arm.read()) is True  # a latch: letting go does not release it
    stop.release()
    assert not stop.engaged
    # another button, or no button configured: never engages
    arm.set_digital_input(2, 0)
    arm.step(1)
    assert not stop.watch(arm.read()) and not EmergencyStop().watch(arm.read())


def test_a_failing_listener_does_not_keep_the_stop_from_engaging():
    def broken(reason):
        raise RuntimeError("listener broke")

    seen = []
    stop = EmergencyStop(on_engage=broken)
    stop.add_listener(on_engage=seen.append)
    stop.engage("x")
    assert stop.engaged and seen == ["x"]
    assert str(stop.listener_errors[-1][1]) == "listener broke"
    with pytest.raises(TypeError, match="callable"):
        stop.add_listener(on_engage="not a function")


# -- the teleoperation loop ---------------------------------------------------------------------
def joint_teleop(**options):
    master_arm, follower = SimulatedArm(realtime=False), SimulatedArm(realtime=False)
    teleop = Teleoperation(master_arm, follower, JointSpaceMaster(FULL, deadband=0.0, cutoff_hz=None),
                           rate_hz=50, **options)
    return master_arm, follower, teleop


def test_loop_holds_the_follower_at_its_reported_pose_and_sends_nothing_else():
    master_arm, follower, teleop = joint_teleop()
    master_arm.set_potentiometers(knob_volts([0.9, 0.5, 0.5, 0.5, 0.5, 0.5]))  # joint 0 to +72 degrees
    teleop.run_steps(10)  # on its way (the firmware slews 1 degree per loop)
    moving = follower.read().servo_degrees[0]
    assert 10 < moving < 70
    sends = Sends(follower)
    teleop.estop.engage("test")  # engaging sends the hold at once, not at the next step
    assert len(sends.calls) == 1
    held = follower.read()
    assert np.allclose(sends.calls[0][0], held.q) and sends.calls[0][1] == held.gripper
    master_arm.set_potentiometers(knob_volts([0.1, 0.2, 0.8, 0.3, 0.7, 0.2]))  # the knobs keep turning
    teleop.run_steps(100)
    assert len(sends.calls) == 1  # nothing after the hold
    assert follower.read().servo_degrees.tolist() == held.servo_degrees.tolist()  # the arm stopped there
    assert np.allclose(teleop.last_target[0], held.q)
    assert "EMERGENCY STOP" in teleop.status()


def test_a_button_of_the_master_device_stops_the_loop():
    master_arm, follower, teleop = joint_teleop(estop=EmergencyStop(digital_input=4))
    master_arm.set_potentiometers(knob_volts([0.1, 0.5, 0.5, 0.5, 0.5, 0.5]))
    teleop.run_steps(5)
    sends = Sends(follower)
    master_arm.set_digital_input(4, 0)  # the student hits the stop button
    teleop.run_steps(3)  # the loop advances the firmware, reads the button, holds
    assert teleop.estop.engaged and "digital input 4" in teleop.estop.reason
    assert len(sends.calls) <= 2  # at most the step before the button was seen, then the hold
    hold = sends.calls[-1][0]
    teleop.run_steps(50)
    assert np.allclose(sends.calls[-1][0], hold) and len(sends.calls) <= 2
    assert np.allclose(follower.read().q, hold)


def test_release_resumes_from_the_reported_pose_without_a_jump():
    master_arm, follower, teleop = joint_teleop()
    master_arm.set_potentiometers(knob_volts([0.5] * 6))
    teleop.run_steps(20)
    teleop.estop.engage("test")
    held = follower.read().q.copy()
    master_arm.set_potentiometers(knob_volts([0.95, 0.1, 0.9, 0.5, 0.5, 0.5]))  # turned far while stopped
    teleop.run_steps(10)
    teleop.estop.release()
    sends = Sends(follower)
    dt = 1 / 50
    teleop.run_steps(200)
    targets = np.array([c[0] for c in sends.calls])
    first = targets[0]
    # the first target after the release is within one ramp step of where the arm was held
    assert np.max(np.abs(first - held)) <= RESUME_RATE_RAD_S * dt + 1e-9
    # and every later one within one ramp step of the one before: no jump, no lunge
    assert np.max(np.abs(np.diff(targets, axis=0))) <= RESUME_RATE_RAD_S * dt + 1e-9
    # until it has caught up with the master; then it follows the knobs exactly
    wanted = teleop.safe_target(*teleop.master.update(master_arm.read(), 0.0))[0]
    assert np.allclose(targets[-1], wanted)


def test_task_space_master_resumes_from_the_reported_pose():
    robot = UMIRobot()
    master_arm, follower = SimulatedArm(realtime=False), SimulatedArm(realtime=False)
    master = TaskSpaceMaster(FULL, robot=robot, deadband=0.0, gripper_button=None)
    teleop = Teleoperation(master_arm, follower, master, rate_hz=50)
    master_arm.set_potentiometers(knob_volts([0.5] * 6))
    teleop.run_steps(50)
    teleop.estop.engage("test")
    master_arm.set_potentiometers(knob_volts([0.9, 0.5, 0.1, 0.5, 0.5, 0.5]))
    teleop.run_steps(25)
    held = follower.read().q.copy()
    teleop.estop.release()
    q, _ = teleop.step()
    assert np.max(np.abs(q - held)) <= RESUME_RATE_RAD_S / 50 + 1e-9
    assert np.allclose(master.q_d, held, atol=0.05)  # the master's own target restarted from the arm too


def test_the_background_loop_obeys_a_stop_from_another_thread():
    master_arm, follower, teleop = joint_teleop()
    master_arm.set_potentiometers(knob_volts([0.8, 0.5, 0.5, 0.5, 0.5, 0.5]))
    sends = Sends(follower)
    with teleop:
        wait_until(lambda: teleop.steps > 20, "the loop to run 20 steps")
        teleop.estop.engage("from the notebook")  # returns once the hold has been sent
        n_sent, n_steps = len(sends.calls), teleop.steps
        wait_until(lambda: teleop.steps > n_steps + 20, "20 more steps while stopped")
    assert len(sends.calls) == n_sent > 20  # nothing after the hold
    assert np.allclose(sends.calls[-1][0], follower.read().q)  # and the hold was the arm's own pose


# -- the panel -------------------------------------------------------------------------------------
@pytest.fixture
def arm():
    a = SimulatedArm(realtime=False)
    yield a
    a.close()


def test_stop_button_is_big_red_and_shows_the_latch(arm):
    panel = ControlPanel(arm, refresh_hz=0)
    try:
        b = panel.estop_button
        assert b.button_style == "danger" and b.description == STOP_LABEL and "umirobot-estop" in b._dom_classes
        panel.emergency_stop()
        assert b.value is True and b.description == STOPPED_LABEL
        panel.release()
        assert b.value is False and b.description == STOP_LABEL
    finally:
        panel.close()


def test_keyboard_stop_box_engages_on_any_key_and_never_releases(arm):
    panel = ControlPanel(arm, refresh_hz=0)
    try:
        panel.set_joint_slider(0, 60)
        arm.step(10)
        panel.stop_controls.press_key("s")  # what typing "s" into the focused box does
        assert panel.emergency_stopped and "keyboard stop box" in panel.estop.reason
        assert panel.stop_key.value == ""  # cleared, ready for the next key
        assert arm.target_degrees.tolist() == [10, 0, 0, 0, 0, 0]
        panel.stop_key.value = " "  # another key: still stopped
        assert panel.emergency_stopped and panel.estop_button.value is True
        with pytest.raises(EmergencyStopActive, match="keyboard stop box"):
            panel.set_joint_slider(1, 10)
        panel.estop_button.value = False  # the click that releases
        assert not panel.emergency_stopped
    finally:
        panel.close()


def test_panel_stop_input_engages_at_refresh_and_release_waits_for_the_button(arm):
    panel = ControlPanel(arm, refresh_hz=0, stop_input=4)
    try:
        panel.set_joint_slider(1, -40)
        arm.step(8)
        arm.set_digital_input(4, 0)
        arm.step(1)
        panel.refresh()
        assert panel.emergency_stopped and "digital input 4" in panel.status_text
        assert arm.target_degrees.tolist() == [0, -9, 0, 0, 0, 0]
        panel.estop_button.value = False  # a click while the master's button is still held
        assert panel.emergency_stopped and panel.estop_button.value is True
        assert "still pressed" in panel.status_text
        arm.set_digital_input(4, 1)
        arm.step(1)
        panel.refresh()
        panel.release()
        assert not panel.emergency_stopped
    finally:
        panel.close()
    with pytest.raises(ValueError, match="not both"):
        ControlPanel(refresh_hz=0, estop=EmergencyStop(), stop_input=2)


def test_the_panels_stop_holds_a_teleoperated_follower_and_refuses_the_sliders(arm):
    master_arm = SimulatedArm(realtime=False)
    panel = ControlPanel(arm, refresh_hz=0)
    try:
        teleop = Teleoperation(master_arm, arm, JointSpaceMaster(FULL, deadband=0.0, cutoff_hz=None), estop=panel.estop)
        master_arm.set_potentiometers(knob_volts([0.2, 0.5, 0.5, 0.5, 0.5, 0.5]))
        teleop.run_steps(10)
        panel.estop_button.value = True  # the STOP button
        held = arm.read().servo_degrees.tolist()
        sends = Sends(arm)
        teleop.run_steps(50)
        assert sends.calls == [] and arm.read().servo_degrees.tolist() == held
        with pytest.raises(EmergencyStopActive):
            panel.jog("x", +1)
        panel.estop_button.value = False
        teleop.run_steps(5)
        assert len(sends.calls) == 5  # teleoperation resumed
        assert np.max(np.abs(sends.calls[0][0] - np.radians(held[:5]))) <= RESUME_RATE_RAD_S / 50 + 1e-9
    finally:
        panel.close()
        master_arm.close()


def test_a_stop_during_a_jog_wins_and_the_sliders_show_the_held_pose(arm):
    from umirobot_edu.control.qp import QPController

    panel = ControlPanel(arm, refresh_hz=0)
    try:
        panel.set_joint_slider(0, 30)
        arm.step(12)
        inner = QPController(UMIRobot())

        class StoppedMidway:  # the stop arrives (as from another thread) while the jog computes
            sampling_time = inner.sampling_time
            calls = 0

            def step(self, q, t_d, r_d):
                StoppedMidway.calls += 1
                if StoppedMidway.calls == 5:
                    panel.estop.engage("during the jog")
                return inner.step(q, t_d, r_d)

        panel._controller = StoppedMidway()
        with pytest.raises(EmergencyStopActive, match="during the jog"):
            panel.jog("x", +1)
        assert arm.target_degrees.tolist() == [12, 0, 0, 0, 0, 0]  # the hold, not the jog's result
        assert panel.slider_degrees.tolist() == [12, 0, 0, 0, 0, 0]
    finally:
        panel.close()


# -- the table guard -------------------------------------------------------------------------------
def test_the_guard_is_the_table_top_plus_the_grasp_offset():
    assert TABLE_MARGIN_M == GRASP_OFFSET_M == 0.0585
    assert TABLE_GUARD_Z_M == pytest.approx(TABLE_TOP_Z_M + 0.0585)


def test_guard_table_adds_one_plane_and_refuses_a_controller_without_constraints():
    from umirobot_edu.control.qp import QPController

    ctrl = QPController(UMIRobot())
    c = guard_table(ctrl)
    assert guard_table(ctrl) is c and ctrl.constraints == (c,)  # shared by two users: one row
    TaskSpaceMaster(FULL, controller=ctrl)
    assert ctrl.constraints == (c,)

    class Duck:
        sampling_time = 0.008

        def step(self, q, t_d, r_d):
            return np.zeros(5)

    with pytest.raises(TypeError, match="table_guard_z_m=None"):
        TaskSpaceMaster(FULL, controller=Duck())
    assert TaskSpaceMaster(FULL, controller=Duck(), table_guard_z_m=None).table_guard is None


def low_master(**options):
    return TaskSpaceMaster(FULL, home_q=np.radians(LOW_Q_DEG), translation_range=(0.04, 0.04, 0.08),
                           deadband=0.0, gripper_button=None, **options)


@pytest.mark.parametrize("guarded", [True, False])
def test_task_space_teleoperation_keeps_the_flange_above_the_table_by_default(guarded):
    robot = UMIRobot()
    master = low_master() if guarded else low_master(table_guard_z_m=None)
    master_arm, follower = SimulatedArm(realtime=False), SimulatedArm(realtime=False)
    follower.set_targets(np.radians(LOW_Q_DEG))
    follower.step(100)
    teleop = Teleoperation(master_arm, follower, master, rate_hz=50, record=True)
    # knob z fully down: t_d is 8 cm under the home pose, 3 cm below the guard
    master_arm.set_potentiometers(knob_volts([0.5, 0.5, 0.0, 0.5, 0.5, 0.5]))
    teleop.run_steps(200)
    assert master.t_d[2] < TABLE_GUARD_Z_M - 0.025
    rec = teleop.recorder.recording()
    target_z = np.asarray(robot.fkine(rec.target_q).translation)[:, 2]
    arm_z = np.asarray(robot.fkine(rec.q).translation)[:, 2]
    if guarded:
        assert target_z.min() >= TABLE_GUARD_Z_M - 1e-6  # every target sent
        assert target_z[-1] == pytest.approx(TABLE_GUARD_Z_M, abs=1e-3)  # and it went as low as allowed
        # the arm itself: whole degrees, each servo slewing on its own (1 degree per loop), so its path
        # strays a few millimetres from the targets' (measured: 2.4 mm below), far inside the 58.5 mm margin
        assert arm_z.min() >= TABLE_GUARD_Z_M - 5e-3
    else:
        assert target_z.min() < TABLE_GUARD_Z_M - 0.01  # joint limits alone let it into the table


def test_whole_degrees_keep_the_flange_above_the_plane():
    robot = UMIRobot()
    rng = np.random.default_rng(8)
    nearest_below = 0
    for _ in range(100):
        q = np.radians(rng.uniform(-80, 80, 5))
        z = flange_z(robot, q)
        q_deg = whole_degrees_above(robot, q, z)  # the plane right at the flange
        assert np.allclose(np.degrees(q_deg), np.rint(np.degrees(q_deg)))
        assert np.max(np.abs(np.degrees(q_deg - q))) <= 1.0 + 1e-9  # each joint rounded down or up
        assert flange_z(robot, q_deg) >= z
        nearest_below += flange_z(robot, np.radians(np.rint(np.degrees(q)))) < z
    assert nearest_below > 20  # plain rounding would have gone below the plane in these


@pytest.mark.parametrize("guarded", [True, False])
def test_panel_jog_keeps_the_flange_above_the_table_by_default(arm, guarded):
    robot = UMIRobot()
    panel = ControlPanel(arm, refresh_hz=0, **({} if guarded else {"table_guard_z_m": None}))
    try:
        for i, d in enumerate(LOW_Q_DEG):
            panel.set_joint_slider(i, d)
        zs = []
        for _ in range(4):  # 4 x 2 cm down from 6 cm: the goal ends 2 cm below the base frame
            sent = panel.jog("z", -1, step_m=0.02)
            zs.append(flange_z(robot, sent))
            assert np.allclose(np.radians(arm.target_degrees[:5]), sent)
        if guarded:
            assert min(zs) >= TABLE_GUARD_Z_M  # the whole degrees sent, exactly
            assert zs[-1] == pytest.approx(TABLE_GUARD_Z_M, abs=3e-3)
            assert "held above the table" in panel.status_text
        else:
            assert min(zs) < TABLE_GUARD_Z_M - 0.01
    finally:
        panel.close()
