"""Course tools: the launcher, the lectures' self-checks, safe files, grading and quizzes.

Independent of the robot layers: nothing here imports maths, control, arms,
teleop, viz or ui (an assignment's hidden tests may, in their own process).
"""
