"""Shared access on one computer: an owner process publishes the arm, others read it and one writes.

The owner runs in a separate process (a simulated arm in real time behind a
``SharedArmHost``); this test process and further child processes attach.
Waits are on conditions with generous deadlines, never on timing.
"""
from __future__ import annotations

import os
import signal
import subprocess
import sys
import textwrap
import time
import uuid
from pathlib import Path

import numpy as np
import pytest
from state_checks import assert_states_cannot_be_corrupted
from waiting import wait_until

from umirobot_edu.arms.base import ArmDisconnected, ArmError
from umirobot_edu.arms.shared.host import SharedArm, SharedArmHost, lock_path, segment_name
from umirobot_edu.arms.sim import SimulatedArm

DEADLINE_S = 60

HOST = textwrap.dedent("""
    import sys
    from umirobot_edu.arms.sim import SimulatedArm
    from umirobot_edu.arms.shared.host import SharedArmHost
    arm = SimulatedArm(potentiometers=[0.5, 1.0, 1.5, 2.0, 2.5, 3.0])
    host = SharedArmHost(arm, name=sys.argv[1])
    print("READY", flush=True)
    for line in sys.stdin:
        if line.strip() == "stats":
            print("APPLIED", host.targets_applied, flush=True)
        if line.strip() == "close":
            break
    host.close()
    print("CLOSED", flush=True)
""")

WRITER = textwrap.dedent("""
    import sys, numpy as np
    from umirobot_edu.arms.shared.host import SharedArm
    arm = SharedArm.attach(sys.argv[1])
    arm.set_targets(np.radians([20, 0, 0, 0, 0]), 0.0)
    print("WRITER", flush=True)
    sys.stdin.readline()
""")


def python(*args):
    env = dict(os.environ, PYTHONUNBUFFERED="1")
    return subprocess.Popen([sys.executable, *args], stdin=subprocess.PIPE, stdout=subprocess.PIPE,
                            stderr=subprocess.PIPE, text=True, env=env)


def expect(proc, prefix):
    line = proc.stdout.readline()
    assert line.startswith(prefix), f"expected {prefix!r}, got {line!r}; stderr: {proc.stderr.read() if proc.poll() is not None else ''}"
    return line


@pytest.fixture
def name():
    name = f"umirobot-test-{uuid.uuid4().hex[:10]}"
    yield name
    lock_path(name).unlink(missing_ok=True)


@pytest.fixture
def host(name):
    proc = python("-c", HOST, name)
    expect(proc, "READY")
    yield proc
    if proc.poll() is None:
        proc.kill()
        proc.wait(DEADLINE_S)


def test_read_state_and_send_targets_across_processes(name, host):
    arm = SharedArm.attach(name)
    state = arm.read()
    assert np.allclose(state.potentiometers, np.array([0.5, 1.0, 1.5, 2.0, 2.5, 3.0]), atol=5 / 1023)
    assert_states_cannot_be_corrupted(arm)
    t0 = state.time
    wait_until(lambda: arm.read().time > t0, "live state updates")
    arm.set_targets(np.radians([10, -10, 5, 0, 0]), np.radians(7))
    wait_until(lambda: arm.read().servo_degrees.tolist() == [10, -10, 5, 0, 0, 7], "the owner's arm to reach the target")
    assert arm.is_writer
    host.stdin.write("stats\n")
    host.stdin.flush()
    assert int(expect(host, "APPLIED").split()[1]) >= 1
    # a second reader in this process sees the same state, without writing
    reader = SharedArm.attach(name)
    assert reader.read().servo_degrees.tolist() == [10, -10, 5, 0, 0, 7]
    assert not reader.is_writer
    reader.close()
    # the owner closes: readers are told
    host.stdin.write("close\n")
    host.stdin.flush()
    expect(host, "CLOSED")
    with pytest.raises(ArmDisconnected, match="closed it"):
        arm.read()
    arm.close()


