"""The "Submit" button every assignment notebook ends with: an upload on the course hub, the hand-in zip on a laptop.

In the assignment notebook::

    from umirobot_edu.ui.submit_button import submit_button
    submit_button("01_servo_maths")

Clicking it asks the page to save the notebook, waits for the file on disk to
change (at most ``save_wait_s``), then uploads it to the hub's
``umirobot-quiz`` service (:func:`umirobot_edu.course.hub_client.submit_notebook`),
which records it under your hub name with the server's time. Off the hub (a
laptop) it saves the same way, then makes the hand-in zip of this notebook and
your quiz response files (:func:`umirobot_edu.course.handin.make_handin`, what
``umirobot-edu handin --assignment NAME`` does) and says where the zip is and
where to upload it; with no quiz key installed it asks for your student id first.
On the hub a second button, *My feedback*, fetches the feedback your
instructor published for you into ``~/umirobot-course/feedback/``
(:func:`umirobot_edu.course.hub_client.fetch_feedback`) and shows it.

Every assignment notebook students get ends with this cell (``umirobot-edu
assign`` adds it, tagged ``grader-skip``: the grader never runs it).

Why the save goes through a widget of its own: a kernel cannot save a notebook
(the unsaved edits live in the page), and output displayed from a button's
callback belongs to no cell, so JupyterLab never runs it. The small anywidget
:class:`SaveRequest` lives in the page from the moment the button exists; the
kernel sends it a message, and it runs JupyterLab's ``docmanager:save``
command when the page exposes the app (``expose_app_in_browser``), otherwise
JupyterLab's own save shortcut (Ctrl-S, Cmd-S on a Mac), which a hub's
JupyterLab always has. Where neither works (a front end that is not
JupyterLab), the wait runs out and the last saved file is uploaded; the status
line says so. Tested in a real browser on the demo hub (``tests/test_hub.py``).
"""
from __future__ import annotations

import html
import time
from pathlib import Path

import anywidget
import ipywidgets as w

from umirobot_edu.course.handin import UPLOAD_HINT, HandinError, NoStudentId, find_workspace, make_handin
from umirobot_edu.course.hub_client import FEEDBACK_FOLDER, HubServiceError, fetch_feedback, on_hub, submit_notebook
from umirobot_edu.course.quiz.markdown import markdown_to_html
from umirobot_edu.ui.shown import ShownWidget

__all__ = ["SaveRequest", "SubmitButton", "submit_button"]

#: the page's side: one handler per widget model (not per view), so a notebook saves once per request
_SAVE_ESM = """
function requestSave() {
  // JupyterLab exposes its app to the page only when configured to; a hub's JupyterLab does not
  const app = globalThis.jupyterapp;
  if (app && app.commands && app.commands.hasCommand("docmanager:save")) {
    app.commands.execute("docmanager:save");
    return "command";
  }
  // otherwise JupyterLab's own shortcut (Accel-S runs docmanager:save on the current document, the
  // notebook whose button was just clicked); Lumino reads the key from event.code, else keyCode
  const mac = /Mac|iPhone|iPad/i.test(navigator.platform || "");
  document.body.dispatchEvent(new KeyboardEvent("keydown", {
    key: "s", code: "KeyS", keyCode: 83, which: 83, ctrlKey: !mac, metaKey: mac,
    bubbles: true, cancelable: true}));
  return "shortcut";
}

export default {
  initialize({ model }) {
    const onMessage = (msg) => {
      if (msg && msg.type === "save") {
        model.send({ type: "save-requested", how: requestSave() });
      }
    };
    model.on("msg:custom", onMessage);
    return () => model.off("msg:custom", onMessage);
  },
};
"""


class SaveRequest(anywidget.AnyWidget):
    """Asks the page to save the current notebook (:meth:`request`); see the module docstring."""

    _esm = _SAVE_ESM

    def __init__(self, **kwargs):
        super().__init__(**kwargs)
        #: how the page last saved ("command" or "shortcut"), as it replied (after the click's handler)
        self.last_reply: str | None = None
        self.on_msg(self._on_reply)

    def request(self) -> None:
        """Send the page the save request (it acts at once; the kernel cannot see the result)."""
        self.send({"type": "save"})

    def _on_reply(self, _widget, content, _buffers) -> None:
        if isinstance(content, dict) and content.get("type") == "save-requested":
            self.last_reply = str(content.get("how"))


