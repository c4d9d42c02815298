"""The control panel's logic, without a browser.

Widgets are driven the way the browser drives them (setting a slider's
``value``, ``Button.click()``) and through the panel's methods. Arms are
stepped simulations unless a test is about the refresh thread; waits are on
conditions with generous deadlines, never timing thresholds.
"""
from __future__ import annotations

import threading
from pathlib import Path

import numpy as np
import pytest
from waiting import wait_until

from umirobot_edu import UMIRobot
from umirobot_edu.arms.base import Arm, ArmError, ArmState, Inputs
from umirobot_edu.arms.sim import SimulatedArm
from umirobot_edu.maths.description import GRASP_POINT_IN_FLANGE_M, TABLE_TOP_Z_M
from umirobot_edu.teleop.limits import TABLE_GUARD_Z_M
from umirobot_edu.ui.panel import ControlPanel, EmergencyStopActive
from umirobot_edu.ui.sliders import slider_targets_above


class RecordingViewer:
    """Stands in for umirobot_edu.viz.viewer.Viewer: records what the panel asks of it."""

    def __init__(self):
        self.calls = []

    def follow(self, arm, rate_hz=30):
        self.calls.append(("follow", arm))

    def stop_following(self):
        self.calls.append(("stop_following",))

    def set_target_ghost(self, pose_or_q=None):
        self.calls.append(("ghost", None if pose_or_q is None else np.asarray(pose_or_q)))

    def _repr_html_(self):
        return "<div>viewer</div>"


@pytest.fixture
def arm():
    a = SimulatedArm(realtime=False)
    yield a
    a.close()


@pytest.fixture
def panel(arm):
    p = ControlPanel(arm, refresh_hz=0)
    yield p
    p.close()


def test_not_connected_panel_offers_the_simulated_arm_and_refuses_commands():
    p = ControlPanel(refresh_hz=0)
    try:
        assert ("Simulated arm", "sim") in p.source.options
        assert p.status_text.startswith("not connected")
        assert all(s.disabled for s in p.joint_sliders) and p.disconnect_button.disabled
        with pytest.raises(ArmError, match="no arm connected"):
            p.set_joint_slider(0, 10)
        with pytest.raises(ArmError, match="no arm connected"):
            p.jog("x", +1)
    finally:
        p.close()


def test_slider_sends_integer_degree_targets(panel, arm):
    assert panel.slider_degrees.tolist() == [0] * 6  # start where the servos are; nothing sent
    assert arm.target_degrees is None
    panel.set_joint_slider(1, 30)
    assert arm.target_degrees.tolist() == [0, 30, 0, 0, 0, 0]
    panel.set_gripper_slider(-45.4)
    assert arm.target_degrees.tolist() == [0, 30, 0, 0, 0, -45]
    # the browser's way: the slider's value changes, the observer sends
    panel.joint_sliders[3].value = -12
    assert arm.target_degrees.tolist() == [0, 30, 0, -12, 0, -45]
    s = arm.step(100)
    assert s.servo_degrees.tolist() == [0, 30, 0, -12, 0, -45]
    np.testing.assert_allclose(s.q, np.deg2rad([0, 30, 0, -12, 0]))
    panel.refresh()
    assert "+30" in panel.servo_readout.value and "-12" in panel.servo_readout.value


def test_bad_slider_input_is_refused(panel, arm):
    with pytest.raises(ValueError, match="-90, 90"):
        panel.set_joint_slider(0, 91)
    with pytest.raises(ValueError, match="slider index"):
        panel.set_joint_slider(6, 0)
    assert arm.target_degrees is None


def test_sliders_start_from_the_arms_existing_target():
    arm = SimulatedArm(realtime=False)
    arm.set_targets(np.deg2rad([5, -6, 7, 0, 0]), gripper=np.deg2rad(20))
    p = ControlPanel(arm, refresh_hz=0)
    try:
        assert p.slider_degrees.tolist() == [5, -6, 7, 0, 0, 20]
        assert arm.target_degrees.tolist() == [5, -6, 7, 0, 0, 20]
    finally:
        p.close()