def test_one_writer_at_a_time(name, host):
    writer = python("-c", WRITER, name)
    expect(writer, "WRITER")
    arm = SharedArm.attach(name)
    wait_until(lambda: arm.read().servo_degrees[0] == 20, "the other writer's target")
    with pytest.raises(ArmError, match=rf"already has a writer \(process {writer.pid}\); only one process"):
        arm.set_targets(np.zeros(5))
    assert arm.read().servo_degrees[0] == 20  # reading still works; the refused target was not sent
    # the writer crashes: the OS releases its token, and this process may write
    writer.kill()
    writer.wait(DEADLINE_S)
    wait_until(lambda: _try_write(arm, [-15, 0, 0, 0, 0]), "the writer token to be free")
    wait_until(lambda: arm.read().servo_degrees[0] == -15, "this process's target")
    # handing over explicitly
    other = SharedArm.attach(name)
    with pytest.raises(ArmError, match="already has a writer"):
        other.set_targets(np.zeros(5))
    arm.release_writer()
    other.set_targets(np.radians([3, 0, 0, 0, 0]))
    wait_until(lambda: arm.read().servo_degrees[0] == 3, "the new writer's target")
    other.close()
    arm.close()


def _try_write(arm, degrees):
    try:
        arm.set_targets(np.radians(degrees))
        return True
    except ArmError:
        return False


def test_a_crashed_owner_is_reported_and_can_be_replaced(name, host):
    arm = SharedArm.attach(name, stale_after_s=0.5)
    arm.read()
    host.send_signal(signal.SIGKILL)
    host.wait(DEADLINE_S)
    wait_until(lambda: _read_fails(arm), "readers to notice the dead owner")
    with pytest.raises(ArmDisconnected, match="stopped or crashed|closed it"):
        arm.read()
    arm.close()
    # a new owner takes the name over (a share left behind by a crash is replaced)
    sim = SimulatedArm(realtime=False)
    with SharedArmHost(sim, name=name) as new_host:
        fresh = SharedArm.attach(name)
        assert fresh.read().servo_degrees.tolist() == [0] * 6
        with pytest.raises(ArmError, match="already served by process"):
            SharedArmHost(SimulatedArm(realtime=False), name=name)
        fresh.close()
        assert "serving" in repr(new_host)
    sim.close()


def test_another_programs_memory_is_never_destroyed(name):
    from multiprocessing import shared_memory

    # zeros where our segment would be: no magic number, so not a share; nobody may touch it
    foreign = shared_memory.SharedMemory(name=segment_name(name), create=True, size=1024)
    try:
        foreign.buf[:5] = b"hello"
        with pytest.raises(ArmError, match="not a umirobot-edu shared arm"):
            SharedArm.attach(name)
        with pytest.raises(ArmError, match="not a umirobot-edu shared arm of this version; it is left alone"):
            SharedArmHost(SimulatedArm(realtime=False), name=name)
        assert bytes(foreign.buf[:5]) == b"hello"
        again = shared_memory.SharedMemory(name=segment_name(name))  # still there
        again.close()
    finally:
        foreign.close()
        foreign.unlink()


def test_segment_and_lock_names_include_the_user(name):
    import getpass

    user = getpass.getuser()
    assert segment_name("umirobot-arm") == f"umi-{user}-umirobot-arm"
    assert f"-{user}-" in lock_path(name).name
    long = segment_name("x" * 100)
    assert len(long) <= 30 and long != segment_name("y" * 100)


class Poke:
    """The owner's segment opened for writing, as any program of the same user may (for faking damage)."""

    def __init__(self, name):
        from multiprocessing import shared_memory

        from umirobot_edu.arms.shared.segment import N_SLOTS, open_existing

        self.shm = open_existing(segment_name(name))
        self.v = np.ndarray((N_SLOTS,), dtype=np.float64, buffer=self.shm.buf)

    def close(self):
        del self.v
        self.shm.close()