class SubmitButton(ShownWidget):
    """The button and its status line; :meth:`submit` does a click's work (tests call it)."""

    def __init__(self, assignment: str, notebook: str | Path | None = None, save_wait_s: float = 10.0):
        if save_wait_s < 0:
            raise ValueError(f"save_wait_s must be >= 0 seconds, got {save_wait_s}")
        self.assignment = assignment
        self.notebook = Path(notebook or f"{assignment}.ipynb")
        self.save_wait_s = save_wait_s
        self.button = w.Button(description="Submit", button_style="success", icon="upload")
        self.button.add_class("umirobot-submit")
        self.status = w.HTML()
        self.status.add_class("umirobot-submit-status")
        self.saver = SaveRequest()
        self.button.on_click(lambda _b: self.submit())
        #: a laptop's hand-in is named after the installed quiz key's id, else the id typed here
        self.student_box = w.Text(description="Student id", placeholder="your student id")
        self.student_box.layout.display = "none"  # shown only when no quiz key names the student
        self.feedback_button = w.Button(description="My feedback", icon="comment")
        self.feedback_button.add_class("umirobot-feedback")
        self.feedback_button.on_click(lambda _b: self.show_feedback())
        self.feedback = w.HTML()
        self.feedback.add_class("umirobot-feedback-text")
        buttons = [self.button, self.feedback_button] if on_hub() else [self.button]
        self.widget = w.VBox([w.HBox(buttons), self.student_box, self.status, self.feedback])

    def _save(self) -> bool:
        """Ask the page to save; True once the file on disk changed (False: the wait ran out)."""
        before = self.notebook.stat().st_mtime_ns
        self.status.value = "Saving the notebook ..."
        self.saver.request()
        deadline = time.monotonic() + self.save_wait_s
        while time.monotonic() < deadline:
            if self.notebook.stat().st_mtime_ns != before:
                return True
            time.sleep(0.1)  # the page saves through the server, asynchronously
        return False

    def submit(self, save: bool = True) -> dict | None:
        """Save (if asked), upload, say what happened; the service's record, or None."""
        if not self.notebook.is_file():
            self.status.value = (f"<span style='color:#b00'>{html.escape(str(self.notebook))} not found; "
                                 "run this cell in the assignment's own notebook.</span>")
            return None
        if not on_hub():
            return self.hand_in(save)
        saved = self._save() if save else None
        try:
            entry = submit_notebook(self.notebook, self.assignment)
        except HubServiceError as exc:
            self.status.value = f"<span style='color:#b00'>Not submitted: {html.escape(str(exc))}</span>"
            return None
        late = " <b style='color:#b00'>(after the due date: marked late)</b>" if entry["late"] else ""
        unsaved = ("" if saved is not False else
                   " <b style='color:#b00'>The page did not save the notebook: this is its last saved "
                   "version. Save it (Ctrl-S) and press Submit again.</b>")
        self.status.value = (f"Submitted as <b>{html.escape(entry['student'])}</b> at {html.escape(entry['time'])}"
                             f" ({entry['bytes']} bytes){late}. You may submit again; the last one counts.{unsaved}")
        return entry

    def hand_in(self, save: bool = True):
        """Off the hub: save (if asked), then write the hand-in zip; the :class:`~umirobot_edu.course.handin.Handin`, or None."""
        saved = self._save() if save else None
        try:
            workspace = find_workspace(self.notebook.resolve().parent)
            handin = make_handin(workspace, self.student_box.value.strip() or None, self.assignment)
        except NoStudentId as exc:
            self.student_box.layout.display = None  # now the student can type it in
            self.status.value = (f"<span style='color:#b00'>{html.escape(str(exc))}.</span> Or type your "
                                 "student id above and press Submit again.")
            return None
        except (HandinError, OSError) as exc:
            self.status.value = f"<span style='color:#b00'>Not handed in: {html.escape(str(exc))}</span>"
            return None
        unsaved = ("" if saved is not False else
                   " <b style='color:#b00'>The page did not save the notebook: the zip holds its last saved "
                   "version. Save it (Ctrl-S) and press Submit again.</b>")
        self.status.value = (f"Not on the course hub, so this notebook and your quiz answers are in the zip "
                             f"<code>{html.escape(str(handin.path))}</code> ({len(handin.files)} files, as "
                             f"<b>{html.escape(handin.student)}</b>). {html.escape(UPLOAD_HINT)}{unsaved}"
                             + "".join(f"<br><i>{html.escape(w_)}</i>" for w_ in handin.warnings))
        return handin

    def show_feedback(self) -> list[Path]:
        """On the hub: fetch the feedback published for you, save it, show it; the files written."""
        try:
            written, items = fetch_feedback()
        except HubServiceError as exc:
            self.feedback.value = f"<span style='color:#b00'>No feedback fetched: {html.escape(str(exc))}</span>"
            return []
        mine = [item for item in items if item["assignment"] == self.assignment]
        if not mine:
            self.feedback.value = (f"No feedback on {html.escape(self.assignment)} yet"
                                   + (f" (feedback on {len(items)} other assignment(s) is in "
                                      f"<code>~/{FEEDBACK_FOLDER}</code>)." if items else "."))
            return written
        last = mine[-1]
        self.feedback.value = (f"<p>Feedback on {html.escape(self.assignment)}, published "
                               f"{html.escape(last['time'])} (saved in <code>~/{FEEDBACK_FOLDER}</code>):</p>"
                               + markdown_to_html(last["text"]))
        return written


def submit_button(assignment: str, notebook: str | Path | None = None) -> SubmitButton:
    """The Submit button of ``assignment`` (its notebook ``ASSIGNMENT.ipynb`` in the current folder by default)."""
    return SubmitButton(assignment, notebook)