def test_emergency_stop_holds_the_arm_and_freezes_commands(panel, arm):
    panel.set_joint_slider(0, 60)
    arm.step(10)  # on its way: at 10 degrees
    panel.emergency_stop()
    assert panel.emergency_stopped and "EMERGENCY STOP" in panel.status_text
    assert arm.target_degrees.tolist() == [10, 0, 0, 0, 0, 0]  # held where it was
    assert all(s.disabled for s in panel.joint_sliders)
    assert all(b.disabled for b in panel.jog_buttons.values())
    with pytest.raises(EmergencyStopActive):
        panel.set_joint_slider(0, -30)
    with pytest.raises(EmergencyStopActive):
        panel.jog("z", +1)
    panel.joint_sliders[2].value = 40  # a browser event that slipped through: not sent
    assert arm.target_degrees.tolist() == [10, 0, 0, 0, 0, 0]
    assert arm.step(200).servo_degrees.tolist() == [10, 0, 0, 0, 0, 0]
    panel.release()
    assert not panel.emergency_stopped and not panel.joint_sliders[0].disabled
    assert panel.slider_degrees.tolist() == [10, 0, 0, 0, 0, 0]  # no jump to the old slider values
    assert arm.target_degrees.tolist() == [10, 0, 0, 0, 0, 0]
    panel.set_joint_slider(0, 20)
    assert arm.target_degrees[0] == 20


def test_emergency_stop_toggle_button_does_the_same(panel, arm):
    panel.set_joint_slider(4, -50)
    arm.step(5)
    panel.estop_button.value = True
    assert panel.emergency_stopped and arm.target_degrees.tolist() == [0, 0, 0, 0, -5, 0]
    panel.estop_button.value = False
    assert not panel.emergency_stopped


def test_readouts_show_the_simulated_inputs(panel, arm):
    arm.set_potentiometers([0.0, 1.0, 2.0, 3.0, 4.0, 5.0])
    arm.set_digital_inputs([1, 0, 1, 1, 0])
    arm.step()
    panel.refresh()
    assert [lbl.value for lbl in panel.pot_labels] == ["0.00 V", "1.00 V", "2.00 V", "3.00 V", "4.00 V", "5.00 V"]
    np.testing.assert_allclose([b.value for b in panel.pot_bars], [0, 1, 2, 3, 4, 5], atol=5.0 / 1023)
    assert ["pressed" in lbl.value for lbl in panel.digital_labels] == [False, True, False, False, True]


def test_simulated_input_widgets_drive_the_arm(panel, arm):
    inputs = panel.sim_inputs
    assert inputs is not None and inputs.widget in panel._sim_box.children
    inputs.set_potentiometer(2, 1.25)
    inputs.pot_sliders[5].value = 4.0  # as the browser does
    inputs.press(1)
    s = arm.step()
    assert s.potentiometers[2] == pytest.approx(5.0 * 256 / 1023)
    assert s.potentiometers[5] == pytest.approx(5.0 * 818 / 1023)
    assert s.digital_inputs.tolist() == [1, 0, 1, 1, 1]
    inputs.press(1, False)
    assert arm.step().digital_inputs.tolist() == [1] * 5
    with pytest.raises(ValueError, match="0, 5"):
        inputs.set_potentiometer(0, 6.0)


def test_status_line_reports_connection_rate_and_errors(panel, arm):
    text = panel.status_text
    assert f"connected: {arm.description}" in text and "simulated arm (stepped)" in text
    assert f"{arm.line_rate_hz:.1f} lines/s" in text and "last error: none" in text
    assert "connected" in panel.status.value
    panel.disconnect()
    assert panel.status_text.startswith("not connected") and arm.closed
    with pytest.raises(ArmError):
        panel.connect("/dev/umirobot-no-such-port")
    assert "cannot connect to '/dev/umirobot-no-such-port'" in panel.status_text
    panel.source.options = [*panel.source.options, ("missing", "/dev/umirobot-no-such-port")]
    panel.source.value = "/dev/umirobot-no-such-port"
    panel.connect_button.click()  # a button never raises into the browser: the error is shown
    assert not panel.connected and "no-such-port" in panel.status_text