def _read_fails(arm):
    try:
        arm.read()
        return False
    except ArmDisconnected:
        return True


def test_an_owner_that_loses_its_arm_tells_the_readers(name):
    sim = SimulatedArm(realtime=False)
    with SharedArmHost(sim, name=name) as owner:
        reader = SharedArm.attach(name)
        reader.read()
        sim.close()  # like a pulled cable: the owner's arm.read() now fails
        wait_until(lambda: _read_fails(reader), "the owner's error to reach the reader")
        with pytest.raises(ArmDisconnected, match="reports: ArmError: SimulatedArm is closed"):
            reader.read()
        assert owner.error is not None
        reader.close()


def test_attach_to_nothing_says_how_to_start_one(name):
    with pytest.raises(ArmError, match="no shared arm named .*SharedArmHost"):
        SharedArm.attach(name)


def test_an_owner_frozen_mid_update_is_reported_as_disconnected(name, host):
    from umirobot_edu.arms.shared.host import STATE_SEQ

    arm = SharedArm.attach(name, stale_after_s=0.5)
    arm.read()
    host.send_signal(signal.SIGSTOP)  # frozen, as if killed between the two halves of an update
    # wait until it really is stopped, so that no update of its own lands after ours
    wait_until(lambda: Path(f"/proc/{host.pid}/stat").read_text().split(") ")[1][0] == "T", "the owner to stop")
    poke = Poke(name)
    try:
        seq = float(poke.v[STATE_SEQ])
        poke.v[STATE_SEQ] = seq if seq % 2 else seq + 1  # odd: "update in progress" (it may be already)
        with pytest.raises(ArmDisconnected, match="stopped or crashed"):
            arm.read()
    finally:
        poke.close()
        host.send_signal(signal.SIGCONT)
        arm.close()


def test_a_writer_killed_mid_update_does_not_freeze_later_writers(name):
    from umirobot_edu.arms.shared.writer import W_SEQ, W_TARGET

    sim = SimulatedArm(realtime=False)
    with SharedArmHost(sim, name=name) as owner:
        dying = SharedArm.attach(name)
        dying.set_targets(np.radians([5, 0, 0, 0, 0]))
        wait_until(lambda: owner.targets_applied == 1, "the first target")
        # what a writer killed between the two halves of an update leaves: counter odd, target torn
        dying._outbox._w[W_SEQ] += 1
        dying._outbox._w[W_TARGET] = [40, 40, 40, 0, 0, 0]
        dying._writer.release()  # its token is released, as the kernel does for a killed process
        nxt = SharedArm.attach(name)
        nxt.set_targets(np.radians([-8, 0, 0, 0, 0]), 0.0)
        wait_until(lambda: owner.targets_applied == 2, "the next writer's target")
        assert sim.target_degrees.tolist() == [-8, 0, 0, 0, 0, 0]  # never the torn [40, 40, 40, ...]
        nxt.set_targets(np.radians([9, 0, 0, 0, 0]), 0.0)  # and the parity stays right afterwards
        wait_until(lambda: owner.targets_applied == 3, "a later target")
        assert sim.target_degrees.tolist() == [9, 0, 0, 0, 0, 0]
        nxt.close()
        dying._outbox.close()
        dying.close()
    sim.close()


