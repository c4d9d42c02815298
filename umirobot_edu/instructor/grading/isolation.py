"""Start a sandboxed process in its own Linux namespaces with bubblewrap (``bwrap``).

A student's notebook runs in a process that sees almost nothing of the machine:

* its own user, PID, network, mount, IPC, UTS and cgroup namespaces
  (``--unshare-all``, never ``--share-net``): no network at all (only its own
  loopback), no other process (every descendant dies with the namespace's
  init, ``setsid`` and double forks included), its own System V IPC;
* a file system of read-only binds of ``/usr``, the interpreter's prefixes,
  the site-packages folders and the installed package folder, plus a private,
  size-limited ``/tmp`` and ``/dev/shm``; not the repository, a home folder,
  the grading bundle, the instructor notebook, other submissions or the output
  folder;
* a new terminal session (``--new-session``: no controlling terminal, so no
  ``TIOCSTI`` keystroke injection) and a private ``/dev`` with its own
  ``/dev/pts``; a seccomp filter also refuses ``TIOCSTI``, new user
  namespaces (which could mount an unlimited tmpfs) and ``memfd_create``
  (memory files the address-space limit does not count);
* an unprivileged uid, 65534, that is *not* root outside the namespace either,
  since Linux exempts root from ``RLIMIT_NPROC``: run as a normal user, bwrap
  maps 65534 to that user; run as root (CI, Gradescope), the grader writes the
  namespace's uid map itself (``--userns-block-fd``) so that 65534 is the real
  ``nobody``, and the child drops to it before any student code runs (see
  ``child.py``).

bwrap's own arguments go through a pipe (``--args FD``), so nothing about the
grader is on a command line the sandbox can read in ``/proc``.
"""
from __future__ import annotations

import functools
import json
import os
import platform
import select
import shutil
import site
import struct
import subprocess
import sys
import time
from dataclasses import dataclass
from pathlib import Path

#: the uid and gid student code runs as, inside and (as root) outside the namespace
SANDBOX_ID = 65534
#: the writable area a sandboxed process has: /tmp (its home and cwd) and /dev/shm
SHM_BYTES = 8 << 20


class IsolationUnavailable(RuntimeError):
    """Namespaces cannot be used here; ``str()`` names the cause and the fix."""


def visible_paths() -> list[str]:
    """What the sandbox sees read-only besides ``/usr``: Python and the installed package."""
    package = Path(__file__).resolve().parents[2]  # .../umirobot_edu (grading -> instructor -> package)
    wanted = {sys.prefix, sys.base_prefix, sys.exec_prefix, sys.base_exec_prefix, str(package)}
    wanted |= {p for p in site.getsitepackages() if os.path.isdir(p)}
    user_site = site.getusersitepackages()
    if user_site in sys.path and os.path.isdir(user_site):
        wanted.add(user_site)
    return minimal_binds(wanted, keep_links=True)


def minimal_binds(paths, keep_links: bool = False) -> list[str]:
    """The folders to bind so that all of ``paths`` are visible, fewest first.

    Real paths (and, with ``keep_links``, the symlinked spellings too, so both
    resolve inside), without those under ``/usr`` (bound whole) or under
    another one in the list.
    """
    existing = {p for p in paths if p and os.path.isdir(p)}
    real = sorted({os.path.realpath(p) for p in existing} | (existing if keep_links else set()))
    kept: list[str] = []
    for path in real:
        if path == "/usr" or path.startswith("/usr/"):
            continue
        if not any(path.startswith(k.rstrip("/") + "/") for k in kept):
            kept.append(path)
    return kept


def _root_links() -> list[str]:
    """Mirror the host's top-level ``/bin``, ``/lib``... (symlinks into /usr, or directories)."""
    args: list[str] = []
    for name in ("bin", "sbin", "lib", "lib32", "lib64", "libx32"):
        path = "/" + name
        if os.path.islink(path):
            args += ["--symlink", os.readlink(path), path]
        elif os.path.isdir(path):
            args += ["--ro-bind", path, path]
    return args


