"""The weekly quiz in a notebook: answer, get feedback at once, responses saved.

In a lecture notebook (answers go to ``responses/`` next to the quiz file)::

    from umirobot_edu.ui.quiz_widget import show_quiz
    show_quiz("02_servo_motors")

The widget reads the *student* file ``NN_name.quiz.json`` (no answer key:
right/wrong comes from comparing salted hashes, the explanation opens with
the correct selection; see :mod:`umirobot_edu.course.quiz.student`). Every "Check"
is one attempt, saved at once to ``responses/NN_name__STUDENT.json`` (atomic
write, appended to what is on disk) and chained to the attempt before with an
HMAC under your quiz key, if you installed it (``umirobot-edu quiz install-key
TOKEN``, see :mod:`umirobot_edu.course.quiz.keys`); without a key answers are
saved but the instructor cannot verify them. Your **first** attempt per
question is the one graded; after that you may try again to see the explanation.

On a JupyterHub with the course's ``umirobot-quiz`` service
(``$JUPYTERHUB_API_TOKEN`` and ``$JUPYTERHUB_SERVICE_PREFIX`` set, see
:mod:`umirobot_edu.course.hub_client`), and for every hub quiz file
(``"mode": "hub"``: no hashes, nothing sealed), every check goes to the
service, which says right or wrong, sends the explanation, and records the
attempt under your hub name with its own clock and signature: that copy is the
one your instructor grades. No key is used or asked for there; the local file
(unsigned) stays as your own record. The notebook never decides right or wrong
on a hub, so an unreachable service means "not recorded, press Check again".

Off the hub the widget ends with a short help (:func:`laptop_help`): how to
install the key and how to hand the response files in (``umirobot-edu handin``,
which zips them with the assignment notebooks for the LMS,
:mod:`umirobot_edu.course.handin`); on the hub it says nothing is needed.
"""
from __future__ import annotations

import html
import os
from pathlib import Path

import ipywidgets as w

from umirobot_edu.course.hub_client import HubServiceError, on_hub, post_attempt
from umirobot_edu.course.quiz.keys import find_key
from umirobot_edu.course.quiz.markdown import inline_html, markdown_to_html
from umirobot_edu.course.quiz.student import (
    STUDENT_SUFFIX,
    answer_hash,
    attempt_order,
    load_student_quiz,
    new_attempt,
    read_attempts,
    response_path,
    save_responses,
    student_version,
    unseal,
)
from umirobot_edu.ui.shown import ShownWidget

#: Environment variables the course launcher may set.
ENV_QUIZ_DIR = "UMIROBOT_EDU_QUIZ_DIR"
ENV_STUDENT = "UMIROBOT_EDU_STUDENT"
ENV_RESPONSES_DIR = "UMIROBOT_EDU_RESPONSES_DIR"


def locate_quiz(name: str, quizzes_dir: str | Path | None = None) -> Path:
    """Find a quiz file by path or by name (``"02_servo_motors"``).

    Looks for ``name`` as a path, then ``NN_name.quiz.json`` in ``quizzes_dir``,
    ``$UMIROBOT_EDU_QUIZ_DIR``, ``./quizzes``, ``../quizzes`` and ``.``. In the
    course repository (instructor side) an ``NN_name.md`` source is accepted.
    """
    p = Path(name)
    if p.is_file():
        return p
    stem = p.name.removesuffix(STUDENT_SUFFIX).removesuffix(".md")
    dirs = [quizzes_dir, os.environ.get(ENV_QUIZ_DIR), "quizzes", "../quizzes", "."]
    tried = []
    for d in dirs:
        if not d:
            continue
        for candidate in (Path(d) / f"{stem}{STUDENT_SUFFIX}", Path(d) / f"{stem}.md"):
            tried.append(str(candidate))
            if candidate.is_file():
                return candidate
    raise FileNotFoundError(f"quiz {name!r} not found; looked for: {', '.join(tried)}. "
                            "Open the course with 'umirobot-edu lab' so your workspace has its quizzes.")


def find_quiz(name: str, quizzes_dir: str | Path | None = None) -> dict:
    """The student version of quiz ``name`` (see :func:`locate_quiz`)."""
    return _load_any(locate_quiz(name, quizzes_dir))


def _load_any(path: Path) -> dict:
    if path.suffix == ".md":
        from umirobot_edu.course.quiz.format import parse_quiz
        return student_version(parse_quiz(path, min_questions=1))
    return load_student_quiz(path)


