"""The instructor's tools: grading, the student edition, quiz keys and grades, the course's JupyterHub.

This is the second of the repository's two products. The students' library
(``maths control arms teleop viz ui`` and the student side of ``course``)
never imports it, and the student edition does not ship it
(``umirobot-edu release``): a student who opens the library finds the
library. This package may import the students' ``course`` layer, never the
other way round (``tests/test_layout.py``).

=============  ==============================================================
``grading``    assignments: student versions, the sandboxed grader, gradebooks, Gradescope
``release``    the student edition: its content, the leak scan, its own git history
``quiz``       quiz keys per student, grading of response files, LMS exports
``hub``        the course's JupyterHub: config, spawner, the quiz service, collection
``challenge``  the challenge's peer-scored results and the survey's report
``term``       the course gradebook over every assessment, LMS imports, Moodle's feedback zip
=============  ==============================================================

:data:`COMMANDS` are the instructor's ``umirobot-edu`` commands; the CLI adds
them when this package is installed (:mod:`umirobot_edu.cli`).
"""
from __future__ import annotations

#: command -> (module, one-line help): added to the students' commands by umirobot_edu.cli;
#: a name that is also a student command ("quiz") replaces it with the instructor's superset
COMMANDS: dict[str, tuple[str, str]] = {
    "assign": ("umirobot_edu.instructor.grading.commands", "write the student version of an assignment"),
    "grade": ("umirobot_edu.instructor.grading.commands", "grade submissions of an assignment"),
    "similarity": ("umirobot_edu.instructor.grading.commands",
                   "rerun a batch's similarity report (a flag for you, never a score)"),
    "gradebook": ("umirobot_edu.instructor.grading.gradebook",
                  "rebuild a batch's gradebook from its results; --course: the course gradebook of the term"),
    "handins": ("umirobot_edu.instructor.term.handins",
                "unpack laptop students' hand-in zips (an LMS download) for grade and quiz term"),
    "feedback": ("umirobot_edu.instructor.term.moodle_feedback",
                 "return a batch's feedback: Moodle's feedback zip (--moodle WORKSHEET.csv) or the hub (--hub URL)"),
    "release": ("umirobot_edu.instructor.release.edition", "write the student edition (the repository students clone)"),
    "quiz": ("umirobot_edu.instructor.quiz.cli", "check, grade or export the weekly quizzes; install a quiz key"),
    "hub": ("umirobot_edu.instructor.hub.cli", "run the course's JupyterHub on this machine (--demo)"),
    "collect": ("umirobot_edu.instructor.hub.collect", "collect an assignment's submissions from the hub (--hub URL)"),
    "challenge": ("umirobot_edu.instructor.challenge.cli",
                  "the challenge: teams, collect from the hub, results page and chart; the students' actions"),
    "survey": ("umirobot_edu.instructor.challenge.cli", "the survey: collect from the hub, the paper's chart (report)"),
}