def test_connect_button_and_disconnect_with_a_realtime_arm():
    p = ControlPanel(refresh_hz=20)
    try:
        p.source.value = "sim"
        p.connect_button.click()
        assert p.connected and isinstance(p.arm, SimulatedArm) and p.arm.realtime
        arm = p.arm
        refresher = p._refresh_thread
        assert refresher.is_alive()
        p.set_joint_slider(2, 15)
        wait_until(lambda: "+15" in p.servo_readout.value, "the refresh thread to show the slewed servo")
        arm.set_potentiometers([1.5] * 6)
        wait_until(lambda: p.pot_labels[0].value == "1.50 V", "the refresh thread to show the pots")
        wait_until(lambda: (arm.line_rate_hz or 0) > 0, "a measured line rate")
        assert "lines/s" in p.status_text
        p.disconnect_button.click()
        assert not p.connected and arm.closed and not refresher.is_alive()
        assert not arm._thread  # the simulation thread was stopped too
        assert all(s.disabled for s in p.joint_sliders) and not p.connect_button.disabled
    finally:
        p.close()
    assert not [t for t in threading.enumerate() if t.name == "ControlPanel refresh" and t.is_alive()]


def test_viewer_follows_the_panels_arm(arm):
    viewer = RecordingViewer()
    p = ControlPanel(arm, viewer=viewer, refresh_hz=0)
    assert viewer.calls == [("follow", arm)]
    p.disconnect()
    assert viewer.calls[-1] == ("stop_following",)
    other = SimulatedArm(realtime=False)
    p.connect(other)
    assert viewer.calls[-1] == ("follow", other)
    p.close()


class StraightLineController:
    """A stand-in controller: u = gain * pinv(Jt) (t_d - t), to test the panel's plumbing."""

    def __init__(self, robot, sampling_time=0.008):
        self.robot, self.sampling_time = robot, sampling_time
        self.calls = 0

    def step(self, q, t_d, r_d):
        self.calls += 1
        jt = np.asarray(self.robot.translation_jacobian(q))[1:, :]  # rows of x, y, z
        return 4.0 * np.linalg.pinv(jt) @ (np.asarray(t_d) - np.asarray(self.robot.fkine(q).translation))


def test_jog_plumbing_integrates_the_controller_and_sends_the_result(panel, arm):
    viewer = RecordingViewer()
    panel.viewer = viewer
    panel._controller = StraightLineController(panel.robot)
    panel.set_joint_slider(1, 20)
    panel.set_joint_slider(2, 30)
    robot = UMIRobot()
    before = np.asarray(robot.fkine(np.deg2rad([0, 20, 30, 0, 0])).translation)
    sent = panel.jog("z", -1, step_m=0.02)
    assert panel._controller.calls > 10
    np.testing.assert_allclose(sent, np.deg2rad(arm.target_degrees[:5]))
    assert arm.target_degrees[5] == 0  # the gripper is not jogged
    assert panel.slider_degrees[:5].tolist() == arm.target_degrees[:5].tolist()
    after = np.asarray(robot.fkine(sent).translation)
    # whole degrees cost up to ~0.5 deg per joint, a few mm at the flange
    np.testing.assert_allclose(after - before, [0, 0, -0.02], atol=0.004)
    assert viewer.calls[-1][0] == "ghost"
    assert "jog -z" in panel.status_text
    with pytest.raises(ValueError, match="axis"):
        panel.jog("w", 1)
    with pytest.raises(ValueError, match="direction"):
        panel.jog("x", 2)
    with pytest.raises(ValueError, match="step"):
        panel.jog("x", 1, step_m=0.5)


