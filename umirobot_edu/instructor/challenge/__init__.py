"""The teleoperation challenge's results and the end-of-course survey's report (the instructor's side).

* :mod:`.results`: each team's mean peer score per dimension, the winners (ties named), the page to post;
* :mod:`.survey`: the paper's "course rating" chart, each component's mean stacked by semester;
* :mod:`.cli`: ``umirobot-edu challenge ...`` and ``umirobot-edu survey ...``.

The students' side is :mod:`umirobot_edu.course.challenge` and :mod:`umirobot_edu.course.survey`; the hub's,
:mod:`umirobot_edu.instructor.hub.service.challenge`.
"""
