"""The control panel: drive any UMIRobot arm from a notebook cell (ipywidgets).

Put ``ControlPanel()`` (or ``ControlPanel(connect("sim"), viewer)``) last in a
cell to show it. It offers:

* a choice of arm: the simulated arm, the emulated UNO when available, or one
  of the serial ports of this computer; connect / disconnect;
* configuration-space control: one slider per joint and one for the gripper,
  in integer degrees (-90..90) as the firmware uses them;
* task-space jogging: +/-x, y, z buttons run the QP controller
  (:class:`umirobot_edu.control.qp.QPController`) from the current target to a
  point ``step`` metres away along that base axis, keeping the orientation;
* live readouts of the six potentiometers (volts), five digital inputs and the
  servo angles, refreshed by a background thread while connected;
* an emergency stop: the arm is held where it is now (one last command: the
  current slewed angles) and no other command is sent until it is released;
* a status line: connection, status-line rate, last error.

Every button has a method behind it (:meth:`ControlPanel.connect`,
:meth:`ControlPanel.set_joint_slider`, :meth:`ControlPanel.jog`,
:meth:`ControlPanel.emergency_stop`, ...), so the logic is tested and usable
without a browser. A viewer passed in follows the panel's arm.
"""
from __future__ import annotations

import html
import importlib.util
import threading

import ipywidgets as widgets
import numpy as np

from umirobot_edu.arms import connect
from umirobot_edu.arms.base import N_DIGITAL_INPUTS, N_JOINTS, N_POTENTIOMETERS, SERVO_LIMIT_DEG, Arm, ArmError
from umirobot_edu.arms.sim import SimulatedArm

_AXES = {"x": 0, "y": 1, "z": 2}
_DIGITAL_PINS = (2, 4, 7, 8, 12)
#: Controller sampling time of the original example, s.
JOG_SAMPLING_TIME_S = 0.008


class EmergencyStopActive(ArmError):
    """A command was refused because the panel's emergency stop is on."""


class SimulatedInputs:
    """Sliders and toggles that play the master device of a simulated or emulated board.

    Six sliders set the potentiometer voltages (0..5 V), five toggles press
    the digital inputs (pressed = 0, as with the pull-ups on the board).

    Parameters
    ----------
    arm : Arm
        A :class:`~umirobot_edu.arms.sim.SimulatedArm`, or an emulated UNO's serial
        arm (``connect("emulated")``, whose ``arm.board`` takes the inputs).
    """

    def __init__(self, arm: Arm) -> None:
        source = input_source(arm)
        if source is None:
            raise TypeError(f"{arm!r} has no simulated inputs (only the simulated and emulated arms do)")
        self.arm = arm
        self._set_pot, self._set_digital = source
        state = arm.read()
        self.pot_sliders = [
            widgets.FloatSlider(value=float(v), min=0.0, max=5.0, step=0.01, description=f"A{i} [V]")
            for i, v in enumerate(state.potentiometers)
        ]
        self.button_toggles = [
            widgets.ToggleButton(value=not bool(d), description=f"press D{i}",
                                 tooltip=f"digital input {i} (pin {_DIGITAL_PINS[i]})")
            for i, d in enumerate(state.digital_inputs)
        ]
        self.error = widgets.HTML()
        for i, s in enumerate(self.pot_sliders):
            s.observe(lambda change, i=i: self._apply(self._set_pot, i, change["new"]), names="value")
        for i, t in enumerate(self.button_toggles):
            t.observe(lambda change, i=i: self._apply(self._set_digital, i, 0 if change["new"] else 1), names="value")
        self.widget = widgets.VBox([widgets.HTML("<b>Simulated master device</b>"), *self.pot_sliders,
                                    widgets.HBox(self.button_toggles), self.error])

    def _apply(self, setter, index: int, value) -> None:
        try:
            setter(index, value)
            self.error.value = ""
        except Exception as exc:  # a widget callback has nobody to raise to: show it
            self.error.value = f'<span style="color:#b00">{html.escape(str(exc))}</span>'

    def set_potentiometer(self, index: int, volts: float) -> None:
        """Move potentiometer slider ``index`` (0..5) to ``volts``; the arm sees it after its next loop."""
        if not 0.0 <= float(volts) <= 5.0:
            raise ValueError(f"potentiometer voltage must be within [0, 5] V, got {volts}")
        self.pot_sliders[index].value = float(volts)

    def press(self, index: int, pressed: bool = True) -> None:
        """Press (``True``) or release digital input ``index`` (0..4)."""
        self.button_toggles[index].value = bool(pressed)


