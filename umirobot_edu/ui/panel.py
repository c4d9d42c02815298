"""The control panel: drive any UMIRobot arm from a notebook cell (ipywidgets).

Put ``ControlPanel()`` (or ``ControlPanel(connect("sim"), viewer)``) last in a
cell to show it. It offers:

* a choice of arm (:mod:`~umirobot_edu.ui.connection`): the simulated arm,
  the emulated UNO when simavr is installed, or one of the serial ports of
  this computer; connect / disconnect;
* configuration-space control: one slider per joint and one for the gripper,
  in integer degrees (-90..90) as the firmware uses them; a target that
  would take the flange below the table guard stops at it
  (:func:`~umirobot_edu.ui.sliders.slider_targets_above`), the slider shows
  the value sent and the status line says why;
* task-space jogging (:mod:`~umirobot_edu.ui.jog`): +/-x, y, z buttons run
  the QP controller (:class:`umirobot_edu.control.qp.QPController`) at its own
  sampling time from the current target to a point ``step`` metres away along
  that base axis, keeping the orientation and, by default, the flange above
  the table (:data:`umirobot_edu.teleop.limits.TABLE_GUARD_Z_M`);
* live readouts (:mod:`~umirobot_edu.ui.readouts`) of the six potentiometers
  (volts), five digital inputs and the servo angles, refreshed by a
  background thread while connected; on an arm whose inputs are simulated
  (``arm.inputs``), sliders that play the master device
  (:mod:`~umirobot_edu.ui.master_inputs`);
* a calibration tab (:class:`~umirobot_edu.ui.calibration_widget.CalibrationWidget`);
* an emergency stop (:mod:`~umirobot_edu.ui.estop`; a STOP toggle, a keyboard
  stop box, optionally a master-device button ``stop_input``): the arm holds
  where it is now (one last command: the current slewed angles) until released.
  ``Teleoperation(..., estop=panel.estop)`` makes it hold that follower too;
* a status line: connection, status-line rate, last error.

Every button has a method behind it (:meth:`ControlPanel.connect`,
:meth:`ControlPanel.set_joint_slider`, :meth:`ControlPanel.jog`,
:meth:`ControlPanel.emergency_stop`, ...), so the logic is tested and usable
without a browser. A viewer passed in follows the panel's arm. No command
ever leaves the panel outside the joint limits (the sliders span +/- 90
degrees, the jog ends on whole degrees inside the model's limits) or, unless
``table_guard_z_m=None``, with the flange below the table guard.
"""
from __future__ import annotations

import threading

import ipywidgets as widgets
import numpy as np

from umirobot_edu.arms import connect
from umirobot_edu.arms.base import Arm, ArmError
from umirobot_edu.arms.firmware.board import N_JOINTS, SERVO_LIMIT_DEG
from umirobot_edu.teleop.estop import EmergencyStop
from umirobot_edu.teleop.limits import TABLE_GUARD_Z_M

from .calibration_widget import CalibrationWidget
from .connection import ConnectionPicker, available_targets
from .estop import StopControls
from .jog import JogControls, check_jog, jog_configuration, jog_controller, jog_message
from .master_inputs import SimulatedInputs
from .readouts import InputReadouts
from .sliders import ServoSliders, slider_targets_above
from .status import status_html, status_line
from .shown import ShownWidget

__all__ = ["ControlPanel", "EmergencyStopActive"]


class EmergencyStopActive(ArmError):
    """A command was refused because the panel's emergency stop is on."""