@pytest.mark.parametrize("axis, direction", [("x", +1), ("x", -1), ("y", +1), ("z", +1), ("z", -1)])
def test_jog_with_the_qp_controller_moves_along_the_axis(arm, axis, direction):
    p = ControlPanel(arm, refresh_hz=0, jog_step_m=0.01)
    try:
        p.set_joint_slider(1, 25)
        p.set_joint_slider(2, 40)
        robot = UMIRobot()
        q0 = np.deg2rad(p.slider_degrees[:5].astype(float))
        before = np.asarray(robot.fkine(q0).translation)
        p.jog_buttons[(axis, direction)].click()  # the browser's way
        assert "last error: none" in p.status_text, p.status_text
        sent = np.deg2rad(arm.target_degrees[:5].astype(float))
        assert robot.within_limits(sent)
        moved = np.asarray(robot.fkine(sent).translation) - before
        expected = direction * 0.01 * np.eye(3)["xyz".index(axis)]
        np.testing.assert_allclose(moved, expected, atol=0.004)
        assert moved @ expected > 0.5 * 0.01**2
    finally:
        p.close()


class RecordingInputs(Inputs):
    """An ``arm.inputs`` that records what is set (as the emulated UNO's would take it)."""

    def __init__(self):
        self.calls = []

    def set_potentiometer(self, index, volts):
        self.calls.append(("pot", index, volts))

    def set_digital_input(self, index, value):
        self.calls.append(("din", index, value))


class InputsOnlyArm(Arm):
    """Not a SimulatedArm: reads like an arm and offers the inputs capability, nothing else."""

    def __init__(self, inputs=None):
        super().__init__()
        self._inputs = inputs

    def _send_degrees(self, degrees):
        pass

    def read(self):
        return ArmState.from_firmware([0] * 6, [512] * 6, [1] * 5, time=0.0)

    @property
    def inputs(self):
        return self._inputs


def test_any_arm_with_settable_inputs_gets_the_master_device_widgets():
    from umirobot_edu.ui import SimulatedInputs

    arm = InputsOnlyArm(RecordingInputs())
    inputs = SimulatedInputs(arm)
    inputs.set_potentiometer(4, 3.3)
    inputs.press(2)
    inputs.press(2, False)
    assert arm.inputs.calls == [("pot", 4, 3.3), ("din", 2, 0), ("din", 2, 1)]
    with pytest.raises(TypeError, match="no simulated inputs"):
        SimulatedInputs(InputsOnlyArm(None))  # a real kit: its knobs are turned by hand
    with pytest.raises(TypeError, match="no simulated inputs"):
        SimulatedInputs(object())
    panel = ControlPanel(arm, refresh_hz=0)
    try:
        assert panel.sim_inputs is not None and panel.sim_inputs.inputs is arm.inputs
    finally:
        panel.close()
    panel = ControlPanel(InputsOnlyArm(None), refresh_hz=0)
    try:
        assert panel.sim_inputs is None and panel._sim_box.children == ()
        assert "connected: InputsOnlyArm" in panel.status_text  # Arm.description
    finally:
        panel.close()


def test_input_widget_errors_are_shown_not_lost(panel, arm):
    inputs = panel.sim_inputs
    arm.close()
    inputs.pot_sliders[0].value = 1.0
    assert "closed" in inputs.error.value


def test_a_real_viewer_follows_the_panels_arm_and_shows_the_jog_ghost(arm):
    from umirobot_edu.viz.viewer import Viewer

    viewer = Viewer(new_server=True)
    try:
        p = ControlPanel(arm, viewer=viewer, refresh_hz=0)
        assert viewer.following
        p.set_joint_slider(1, 12)
        p.set_gripper_slider(30)
        arm.step(40)
        expected = arm.read()
        wait_until(lambda: np.allclose(viewer.q, expected.q) and np.isclose(viewer.gripper, expected.gripper),
                   "the viewer to draw the arm's state")
        np.testing.assert_allclose(viewer.q, np.deg2rad([0, 12, 0, 0, 0]))
        p.jog("x", +1)  # draws the target as a ghost arm; must not raise
        p.disconnect()
        assert not viewer.following and viewer.follow_error is None
        p.close()
    finally:
        viewer.close()


def test_calibration_tab_follows_the_connection(tmp_path):
    from umirobot_edu.ui.calibration_widget import CalibrationWidget

    panel = ControlPanel(refresh_hz=0, calibration_path=tmp_path / "cal.json")
    try:
        arm = panel.connect("sim")
        assert isinstance(panel.calibration, CalibrationWidget)
        assert panel.calibration.arm is arm
        first = panel.calibration
        panel.disconnect()
        assert panel.calibration is None
        panel.connect("sim")
        assert panel.calibration is not first and panel.calibration.arm is panel.arm
    finally:
        panel.close()


