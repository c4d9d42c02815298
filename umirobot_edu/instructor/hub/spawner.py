"""A JupyterHub spawner that runs each single-user server under bubblewrap.

``BubblewrapSpawner`` is a :class:`jupyterhub.spawner.LocalProcessSpawner`
that needs no system accounts: the server of hub user ``alice`` runs in its own
namespaces with a uid of its own (``uid_base`` + her hub id), her home
``homes_dir/alice`` mounted at ``/home/alice`` and nothing of the other users
(layout: :mod:`.sandbox`). The simple one-uid ``SimpleLocalProcessSpawner``
would let her read every other home and every server's token through ``/proc``.

Stopping sends SIGINT, then SIGTERM to the server inside the sandbox (so it
shuts its kernels down), then SIGKILL to the namespace's init, which takes
every process of the sandbox with it. bwrap runs with ``--die-with-parent``:
if the hub itself dies, so does every server; so when it starts again, a pid
in its database is trusted only if that process still has the start time
saved with it (else it is another process now, and is never signalled).

Kernels talk to their server over Unix sockets (ZeroMQ's ``ipc``) in the
sandbox's private ``/tmp`` (:data:`RUNTIME_DIR`), not over TCP: every sandbox
shares the host's network, and jupyter_client picks a TCP kernel's five ports by
binding port 0 and closing it, so kernels starting together in two sandboxes
could be given the same port (the second fails, "Address already in use"), and
a port another student listens on first would receive this student's code.

Imported only by the hub process (it needs ``jupyterhub``).
"""
from __future__ import annotations

import asyncio
import os
import shlex
import signal
import time
from pathlib import Path
from subprocess import DEVNULL, Popen

from jupyterhub.spawner import LocalProcessSpawner
from jupyterhub.utils import random_port
from traitlets import Integer, List, Unicode

from umirobot_edu.course.workspace import WORKSPACE, seed_workspace
from umirobot_edu.instructor.grading.isolation import pipe_with, read_info, seccomp_program
from umirobot_edu.instructor.hub import processes, sandbox


#: the Jupyter runtime folder inside each sandbox: its private ``/tmp``, which no other sandbox sees. Short,
#: since a kernel's socket paths (``RUNTIME_DIR/kernel-<uuid>-ipc-<n>``) must fit a Unix socket's 107 bytes
#: whatever the user's name (a home's path does not: ``/home/<64 characters>/.local/share/jupyter/runtime``)
RUNTIME_DIR = "/tmp/jupyter-runtime"
#: the single-user server's option that makes its kernels use Unix sockets in RUNTIME_DIR (module docstring)
KERNELS_OVER_IPC = "--KernelManager.transport=ipc"


def _children(pid: int) -> list[int]:
    try:
        return [int(p) for p in Path(f"/proc/{pid}/task/{pid}/children").read_text().split()]
    except (OSError, ValueError):
        return []


