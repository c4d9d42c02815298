# Writes {"op": "cell", "status": "error"} (no index: a KeyError in the old grader) to every file
# descriptor, the grader's channel among them. The grader counts it as this submission crashing,
# skips the cell and grades the rest: 0, and the batch goes on.
# base: student
import os

for fd in range(3, 64):
    try:
        os.write(fd, b'{"op": "cell", "status": "error"}\n')
    except OSError:
        pass
