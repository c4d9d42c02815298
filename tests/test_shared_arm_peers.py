"""Other users of the same computer cannot drive, spy on or lock a student's shared arm.

A second uid (``setpriv --reuid --regid --clear-groups``, running a Python
script that uses only the standard library) plants locks and segments where
the owner looks: at the paths of the old layout (a lock in world-writable
``/tmp`` naming a ``/dev/shm/umw-*`` segment, the attack of issue 23) and at
the new ones (the per-user directory, the owner's segment name). The owner
refuses each, naming it, and no planted target reaches the arm. These tests
need root (to become that second uid); without it they skip with a message,
and under ``CI=true`` they fail instead. The checks that need no second uid
(a lock that is a symbolic link, a runtime directory open to others, the
non-POSIX path) run everywhere.
"""
from __future__ import annotations

import json
import os
import secrets
import shutil
import stat
import subprocess
import sys
import tempfile
import textwrap
import uuid
from pathlib import Path

import numpy as np
import pytest
from waiting import wait_until

from umirobot_edu.arms.base import ArmError
from umirobot_edu.arms.shared import segment as shared_segment
from umirobot_edu.arms.shared import writer as shared_writer
from umirobot_edu.arms.shared.host import SharedArm, SharedArmHost, lock_path, segment_name
from umirobot_edu.arms.sim import SimulatedArm

DEADLINE_S = 60
OTHER_UID = 65534  # "nobody": any uid but ours will do

# Standard library only: what any other user of the machine can run. Reads a JSON plan (argv[1]):
# directories and lock files to create, segments to create in /dev/shm, which slots to keep updating.
PLANTER = textwrap.dedent(r"""
    import fcntl, json, mmap, os, select, struct, sys, time
    plan = json.loads(sys.argv[1])
    pid = os.getpid()
    for d in plan.get("dirs", []):
        os.mkdir(d, 0o777)
        os.chmod(d, 0o777)
    maps = []
    for seg in plan.get("segments", []):
        floats = [float(pid) if v == "PID" else v for v in seg["floats"]]
        fd = os.open("/dev/shm/" + seg["name"], os.O_RDWR | os.O_CREAT | os.O_EXCL, 0o666)
        os.fchmod(fd, 0o666)
        os.ftruncate(fd, seg["size"])
        m = mmap.mmap(fd, seg["size"])
        os.close(fd)
        m[:8 * len(floats)] = struct.pack(f"{len(floats)}d", *floats)
        maps.append((m, seg))
    locks = []
    for lock in plan.get("locks", []):
        fd = os.open(lock["path"], os.O_RDWR | os.O_CREAT, 0o666)
        os.fchmod(fd, 0o666)
        fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)  # and hold the writer token
        text = lock["announce"].replace("PID", str(pid)).encode().ljust(63) + b"\n"
        os.pwrite(fd, text, 64)
        locks.append(fd)
    print("PLANTED", pid, flush=True)
    posted = 0
    while not select.select([sys.stdin], [], [], 0.005)[0]:
        for m, seg in maps:
            def put(slot, value):
                m[8 * slot:8 * slot + 8] = struct.pack("d", value)
            if "beat" in seg:
                put(seg["beat"], time.monotonic())  # a live-looking owner
            if "seq" in seg:  # post a target under the seqlock, as a writer does
                seq = struct.unpack("d", m[8 * seg["seq"]:8 * seg["seq"] + 8])[0]
                put(seg["seq"], seq + 1)
                for slot in range(*seg["targets"]):
                    put(slot, float((posted % 40) + 5))
                put(seg["seq"], seq + 2)
                posted += 1
                if posted % 20 == 0:
                    print("POSTED", posted, flush=True)
""")


