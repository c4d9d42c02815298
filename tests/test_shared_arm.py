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
import uuid
from pathlib import Path

import numpy as np
import pytest

from umirobot_edu.arms.base import ArmDisconnected, ArmError
from umirobot_edu.arms.shared import SharedArm, SharedArmHost, _lock_path
from umirobot_edu.arms.sim import SimulatedArm
from waiting import wait_until

DEADLINE_S = 60

HOST = textwrap.dedent("""
    import sys
    from umirobot_edu.arms.sim import SimulatedArm
    from umirobot_edu.arms.shared import SharedArmHost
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
    from umirobot_edu.arms.shared import SharedArm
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
    _lock_path(name).unlink(missing_ok=True)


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


def test_a_share_left_behind_is_replaced(name):
    from multiprocessing import shared_memory

    leftover = shared_memory.SharedMemory(name=name, create=True, size=1024)  # zeros: nobody serves it
    try:
        with pytest.raises(ArmError, match="not a umirobot-edu shared arm"):
            SharedArm.attach(name)
        sim = SimulatedArm(realtime=False)
        with SharedArmHost(sim, name=name):
            assert SharedArm.attach(name).read().servo_degrees.tolist() == [0] * 6
        sim.close()
    finally:
        leftover.close()
        try:
            leftover.unlink()
        except FileNotFoundError:
            pass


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
    from umirobot_edu.arms.shared import STATE_SEQ

    arm = SharedArm.attach(name, stale_after_s=0.5)
    arm.read()
    host.send_signal(signal.SIGSTOP)  # frozen, as if killed between the two halves of an update
    # wait until it really is stopped, so that no update of its own lands after ours
    wait_until(lambda: Path(f"/proc/{host.pid}/stat").read_text().split(") ")[1][0] == "T", "the owner to stop")
    try:
        seq = float(arm._v[STATE_SEQ])
        arm._v[STATE_SEQ] = seq if seq % 2 else seq + 1  # odd: "update in progress" (it may be already)
        with pytest.raises(ArmDisconnected, match="stopped or crashed"):
            arm.read()
    finally:
        host.send_signal(signal.SIGCONT)
        arm.close()