def input_source(arm: Arm):
    """``(set_potentiometer(i, volts), set_digital_input(i, value))`` of an arm whose inputs are simulated, else ``None``."""
    if isinstance(arm, SimulatedArm):
        return arm.set_potentiometer, arm.set_digital_input
    board = getattr(arm, "board", None)  # the emulated UNO
    if callable(getattr(board, "set_potentiometer_volts", None)) and callable(getattr(board, "set_digital_input", None)):
        return board.set_potentiometer_volts, board.set_digital_input
    return None


class ControlPanel:
    """An ipywidgets panel to connect to an arm and drive it.

    Parameters
    ----------
    arm : Arm, optional
        An arm to control from the start (e.g. ``connect("sim")``). The
        panel's *Disconnect* closes it.
    viewer : umirobot_edu.viz.viewer.Viewer, optional
        A viewer that follows the panel's arm (``viewer.follow(arm)``) and
        shows the jog targets as a ghost; it is shown under the panel.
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
    """

    def __init__(self, arm: Arm | None = None, viewer=None, *, refresh_hz: float = 10.0,
                 jog_step_m: float = 0.01, robot=None, calibration_path=None) -> None:
        if refresh_hz < 0:
            raise ValueError(f"refresh_hz must be >= 0 (0 = no refresh thread), got {refresh_hz}")
        self.arm: Arm | None = None
        self.viewer = viewer
        self.refresh_hz = float(refresh_hz)
        self._robot = robot
        self._controller = None
        self._estop = False
        self._suppress = False  # True while the panel itself moves sliders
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
        self.source = widgets.Dropdown(options=self.available_targets(), description="Arm")
        self.rescan_button = widgets.Button(description="Rescan ports", icon="refresh")
        self.connect_button = widgets.Button(description="Connect", button_style="success")
        self.disconnect_button = widgets.Button(description="Disconnect", disabled=True)
        self.rescan_button.on_click(lambda _: self.rescan())
        self.connect_button.on_click(lambda _: self._guarded(lambda: self.connect(self.source.value)))
        self.disconnect_button.on_click(lambda _: self._guarded(self.disconnect))

        def slider(label: str, index: int) -> widgets.IntSlider:
            s = widgets.IntSlider(value=0, min=-SERVO_LIMIT_DEG, max=SERVO_LIMIT_DEG, step=1,
                                  description=label, disabled=True, continuous_update=True,
                                  style={"description_width": "7em"})
            s.add_class(f"umirobot-servo-{index}")  # a stable handle for browser tests
            s.observe(self._on_slider, names="value")
            return s

        self.joint_sliders = [slider(f"q{i} [deg]", i) for i in range(N_JOINTS)]
        self.gripper_slider = slider("gripper [deg]", N_JOINTS)

        self.jog_step = widgets.BoundedFloatText(value=1000 * jog_step_m, min=0.1, max=50.0, step=1.0,
                                                 description="step [mm]")
        self.jog_buttons: dict[tuple[str, int], widgets.Button] = {}
        for axis in _AXES:
            for direction in (-1, +1):
                b = widgets.Button(description=f"{'+' if direction > 0 else '-'}{axis}", disabled=True,
                                   layout=widgets.Layout(width="4em"))
                b.add_class(f"umirobot-jog-{axis}-{'plus' if direction > 0 else 'minus'}")
                b.on_click(lambda _, a=axis, d=direction: self._guarded(lambda: self.jog(a, d)))
                self.jog_buttons[(axis, direction)] = b

        self.estop_button = widgets.ToggleButton(value=False, description="EMERGENCY STOP", button_style="danger",
                                                 icon="stop", layout=widgets.Layout(width="16em"))
        self.estop_button.add_class("umirobot-estop")
        self.estop_button.observe(self._on_estop, names="value")

        self.pot_bars = [widgets.FloatProgress(value=0.0, min=0.0, max=5.0, description=f"A{i}")
                         for i in range(N_POTENTIOMETERS)]
        self.pot_labels = [widgets.Label("-", layout=widgets.Layout(width="5em")) for _ in range(N_POTENTIOMETERS)]
        self.digital_labels = [widgets.HTML("-", layout=widgets.Layout(width="7em")) for _ in range(N_DIGITAL_INPUTS)]
        self.servo_readout = widgets.HTML("servos: -")
        self.status = widgets.HTML()
        self.status.add_class("umirobot-status")
        self._sim_box = widgets.VBox()
        self._viewer_out = widgets.Output()
        if self.viewer is not None:
            with self._viewer_out:
                from IPython.display import display

                display(self.viewer)

        self._calibration_box = widgets.Accordion(children=[])
        jog_rows = [widgets.HBox([self.jog_buttons[(a, -1)], self.jog_buttons[(a, +1)]]) for a in _AXES]
        readouts = widgets.VBox(
            [widgets.HBox([bar, label]) for bar, label in zip(self.pot_bars, self.pot_labels)]
            + [widgets.HBox(self.digital_labels), self.servo_readout]
        )
        self.widget = widgets.VBox([
            widgets.HBox([self.source, self.rescan_button, self.connect_button, self.disconnect_button]),
            widgets.HBox([
                widgets.VBox([widgets.HTML("<b>Joints</b>"), *self.joint_sliders, self.gripper_slider]),
                widgets.VBox([widgets.HTML("<b>Task-space jog</b>"), *jog_rows, self.jog_step]),
            ]),
            self.estop_button,
            widgets.HBox([widgets.VBox([widgets.HTML("<b>Inputs</b>"), readouts]), self._sim_box]),
            self._calibration_box,
            self.status,
            self._viewer_out,
        ])
        self.widget.add_class("umirobot-control-panel")

    def _repr_mimebundle_(self, **kwargs):
        return self.widget._repr_mimebundle_(**kwargs)

    @staticmethod
    def available_targets() -> list[tuple[str, str]]:
        """``(label, target)`` pairs: the simulated arm, the emulated UNO if installed, the serial ports."""
        options = [("Simulated arm", "sim")]
        if importlib.util.find_spec("umirobot_edu.arms.emulator") is not None:
            options.append(("Emulated UNO (simavr)", "emulated"))
        try:
            from umirobot_edu.arms.serial_arm import list_serial_ports

            ports = list_serial_ports()
        except Exception:  # listing ports must never break the panel; the simulated arm still works
            ports = []
        options += [(f"{p.device} ({p.description})" if p.description else p.device, p.device) for p in ports]
        return options

    def rescan(self) -> None:
        """List the serial ports again (after plugging the arm in)."""
        current = self.source.value
        self.source.options = self.available_targets()
        if current in [value for _, value in self.source.options]:
            self.source.value = current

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
        if input_source(arm) is not None:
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
        self.widget.close()

    def _open_calibration(self, arm: Arm) -> None:
        """A fresh calibration tab for the connected arm's potentiometers."""
        from .calibration_widget import CalibrationWidget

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
        sliders = [*self.joint_sliders, self.gripper_slider]
        if isinstance(index, bool) or not isinstance(index, (int, np.integer)) or not 0 <= index <= N_JOINTS:
            raise ValueError(f"slider index must be 0..{N_JOINTS - 1} (joints) or {N_JOINTS} (gripper), got {index!r}")
        if not np.isfinite(degrees) or abs(degrees) > SERVO_LIMIT_DEG:
            raise ValueError(f"slider angle must be within [-90, 90] degrees, got {degrees}")
        self._require_commands()
        self._suppress = True
        try:
            sliders[index].value = int(round(degrees))
        finally:
            self._suppress = False
        self._send_sliders()

    def set_gripper_slider(self, degrees: float) -> None:
        """Move the gripper slider (servo 6, degrees) and send the targets."""
        self.set_joint_slider(N_JOINTS, degrees)

    @property
    def slider_degrees(self) -> np.ndarray:
        """The six slider values, integer degrees (index 5 = gripper)."""
        return np.array([s.value for s in self.joint_sliders] + [self.gripper_slider.value], dtype=int)

    def _on_slider(self, change) -> None:
        if self._suppress or self._estop or self.arm is None:
            return
        self._guarded(self._send_sliders)

    def _send_sliders(self) -> None:
        self._require_commands()
        deg = self.slider_degrees
        try:
            self.arm.set_targets(np.deg2rad(deg[:N_JOINTS]), gripper=np.deg2rad(deg[N_JOINTS]))
        except Exception as exc:
            self._error = str(exc)
            self._update_status()
            raise

    def _sync_sliders(self) -> None:
        """Put the sliders where the arm's target is (or its servos, before any target); sends nothing."""
        deg = self.arm.target_degrees
        if deg is None:
            deg = np.asarray(self.arm.read().servo_degrees)
        self._suppress = True
        try:
            for s, d in zip([*self.joint_sliders, self.gripper_slider], deg):
                s.value = int(d)
        finally:
            self._suppress = False

    # -- task space -------------------------------------------------------------------
    @property
    def robot(self):
        if self._robot is None:
            from umirobot_edu.maths.kinematics import UMIRobot

            self._robot = UMIRobot()
        return self._robot

    def jog(self, axis: str, direction: int, step_m: float | None = None, max_iterations: int = 500) -> np.ndarray:
        """Move the end effector ``step_m`` along base axis ``axis``, keeping its orientation.

        From the sliders' configuration :math:`q` the QP controller is
        integrated, :math:`q \\leftarrow \\operatorname{clip}(q + T u, q_{min}, q_{max})`
        with :math:`u = \\mathrm{QPController.step}(q, t_d, r_d)` and
        :math:`T = 8` ms, until the translation is within 0.2 mm of
        :math:`t_d = t(q) + \\pm\\,\\text{step}\\, e_{axis}` (or ``max_iterations``).
        The result, rounded to whole degrees, goes to the sliders and the arm.

        Returns
        -------
        (5,) ndarray
            The joint targets sent, radians.
        """
        if axis not in _AXES:
            raise ValueError(f"jog axis must be one of 'x', 'y', 'z', got {axis!r}")
        if direction not in (-1, 1):
            raise ValueError(f"jog direction must be +1 or -1, got {direction!r}")
        step = self.jog_step.value / 1000.0 if step_m is None else float(step_m)
        if not np.isfinite(step) or not 0 < step <= 0.05:
            raise ValueError(f"jog step must be within (0, 0.05] m, got {step}")
        self._require_commands()
        robot, ctrl = self.robot, self._qp_controller()
        q = np.deg2rad(self.slider_degrees[:N_JOINTS].astype(float))
        start = robot.fkine(q)
        t_d = np.asarray(start.translation, dtype=float) + direction * step * np.eye(3)[_AXES[axis]]
        r_d = np.asarray(start.rotation, dtype=float)
        for _ in range(int(max_iterations)):
            if np.linalg.norm(np.asarray(robot.fkine(q).translation) - t_d) < 2e-4:
                break
            u = np.asarray(ctrl.step(q, t_d, r_d), dtype=float)
            q = np.clip(q + JOG_SAMPLING_TIME_S * u, robot.q_min, robot.q_max)
        deg = np.clip(np.rint(np.rad2deg(q)), -SERVO_LIMIT_DEG, SERVO_LIMIT_DEG).astype(int)
        self._suppress = True
        try:
            for s, d in zip(self.joint_sliders, deg):
                s.value = int(d)
        finally:
            self._suppress = False
        self._send_sliders()
        sent = np.deg2rad(deg.astype(float))
        moved = float(np.asarray(robot.fkine(sent).translation)[_AXES[axis]] - start.translation[_AXES[axis]])
        self._message = f"jog {'+' if direction > 0 else '-'}{axis}: moved {1000 * moved:+.1f} mm of {1000 * direction * step:+.1f} mm"
        if self.viewer is not None:
            self.viewer.set_target_ghost(sent)
        self._update_status()
        return sent

    def _qp_controller(self):
        if self._controller is None:
            try:
                from umirobot_edu.control.qp import QPController
            except ImportError as exc:
                raise ArmError(f"task-space jogging needs umirobot_edu.control.qp.QPController: {exc}") from exc
            self._controller = QPController(self.robot)
        return self._controller

    # -- emergency stop ----------------------------------------------------------------
    def emergency_stop(self) -> None:
        """Hold the arm where it is now and refuse every command until :meth:`release`.

        One last command is sent: the arm's current slewed angles, so the
        firmware stops slewing toward the old target. Sliders and jog
        buttons are disabled.
        """
        self._estop = True
        self._suppress = True
        try:
            self.estop_button.value = True
        finally:
            self._suppress = False
        self._set_enabled(self.arm is not None)
        if self.arm is not None:
            try:
                s = self.arm.read()
                self.arm.set_targets(s.q, gripper=s.gripper)
                self._sync_sliders()
            except Exception as exc:  # the stop itself stays on; say what failed
                self._error = f"emergency stop could not send the hold command: {exc}"
        self._update_status()

    def release(self) -> None:
        """Release the emergency stop; the sliders start from the held position (no jump)."""
        self._estop = False
        self._suppress = True
        try:
            self.estop_button.value = False
        finally:
            self._suppress = False
        if self.arm is not None:
            self._sync_sliders()
        self._set_enabled(self.arm is not None)
        self._update_status()

    @property
    def emergency_stopped(self) -> bool:
        return self._estop

    def _on_estop(self, change) -> None:
        if self._suppress:
            return
        self.emergency_stop() if change["new"] else self.release()

    def _require_commands(self) -> None:
        if self._estop:
            raise EmergencyStopActive("the emergency stop is on: release it first (panel.release())")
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
            for bar, label, v in zip(self.pot_bars, self.pot_labels, state.potentiometers):
                text = f"{v:.2f} V"
                if label.value != text:
                    bar.value = float(v)
                    label.value = text
            for i, (label, d) in enumerate(zip(self.digital_labels, state.digital_inputs)):
                text = f"D{i}: {'open' if d else '<b>pressed</b>'}"
                if label.value != text:
                    label.value = text
            text = "servos [deg]: " + " ".join(f"{int(d):+d}" for d in state.servo_degrees)
            if self.servo_readout.value != text:
                self.servo_readout.value = text
        self._update_status()
        return state

    def _refresh_loop(self, stop: threading.Event) -> None:
        period = 1.0 / self.refresh_hz
        while not stop.wait(period):
            try:
                self.refresh()
            except Exception as exc:  # keep refreshing; show what went wrong
                self._error = f"readout refresh failed: {exc!r}"

    @property
    def status_text(self) -> str:
        """The status line as plain text."""
        arm = self.arm
        if arm is None:
            parts = ["not connected"]
        else:
            rate = arm.line_rate_hz
            parts = [f"connected: {_describe(arm)}",
                     "line rate: " + ("n/a" if rate is None else f"{rate:.1f} lines/s")]
        error = (arm.last_error if arm is not None else None) or self._error
        parts.append(f"last error: {error or 'none'}")
        if self._estop:
            parts.insert(0, "EMERGENCY STOP: commands frozen")
        if self._message:
            parts.append(self._message)
        return " | ".join(parts)

    def _update_status(self) -> None:
        colour = "#b00" if self._estop or (self._error and self.arm is None) else "#333"
        value = f'<span style="color:{colour}">{html.escape(self.status_text)}</span>'
        if self.status.value != value:
            self.status.value = value

    def _set_enabled(self, connected: bool) -> None:
        commands = connected and not self._estop
        for s in [*self.joint_sliders, self.gripper_slider, *self.jog_buttons.values()]:
            s.disabled = not commands
        self.connect_button.disabled = connected
        self.disconnect_button.disabled = not connected

    def _guarded(self, action) -> None:
        """Run a button's action; show an error in the status line instead of losing it in a callback."""
        try:
            action()
        except Exception as exc:
            self._error = str(exc)
            self._update_status()


def _describe(arm: Arm) -> str:
    if isinstance(arm, SimulatedArm):
        return f"simulated arm ({'real time' if arm.realtime else 'stepped'})"
    port = getattr(arm, "port", None)
    return f"serial port {port}" if port else repr(arm)
