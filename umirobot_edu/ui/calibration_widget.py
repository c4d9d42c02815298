"""The calibration widget: run a potentiometer sweep from an arm's readings and save it.

``CalibrationWidget(arm)`` is an ``ipywidgets.VBox``: show it on its own in a
notebook cell, or put it inside another layout (the control panel adds it as
one of its tabs). It reads ``arm.read()`` in a background thread while the
student turns the knobs, shows each channel's robust span live, computes the
calibration with :class:`~umirobot_edu.teleop.sweep.CalibrationSweep` and saves
it with :meth:`~umirobot_edu.teleop.calibration.Calibration.save` (never over an
existing file unless "replace" is ticked; the old file is then kept as a
``.bak`` copy). Every step is also a method (:meth:`start`, :meth:`sample_once`,
:meth:`finish`, :meth:`save`) so code and tests can drive it without clicks.
"""
from __future__ import annotations

import html
import threading
from pathlib import Path

import ipywidgets as w
import numpy as np

from umirobot_edu.arms.base import Arm
from umirobot_edu.arms.firmware.board import N_POTENTIOMETERS
from umirobot_edu.teleop.calibration import CHANNEL_NAMES, DEFAULT_FILENAME, Calibration, CalibrationError
from umirobot_edu.teleop.sweep import DEFAULT_MIN_SPAN_V, CalibrationSweep

__all__ = ["CalibrationWidget"]

_INSTRUCTIONS = (
    "<b>Potentiometer calibration.</b> Press <i>Start sweep</i>, turn every knob slowly from one end "
    "of its travel to the other (hold each end for a moment), then press <i>Stop and compute</i>. "
    "Tick <i>invert</i> for a knob that moves its joint the wrong way, then <i>Save</i>."
)


