"""Live readouts of an arm's inputs and servos: six potentiometer bars, five buttons, six servo angles."""
from __future__ import annotations

import ipywidgets as widgets

from umirobot_edu.arms.base import ArmState
from umirobot_edu.arms.firmware.board import ADC_REFERENCE_V, N_DIGITAL_INPUTS, N_POTENTIOMETERS

__all__ = ["InputReadouts"]


class InputReadouts:
    """Bars and labels showing one :class:`~umirobot_edu.arms.base.ArmState`; :meth:`show` updates them."""

    def __init__(self) -> None:
        self.pot_bars = [widgets.FloatProgress(value=0.0, min=0.0, max=ADC_REFERENCE_V, description=f"A{i}")
                         for i in range(N_POTENTIOMETERS)]
        self.pot_labels = [widgets.Label("-", layout=widgets.Layout(width="5em")) for _ in range(N_POTENTIOMETERS)]
        self.digital_labels = [widgets.HTML("-", layout=widgets.Layout(width="7em")) for _ in range(N_DIGITAL_INPUTS)]
        self.servo_readout = widgets.HTML("servos: -")
        self.widget = widgets.VBox(
            [widgets.HTML("<b>Inputs</b>")]
            + [widgets.HBox([bar, label]) for bar, label in zip(self.pot_bars, self.pot_labels)]
            + [widgets.HBox(self.digital_labels), self.servo_readout]
        )

    def show(self, state: ArmState) -> None:
        """Show ``state``; a widget is only written when its text changes (fewer messages to the browser)."""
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