def parent_dirs(paths: list[str]) -> list[str]:
    """``--dir`` for each parent of a bind (mode 0755, or /root would come out 0700).

    Not ``/tmp`` or ``/usr``: those are mounted whole (a course cloned under
    ``/tmp`` is bound on top of the private ``/tmp``, which must stay 1777).
    """
    args, made = [], set()
    for path in paths:
        parts = path.split("/")
        for i in range(2, len(parts)):
            parent = "/".join(parts[:i])
            if parent not in made and parent not in ("/tmp", "/usr") and not parent.startswith("/usr/"):
                made.add(parent)
                args += ["--perms", "0755", "--dir", parent]
    return args


def seccomp_program() -> bytes | None:
    """A classic-BPF seccomp filter: no new user namespaces, no ``TIOCSTI``, no ``memfd_create``, no foreign ABIs.

    ``memfd_create`` would give memory files that ``RLIMIT_AS`` never counts
    (written, not mapped), and ``/tmp`` and ``/dev/shm`` are size-limited tmpfs.

    ``clone3`` answers ENOSYS (its flags live in memory a filter cannot read;
    the C library then falls back to ``clone``, whose flags it can). ``None``
    on an architecture this does not know (bwrap's namespaces still apply).
    """
    arch = {"x86_64": (0xC000003E, 272, 56, 16, 319),
            "aarch64": (0xC00000B7, 97, 220, 29, 279)}.get(platform.machine())
    if arch is None:
        return None
    audit_arch, nr_unshare, nr_clone, nr_ioctl, nr_memfd = arch
    allow, eperm, enosys = 0x7FFF0000, 0x00050000 | 1, 0x00050000 | 38
    ld, jeq, jge, jset, ret = 0x20, 0x15, 0x35, 0x45, 0x06
    program = [
        (ld, 0, 0, 4), (jeq, 1, 0, audit_arch), (ret, 0, 0, enosys),    # 0-2 native ABI only
        (ld, 0, 0, 0), (jge, 0, 1, 0x40000000), (ret, 0, 0, enosys),    # 3-5 no x32 syscalls
        (jeq, 0, 1, 435), (ret, 0, 0, enosys),                          # 6-7 clone3
        (jeq, 0, 1, nr_memfd), (ret, 0, 0, eperm),                      # 8-9 memfd_create
        (jeq, 2, 0, nr_unshare), (jeq, 1, 0, nr_clone),                  # 10-11
        (jeq, 3, 6, nr_ioctl),                                          # 12
        (ld, 0, 0, 16), (jset, 0, 4, 0x10000000), (ret, 0, 0, eperm),    # 13-15 CLONE_NEWUSER
        (ld, 0, 0, 24), (jeq, 0, 1, 0x5412), (ret, 0, 0, eperm),         # 16-18 TIOCSTI
        (ret, 0, 0, allow),                                             # 19
    ]
    return b"".join(struct.pack("=HBBI", *ins) for ins in program)


def pipe_with(data: bytes) -> int:
    """The read end of a pipe already holding ``data`` (small: well under the pipe's buffer)."""
    r, w = os.pipe()
    try:
        os.write(w, data)
    finally:
        os.close(w)
    return r


@dataclass
class IsolatedProcess:
    """A bwrap-launched process: ``proc`` is bwrap's monitor, ``init_pid`` the namespace's init."""

    proc: subprocess.Popen
    init_pid: int | None

    def kill(self) -> None:
        """SIGKILL the namespace's init (every process in it dies), then the monitor."""
        if self.init_pid and self.proc.poll() is None:
            try:
                os.kill(self.init_pid, 9)
            except (ProcessLookupError, PermissionError):
                pass
        try:
            self.proc.kill()
        except ProcessLookupError:
            pass
        self.proc.wait()


