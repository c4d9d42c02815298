"""Assignments and their autograder: student versions, sandboxed grading, Gradescope."""