class ControlPanel(ShownWidget):
    """An ipywidgets panel to connect to an arm and drive it.

    Parameters
    ----------
    arm : Arm, optional
        An arm to control from the start (e.g. ``connect("sim")``). The
        panel's *Disconnect* closes it.
    viewer : umirobot_edu.viz.viewer.Viewer, optional
        A viewer that follows the panel's arm (``viewer.follow(arm)``) and
        shows every target the panel sends (slider, typed readout, jog) as a
        ghost; it is shown under the panel.
    refresh_hz : float
        Rate of the readout refresh thread; 0 disables it (call
        :meth:`refresh` yourself, e.g. in tests).
    jog_step_m : float
        Initial task-space jog step, metres.
    robot : UMIRobot, optional
        The kinematic model for jogging; default ``UMIRobot()``.
    calibration_path : path-like
        Where the calibration tab saves the master's calibration (default
        ``umirobot-calibration.json`` in the current folder, the workspace).
    estop : EmergencyStop, optional
        The emergency-stop latch (default a new one), e.g. shared with a ``Teleoperation``.
    stop_input : int, optional
        For a new latch: a master-device digital input (0..4) that stops when pressed (reads 0).
    table_guard_z_m : float or None
        The sliders and the jog keep the flange above this plane (m, base frame); default the
        table top plus a margin (:data:`~umirobot_edu.teleop.limits.TABLE_GUARD_Z_M`); ``None`` opts out.
    """

    def __init__(self, arm: Arm | None = None, viewer=None, *, refresh_hz: float = 10.0,
                 jog_step_m: float = 0.01, robot=None, calibration_path=None, estop: EmergencyStop | None = None,
                 stop_input: int | None = None, table_guard_z_m: float | None = TABLE_GUARD_Z_M) -> None:
        if refresh_hz < 0:
            raise ValueError(f"refresh_hz must be >= 0 (0 = no refresh thread), got {refresh_hz}")
        if estop is not None and stop_input is not None:
            raise ValueError("give either an EmergencyStop (estop=...) or a stop_input for a new one, not both "
                             "(EmergencyStop(digital_input=...) sets the button of a shared latch)")
        self.arm: Arm | None = None
        self.viewer = viewer
        self.refresh_hz = float(refresh_hz)
        self._robot = robot
        self._controller = None
        self.table_guard_z_m = table_guard_z_m
        self._sent_degrees: np.ndarray | None = None  # the joint targets sent (or synced) last: the guard's start
        self._ghost_q: np.ndarray | None = None  # the target the ghost shows, until the arm is there
        #: the emergency-stop latch (umirobot_edu.teleop.estop.EmergencyStop)
        self.estop = EmergencyStop(digital_input=stop_input) if estop is None else estop
        self._send_lock = threading.RLock()  # a hold from another thread never lands between check and send
        # the hold first, then the widgets show it (StopControls listens after this)
        self.estop.add_listener(on_engage=self._on_engage, on_release=self._on_release)
        self._error: str | None = None
        self._message = ""
        self._refresh_stop = threading.Event()
        self._refresh_thread: threading.Thread | None = None
        self.sim_inputs: SimulatedInputs | None = None
        self.calibration = None  # a CalibrationWidget while connected
        self._calibration_path = calibration_path
        self._build(jog_step_m)
        if arm is not None:
            self.connect(arm)
        else:
            self._update_status()

    # -- layout ---------------------------------------------------------------------
    def _build(self, jog_step_m: float) -> None:
        self.picker = ConnectionPicker(on_connect=lambda target: self._guarded(lambda: self.connect(target)),
                                       on_disconnect=lambda: self._guarded(self.disconnect))
        # the picker's widgets, under the names the panel has always had
        self.source, self.rescan_button = self.picker.source, self.picker.rescan_button
        self.connect_button, self.disconnect_button = self.picker.connect_button, self.picker.disconnect_button

        self.sliders = ServoSliders(on_change=self._on_slider)
        self.joint_sliders, self.gripper_slider = self.sliders.joints, self.sliders.gripper

        self.jog_controls = JogControls(on_jog=lambda a, d: self._guarded(lambda: self.jog(a, d)), step_m=jog_step_m)
        self.jog_step, self.jog_buttons = self.jog_controls.step_box, self.jog_controls.buttons

        self.stop_controls = StopControls(self.estop, on_error=self._show_error)  # a refused release
        self.estop_button, self.stop_key = self.stop_controls.button, self.stop_controls.key_box

        self.readouts = InputReadouts()
        self.pot_bars, self.pot_labels = self.readouts.pot_bars, self.readouts.pot_labels
        self.digital_labels, self.servo_readout = self.readouts.digital_labels, self.readouts.servo_readout
        self.status = widgets.HTML()
        self.status.add_class("umirobot-status")
        self._sim_box = widgets.VBox()
        self._viewer_out = widgets.Output()
        if self.viewer is not None:
            with self._viewer_out:
                from IPython.display import display

                display(self.viewer)

        self._calibration_box = widgets.Accordion(children=[])
        self.widget = widgets.VBox([
            self.picker.widget,
            widgets.HBox([self.sliders.widget, self.jog_controls.widget]),
            self.stop_controls.widget,
            widgets.HBox([self.readouts.widget, self._sim_box]),
            self._calibration_box,
            self.status,
            self._viewer_out,
        ])
        self.widget.add_class("umirobot-control-panel")

    #: ``(label, target)`` pairs the arm dropdown offers (:func:`umirobot_edu.ui.connection.available_targets`)
    available_targets = staticmethod(available_targets)

    def rescan(self) -> None:
        """List the serial ports again (after plugging the arm in)."""
        self.picker.rescan()

    # -- connecting -------------------------------------------------------------------
    def connect(self, target: str | Arm = "sim", **options) -> Arm:
        """Connect to ``target`` (``"sim"``, ``"emulated"``, a port, or an open :class:`Arm`).

        A previous connection is closed first. The sliders start where the
        arm's target (or, without one, its servos) are; nothing is sent.
        """
        if self.arm is not None:
            self.disconnect()
        if isinstance(target, Arm):
            arm = target
        else:
            try:
                arm = connect(target, **options)
            except Exception as exc:
                self._error = f"cannot connect to {target!r}: {exc}"
                self._update_status()
                raise
        if arm.closed:
            raise ArmError(f"{arm!r} is closed; open a new one with umirobot_edu.connect(...)")
        self.arm = arm
        self._error, self._message = None, ""
        self._sync_sliders()
        if arm.inputs is not None:  # a simulated or emulated board: sliders play its master device
            self.sim_inputs = SimulatedInputs(arm)
            self._sim_box.children = [self.sim_inputs.widget]
        self._open_calibration(arm)
        self._set_enabled(True)
        if self.viewer is not None:
            self.viewer.follow(arm)
        self.refresh()
        if self.refresh_hz > 0:
            self._refresh_stop = threading.Event()
            self._refresh_thread = threading.Thread(target=self._refresh_loop, args=(self._refresh_stop,),
                                                    name="ControlPanel refresh", daemon=True)
            self._refresh_thread.start()
        return arm

    def disconnect(self) -> None:
        """Stop the refresh thread and the viewer's following, and close the arm."""
        self._refresh_stop.set()
        thread, self._refresh_thread = self._refresh_thread, None
        if thread is not None and thread is not threading.current_thread():
            thread.join(timeout=5.0)
        arm, self.arm = self.arm, None
        if self.viewer is not None and arm is not None:
            self.viewer.stop_following()
        self.sim_inputs = None
        self._sim_box.children = []
        self._close_calibration()
        self._set_enabled(False)
        if arm is not None:
            arm.close()
        self._update_status()

    def close(self) -> None:
        """Disconnect and remove the panel's widgets (the viewer is left to its owner)."""
        self.disconnect()
        self.estop.remove_listener(on_engage=self._on_engage, on_release=self._on_release)
        self.stop_controls.close()
        self.widget.close()

    def _open_calibration(self, arm: Arm) -> None:
        """A fresh calibration tab for the connected arm's potentiometers."""
        options = {} if self._calibration_path is None else {"path": self._calibration_path}
        self.calibration = CalibrationWidget(arm, **options)
        self._calibration_box.children = [self.calibration]
        self._calibration_box.set_title(0, "Calibrate the master device")
        self._calibration_box.selected_index = None  # folded until the student opens it

    def _close_calibration(self) -> None:
        if self.calibration is not None:
            self.calibration.close()
        self.calibration = None
        self._calibration_box.children = []

    @property
    def connected(self) -> bool:
        return self.arm is not None and not self.arm.closed

    # -- configuration space ---------------------------------------------------------
    def set_joint_slider(self, index: int, degrees: float) -> None:
        """Move joint slider ``index`` (0..4; 5 is the gripper) and send the sliders' targets.

        Raises
        ------
        ValueError
            If ``index`` or ``degrees`` (-90..90) is out of range.
        EmergencyStopActive
            While the emergency stop is on.
        ArmError
            If no arm is connected, or the arm refuses the command.
        """
        if isinstance(index, bool) or not isinstance(index, (int, np.integer)) or not 0 <= index <= N_JOINTS:
            raise ValueError(f"slider index must be 0..{N_JOINTS - 1} (joints) or {N_JOINTS} (gripper), got {index!r}")
        if not np.isfinite(degrees) or abs(degrees) > SERVO_LIMIT_DEG:
            raise ValueError(f"slider angle must be within [-90, 90] degrees, got {degrees}")
        self._require_commands()
        self.sliders.show([degrees], start=int(index))
        self._send_sliders()

    def set_gripper_slider(self, degrees: float) -> None:
        """Move the gripper slider (servo 5, degrees) and send the targets."""
        self.set_joint_slider(N_JOINTS, degrees)

    @property
    def slider_degrees(self) -> np.ndarray:
        """The six slider values, integer degrees (index 5 = gripper)."""
        return self.sliders.degrees

    def _on_slider(self) -> None:
        if self.estop.engaged or self.arm is None:
            return
        self._guarded(self._send_sliders)

    def _send_sliders(self) -> None:
        with self._send_lock:  # the check and the command together: a stop cannot slip in between
            try:
                self._require_commands()
                deg = self._guarded_slider_degrees()
                q = np.deg2rad(deg[:N_JOINTS].astype(float))
                self.arm.set_targets(q, gripper=np.deg2rad(deg[N_JOINTS]))
                self._sent_degrees = deg
            except Exception as exc:
                if self.estop.engaged and self.arm is not None:  # a stop came first: show the held pose
                    self._sync_sliders()
                self._show_error(str(exc))
                raise
        if self.viewer is not None:  # every target sent, however set (slider, readout, jog)
            try:
                self.viewer.set_target_ghost(q)
                self._ghost_q = q
            except Exception as exc:  # the arm has its target; a closed viewer must not hide that
                self._show_error(f"the viewer could not draw the target: {exc}")

    def _guarded_slider_degrees(self) -> np.ndarray:
        """The sliders' values with the table guard applied; a held slider shows the value sent, the status why."""
        deg = self.slider_degrees
        message = None
        if self.table_guard_z_m is not None and self._sent_degrees is not None:
            joints, message = slider_targets_above(self.robot, self._sent_degrees[:N_JOINTS], deg[:N_JOINTS],
                                                   self.table_guard_z_m)
            if message is not None:
                self.sliders.show(joints)  # the slider shows what the arm is sent
                deg = self.slider_degrees
        self._message = message or ""
        self._update_status()
        return deg

    def _sync_sliders(self) -> None:
        """Put the sliders where the arm's target is (or its servos, before any target); sends nothing."""
        deg = self.arm.target_degrees
        if deg is None:
            deg = np.asarray(self.arm.read().servo_degrees)
        self.sliders.show(deg)
        self._sent_degrees = self.slider_degrees

    # -- task space -------------------------------------------------------------------
    @property
    def robot(self):
        if self._robot is None:
            from umirobot_edu.maths.umirobot import UMIRobot

            self._robot = UMIRobot()
        return self._robot

    def jog(self, axis: str, direction: int, step_m: float | None = None, max_iterations: int = 500) -> np.ndarray:
        """Move the end effector ``step_m`` along base axis ``axis``, keeping its orientation.

        From the sliders' configuration the QP controller is integrated at its
        own sampling time ``T`` (:func:`umirobot_edu.ui.jog.jog_configuration`)
        until the translation is within 0.2 mm of the goal (or
        ``max_iterations``). The result, whole degrees inside the model's
        joint limits with the flange above :attr:`table_guard_z_m`, goes to
        the sliders and the arm; a goal below that plane ends on it.

        Returns
        -------
        (5,) ndarray
            The joint targets sent, radians.
        """
        step = check_jog(axis, direction, self.jog_controls.step_m if step_m is None else step_m)
        self._require_commands()
        robot = self.robot
        q = np.deg2rad(self.slider_degrees[:N_JOINTS].astype(float))
        if self._controller is None:  # cvxpy/quadprog: loaded on the first jog
            self._controller = jog_controller(robot, self.table_guard_z_m)
        sent = jog_configuration(robot, self._controller, q, axis, direction, step, max_iterations,
                                 floor_z_m=self.table_guard_z_m)
        self.sliders.show(np.rint(np.rad2deg(sent)))
        self._send_sliders()
        sent = np.deg2rad(self._sent_degrees[:N_JOINTS].astype(float))  # what the arm was sent
        self._message = jog_message(robot, q, sent, axis, direction, step, self.table_guard_z_m)
        self._update_status()
        return sent

    # -- emergency stop ----------------------------------------------------------------
    def emergency_stop(self, reason: str = "panel.emergency_stop()") -> None:
        """Hold the arm where it is now and refuse every command until :meth:`release`.

        Engages :attr:`estop`; one last command, the arm's current slewed angles, stops the
        firmware slewing toward the old target. Sliders and jog buttons are disabled.
        """
        self.estop.engage(reason)

    def release(self) -> None:
        """Release the emergency stop; the sliders start from the held position (no jump).

        Raises
        ------
        umirobot_edu.teleop.estop.EmergencyStopPressed
            While the master device's stop button (``stop_input``) is still pressed.
        """
        self.estop.release()

    @property
    def emergency_stopped(self) -> bool:
        return self.estop.engaged

    def _on_engage(self, reason: str) -> None:
        """The latch engaged (in any thread): hold the arm, freeze the controls."""
        with self._send_lock:
            arm = self.arm
            if arm is not None and not arm.closed:
                try:
                    s = arm.read()
                    arm.set_targets(s.q, gripper=s.gripper)
                    self._sync_sliders()
                except Exception as exc:  # the stop itself stays on; say what failed
                    self._error = f"emergency stop could not send the hold command: {exc}"
        self._set_enabled(self.arm is not None)
        self._update_status()

    def _on_release(self) -> None:
        if self.arm is not None:
            self._sync_sliders()
        self._set_enabled(self.arm is not None)
        self._update_status()

    def _require_commands(self) -> None:
        if self.estop.engaged:
            raise EmergencyStopActive(f"the emergency stop is on ({self.estop.reason}): release it first "
                                      "(the STOP button, or panel.release())")
        if self.arm is None:
            raise ArmError("no arm connected: choose one and press Connect (or panel.connect('sim'))")

    # -- readouts and status -------------------------------------------------------------
    def refresh(self):
        """Read the arm once and update the readouts and the status line; returns the state or ``None``."""
        arm, state = self.arm, None
        if arm is not None:
            try:
                state = arm.read()
            except ArmError as exc:
                self._error = str(exc)
        if state is not None:
            self.readouts.show(state)
            self.estop.watch(state)  # the master device's stop button, if one is configured
            self._hide_ghost_on_arrival(state)
        self._update_status()
        return state

    #: the arm is "at" the ghost's target within this (rad): the firmware moves in whole degrees
    GHOST_ARRIVED_RAD = float(np.deg2rad(0.75))

    def _hide_ghost_on_arrival(self, state) -> None:
        """The ghost shows where the arm is going; once it is there the ghost would only tint it: hide it."""
        target, viewer = self._ghost_q, self.viewer
        if target is None or viewer is None:
            return
        if np.max(np.abs(np.asarray(state.q, dtype=float) - target)) <= self.GHOST_ARRIVED_RAD:
            self._ghost_q = None
            try:
                viewer.set_target_ghost(None)
            except Exception as exc:  # a closed viewer: the readouts still matter
                self._error = f"the viewer could not hide the target: {exc}"

    def _refresh_loop(self, stop: threading.Event) -> None:
        period = 1.0 / self.refresh_hz
        while not stop.wait(period):
            try:
                self.refresh()
            except Exception as exc:  # keep refreshing; show what went wrong
                self._error = f"readout refresh failed: {exc!r}"

    @property
    def status_text(self) -> str:
        """The status line as plain text (:func:`umirobot_edu.ui.status.status_line`)."""
        return status_line(self.arm, self._error, self.estop, self._message)

    def _update_status(self) -> None:
        value = status_html(self.status_text, self.estop.engaged or bool(self._error and self.arm is None))
        if self.status.value != value:
            self.status.value = value

    def _set_enabled(self, connected: bool) -> None:
        commands = connected and not self.estop.engaged
        self.sliders.enable(commands)
        self.jog_controls.enable(commands)
        self.picker.show_connected(connected)

    def _show_error(self, message: str) -> None:
        self._error = message
        self._update_status()

    def _guarded(self, action) -> None:
        """Run a button's action; show an error in the status line instead of losing it in a callback."""
        try:
            action()
        except Exception as exc:
            self._show_error(str(exc))