class CalibrationWidget(w.VBox):
    """A sweep-and-save calibration panel for one arm's six potentiometers.

    Parameters
    ----------
    arm : Arm
        Any arm whose ``read().potentiometers`` are the master's knobs (a real
        board, the emulated one, or a simulated arm moved by sliders).
    path : path-like
        Where :meth:`save` writes (default ``umirobot-calibration.json`` in the
        current folder, the student's workspace).
    min_span_v : float
        Smallest span accepted per channel (volts).
    sample_hz : float
        How often the background thread reads the arm.

    Attributes
    ----------
    calibration : Calibration or None
        The last computed calibration (inversions from the check boxes applied).
    """

    def __init__(self, arm: Arm, path=DEFAULT_FILENAME, min_span_v: float = DEFAULT_MIN_SPAN_V,
                 sample_hz: float = 50.0) -> None:
        self.arm = arm
        self.sweep = CalibrationSweep(min_span_v=min_span_v)
        self.sample_hz = float(sample_hz)
        self.calibration: Calibration | None = None
        self.last_error: str | None = None
        self._thread: threading.Thread | None = None
        self._stop = threading.Event()

        self.start_button = w.Button(description="Start sweep", icon="play", button_style="primary")
        self.stop_button = w.Button(description="Stop and compute", icon="stop", disabled=True)
        self.save_button = w.Button(description="Save", icon="save", disabled=True)
        self.path_text = w.Text(value=str(path), description="File", layout=w.Layout(width="28em"))
        self.overwrite_box = w.Checkbox(value=False, description="replace an existing file (keeps a .bak)",
                                        indent=False)
        self.count_label = w.Label("0 readings")
        self.message = w.HTML("")
        self.invert_boxes = [w.Checkbox(value=False, description="invert", indent=False,
                                        layout=w.Layout(width="6em")) for _ in range(N_POTENTIOMETERS)]
        self.value_labels = [w.Label("-", layout=w.Layout(width="7em")) for _ in range(N_POTENTIOMETERS)]
        self.span_labels = [w.Label("-", layout=w.Layout(width="16em")) for _ in range(N_POTENTIOMETERS)]
        rows = [
            w.HBox([w.Label(name, layout=w.Layout(width="5em")), self.value_labels[i], self.span_labels[i],
                    self.invert_boxes[i]])
            for i, name in enumerate(CHANNEL_NAMES)
        ]
        self.start_button.on_click(lambda _: self.start())
        self.stop_button.on_click(lambda _: self.finish())
        self.save_button.on_click(lambda _: self.save())
        for box in self.invert_boxes:
            box.observe(lambda _change: self._apply_inversions(), names="value")
        super().__init__([
            w.HTML(_INSTRUCTIONS),
            w.HBox([self.start_button, self.stop_button, self.count_label]),
            *rows,
            w.HBox([self.path_text, self.save_button]),
            self.overwrite_box,
            self.message,
        ])

    # -- the sweep ---------------------------------------------------------------
    def start(self) -> None:
        """Forget earlier readings and start sampling the arm in the background."""
        self.stop_sampling()
        self.sweep.clear()
        self.calibration = None
        self.save_button.disabled = True
        self._say("Sweeping: turn every knob from end to end.")
        self._stop = threading.Event()
        self._thread = threading.Thread(target=self._sample_loop, args=(self._stop,), daemon=True,
                                        name="CalibrationWidget sweep")
        self.start_button.disabled, self.stop_button.disabled = True, False
        self._thread.start()

    def _sample_loop(self, stop: threading.Event) -> None:
        period = 1.0 / self.sample_hz
        refresh = 0
        while not stop.wait(period):
            try:
                self.sample_once(refresh_display=(refresh % 5 == 0))
            except Exception as exc:  # shown in the widget, never lost with the thread
                self.last_error = f"reading the arm failed: {exc}"
                self._say(self.last_error, error=True)
                break
            refresh += 1
        self.start_button.disabled, self.stop_button.disabled = False, True

    def sample_once(self, refresh_display: bool = True) -> bool:
        """Read the arm once and add the reading (if it is a new status line)."""
        state = self.arm.read()
        added = self.sweep.add_state(state)
        if refresh_display:
            self._refresh(state.potentiometers)
        return added

    def stop_sampling(self) -> None:
        self._stop.set()
        thread = self._thread
        if thread is not None and thread is not threading.current_thread():
            thread.join(timeout=5.0)
        self._thread = None
        self.start_button.disabled, self.stop_button.disabled = False, True

    def finish(self) -> Calibration | None:
        """Stop sampling and compute the calibration; a refused channel is reported in the widget."""
        self.stop_sampling()
        self._refresh(None)
        try:
            self.calibration = self.sweep.result(note="CalibrationWidget sweep")
        except CalibrationError as exc:
            self.calibration = None
            self.last_error = str(exc)
            self._say(str(exc), error=True)
            self.save_button.disabled = True
            return None
        self._apply_inversions()
        self.last_error = None
        self._say(f"Calibrated from {len(self.sweep)} readings. Check the directions, then save.")
        self.save_button.disabled = False
        return self.calibration

    def _apply_inversions(self) -> None:
        if self.calibration is None:
            return
        cal = self.calibration
        for i, box in enumerate(self.invert_boxes):
            cal = cal.with_inverted(i, box.value)
        self.calibration = cal

    # -- saving ------------------------------------------------------------------
    def save(self) -> Path | None:
        """Save the calibration to the path in the text box; report the result in the widget."""
        if self.calibration is None:
            self._say("Nothing to save yet: run a sweep and press Stop and compute first.", error=True)
            return None
        path = Path(self.path_text.value).expanduser()
        try:
            backup = self.calibration.save(path, overwrite=self.overwrite_box.value)
        except (OSError, CalibrationError) as exc:
            self.last_error = str(exc)
            self._say(str(exc), error=True)
            return None
        note = f" (the previous file was kept as {backup.name})" if backup else ""
        self._say(f"Saved to {path}{note}.")
        self.last_error = None
        return path

    # -- display -----------------------------------------------------------------
    def _refresh(self, volts) -> None:
        n = len(self.sweep)
        self.count_label.value = f"{n} readings"
        if volts is not None:
            for label, v in zip(self.value_labels, np.asarray(volts, dtype=float)):
                label.value = f"{v:5.3f} V"
        if n:
            low, high = self.sweep.spans()
            for i, label in enumerate(self.span_labels):
                span = high[i] - low[i]
                mark = "" if span >= self.sweep.min_span_v else "  (too small)"
                label.value = f"{low[i]:.3f}..{high[i]:.3f} V, span {span:.3f}{mark}"

    def _say(self, text: str, error: bool = False) -> None:
        color = "#b00020" if error else "#1b5e20"
        self.message.value = f'<span style="color:{color}">{html.escape(text)}</span>'

    def close(self) -> None:
        self.stop_sampling()
        super().close()