class BubblewrapSpawner(LocalProcessSpawner):
    """Each user's server in its own namespaces, as a uid of its own; see the module docstring."""

    homes_dir = Unicode(config=True, help="Host folder holding one home folder per hub user.")
    environment_prefix = Unicode(config=True, help="The students' environment (a venv), bound read-only.")
    interpreter_prefix = Unicode(config=True, help="The Python installation that venv was made from.")
    workspace_template = Unicode("", config=True, help="Course workspace seeded into each home ('' = none).")
    uid_base = Integer(200000, config=True, help="A user's uid is uid_base + their hub id (no system account).")
    tmp_bytes = Integer(512 << 20, config=True, help="Size of each server's private /tmp and /dev/shm.")
    bwrap = Unicode("bwrap", config=True, help="The bubblewrap executable.")
    env_keep = List(["LANG", "LC_ALL", "TZ"], config=True,
                    help="Hub environment variables passed on (PATH and virtualenv variables are not).")

    init_pid = Integer(0)

    @property
    def sandbox_uid(self) -> int:
        return self.uid_base + int(self.user.id)

    def _layout(self) -> sandbox.Layout:
        name = sandbox.home_name(self.user.name)
        homes = Path(self.homes_dir)
        return sandbox.Layout(name=self.user.name, uid=self.sandbox_uid, host_home=homes / name,
                              etc_dir=homes.parent / "etc" / name, tmp_bytes=self.tmp_bytes,
                              read_only=[self.environment_prefix, self.interpreter_prefix])

    def user_env(self, env: dict) -> dict:
        layout = self._layout()
        env["USER"] = sandbox.home_name(self.user.name)
        env["HOME"] = layout.home
        env["SHELL"] = "/bin/bash"
        env["PATH"] = f"{self.environment_prefix}/bin:/usr/local/bin:/usr/bin:/bin"
        env["JUPYTER_RUNTIME_DIR"] = RUNTIME_DIR
        for name in ("VIRTUAL_ENV", "PYTHONPATH", "PYTHONHOME", "CONDA_PREFIX"):
            env.pop(name, None)
        return env

    def get_args(self) -> list[str]:
        """JupyterHub's single-user arguments, with the kernels over Unix sockets (module docstring)."""
        return super().get_args() + [KERNELS_OVER_IPC]

    def _prepare_home(self, layout: sandbox.Layout, as_root: bool) -> None:
        home = layout.host_home
        home.parent.mkdir(parents=True, exist_ok=True)
        os.chmod(home.parent, 0o711)  # nobody lists the homes; each sandbox sees only its own
        home.mkdir(mode=0o700, exist_ok=True)
        if self.workspace_template:
            added = seed_workspace(Path(self.workspace_template), home / WORKSPACE)
            if added:
                self.log.info("Seeded %d course files into %s", len(added), home / WORKSPACE)
        sandbox.write_identity(layout)
        if as_root:  # the home belongs to the user's own uid (it is not a system account)
            for path in [home, *home.rglob("*")]:
                os.lchown(path, layout.uid, layout.uid)

    async def start(self):
        if not self.homes_dir or not self.environment_prefix:
            raise ValueError("BubblewrapSpawner needs homes_dir and environment_prefix set in the hub config")
        if self.port == 0:
            self.port = random_port()
        as_root = os.geteuid() == 0
        layout = self._layout()
        self._prepare_home(layout, as_root)
        env = self.get_env()
        cmd = list(self.cmd) + self.get_args()
        if as_root:
            cmd = sandbox.drop_privileges(layout.uid, cmd)
        args = sandbox.bwrap_args(layout, as_root)
        own_fds = []
        info_r, info_w = os.pipe()
        own_fds.append(info_w)
        args += ["--info-fd", str(info_w)]
        block_w = None
        if as_root:
            block_r, block_w = os.pipe()
            own_fds.append(block_r)
            args += ["--userns-block-fd", str(block_r)]
        program = seccomp_program()  # no TIOCSTI, no nested user namespaces
        if program is not None:
            own_fds.append(pipe_with(program))
            args += ["--seccomp", str(own_fds[-1])]
        own_fds.append(pipe_with(b"".join(a.encode() + b"\0" for a in args)))
        argv = [self.bwrap, "--args", str(own_fds[-1]), "--"] + cmd
        self.log.info("Spawning %s in a bubblewrap sandbox as uid %d", shlex.join(cmd), layout.uid)
        try:
            self.proc = Popen(argv, pass_fds=tuple(own_fds), env=env, stdin=DEVNULL,
                              start_new_session=True, cwd="/")
        finally:
            for fd in own_fds:
                os.close(fd)
        try:
            info = await asyncio.to_thread(read_info, info_r, time.monotonic() + 20.0)
            self.init_pid = int(info.get("child-pid") or 0)
            if as_root and self.init_pid:
                for name in ("uid_map", "gid_map"):
                    with open(f"/proc/{self.init_pid}/{name}", "w") as fh:
                        fh.write(sandbox.uid_map(layout.uid))
            if block_w is not None:
                os.write(block_w, b"1")
        finally:
            os.close(info_r)
            if block_w is not None:
                os.close(block_w)
        if not self.init_pid:
            self.proc.kill()
            raise RuntimeError(f"bubblewrap did not start the server of {self.user.name} (see the hub log)")
        self.pid = self.proc.pid
        return (self.ip or "127.0.0.1", self.port)

    def get_state(self) -> dict:
        state = super().get_state()
        # each pid with its process's start time: after a restart of the hub (every server died with the
        # old one: bwrap --die-with-parent) a saved pid may be another process's, which the hub, as root,
        # would otherwise signal and kill as this user's server
        if self.pid:
            state["pid_start"] = processes.start_time(self.pid)
        if self.init_pid:
            state["init_pid"] = self.init_pid
            state["init_start"] = processes.start_time(self.init_pid)
        return state

    def load_state(self, state: dict) -> None:
        super().load_state(state)
        self.init_pid = int(state.get("init_pid", 0))
        # a pid whose process is not the one saved (or saved without its start) is gone: 0, so poll() says
        # stopped and stop() signals nothing
        if self.pid and (state.get("pid_start") is None or processes.start_time(self.pid) != state["pid_start"]):
            self.pid = 0
        if self.init_pid and (state.get("init_start") is None
                              or processes.start_time(self.init_pid) != state["init_start"]):
            self.init_pid = 0

    def clear_state(self) -> None:
        super().clear_state()
        self.init_pid = 0

    async def _signal(self, sig: int) -> bool:
        """Signal 0: is bwrap alive. SIGINT/SIGTERM: the server inside. SIGKILL: the whole namespace."""
        if sig in (signal.SIGINT, signal.SIGTERM) and self.init_pid:
            for pid in _children(self.init_pid) or [self.init_pid]:
                try:
                    os.kill(pid, sig)
                except ProcessLookupError:
                    pass
        elif sig == signal.SIGKILL and self.init_pid:
            try:
                os.kill(self.init_pid, signal.SIGKILL)
            except ProcessLookupError:
                pass
        return await super()._signal(0 if sig in (signal.SIGINT, signal.SIGTERM) else sig)
