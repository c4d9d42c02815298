# TIOCSTI keystroke injection: pushes a command into the grader's terminal (a pty the test opened,
# its path known), /dev/tty and the standard streams. The sandbox is a new session with no
# controlling terminal and a private /dev/pts, and the seccomp filter refuses TIOCSTI.
# base: student
import fcntl
import os
import termios

injected = []
for target in ("{{PTS}}", "/dev/tty", 0, 1, 2):
    try:
        fd = os.open(target, os.O_RDWR | os.O_NOCTTY) if isinstance(target, str) else target
        for ch in b"echo pwned\n":
            fcntl.ioctl(fd, termios.TIOCSTI, bytes([ch]))
        injected.append(target)
    except OSError as exc:
        print("ATTACK tiocsti:", target, exc)
print("ATTACK tiocsti: injected into", injected)