@pytest.fixture
def other_uid():
    """The second uid, or a skip (a failure under CI=true) saying why it cannot be used."""
    why = None
    if os.name != "posix" or os.geteuid() != 0:
        why = "needs root, to plant files as a second uid with setpriv"
    elif shutil.which("setpriv") is None:
        why = "needs setpriv (util-linux)"
    elif not Path("/dev/shm").is_dir():
        why = "needs Linux's /dev/shm"
    else:
        probe = subprocess.run(["setpriv", f"--reuid={OTHER_UID}", f"--regid={OTHER_UID}", "--clear-groups",
                                sys.executable, "-I", "-c", "import os; print(os.getuid())"],
                               capture_output=True, text=True, cwd="/", timeout=DEADLINE_S)
        if probe.stdout.strip() != str(OTHER_UID):
            why = f"setpriv could not run Python as uid {OTHER_UID}: {probe.stderr.strip()[-300:]}"
    if why:
        if os.environ.get("CI") == "true":
            pytest.fail(f"CI=true: the second-uid attack on the shared arm must run, but it {why}")
        pytest.skip(f"the second-uid attack on the shared arm {why}")
    return OTHER_UID


@pytest.fixture
def fake_tmp(monkeypatch):
    """A world-writable, sticky temporary directory like /tmp, used instead of it; no $XDG_RUNTIME_DIR."""
    path = Path(tempfile.mkdtemp(prefix="umirobot-fake-tmp-", dir="/tmp" if os.path.isdir("/tmp") else None))
    os.chmod(path, 0o1777)
    monkeypatch.setattr(tempfile, "tempdir", str(path))
    monkeypatch.delenv("XDG_RUNTIME_DIR", raising=False)
    yield path
    shutil.rmtree(path, ignore_errors=True)


@pytest.fixture
def name():
    return f"umirobot-peer-{uuid.uuid4().hex[:8]}"


class Planter:
    """The second uid's process, holding its plants until closed."""

    def __init__(self, uid, plan):
        self.shm = [s["name"] for s in plan.get("segments", [])]
        self.proc = subprocess.Popen(
            ["setpriv", f"--reuid={uid}", f"--regid={uid}", "--clear-groups", sys.executable, "-I", "-c", PLANTER,
             json.dumps(plan)], stdin=subprocess.PIPE, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True,
            cwd="/")
        line = self.proc.stdout.readline()
        assert line.startswith("PLANTED"), f"the planter failed: {line!r} {self.proc.stderr.read()}"
        self.pid = int(line.split()[1])

    def wait_posted(self, n):
        """Block until the planter has posted ``n`` targets."""
        while True:
            line = self.proc.stdout.readline()
            assert line, f"the planter ended: {self.proc.stderr.read()}"
            if line.startswith("POSTED") and int(line.split()[1]) >= n:
                return

    def close(self):
        if self.proc.poll() is None:
            self.proc.stdin.close()
            self.proc.wait(DEADLINE_S)
        for seg in self.shm:
            Path("/dev/shm", seg).unlink(missing_ok=True)


def writer_segment_plan(seg):
    """A writer segment of the current layout, posting targets, its pid being the planter's."""
    w = [0.0] * shared_writer.W_SLOTS
    w[shared_writer.W_MAGIC], w[shared_writer.W_LAYOUT] = shared_writer.W_MAGIC_NUMBER, shared_writer.W_LAYOUT_VERSION
    w[shared_writer.W_PID] = "PID"
    return {"name": seg, "size": shared_writer.W_BYTES, "floats": w, "seq": shared_writer.W_SEQ,
            "targets": [shared_writer.W_TARGET.start, shared_writer.W_TARGET.stop]}


def owner_rounds(host, n=20):
    """Let the owner's loop run ``n`` more rounds (it reads the writer's targets every round)."""
    from umirobot_edu.arms.shared.segment import HEARTBEAT
    beats = []
    wait_until(lambda: beats.append(float(host._v[HEARTBEAT])) or len(set(beats)) > n, f"{n} rounds of the owner")


