"""A "Submit" button for an assignment notebook on the course hub.

In the assignment notebook::

    from umirobot_edu.ui.submit_button import submit_button
    submit_button("01_servo_maths")

Clicking it asks JupyterLab to save the notebook, waits for the file on disk
to change (at most ``save_wait_s``), then uploads it to the hub's
``umirobot-quiz`` service (:func:`umirobot_edu.course.hub.client.submit_notebook`),
which records it under your hub name with the server's time. Off the hub the
button says so and uploads nothing.
"""
from __future__ import annotations

import html
import time
from pathlib import Path

import ipywidgets as w

from umirobot_edu.course.hub.client import HubServiceError, on_hub, submit_notebook

#: JupyterLab's "save" command, run from the page: the kernel cannot save a notebook itself
_SAVE_JS = ("(function(){var app=window.jupyterapp||window.jupyterlab;"
            "if(app&&app.commands){app.commands.execute('docmanager:save');}})();")


def _request_save() -> None:
    from IPython.display import Javascript, display

    display(Javascript(_SAVE_JS))


class SubmitButton:
    """The button and its status line; :meth:`submit` does a click's work (tests call it)."""

    def __init__(self, assignment: str, notebook: str | Path | None = None, save_wait_s: float = 3.0):
        self.assignment = assignment
        self.notebook = Path(notebook or f"{assignment}.ipynb")
        self.save_wait_s = save_wait_s
        self.button = w.Button(description="Submit", button_style="success", icon="upload")
        self.status = w.HTML()
        self.button.on_click(lambda _b: self.submit())
        self.widget = w.VBox([self.button, self.status])

    def submit(self, save: bool = True) -> dict | None:
        """Save (if asked), upload, say what happened; the service's record, or None."""
        if not on_hub():
            self.status.value = ("<span style='color:#b00'>Not on the course hub: submit this notebook "
                                 "the way your instructor said (e.g. the LMS).</span>")
            return None
        if not self.notebook.is_file():
            self.status.value = (f"<span style='color:#b00'>{html.escape(str(self.notebook))} not found; "
                                 "run this cell in the assignment's own notebook.</span>")
            return None
        if save:
            before = self.notebook.stat().st_mtime
            _request_save()
            deadline = time.monotonic() + self.save_wait_s
            while self.notebook.stat().st_mtime == before and time.monotonic() < deadline:
                time.sleep(0.1)  # the front end saves asynchronously
        try:
            entry = submit_notebook(self.notebook, self.assignment)
        except HubServiceError as exc:
            self.status.value = f"<span style='color:#b00'>Not submitted: {html.escape(str(exc))}</span>"
            return None
        late = " <b style='color:#b00'>(after the due date: marked late)</b>" if entry["late"] else ""
        self.status.value = (f"Submitted as <b>{html.escape(entry['student'])}</b> at {html.escape(entry['time'])}"
                             f" ({entry['bytes']} bytes){late}. You may submit again; the last one counts.")
        return entry

    def _repr_mimebundle_(self, **kwargs):  # pragma: no cover - needs a front end
        return self.widget._repr_mimebundle_(**kwargs)


def submit_button(assignment: str, notebook: str | Path | None = None) -> SubmitButton:
    """The Submit button of ``assignment`` (its notebook ``ASSIGNMENT.ipynb`` in the current folder by default)."""
    return SubmitButton(assignment, notebook)