def read_info(fd: int, deadline: float) -> dict:
    """bwrap's ``--info-fd`` JSON (the namespace init's pid), or ``{}`` if it died first."""
    buf = b""
    while time.monotonic() < deadline:
        readable, _, _ = select.select([fd], [], [], max(0.0, deadline - time.monotonic()))
        if not readable:
            break
        chunk = os.read(fd, 4096)
        if not chunk:
            break
        buf += chunk
        try:
            return json.loads(buf)
        except ValueError:
            continue
    return {}


def spawn(command: list[str], pass_fds: tuple[int, ...], env: dict[str, str], tmp_bytes: int,
          stdout=subprocess.PIPE) -> IsolatedProcess:
    """Run ``command`` in a fresh sandbox (see the module docstring).

    ``pass_fds`` stay open at the same numbers inside; ``tmp_bytes`` sizes the
    private ``/tmp``. Run as root, the uid map is written from here and the
    command must drop to :data:`SANDBOX_ID` itself (``child.py`` does).
    """
    as_root = os.geteuid() == 0
    paths = visible_paths()
    args = ["--unshare-all", "--unshare-user", "--die-with-parent", "--new-session", "--hostname", "sandbox",
            # the private areas first, so a course or an environment under /tmp is bound on top of them
            "--proc", "/proc", "--dev", "/dev",
            # 1777: as root the tmpfs belongs to the namespace's root, and 65534 must write there
            "--perms", "01777", "--size", str(int(tmp_bytes)), "--tmpfs", "/tmp",
            "--perms", "01777", "--size", str(SHM_BYTES), "--tmpfs", "/dev/shm",
            "--ro-bind", "/usr", "/usr"]
    args += _root_links() + parent_dirs(paths)
    for path in paths:
        args += ["--ro-bind", path, path]
    args += ["--remount-ro", "/", "--chdir", "/tmp"]
    fds = list(pass_fds)
    info_r, info_w = os.pipe()
    fds.append(info_w)
    args += ["--info-fd", str(info_w)]
    block_w = None
    if as_root:
        block_r, block_w = os.pipe()
        fds.append(block_r)
        args += ["--userns-block-fd", str(block_r)]
    else:
        args += ["--uid", str(SANDBOX_ID), "--gid", str(SANDBOX_ID), "--disable-userns"]
    program = seccomp_program()
    if program is not None:
        seccomp_fd = pipe_with(program)
        fds.append(seccomp_fd)
        args += ["--seccomp", str(seccomp_fd)]
    args_fd = pipe_with(b"".join(a.encode() + b"\0" for a in args))
    fds.append(args_fd)
    try:
        proc = subprocess.Popen([bwrap_path() or "bwrap", "--args", str(args_fd), "--"] + command,
                                pass_fds=tuple(fds), stdin=subprocess.DEVNULL, stdout=stdout,
                                stderr=subprocess.STDOUT, env=env, cwd="/")
    finally:
        for fd in fds[len(pass_fds):]:  # the launcher's own: the caller closes its pass_fds
            os.close(fd)
    try:
        info = read_info(info_r, time.monotonic() + 10.0)
        init_pid = info.get("child-pid") if isinstance(info.get("child-pid"), int) else None
        if as_root:
            if init_pid is not None:
                _map_ids(init_pid)
            os.write(block_w, b"1")
    except OSError:
        init_pid = None
    finally:
        os.close(info_r)
        if block_w is not None:
            os.close(block_w)
    return IsolatedProcess(proc, init_pid)


def _map_ids(pid: int) -> None:
    """As root: map 0 (bwrap's setup) and 65534 (the student) to themselves in the new namespace."""
    line = f"0 0 1\n{SANDBOX_ID} {SANDBOX_ID} 1\n"
    for name in ("uid_map", "gid_map"):
        with open(f"/proc/{pid}/{name}", "w") as fh:
            fh.write(line)


@functools.lru_cache(maxsize=1)
def bwrap_path() -> str | None:
    return shutil.which("bwrap")