def test_a_torn_copy_is_never_accepted_whatever_order_the_stores_became_visible_in(name):
    """What an ARM core may show a reader of a seqlock without barriers: the new (even) sequence number
    with only some of the new payload, under the old or the new checksum. Every such copy is refused;
    only the whole old and the whole new state are ever read."""
    from umirobot_edu.arms.shared import host as shared

    sim = SimulatedArm(realtime=False)
    with SharedArmHost(sim, name=name) as owner:
        owner._stop.set()  # the owner's loop stops: what is in memory is what this test writes
        owner._thread.join(DEADLINE_S)
        v = owner._v
        old = v.copy()
        sim.set_targets(np.radians([30, -20, 10, 5, -5]), gripper=0.4)
        sim.step(40)
        owner._publish(sim.read())
        new = v.copy()
        payload = range(shared.STATE_PAYLOAD.start, shared.STATE_PAYLOAD.stop)
        assert not np.array_equal(old[shared.STATE_PAYLOAD], new[shared.STATE_PAYLOAD])
        arm = SharedArm.attach(name, stale_after_s=0.1)

        def read():  # the stopped owner's heartbeat kept fresh: only the copy's consistency decides
            v[shared.HEARTBEAT] = time.monotonic()
            return arm.read()

        v[:] = old
        accepted = {"old": read().q.tolist()}
        v[:] = old
        accepted["again old"] = read().q.tolist()
        torn = 0
        for k in range(1, len(payload)):  # the first k slots of the new payload visible, the rest old
            for check in (old, new):
                for visible in (payload[:k], payload[k:]):
                    v[:] = old
                    v[shared.STATE_SEQ] = new[shared.STATE_SEQ]  # the number became visible early
                    v[shared.STATE_CHECK] = check[shared.STATE_CHECK]
                    for i in visible:
                        v[i] = new[i]
                    if np.array_equal(v[shared.STATE_PAYLOAD], new[shared.STATE_PAYLOAD]) and check is new:
                        continue  # a whole new state, not a torn one
                    torn += 1
                    with pytest.raises(ArmError, match="could not read a consistent state|stopped"):
                        read()  # refused, retried until the share would count as stale
        v[:] = new
        accepted["new"] = read().q.tolist()
        assert torn > 2 * len(payload)
        assert accepted["old"] == accepted["again old"] == old[shared.Q].tolist()
        assert accepted["new"] == new[shared.Q].tolist() != accepted["old"]
        arm.close()
    sim.close()


def test_a_torn_target_is_never_taken(name):
    """The same on the writer's side: a target copy mixing two posts is never applied."""
    from umirobot_edu.arms.shared import writer as w

    sim = SimulatedArm(realtime=False)
    with SharedArmHost(sim, name=name) as owner:
        writer = SharedArm.attach(name)
        writer.set_targets(np.radians([5, 0, 0, 0, 0]), 0.0)
        wait_until(lambda: owner.targets_applied == 1, "the first target")
        owner._stop.set()
        owner._thread.join(DEADLINE_S)
        slots = writer._outbox._w
        old = slots.copy()
        writer._outbox.post(np.array([-7, 12, 3, 0, 0, 0]))
        new = slots.copy()
        inbox = owner._inbox
        for k in range(1, 6):
            slots[:] = old
            slots[w.W_SEQ] = new[w.W_SEQ]
            slots[w.W_TARGET.start:w.W_TARGET.start + k] = new[w.W_TARGET][:k]
            assert inbox.take() is None, k  # torn: not taken
        slots[:] = new
        assert inbox.take().tolist() == [-7, 12, 3, 0, 0, 0]
        writer.close()
    sim.close()