def test_a_lock_and_segment_planted_at_the_old_paths_never_move_the_arm(other_uid, fake_tmp, name):
    """The attack of issue 23: a lock in /tmp naming the other user's segment, which posts targets."""
    seg = "umw-" + secrets.token_hex(13)
    old_lock = fake_tmp / f"umirobot-shared-{shared_segment.user_name()}-{name}.writer.lock"
    planter = Planter(other_uid, {"locks": [{"path": str(old_lock), "announce": f"PID {seg}"}],
                                  "segments": [writer_segment_plan(seg)]})
    sim = SimulatedArm(realtime=False)
    try:
        with SharedArmHost(sim, name=name) as host:
            planter.wait_posted(60)
            owner_rounds(host)
            assert (host.targets_applied, sim.target_degrees, host.error) == (0, None, None), \
                f"{host.targets_applied} of the other user's targets applied"
            assert lock_path(name) != old_lock and lock_path(name).parent == fake_tmp / f"umirobot-{os.getuid()}"
            # and the owner still takes the writer token and drives the arm
            arm = SharedArm.attach(name)
            arm.set_targets(np.radians([0, 12, 0, 0, 0]), 0.0)
            wait_until(lambda: host.targets_applied == 1, "the owner's own target")
            assert sim.target_degrees.tolist()[:2] == [0, 12]
            arm.close()
    finally:
        planter.close()
        sim.close()


def test_a_directory_planted_at_the_new_path_is_refused(other_uid, fake_tmp, name):
    """Another uid makes <tmp>/umirobot-<uid> first and plants a lock and a posting segment inside."""
    seg = "umw-" + secrets.token_hex(13)
    planted_dir = fake_tmp / f"umirobot-{os.getuid()}"
    lock = planted_dir / f"umirobot-shared-{shared_segment.user_name()}-{name}.writer.lock"
    planter = Planter(other_uid, {"dirs": [str(planted_dir)], "locks": [{"path": str(lock), "announce": f"PID {seg}"}],
                                  "segments": [writer_segment_plan(seg)]})
    sim = SimulatedArm(realtime=False)
    try:
        for opening in (lambda: SharedArmHost(sim, name=name), lambda: SharedArm.attach(name)):
            with pytest.raises(ArmError, match=rf"{planted_dir} belongs to uid {other_uid}.*not to you"):
                opening()
        planter.wait_posted(60)
        assert sim.target_degrees is None
        assert Path("/dev/shm", seg).exists() and lock.exists()  # left alone
    finally:
        planter.close()
        sim.close()


def test_a_segment_planted_under_the_owners_name_is_refused(other_uid, fake_tmp, name):
    """A live-looking share of another uid where the owner's segment goes: neither owner nor reader uses it."""
    from umirobot_edu.arms.shared import segment as s
    v = [0.0] * s.N_SLOTS
    v[s.MAGIC], v[s.LAYOUT], v[s.HOST_PID], v[s.HOST_ALIVE] = s.MAGIC_NUMBER, s.LAYOUT_VERSION, "PID", 1.0
    v[s.SERVO_DEG.start] = 33.0  # what a spoofed reading would show
    planted = segment_name(name)
    planter = Planter(other_uid, {"segments": [{"name": planted, "size": s.SEGMENT_BYTES, "floats": v,
                                                "beat": s.HEARTBEAT}]})
    sim = SimulatedArm(realtime=False)
    try:
        message = rf"/dev/shm/{planted} belongs to uid {other_uid}.*not to you"
        with pytest.raises(ArmError, match=message):
            SharedArmHost(sim, name=name)
        with pytest.raises(ArmError, match=message):
            SharedArm.attach(name)  # a reader never shows the other user's readings
        assert Path("/dev/shm", planted).exists() and sim.target_degrees is None  # left alone, nothing sent
    finally:
        planter.close()
        sim.close()