@functools.lru_cache(maxsize=1)
def isolation_problem() -> str | None:
    """Why namespaces cannot be used on this machine (cause and fix), or ``None`` if they can.

    Probes once per process by starting a real sandbox that imports numpy.
    """
    if not sys.platform.startswith("linux"):
        return (f"this is {platform.system() or sys.platform}, and the grading sandbox needs Linux "
                "namespaces; grade on Linux (a VM or a container that allows user namespaces)")
    if bwrap_path() is None:
        return "bubblewrap is not installed; install it: sudo apt-get install bubblewrap"
    env = {"PATH": "/usr/bin:/bin", "HOME": "/tmp", "LANG": "C.UTF-8"}
    check = ("import os, numpy\n"
             "if os.geteuid() == 0:\n"
             f"    os.setgroups([]); os.setgid({SANDBOX_ID}); os.setuid({SANDBOX_ID})\n"
             "print('sandbox-ok', os.getuid())\n")
    try:
        launched = spawn([sys.executable, "-I", "-c", check], (), env, 1 << 20)
        out, _ = launched.proc.communicate(timeout=60)
    except (OSError, subprocess.SubprocessError) as exc:
        return f"bubblewrap could not be started ({exc})"
    text = out.decode("utf-8", "replace").strip()
    if launched.proc.returncode == 0 and f"sandbox-ok {SANDBOX_ID}" in text:
        return None
    hint = ""
    lowered = text.lower()
    if "permission" in lowered or "operation not permitted" in lowered or "no permissions" in lowered:
        hint = ("; user namespaces are forbidden here: allow them (Debian: sysctl "
                "kernel.unprivileged_userns_clone=1; Ubuntu 24.04: sysctl "
                "kernel.apparmor_restrict_unprivileged_userns=0, or an AppArmor profile for bwrap; "
                "Docker: run the container with --security-opt seccomp=unconfined or use a VM)")
    return f"a bubblewrap sandbox does not start here: {text[-400:] or 'no output'}{hint}"


def require_isolation() -> None:
    """Raise :class:`IsolationUnavailable` (cause, fix, and the unsafe flag) if namespaces are unusable."""
    problem = isolation_problem()
    if problem:
        raise IsolationUnavailable(
            f"refusing to run untrusted submissions without the namespace sandbox: {problem}. "
            "Only for submissions you trust, pass --unsafe-no-sandbox (grade(..., unsafe_no_sandbox=True)).")



def run_as_problem(user: str, python: str | None = None) -> str | None:
    """Why ``user`` cannot start ``python`` and import numpy (root only), or ``None`` if it can."""
    import pwd

    try:
        entry = pwd.getpwnam(user)
        done = subprocess.run([python or sys.executable, "-I", "-c", "import numpy"], user=entry.pw_uid,
                              group=entry.pw_gid, extra_groups=[], cwd="/", capture_output=True, text=True,
                              timeout=60)
    except KeyError:
        return f"there is no user {user!r}"
    except (OSError, subprocess.SubprocessError) as exc:
        return str(exc)
    return None if done.returncode == 0 else (done.stderr.strip().splitlines() or ["no output"])[-1]


def require_runs_as(user: str) -> None:
    """Raise :class:`IsolationUnavailable` if ``user`` cannot run this Python (see :func:`run_as_problem`).

    Without the sandbox, root runs submissions as ``nobody``; a Python under
    ``/root`` (pyenv, a venv there) is unreadable to it, and every submission,
    correct ones too, would crash and score 0.
    """
    problem = run_as_problem(user)
    if problem is not None:
        raise IsolationUnavailable(
            f"without the sandbox, root runs every submission as {user!r}, who cannot start {sys.executable} "
            f"({problem}): every submission would score 0. Install Python where other users can read it "
            "(not under /root), or run grade as a normal user, or with the sandbox (no --unsafe-no-sandbox).")