@pytest.mark.parametrize("field, value", [
    ("SERVO_DEG", 91.0), ("SERVO_DEG", 1.5), ("Q", float("nan")), ("POTS", 7.0), ("DIGITAL", 2.0),
    ("STATE_TIME", float("inf")), ("HOST_PID", -3.0), ("HOST_PID", float("nan")), ("HEARTBEAT", float("nan")),
    ("MAGIC", 1.0), ("LAYOUT", 1.0), ("WRITER_PID", float("nan")), ("ERROR_SEQ", float("inf")),
])
def test_garbage_in_any_field_is_an_arm_error(name, field, value):
    from umirobot_edu.arms.shared import host as shared

    sim = SimulatedArm(realtime=False)
    with SharedArmHost(sim, name=name) as owner:
        owner._stop.set()  # the owner stops rewriting the state: the garbage stays
        owner._thread.join(DEADLINE_S)
        arm = SharedArm.attach(name, stale_after_s=DEADLINE_S)
        arm.read()
        poke = Poke(name)
        poke.v[getattr(shared, field)] = value
        # an owner that *published* the garbage: its checksum matches (a torn copy is another test's case)
        poke.v[shared.STATE_CHECK] = shared.payload_check(poke.v[shared.STATE_SEQ], poke.v[shared.STATE_PAYLOAD])
        with pytest.raises(ArmError, match="garbage|not a umirobot-edu") as info:
            arm.read()
        assert type(info.value) is ArmError  # garbage, not a disconnection
        poke.v[shared.MAGIC] = shared.MAGIC_NUMBER  # let close() run normally
        poke.close()
        arm.close()
    sim.close()


def test_a_readers_stray_write_cannot_move_the_arm(name):
    sim = SimulatedArm(realtime=False)
    with SharedArmHost(sim, name=name) as owner:
        reader = SharedArm.attach(name)
        before = owner.targets_applied
        with pytest.raises(ValueError, match="read-only"):
            reader._v[:] = 45.0  # a stray write through the reader's own mapping
        if Path("/dev/shm").is_dir():  # Linux: the mapping itself is read-only, not just the NumPy view
            import ctypes
            assert reader._shm._mm is not None
            with pytest.raises(TypeError):
                ctypes.c_char.from_buffer(reader._shm._mm)  # no writable pointer into it can be made
        from umirobot_edu.arms.shared.host import HEARTBEAT
        beat = float(reader._v[HEARTBEAT])
        wait_until(lambda: float(reader._v[HEARTBEAT]) > beat, "a few more rounds of the owner")
        assert owner.targets_applied == before == 0 and sim.target_degrees is None  # nothing was ever sent
        # the targets are not in the owner's segment at all: even a program of the same user writing
        # there (no protection against it, as documented) finds no target slot to move the arm with
        from umirobot_edu.arms.shared import segment as shared_segment
        assert not hasattr(shared_segment, "TARGET") and not hasattr(shared_segment, "TARGET_SEQ")
        reader.close()
    sim.close()


KILLED_WRITER = textwrap.dedent("""
    import sys, numpy as np
    from umirobot_edu.arms.shared.host import SharedArm
    arm = SharedArm.attach(sys.argv[1])
    k = 0
    print("WRITING", flush=True)
    while True:  # as fast as it can: the kill lands at a random point of an update
        k = (k + 1) % 60
        arm.set_targets(np.radians([k - 30, 30 - k, 0, 0, 0]), 0.0)
""")


def test_writers_sigkilled_at_random_points_never_freeze_the_next(name):
    """30 writers, each killed at a random moment of its update loop; each next writer's target lands."""
    import random

    sim = SimulatedArm(realtime=False)
    rng = random.Random(16)
    with SharedArmHost(sim, name=name) as owner:
        for i in range(30):
            proc = python("-c", KILLED_WRITER, name)
            expect(proc, "WRITING")
            applied = owner.targets_applied
            wait_until(lambda: owner.targets_applied > applied, "the writer's targets to arrive")
            time.sleep(rng.uniform(0.0, 0.02))  # a random point of the writer's loop (not a wait)
            proc.send_signal(signal.SIGKILL)
            proc.wait(DEADLINE_S)
            # the next writer (this process) takes the token once the kernel released it; its target lands
            arm = SharedArm.attach(name)
            goal = [rng.randint(-40, 40), 0, 0, 7, 0, 0]
            wait_until(lambda: _try_write(arm, goal[:5]), "the writer token to be free")
            wait_until(lambda: sim.target_degrees.tolist() == goal, f"round {i}: the next writer's target")
            arm.close()
        assert owner.error is None
    sim.close()