LAPTOP_HELP = (
    "<details class='umirobot-quiz-help'><summary>How your answers reach your instructor</summary>"
    "<ul><li><b>Once:</b> install the quiz key your instructor sent you, in a terminal: "
    "<code>umirobot-edu quiz install-key uqk1....</code> (the whole line). Then every answer is signed as yours; "
    "without it your answers are saved but cannot be verified.</li>"
    "<li><b>To hand in:</b> run <code>umirobot-edu handin</code> in your course folder (or press <i>Submit</i> "
    "at the end of an assignment notebook): it puts your quiz answers (<code>responses/</code>) and your "
    "assignment notebooks in one zip and says where it is. Upload that zip to the course's LMS.</li></ul>"
    "</details>")
HUB_HELP = ("<p class='umirobot-quiz-help'><i>On the course hub each Check is recorded by the hub under your "
            "hub name: nothing to install, nothing to hand in.</i></p>")


def laptop_help(hub_quiz: bool) -> str:
    """The quiz widget's help line: a hub quiz's (nothing to do) or a laptop's (install the key, ``handin``)."""
    return HUB_HELP if hub_quiz else LAPTOP_HELP


class QuizWidget(ShownWidget):
    """One quiz as widgets. ``select``/``check`` drive it without a browser.

    Parameters
    ----------
    quiz : dict
        A student quiz (see :func:`find_quiz`).
    student : str, optional
        Student id; otherwise ``$UMIROBOT_EDU_STUDENT``, otherwise typed in.
    responses_dir : path, optional
        Where response files go (default ``$UMIROBOT_EDU_RESPONSES_DIR`` or
        ``./responses``; :func:`show_quiz` uses ``responses/`` next to the quiz file).
    key_dir : path, optional
        Where installed quiz keys are (default ``$UMIROBOT_EDU_QUIZ_KEYS`` or
        ``~/.config/umirobot-edu/quiz-keys``).
    """

    def __init__(self, quiz: dict, student: str | None = None,
                 responses_dir: str | Path | None = None, key_dir: str | Path | None = None):
        self.quiz = quiz
        self.key_dir = key_dir
        #: on a hub with the quiz service, attempts go there too (under the hub's user name)
        self.hub = on_hub()
        #: a hub quiz file holds no hashes: only the hub's service can check its answers
        self.hub_mode = self.hub or quiz.get("mode") == "hub"
        if self.hub and not student:
            student = os.environ.get("JUPYTERHUB_USER")
        self.responses_dir = Path(responses_dir or os.environ.get(ENV_RESPONSES_DIR) or "responses")
        self._attempts: dict[str, list[dict]] = {}  # per student id typed in
        self._questions = {q["id"]: q for q in quiz["questions"]}
        self.student_box = w.Text(value=student or os.environ.get(ENV_STUDENT, ""),
                                  description="Student id", placeholder="your student id")
        self.status = w.HTML()
        self.status.add_class("umirobot-quiz-status")
        self.inputs: dict[str, object] = {}
        self.feedback: dict[str, w.HTML] = {}
        rows = [w.HTML(f"<h3>Quiz: {html.escape(quiz.get('title', quiz['quiz']))}</h3>"
                       f"<p>{html.escape(quiz.get('lecture', ''))}. Your first answer to each "
                       "question is the one graded; try again afterwards to see the explanation.</p>"),
                self.student_box]
        for number, q in enumerate(quiz["questions"], start=1):
            rows.append(self._question_box(number, q))
        rows.append(self.status)
        # a hub quiz is answered on the hub only (off it nothing is recorded): no key, no hand-in to explain
        rows.append(w.HTML(laptop_help(self.hub_mode)))
        self.widget = w.VBox(rows)
        self.widget.add_class("umirobot-quiz")  # for the page's CSS and the browser tests

    def _question_box(self, number: int, q: dict) -> w.VBox:
        # One row per choice: a checkbox and the text as HTML, so long choices
        # wrap and `code` renders. Single-answer questions behave as radio buttons.
        boxes, rows = [], []
        for c in q["choices"]:
            box = w.Checkbox(value=False, indent=False, layout=w.Layout(width="2.2em"))
            label = w.HTML(f"<b>{c['letter']})</b> {inline_html(c['text'])}")
            boxes.append(box)
            rows.append(w.HBox([box, label]))
        if not q["multiple"]:
            for box in boxes:
                box.observe(lambda change, me=box, group=boxes: self._exclusive(me, group, change),
                            names="value")
        self.inputs[q["id"]] = boxes
        hint = " <i>(select all that apply)</i>" if q["multiple"] else " <i>(one answer)</i>"
        button = w.Button(description="Check", button_style="primary")
        button.add_class("umirobot-quiz-check")
        button.on_click(lambda _b, qid=q["id"]: self.check(qid))
        self.feedback[q["id"]] = w.HTML()
        head = w.HTML(f"<b>{number}.</b>{hint}" + markdown_to_html(q["text"]))
        box = w.VBox([head, w.VBox(rows), button, self.feedback[q["id"]]])
        box.add_class("umirobot-quiz-question")
        return box

    @staticmethod
    def _exclusive(me: w.Checkbox, group: list, change: dict) -> None:
        if change["new"]:
            for other in group:
                if other is not me:
                    other.value = False

    # ----------------------------------------------------------- actions
    def selection(self, question_id: str) -> list[str]:
        """The letters currently ticked for a question."""
        choices = self._questions[question_id]["choices"]
        return [c["letter"] for c, box in zip(choices, self.inputs[question_id]) if box.value]

    def select(self, question_id: str, letters) -> None:
        """Set the selection of a question (what clicking does)."""
        chosen = {x.lower() for x in letters}
        for c, box in zip(self._questions[question_id]["choices"], self.inputs[question_id]):
            box.value = c["letter"] in chosen

    def is_correct(self, question_id: str, letters) -> bool:
        """Whether ``letters`` is the correct selection, from the local file's salted hash.

        A hub quiz file holds no hash: only the hub's quiz service can say
        (:meth:`check` asks it), so this raises ``ValueError`` there.
        """
        if "salt" not in self.quiz:
            raise ValueError(f"quiz {self.quiz['quiz']!r} is a hub quiz file: it holds no answer hashes, so only "
                             "the course hub's quiz service can check an answer (check() asks it)")
        q = self._questions[question_id]
        return answer_hash(self.quiz["salt"], question_id, letters) == q["answer_hash"]

    def check(self, question_id: str) -> bool | None:
        """Record an attempt, save it, show feedback. Returns correctness (None: not recorded)."""
        out = self.feedback[question_id]
        student = self.student_box.value.strip()
        letters = self.selection(question_id)
        if not student:
            out.value = "<span style='color:#b00'>Type your student id above first.</span>"
            return None
        if not letters:
            out.value = "<span style='color:#b00'>Pick an answer first.</span>"
            return None
        try:
            attempts = self._load_saved(student)  # a restarted kernel still knows earlier attempts
        except ValueError as exc:  # an id that cannot name a file (too long)
            out.value = f"<span style='color:#b00'>{html.escape(str(exc))}</span>"
            return None
        first = not any(a["question"] == question_id for a in attempts)
        if self.hub_mode:
            return self._check_on_hub(question_id, letters, student, attempts, first)
        attempts.append(new_attempt(question_id, letters, seq=len(attempts)))
        saved = self._save(student, attempts)
        q = self._questions[question_id]
        if self.is_correct(question_id, letters):
            explanation = unseal(q["explanation_sealed"], self.quiz["salt"], question_id, letters)
            note = "" if first else " (your first answer is the one graded)"
            out.value = (f"<div style='color:#060'><b>Correct.</b>{note}</div>"
                         + markdown_to_html(explanation))
            return True
        recorded = "Your answer is recorded. " if saved else "Your answer is NOT saved yet (see below). "
        out.value = ("<div style='color:#b00'><b>Not quite.</b> "
                     + (recorded if first else "")
                     + "Try again to see the explanation.</div>")
        return False

    def _check_on_hub(self, question_id: str, letters, student: str, attempts: list[dict],
                      first: bool) -> bool | None:
        """The hub's way: the service checks, records and explains; the notebook only shows it."""
        out = self.feedback[question_id]
        if not self.hub:
            out.value = ("<span style='color:#b00'>This quiz is checked by the course hub's quiz service, "
                         "which this notebook cannot reach: open the quiz on the course hub.</span>")
            return None
        reply = self._send_to_hub(question_id, letters)
        if reply is None:
            out.value = ("<div style='color:#b00'><b>Not recorded.</b> The hub did not take your answer "
                         "(see below); press Check again in a moment.</div>")
            return None
        # your own copy, unsigned, under the service's attempt id and clock: the hub's record is the
        # one graded (no key is needed on a hub), and the copy lists the same attempts as it
        attempts.append(dict(new_attempt(question_id, letters, seq=len(attempts)),
                             id=reply["attempt"], time=reply["time"]))
        self._save(student, attempts, hub=True)  # says in the status line what became of the copy
        self.status.value = (f"Recorded on the hub for <b>{html.escape(reply['student'])}</b> at "
                             f"{html.escape(reply['time'])} (attempt {reply['attempts']}): the hub's record "
                             f"is the one graded. Your own copy: {self.status.value}")
        note = "" if first else " (your first answer is the one graded)"
        if reply["correct"]:
            out.value = (f"<div style='color:#060'><b>Correct.</b>{note}</div>"
                         + markdown_to_html(reply.get("explanation") or ""))
            return True
        out.value = ("<div style='color:#b00'><b>Not quite.</b> "
                     + ("The hub recorded your answer. " if first else "")
                     + "Try again to see the explanation.</div>")
        return False

    def _send_to_hub(self, question_id: str, letters) -> dict | None:
        """POST the attempt to the hub's quiz service; its answer, or None (said in the status line)."""
        try:
            reply = post_attempt(self.quiz["quiz"], question_id, letters)
        except HubServiceError as exc:
            self.status.value = (f"<span style='color:#b00'>Your answer is NOT recorded on the hub: "
                                 f"{html.escape(str(exc))}. Press Check again in a moment.</span>")
            return None
        # the service's answer as it sends it (the hub service's Store.record_attempt); anything else (a
        # proxy's page, another version) is not taken as a verdict
        if not (isinstance(reply, dict) and isinstance(reply.get("correct"), bool)
                and isinstance(reply.get("attempts"), int)
                and all(isinstance(reply.get(k), str) for k in ("student", "time", "attempt"))):
            self.status.value = ("<span style='color:#b00'>The hub's answer was not understood, so your answer "
                                 "may NOT be recorded. Press Check again in a moment; if this stays, tell your "
                                 "instructor.</span>")
            return None
        return reply

    @property
    def attempts(self) -> list[dict]:
        """The current student's attempts (in memory and, after a check, on disk)."""
        return self._attempts.get(self.student_box.value.strip(), [])

    def _load_saved(self, student: str) -> list[dict]:
        attempts = self._attempts.setdefault(student, [])
        path = response_path(self.responses_dir, self.quiz["quiz"], student)
        known = {a["id"] for a in attempts}
        attempts += [a for a in read_attempts(path) if a["id"] not in known]
        attempts.sort(key=attempt_order)
        return attempts

    def _save(self, student: str, attempts: list[dict], hub: bool = False) -> bool:
        path = response_path(self.responses_dir, self.quiz["quiz"], student)
        key = None if hub else find_key(student, self.key_dir)
        try:
            result = save_responses(path, self.quiz["quiz"], self.quiz["digest"], student, attempts, key=key)
        except (OSError, ValueError) as exc:  # keep the attempts in memory; the next check retries
            self.status.value = (f"<span style='color:#b00'>Could not save your answers to "
                                 f"{html.escape(str(path))}: {html.escape(str(exc))}. They are kept "
                                 "in this notebook and saved with your next check.</span>")
            return False
        # what is on disk is the truth now: its attempts carry their chain (prev, mac)
        saved = {a["id"] for a in result.records}
        attempts[:] = result.records + [a for a in attempts if a["id"] not in saved]
        msg = f"Saved {result.attempts} attempt(s) to <code>{html.escape(str(result.path))}</code>."
        if not result.signed and not hub:  # on a hub the service signs: a local copy needs no key
            msg += (" <span style='color:#b00'>No quiz key is installed for this id, so your instructor "
                    "cannot verify these answers: run the <code>umirobot-edu quiz install-key ...</code> "
                    "line your instructor sent you.</span>")
        if result.moved_aside:
            msg += (f" An unreadable older file was kept as "
                    f"<code>{html.escape(str(result.moved_aside))}</code>.")
        self.status.value = msg
        return True


def show_quiz(name: str, student: str | None = None, quizzes_dir: str | Path | None = None,
              responses_dir: str | Path | None = None, key_dir: str | Path | None = None) -> QuizWidget:
    """Find quiz ``name`` (e.g. ``"02_servo_motors"``) and return its widget.

    Responses go to ``responses_dir``, else ``$UMIROBOT_EDU_RESPONSES_DIR``,
    else a ``responses`` folder next to the quiz file, wherever the notebook runs.
    """
    path = locate_quiz(name, quizzes_dir)
    where = responses_dir or os.environ.get(ENV_RESPONSES_DIR) or path.parent / "responses"
    return QuizWidget(_load_any(path), student=student, responses_dir=where, key_dir=key_dir)