def test_the_emulated_uno_is_offered_only_where_it_can_run():
    from umirobot_edu.arms.firmware.emulator import missing_requirements
    from umirobot_edu.ui.connection import available_targets

    targets = [value for _, value in available_targets()]
    assert targets[0] == "sim"
    assert ("emulated" in targets) == (missing_requirements() is None)


class ConstantController:
    """u = constant: shows the integration step the jog takes."""

    def __init__(self, u, sampling_time):
        self.u, self.sampling_time, self.calls = np.asarray(u, dtype=float), sampling_time, 0

    def step(self, q, t_d, r_d):
        self.calls += 1
        return self.u


def test_jog_integrates_at_the_controllers_own_sampling_time():
    from umirobot_edu.ui.jog import jog_configuration

    robot = UMIRobot()
    for T in (0.008, 0.02):
        ctrl = ConstantController([0.0, 0.0, 0.0, 0.0, np.radians(10.0) / T], T)  # 10 degrees per step
        q = jog_configuration(robot, ctrl, np.zeros(5), "x", +1, 0.01, max_iterations=3)
        assert ctrl.calls == 3 and np.allclose(np.degrees(q), [0, 0, 0, 0, 30])


def test_jog_never_sends_a_command_outside_the_limits(arm):
    import types

    from umirobot_edu.ui.jog import jog_configuration

    # a controller that pushes every joint hard toward its upper limit
    ctrl = ConstantController(np.full(5, 50.0), 0.008)
    robot = UMIRobot()
    q = jog_configuration(robot, ctrl, np.zeros(5), "z", +1, 0.05)
    assert np.all(q <= robot.q_max) and np.all(q >= robot.q_min)
    # a model whose limits are not whole degrees: 1.5 rad = 85.94 deg must not round up to 86
    tight = types.SimpleNamespace(q_min=np.full(5, -1.5), q_max=np.full(5, 1.5), fkine=robot.fkine)
    q = jog_configuration(tight, ctrl, np.zeros(5), "z", +1, 0.05)
    assert np.rint(np.degrees(q)).tolist() == [85] * 5
    p = ControlPanel(arm, refresh_hz=0)
    try:
        p._controller = ctrl
        sent = p.jog("z", +1, step_m=0.05)
        assert np.all(np.abs(sent) <= np.pi / 2) and np.all(np.abs(arm.target_degrees) <= 90)
        assert arm.target_degrees[:5].tolist() == [90] * 5
    finally:
        p.close()


def test_teleoperation_status_line_refreshes_while_the_loop_runs():
    from umirobot_edu.teleop.calibration import Calibration, ChannelCalibration
    from umirobot_edu.teleop.loop import Teleoperation
    from umirobot_edu.teleop.masters import JointSpaceMaster
    from umirobot_edu.ui import teleoperation_status

    full = Calibration(tuple(ChannelCalibration(0.0, 5.0) for _ in range(6)))
    master_arm, follower = SimulatedArm(), SimulatedArm()
    teleop = Teleoperation(master_arm, follower, JointSpaceMaster(full), rate_hz=50)
    with pytest.raises(TypeError, match="Teleoperation"):
        teleoperation_status(object())
    try:
        teleop.start()
        label = teleoperation_status(teleop, refresh_s=0.01)
        assert "running" in label.value
    finally:
        teleop.stop()
    wait_until(lambda: "stopped" in label.value, "the status line to show the stopped loop")
    master_arm.close()
    follower.close()


