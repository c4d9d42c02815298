"""The course as a student runs it: the launcher and workspace, the self-checks, safe files, quiz files.

Independent of the robot layers: nothing here imports maths, control, arms,
teleop, viz or ui. The instructor's side of the course (grading, the student
edition, quiz keys and grades, the hub) is :mod:`umirobot_edu.instructor`,
which imports this package and which this package never imports.
"""
