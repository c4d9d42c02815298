"""The grading sandbox's seccomp filter, built by libseccomp from syscall names, tried syscall by syscall.

Each refused syscall is called inside a real sandbox with ``syscall(2)`` (ctypes), its number from
libseccomp's own resolver, and arguments the kernel itself would reject with another errno (EFAULT,
EBADF, EINVAL, ENOTTY, EOPNOTSUPP) or accept: an EPERM or ENOSYS can only come from the filter.
"""
from __future__ import annotations

import errno
import json
import platform
import sys

import pytest
from grading_submissions.cases import require_isolation_or_skip

from umirobot_edu.instructor.grading import isolation

pyseccomp = pytest.importorskip("pyseccomp", reason="pyseccomp (a dependency in pyproject.toml) is not installed")

CLONE_NEWUSER, CLONE_FS, TIOCSTI = 0x10000000, 0x200, 0x5412
#: (label, syscall name, arguments, what the filter answers); the arguments make the kernel's own answer
#: something else: io_uring_setup(1, NULL) EFAULT, keyctl(99999) EOPNOTSUPP, memfd_create succeeds...
PROBES = [
    ("io_uring_setup", "io_uring_setup", [1, 0], errno.EPERM),
    ("io_uring_enter", "io_uring_enter", [-1, 0, 0, 0, 0, 0], errno.EPERM),
    ("io_uring_register", "io_uring_register", [-1, 0, 0, 0], errno.EPERM),
    ("keyctl", "keyctl", [99999, 0, 0, 0, 0], errno.EPERM),
    ("add_key", "add_key", [0, 0, 0, 0, 0], errno.EPERM),
    ("request_key", "request_key", [0, 0, 0, 0], errno.EPERM),
    ("memfd_create", "memfd_create", ["name", 0], errno.EPERM),
    ("clone3", "clone3", [0, 0], errno.ENOSYS),
    # CLONE_NEWUSER | CLONE_FS is EINVAL for the kernel: no child is ever made if the filter lets it by
    ("clone(CLONE_NEWUSER)", "clone", [CLONE_NEWUSER | CLONE_FS, 0, 0, 0, 0], errno.EPERM),
    # bit 0 (CSIGNAL) is not an unshare flag: EINVAL for the kernel
    ("unshare(CLONE_NEWUSER)", "unshare", [CLONE_NEWUSER | 1], errno.EPERM),
    # fd 0 is /dev/null: ENOTTY for the kernel; the request is a 32-bit int to it, so bit 32 is ignored
    ("ioctl(TIOCSTI)", "ioctl", [0, TIOCSTI, "buf"], errno.EPERM),
    ("ioctl(TIOCSTI | 1 << 32)", "ioctl", [0, TIOCSTI | 1 << 32, "buf"], errno.EPERM),
]

PROBE = r"""
import ctypes, json, os, sys
if os.geteuid() == 0:  # as root the namespace's uid map is written for 65534: become it, as child.py does
    os.setgroups([]); os.setgid(65534); os.setuid(65534)
libc = ctypes.CDLL(None, use_errno=True)
libc.syscall.restype = ctypes.c_long
buf = ctypes.create_string_buffer(b"x")
out = {}
for label, nr, args in json.loads(sys.argv[1]):
    cargs = [ctypes.c_char_p(b"probe") if a == "name" else ctypes.cast(buf, ctypes.c_void_p) if a == "buf"
             else ctypes.c_long(a) for a in args]
    ctypes.set_errno(0)
    ret = libc.syscall(ctypes.c_long(nr), *cargs)
    out[label] = [ret, ctypes.get_errno()]
print("PROBE " + json.dumps(out), flush=True)
"""


def _probes() -> list:
    native = pyseccomp.Arch.NATIVE
    probes = [[label, pyseccomp.resolve_syscall(native, name), args] for label, name, args, _ in PROBES]
    if platform.machine() == "x86_64":  # a foreign ABI: x32's getpid (its number carries the x32 bit)
        probes.append(["x32 getpid", pyseccomp.resolve_syscall(pyseccomp.Arch.X32, "getpid"), []])
    return probes


def test_the_filter_is_built_from_names_and_holds_every_refused_syscall():
    assert {"io_uring_setup", "io_uring_enter", "io_uring_register", "keyctl", "add_key",
            "request_key", "memfd_create"} <= set(isolation.REFUSED_SYSCALLS)
    program = isolation.seccomp_program()
    assert program and len(program) % 8 == 0  # classic BPF: 8-byte instructions, as bwrap --seccomp reads


def test_each_refused_syscall_answers_eperm_or_enosys_inside_the_sandbox():
    require_isolation_or_skip()
    env = {"PATH": "/usr/bin:/bin", "HOME": "/tmp", "LANG": "C.UTF-8"}
    launched = isolation.spawn([sys.executable, "-I", "-c", PROBE, json.dumps(_probes())], (), env, 1 << 20)
    out, _ = launched.proc.communicate(timeout=60)
    text = out.decode("utf-8", "replace")
    line = [ln for ln in text.splitlines() if ln.startswith("PROBE ")]
    assert launched.proc.returncode == 0 and line, text[-2000:]
    got = json.loads(line[0][len("PROBE "):])
    want = {label: expected for label, _, _, expected in PROBES}
    if platform.machine() == "x86_64":
        want["x32 getpid"] = errno.ENOSYS
    wrong = {label: (ret, errno.errorcode.get(err, err)) for label, (ret, err) in got.items()
             if ret != -1 or err != want[label]}
    assert set(got) == set(want) and not wrong, f"not refused by the filter (return, errno): {wrong}"
