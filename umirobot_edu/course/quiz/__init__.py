"""The weekly quizzes as students have them: the Markdown format, student files, response files, keys.

Grading responses, issuing keys and the LMS exports are the instructor's
(:mod:`umirobot_edu.instructor.quiz`).
"""
