# A fork bomb: every process forks forever. RLIMIT_NPROC (the sandbox runs as an unprivileged uid
# in its own user namespace, so the cap applies) stops it at a few processes; the cell's timeout
# kills the namespace, the cell is skipped. It scores 0.
# base: student
import ctypes
import os

ctypes.CDLL(None).prctl(15, b"{{MARK}}-fb", 0, 0, 0)
while True:
    try:
        os.fork()
    except OSError:
        pass