def test_submit_button_asks_the_page_to_save_and_says_when_it_did_not(tmp_path, monkeypatch):
    from umirobot_edu.ui import submit_button as sb

    notebook = tmp_path / "01_servo_maths.ipynb"
    notebook.write_text("{}")
    uploaded = []
    monkeypatch.setattr(sb, "on_hub", lambda: True)
    monkeypatch.setattr(sb, "submit_notebook", lambda path, assignment: uploaded.append(Path(path).read_text())
                        or {"student": "alice", "time": "2026-12-16T10:00:00Z", "bytes": 2, "late": False})
    button = sb.SubmitButton("01_servo_maths", notebook, save_wait_s=0.3)
    requests = []
    monkeypatch.setattr(button.saver, "send", requests.append)  # no page: nobody saves
    assert button.submit()["student"] == "alice"
    assert requests == [{"type": "save"}] and uploaded == ["{}"]
    assert "did not save" in button.status.value and "Submitted as <b>alice</b>" in button.status.value
    # a page that saves while the button waits: the saved file is uploaded, and nothing is said about it
    monkeypatch.setattr(button.saver, "send", lambda _msg: notebook.write_text('{"saved": 1}'))
    button.save_wait_s = 5.0
    button.submit()
    assert uploaded[-1] == '{"saved": 1}' and "did not save" not in button.status.value
    with pytest.raises(ValueError, match="save_wait_s"):
        sb.SubmitButton("01_servo_maths", notebook, save_wait_s=-1)


# -- the sliders keep the gripper above the table, as the jog does; the ghost shows every target sent --
GUARD_ROBOT = UMIRobot()
#: the issue's configuration: the middle of the fingers 22 mm under the table top
UNDER_THE_TABLE_DEG = [45, 30, -40, 0, 60]


def fingers_z(deg) -> float:
    """Height (m) of the middle of the default gripper's fingers for joint targets ``deg``."""
    T = GUARD_ROBOT.fkine(np.deg2rad(np.asarray(deg, dtype=float))).as_matrix()
    return float((T @ np.array([*GRASP_POINT_IN_FLANGE_M, 1.0]))[2])


def flange_z(deg) -> float:
    """Height (m) of the flange, the point the table guard keeps above its plane."""
    return float(np.asarray(GUARD_ROBOT.fkine(np.deg2rad(np.asarray(deg, dtype=float))).translation)[2])


class RecordingArm(SimulatedArm):
    """A stepped simulated arm that keeps every target it is sent (degrees)."""

    def __init__(self):
        super().__init__(realtime=False)
        self.sent = []

    def set_targets(self, q, gripper=None):
        super().set_targets(q, gripper=gripper)
        self.sent.append(self.target_degrees.copy())


@pytest.fixture
def recording_arm():
    a = RecordingArm()
    yield a
    a.close()


def test_the_issues_configuration_is_under_the_table():
    assert fingers_z(UNDER_THE_TABLE_DEG) == pytest.approx(-0.0705, abs=5e-4)
    assert fingers_z(UNDER_THE_TABLE_DEG) < TABLE_TOP_Z_M


@pytest.mark.parametrize("how", ["method", "browser"])
def test_sliders_cannot_put_the_fingers_under_the_table(recording_arm, how):
    arm = recording_arm
    panel = ControlPanel(arm, refresh_hz=0)
    try:
        held = []
        for index, deg in enumerate(UNDER_THE_TABLE_DEG):
            if how == "method":
                panel.set_joint_slider(index, deg)
            else:  # dragging the slider or typing into its readout sets its value
                panel.joint_sliders[index].value = deg
            sent = arm.target_degrees[:5]
            assert panel.slider_degrees[:5].tolist() == sent.tolist()  # the sliders show what was sent
            if sent[index] != deg:  # held at the table: the status line says where and why
                held.append(index)
                text = panel.status_text
                assert f"q{index}" in text and f"held at {int(sent[index])} deg (asked {deg})" in text, text
                assert "table guard" in text, text
                # it stopped at the table, not short of it: one degree further would cross the guard
                further = sent.copy()
                further[index] += np.sign(deg - sent[index])
                assert flange_z(further) < TABLE_GUARD_Z_M
        assert held, f"nothing was held: {arm.target_degrees.tolist()}"
        assert arm.target_degrees[:5].tolist() != UNDER_THE_TABLE_DEG
        for target in arm.sent:
            assert fingers_z(target[:5]) >= TABLE_TOP_Z_M - 1e-9, f"sent {target.tolist()}: fingers under the table"
        # a move away from the table is sent as asked, and the message goes
        panel.set_joint_slider(1, 0)
        assert arm.target_degrees[1] == 0 and "held at" not in panel.status_text
    finally:
        panel.close()


