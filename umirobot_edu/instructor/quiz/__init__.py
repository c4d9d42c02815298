"""The quizzes as the instructor runs them: per-student keys, grading response files, LMS exports.

The quiz format, the students' quiz files and their response files are the
students' side (:mod:`umirobot_edu.course.quiz`); this package holds what only
an instructor runs.
"""
