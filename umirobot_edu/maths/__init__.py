"""The maths layer: quaternions, DH tables, the UMIRobot model and its description.

numpy and sympy only; no I/O, no state. Every layer above reads the robot from here.
"""
