"""The bubblewrap layout of one student's server: what it sees, which uid it runs as.

Each single-user server gets its own user, PID, mount, IPC, UTS and cgroup
namespaces (``--unshare-all``) but keeps the host's network (``--share-net``):
the proxy and the hub reach it, and it reaches the hub, on the host loopback.
It sees read-only ``/usr``, a few ``/etc`` files, the students' environment and
the interpreter it was made from; read-write only its own home and a private,
size-limited ``/tmp`` and ``/dev/shm``. Not the instructor's repository, not
the hub's state (database, cookie secret, other homes), not another server's
processes (its ``/proc`` is its PID namespace's).

The uid is one of its own, without a system account (``/etc/passwd`` inside is
written for it):

* hub run by a normal user: bwrap maps the uid inside to that user outside
  (``--uid``); the users are apart by their namespaces, not by uid;
* hub run as root: the hub writes the namespace's uid map itself
  (``--userns-block-fd``), so the uid is the same number outside, a real
  unprivileged uid of its own; ``setpriv`` drops to it before the server
  starts (bwrap needs root inside only to set up the mounts).

bwrap's arguments go through a pipe (``--args FD``), not a command line.
"""
from __future__ import annotations

import hashlib
import os
import re
from dataclasses import dataclass, field
from pathlib import Path

from umirobot_edu.instructor.grading.isolation import minimal_binds, parent_dirs

#: /etc entries a Jupyter server and its kernels read (name resolution, TLS roots, fonts, time zone)
ETC_ENTRIES = ("hosts", "resolv.conf", "nsswitch.conf", "host.conf", "gai.conf", "services", "protocols",
               "ssl", "ca-certificates", "fonts", "localtime", "timezone", "mime.types", "alternatives",
               "ld.so.cache", "ld.so.conf", "ld.so.conf.d", "bash.bashrc", "inputrc", "profile", "terminfo")
ROOT_LINKS = ("bin", "sbin", "lib", "lib32", "lib64", "libx32")
_SAFE_NAME = re.compile(r"[a-z0-9][a-z0-9._-]{0,63}")


def home_name(user: str) -> str:
    """A folder name for a hub user: the name itself when it is plain, else a hash of it."""
    if _SAFE_NAME.fullmatch(user) and user not in (".", ".."):
        return user
    return "u-" + hashlib.sha256(user.encode()).hexdigest()[:16]


@dataclass
class Layout:
    """What one server's sandbox holds.

    ``uid`` (also its gid) is the server's own; ``host_home`` is the folder on
    the host mounted read-write at ``home``; ``read_only`` are host paths bound
    at the same place (the students' environment, the interpreter);
    ``etc_dir`` holds this user's ``passwd`` and ``group``; ``tmp_bytes``
    sizes ``/tmp`` and ``/dev/shm`` each.
    """

    name: str
    uid: int
    host_home: Path
    etc_dir: Path
    read_only: list[str] = field(default_factory=list)
    tmp_bytes: int = 512 << 20
    hostname: str = "umirobot-hub"

    @property
    def home(self) -> str:
        return f"/home/{home_name(self.name)}"


def write_identity(layout: Layout) -> None:
    """Write the ``passwd`` and ``group`` the sandbox shows (its one user, and root for tools)."""
    layout.etc_dir.mkdir(parents=True, exist_ok=True)
    user = home_name(layout.name)
    (layout.etc_dir / "passwd").write_text(
        f"root:x:0:0:root:/root:/usr/sbin/nologin\n{user}:x:{layout.uid}:{layout.uid}:{layout.name}:"
        f"{layout.home}:/bin/bash\nnobody:x:65534:65534:nobody:/nonexistent:/usr/sbin/nologin\n")
    (layout.etc_dir / "group").write_text(f"root:x:0:\n{user}:x:{layout.uid}:\nnogroup:x:65534:\n")


def bwrap_args(layout: Layout, as_root: bool) -> list[str]:
    """bubblewrap's options (without the command) for ``layout``; see the module docstring."""
    args = ["--unshare-all", "--unshare-user", "--share-net", "--die-with-parent", "--new-session",
            "--hostname", layout.hostname,
            # the private areas first, so binds below /tmp (an environment there) land on top of them
            "--proc", "/proc", "--dev", "/dev",
            "--perms", "01777", "--size", str(int(layout.tmp_bytes)), "--tmpfs", "/tmp",
            "--perms", "01777", "--size", str(int(layout.tmp_bytes)), "--tmpfs", "/dev/shm",
            "--ro-bind", "/usr", "/usr"]
    for name in ROOT_LINKS:
        path = "/" + name
        if os.path.islink(path):
            args += ["--symlink", os.readlink(path), path]
        elif os.path.isdir(path):
            args += ["--ro-bind", path, path]
    args += ["--perms", "0755", "--dir", "/etc"]
    for name in ETC_ENTRIES:
        if os.path.exists("/etc/" + name):
            args += ["--ro-bind", "/etc/" + name, "/etc/" + name]
    for name in ("passwd", "group"):
        args += ["--ro-bind", str(layout.etc_dir / name), "/etc/" + name]
    kept = minimal_binds(layout.read_only)
    args += parent_dirs(kept)
    for path in kept:
        args += ["--ro-bind", path, path]
    args += ["--perms", "0755", "--dir", "/home", "--bind", str(layout.host_home), layout.home,
             "--remount-ro", "/", "--chdir", layout.home]
    if not as_root:
        args += ["--uid", str(layout.uid), "--gid", str(layout.uid), "--disable-userns"]
    return args


def drop_privileges(uid: int, command: list[str]) -> list[str]:
    """``command`` run as ``uid`` (and gid) with no groups, capabilities or new privileges (root only)."""
    return ["/usr/bin/setpriv", f"--reuid={uid}", f"--regid={uid}", "--clear-groups",
            "--inh-caps=-all", "--bounding-set=-all", "--no-new-privs", "--"] + command


def uid_map(uid: int) -> str:
    """The namespace's uid/gid map when the hub is root: 0 for bwrap's set-up, ``uid`` as itself."""
    return f"0 0 1\n{uid} {uid} 1\n"
