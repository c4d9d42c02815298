"""Start a sandboxed process in its own Linux namespaces with bubblewrap (``bwrap``).

A student's notebook runs in a process that sees almost nothing of the machine:

* its own user, PID, network, mount, IPC, UTS and cgroup namespaces
  (``--unshare-all``, never ``--share-net``): no network at all (only its own
  loopback), no other process (every descendant dies with the namespace's
  init, ``setsid`` and double forks included), its own System V IPC;
* a file system of read-only binds of ``/usr``, the interpreter's prefixes
  and the site-packages folders, plus a private, size-limited ``/tmp`` and
  ``/dev/shm`` and the harness folder (``/harness``: a copy of ``child.py`` and
  the assignment's provided modules); not the course library (an installed
  copy is covered by an empty tmpfs), the repository, a home folder, the
  grading bundle, the instructor notebook, other submissions or the output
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

import errno
import functools
import json
import os
import platform
import select
import shutil
import site
import subprocess
import sys
import tempfile
import time
from dataclasses import dataclass
from pathlib import Path

#: the uid and gid student code runs as, inside and (as root) outside the namespace
SANDBOX_ID = 65534
#: the writable area a sandboxed process has: /tmp (its home and cwd) and /dev/shm
SHM_BYTES = 8 << 20


class IsolationUnavailable(RuntimeError):
    """Namespaces cannot be used here; ``str()`` names the cause and the fix."""


#: the course library's import name: never visible inside the sandbox (see :func:`hidden_paths`)
LIBRARY = "umirobot_edu"


def visible_paths() -> list[str]:
    """What the sandbox sees read-only besides ``/usr``: the interpreter and its site-packages.

    Not the course library: a submission that imports it (through ``exec``,
    ``importlib`` or a file read by path) finds nothing, and the harness
    (``child.py``) is copied into a folder of its own (see :func:`spawn`).
    """
    wanted = {sys.prefix, sys.base_prefix, sys.exec_prefix, sys.base_exec_prefix}
    wanted |= {p for p in site.getsitepackages() if os.path.isdir(p)}
    user_site = site.getusersitepackages()
    if user_site in sys.path and os.path.isdir(user_site):
        wanted.add(user_site)
    return minimal_binds(wanted, keep_links=True)


def hidden_paths(binds: list[str]) -> list[str]:
    """The course library's folders that ``/usr`` or a bind would show: each gets an empty tmpfs over it.

    An installed (not editable) library lives in a site-packages folder, which
    the sandbox needs for numpy; its ``umirobot_edu`` folder is covered. An
    editable install's finder points at the repository, which is not bound.
    """
    package = Path(__file__).resolve().parents[2]  # .../umirobot_edu (grading -> instructor -> package)
    sites = [*site.getsitepackages(), site.getusersitepackages()]
    candidates = {str(package)} | {os.path.realpath(Path(sp) / LIBRARY) for sp in sites}
    for base in binds:  # prefixes (a venv, pyenv's interpreter): their own site-packages
        candidates |= {str(c) for c in Path(base).glob(f"lib*/python3*/*-packages/{LIBRARY}")}
        candidates.add(str(Path(base) / LIBRARY))
    roots = ["/usr", *binds]
    shown = [c for c in candidates
             if os.path.isdir(c) and any(c == r or c.startswith(r.rstrip("/") + "/") for r in roots)]
    return sorted(shown)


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


#: syscalls refused outright with EPERM: memory files ``RLIMIT_AS`` never counts, io_uring (a second
#: syscall interface whose operations no filter sees) and the kernel keyring (keys shared across the uid)
REFUSED_SYSCALLS = ("memfd_create", "io_uring_setup", "io_uring_enter", "io_uring_register",
                    "keyctl", "add_key", "request_key")
CLONE_NEWUSER = 0x10000000
TIOCSTI = 0x5412


def _seccomp():
    """The ``pyseccomp`` module (libseccomp through ctypes), or :class:`IsolationUnavailable` saying how to get it."""
    try:
        import pyseccomp
    except (ImportError, OSError) as exc:  # pyseccomp raises when libseccomp.so.2 is not found
        raise IsolationUnavailable(
            f"the sandbox's seccomp filter needs libseccomp ({type(exc).__name__}: {exc}); install it: "
            "sudo apt-get install libseccomp2, and pip install 'umirobot-edu[instructor]' (pyseccomp)") from None
    return pyseccomp


def seccomp_filter():
    """The sandbox's seccomp filter as a ``pyseccomp.SyscallFilter``, built from syscall names.

    Everything is allowed except:

    * :data:`REFUSED_SYSCALLS` (EPERM);
    * ``unshare`` and ``clone`` with ``CLONE_NEWUSER`` (EPERM): a new user
      namespace could mount an unlimited tmpfs;
    * ``ioctl(fd, TIOCSTI, ...)`` (EPERM): typing into a terminal. The kernel
      reads the request as a 32-bit ``unsigned int``, so only the low 32 bits
      are compared (``TIOCSTI | 1 << 32`` is refused too);
    * ``clone3`` (ENOSYS): its flags live in memory a filter cannot read; the C
      library then falls back to ``clone``, whose flags it can;
    * syscalls of any other ABI (ENOSYS: i386 ``int 0x80``, x32): the filter
      holds the native architecture only, and libseccomp answers the others
      with the bad-architecture action.
    """
    sc = _seccomp()
    eperm, enosys = sc.ERRNO(errno.EPERM), sc.ERRNO(errno.ENOSYS)
    filt = sc.SyscallFilter(sc.ALLOW)
    filt.set_attr(sc.Attr.ACT_BADARCH, enosys)
    for name in REFUSED_SYSCALLS:
        filt.add_rule(eperm, name)
    for name in ("unshare", "clone"):  # the flags are the first argument of both, on x86_64 and aarch64
        filt.add_rule(eperm, name, sc.Arg(0, sc.MASKED_EQ, CLONE_NEWUSER, CLONE_NEWUSER))
    filt.add_rule(eperm, "ioctl", sc.Arg(1, sc.MASKED_EQ, 0xFFFFFFFF, TIOCSTI))
    filt.add_rule(enosys, "clone3")
    return filt


def seccomp_program() -> bytes:
    """:func:`seccomp_filter` as classic BPF (``seccomp_export_bpf``), what ``bwrap --seccomp FD`` loads."""
    with tempfile.TemporaryFile() as fh:
        seccomp_filter().export_bpf(fh)
        fh.seek(0)
        return fh.read()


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
          stdout=subprocess.PIPE, ro_binds: dict[str, str] | None = None) -> IsolatedProcess:
    """Run ``command`` in a fresh sandbox (see the module docstring).

    ``pass_fds`` stay open at the same numbers inside; ``tmp_bytes`` sizes the
    private ``/tmp``. ``ro_binds`` maps host folders to where the sandbox sees
    them, read-only (the harness, an assignment's provided module); they are
    bound under ``/``, outside every other bind. Run as root, the uid map is
    written from here and the command must drop to :data:`SANDBOX_ID` itself
    (``child.py`` does).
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
    for path in hidden_paths(paths):  # the library, if it is installed in a bound site-packages
        args += ["--perms", "0555", "--size", "4096", "--tmpfs", path]
    for host, inside in (ro_binds or {}).items():
        args += ["--ro-bind", host, inside]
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
    try:
        seccomp_program()  # the filter is part of the sandbox: no libseccomp, no grading
    except IsolationUnavailable as exc:
        return str(exc)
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