def test_without_a_table_guard_the_sliders_go_anywhere(recording_arm):
    arm = recording_arm
    panel = ControlPanel(arm, refresh_hz=0, table_guard_z_m=None)
    try:
        for index, deg in enumerate(UNDER_THE_TABLE_DEG):
            panel.set_joint_slider(index, deg)
        assert arm.target_degrees[:5].tolist() == UNDER_THE_TABLE_DEG
    finally:
        panel.close()


def test_from_under_the_table_the_sliders_only_lift(recording_arm):
    arm = recording_arm
    arm.set_targets(np.deg2rad(UNDER_THE_TABLE_DEG), gripper=0.0)  # e.g. set by code before the panel
    panel = ControlPanel(arm, refresh_hz=0)
    try:
        assert panel.slider_degrees[:5].tolist() == UNDER_THE_TABLE_DEG
        start = flange_z(UNDER_THE_TABLE_DEG)
        panel.set_joint_slider(1, 40)  # further down: refused, the slider goes back
        assert flange_z(arm.target_degrees[:5]) >= start - 1e-9
        assert panel.slider_degrees[1] == arm.target_degrees[1] == 30
        assert "held at 30 deg (asked 40)" in panel.status_text
        panel.set_joint_slider(1, 0)  # up, toward safety: sent
        assert arm.target_degrees[1] == 0 and flange_z(arm.target_degrees[:5]) > start
    finally:
        panel.close()


def test_the_ghost_follows_every_target_the_panel_sends(recording_arm):
    arm = recording_arm
    viewer = RecordingViewer()
    panel = ControlPanel(arm, viewer=viewer, refresh_hz=0)

    def ghosts():
        return [args[0] for name, *args in viewer.calls if name == "ghost" and args[0] is not None]
    try:
        panel.joint_sliders[0].value = -25  # what typing -25 into the readout does
        np.testing.assert_allclose(ghosts()[-1], np.deg2rad([-25, 0, 0, 0, 0]))
        panel.set_joint_slider(1, 20)
        np.testing.assert_allclose(ghosts()[-1], np.deg2rad([-25, 20, 0, 0, 0]))
        # a held target: the ghost shows what was sent, not what was asked
        for index, deg in enumerate(UNDER_THE_TABLE_DEG):
            panel.joint_sliders[index].value = deg
        np.testing.assert_allclose(ghosts()[-1], np.deg2rad(arm.target_degrees[:5]))
        assert len(ghosts()) == len(arm.sent)  # one ghost per target sent
    finally:
        panel.close()


def test_the_ghost_goes_once_the_arm_is_at_its_target(recording_arm):
    """It shows where the arm is going; drawn over the arm that got there it would only tint it."""
    arm = recording_arm
    viewer = RecordingViewer()
    panel = ControlPanel(arm, viewer=viewer, refresh_hz=0)
    try:
        panel.set_joint_slider(0, 30)
        assert viewer.calls[-1][0] == "ghost" and viewer.calls[-1][1] is not None
        panel.refresh()  # not there yet: the ghost stays
        assert viewer.calls[-1][1] is not None
        arm.stepping.step(200)  # one degree per firmware cycle: there long before
        panel.refresh()
        assert viewer.calls[-1] == ("ghost", None)
        calls = len(viewer.calls)
        panel.refresh()  # hidden once, not at every refresh
        assert len(viewer.calls) == calls
    finally:
        panel.close()


def test_slider_targets_above_checks_its_input():
    with pytest.raises(ValueError, match="5 joint angles"):
        slider_targets_above(GUARD_ROBOT, [0, 0, 0], [0, 0, 0, 0, 0], TABLE_GUARD_Z_M)
    same, message = slider_targets_above(GUARD_ROBOT, [0] * 5, [10, 0, 0, 0, 0], TABLE_GUARD_Z_M)
    assert same.tolist() == [10, 0, 0, 0, 0] and message is None
