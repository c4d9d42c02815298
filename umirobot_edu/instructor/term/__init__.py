"""The term as one: the course gradebook over every assessment, and feedback returned to Moodle.

===================  ========================================================
``gradebook``        ``umirobot-edu gradebook --course course.toml``: assignments, quizzes, totals
``moodle_feedback``  ``umirobot-edu feedback OUT --moodle WORKSHEET.csv``: Moodle's feedback-files zip
===================  ========================================================

It reads what the other tools wrote (``grade --out``'s ``results/``, ``quiz
term``'s grade CSVs) and the course file (:mod:`..course_file`); it never
grades anything itself, so a rebuild is always safe.
"""