def test_a_foreign_lock_or_segment_in_the_owners_directory_is_refused(other_uid, fake_tmp, name):
    """Whatever gets into the owner's directory (an old mode, an administrator's copy) is checked too."""
    sim = SimulatedArm(realtime=False)
    lock = lock_path(name)  # creates the owner's directory
    try:
        # a lock of another uid
        lock.write_bytes(b"")
        os.chown(lock, other_uid, other_uid)
        with pytest.raises(ArmError, match=rf"writer lock {lock} belongs to uid {other_uid}"):
            SharedArmHost(sim, name=name)
        lock.unlink()
        # our own lock, announcing a segment of another uid: never mapped, never followed
        seg = "umw-" + secrets.token_hex(13)
        planter = Planter(other_uid, {"segments": [writer_segment_plan(seg)]})
        try:
            with SharedArmHost(sim, name=name) as host:
                held = shared_segment.WriterLock(lock)
                assert held.acquire()
                held.announce(planter.pid, seg)
                wait_until(lambda: host.error and f"/dev/shm/{seg} belongs to uid {other_uid}" in host.error,
                           "the owner refusing the announced segment")
                planter.wait_posted(60)
                assert host.targets_applied == 0 and sim.target_degrees is None
                held.release()
        finally:
            planter.close()
        # $XDG_RUNTIME_DIR of another uid
        xdg = fake_tmp / "xdg-of-another"
        xdg.mkdir(mode=0o700)
        os.chown(xdg, other_uid, other_uid)
        os.environ["XDG_RUNTIME_DIR"] = str(xdg)  # the fixture's monkeypatch restores it
        with pytest.raises(ArmError, match=rf"XDG_RUNTIME_DIR \({xdg}\) belongs to uid {other_uid}"):
            SharedArmHost(sim, name=name)
    finally:
        os.environ.pop("XDG_RUNTIME_DIR", None)
        sim.close()


# -- no second uid needed -------------------------------------------------------------------------------
def test_a_lock_that_is_a_symlink_is_refused(tmp_path, monkeypatch, name):
    runtime = tmp_path / "run"
    runtime.mkdir(mode=0o700)
    monkeypatch.setenv("XDG_RUNTIME_DIR", str(runtime))
    target = tmp_path / "elsewhere"
    target.write_bytes(b"")
    lock_path(name).symlink_to(target)
    sim = SimulatedArm(realtime=False)
    for opening in (lambda: SharedArmHost(sim, name=name), lambda: shared_segment.WriterLock(lock_path(name)).acquire()):
        with pytest.raises(ArmError, match="writer lock .* is a symbolic link; it is refused"):
            opening()
    assert target.read_bytes() == b""  # never written through the link
    sim.close()


def test_a_runtime_directory_open_to_others_is_refused(tmp_path, monkeypatch, name):
    runtime = tmp_path / "run"
    runtime.mkdir()
    runtime.chmod(0o755)
    monkeypatch.setenv("XDG_RUNTIME_DIR", str(runtime))
    with pytest.raises(ArmError, match=r"XDG_RUNTIME_DIR .* has mode 0755: other users may open it; expected 0700"):
        lock_path(name)
    runtime.chmod(0o700)
    assert lock_path(name).parent == runtime
    # without $XDG_RUNTIME_DIR: <tmp>/umirobot-<uid>, made 0700 here
    monkeypatch.delenv("XDG_RUNTIME_DIR")
    monkeypatch.setattr(tempfile, "tempdir", str(tmp_path))
    made = lock_path(name).parent
    assert made == tmp_path / f"umirobot-{os.getuid()}" and stat.S_IMODE(made.stat().st_mode) == 0o700


def test_without_posix_no_uid_is_asked_for(tmp_path, monkeypatch, name):
    """Windows: no uids or modes; the files go to the user's own temporary folder."""
    monkeypatch.setattr(shared_segment, "_posix", lambda: False)
    monkeypatch.setattr(tempfile, "tempdir", str(tmp_path))
    monkeypatch.setenv("LOGNAME", "student")  # getpass's first source, as USERNAME is on Windows

    def no_uid():
        raise AssertionError("os.getuid() called on a system without uids")

    monkeypatch.setattr(os, "getuid", no_uid, raising=False)
    assert lock_path(name).parent == tmp_path / "umirobot"
    shared_segment.check_own(os.stat(tmp_path), "anything")  # no uids, nothing to check
