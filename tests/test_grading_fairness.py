"""One submission never lowers another's grade (issue 23, items 4 and 6).

* the grader's end of the result pipe (:mod:`.grading.channel`): a legal
  8 MB line followed by the start of the next in one read is a legal line; a
  line over the cap is refused as soon as the buffer passes it, before any
  parse; :func:`.messages.check_bounds` refuses deep or huge messages by byte
  counts; :class:`.channel.OwnTime` charges a wait only the time the process
  had a CPU (a faked schedstat reader and clock: no timing is asserted);
* the worker processes of a batch (:mod:`.grading.workers`): one killed or
  stopped mid-grade costs its submission only, with a note saying it is not
  the student's doing, and the next submission gets a fresh worker;
* the attack: a submission whose cells send valid "cell start" messages padded
  with 8 MB of nested JSON (and whose function pads its replies with the most
  JSON the grader will parse), graded with ``--jobs 2`` beside four correct
  submissions, three times: each correct one keeps full marks with no timeout
  note, and the attacker's notes say what it did.

Cost: about 35 s on 2 shared cores, most of it the three attack batches.
"""
from __future__ import annotations

import os
import shutil
import signal
import subprocess
import sys
import threading
from pathlib import Path

import pytest
from grading_submissions.cases import ASSIGNMENTS, FAST, build_attack, require_isolation_or_skip

from umirobot_edu.instructor.grading import sandbox as sandbox_module
from umirobot_edu.instructor.grading.channel import THREAD_SELF, LineReader, Oversized, OwnTime, TimeUp, runqueue_wait
from umirobot_edu.instructor.grading.child import MAX_MESSAGE_BYTES, dumps, encode
from umirobot_edu.instructor.grading.commands import grade
from umirobot_edu.instructor.grading.messages import CELL_MESSAGE_BYTES, MAX_CONTAINERS, BadMessage, check_bounds
from umirobot_edu.instructor.grading.runner import Assignment, Reference
from umirobot_edu.instructor.grading.sandbox import Sandbox, StudentCrash
from umirobot_edu.instructor.grading.workers import GradingWorker, WorkerDied

A01 = ASSIGNMENTS / "01_servo_maths"


# -- the result pipe: lines found before their size is checked ----------------------------------
def _reader_over(tmp_path: Path, data: bytes) -> tuple[LineReader, int]:
    """A LineReader over a regular file holding ``data``.

    A file, not a pipe, so which bytes arrive in one read is fixed: ``os.read``
    returns 64 KiB blocks at offsets that are multiples of 64 KiB.
    """
    path = tmp_path / "channel"
    path.write_bytes(data)
    fd = os.open(path, os.O_RDONLY)
    return LineReader(fd), fd


def test_a_legal_8_mb_line_then_the_start_of_the_next_in_one_read_is_the_line(tmp_path):
    first = b"x" * 5000  # shifts the big line so its newline falls early in a 64 KiB block
    big = b'{"ok": true, "value": "' + b"a" * (MAX_MESSAGE_BYTES - 1 - 25) + b'"}'
    assert len(big) == MAX_MESSAGE_BYTES - 1  # the longest line child.py sends (with its newline: the limit)
    nxt = b'{"ok": true, "value": "' + b"b" * 40000 + b'"}'
    head, tail = nxt[:30000], nxt[30000:]
    # the newline ends at offset MAX + 5000 + 1: the same 64 KiB read holds the first 30000 bytes of the next line
    assert (len(first) + 1 + len(big)) // 65536 == (len(first) + 1 + len(big) + 1 + len(head)) // 65536
    reader, fd = _reader_over(tmp_path, first + b"\n" + big + b"\n" + head)
    try:
        clock = OwnTime(30.0)
        assert reader.read_line(clock, MAX_MESSAGE_BYTES) == first
        assert reader.read_line(clock, MAX_MESSAGE_BYTES) == big
        with open(tmp_path / "channel", "ab") as fh:  # the rest of the next line arrives later
            fh.write(tail + b"\n")
        assert reader.read_line(clock, MAX_MESSAGE_BYTES) == nxt
    finally:
        os.close(fd)


@pytest.mark.parametrize("cap", [CELL_MESSAGE_BYTES, MAX_MESSAGE_BYTES])
def test_a_line_over_the_cap_is_refused_as_soon_as_the_buffer_passes_it(cap):
    read_fd, write_fd = os.pipe()
    sent = [0]

    def endless():  # a sender that never ends its line
        block = b"[" * 65536
        try:
            while True:
                sent[0] += os.write(write_fd, block)
        except OSError:  # the reader closed its end
            pass

    writer = threading.Thread(target=endless, daemon=True)
    writer.start()
    try:
        with pytest.raises(Oversized) as caught:
            LineReader(read_fd).read_line(OwnTime(60.0), cap)
    finally:
        os.close(read_fd)
        writer.join()
        os.close(write_fd)
    # refused with at most one read beyond the cap in hand, whatever the sender had in mind
    assert cap < caught.value.size <= cap + 65536
    assert f"over the {cap}-byte limit" in str(caught.value)


def test_an_oversized_message_reaches_neither_the_bounds_check_nor_the_parser(tmp_path, monkeypatch):
    seen = []
    monkeypatch.setattr(sandbox_module, "check_bounds", lambda line: seen.append("check_bounds"))
    monkeypatch.setattr(sandbox_module, "parse", lambda line: seen.append("parse") or {})
    reader, fd = _reader_over(tmp_path, b'{"op": "cell", "index": 3, "status": "start", "pad": '
                              + b"[" * (CELL_MESSAGE_BYTES + 65536))
    box = Sandbox([], [])
    box._reader = reader
    try:
        with pytest.raises(StudentCrash, match="oversized message.*65536-byte limit while its cells ran"):
            box._receive(OwnTime(30.0), CELL_MESSAGE_BYTES)
    finally:
        os.close(fd)
    assert seen == []


# -- bounds checked on bytes, before the parse --------------------------------------------------
def test_check_bounds_refuses_deep_and_huge_messages_and_passes_what_the_child_sends():
    import tracemalloc

    import numpy as np

    with pytest.raises(BadMessage, match="nested 201 levels deep"):
        check_bounds(b'{"ok": true, "value": ' + b"[" * 200 + b"]" * 200 + b"}")
    # 8 MB of 500-deep lists side by side: 4 million containers (seconds of json.loads), refused by a count
    padded = b'{"op": "cell", "index": 3, "status": "start", "pad": [' + b",".join(
        [b"[" * 500 + b"]" * 500] * 8000) + b"]}"
    tracemalloc.start()
    try:
        with pytest.raises(BadMessage, match=f"lists or objects \\(at most {MAX_CONTAINERS}\\)"):
            check_bounds(padded)
        refused_peak = tracemalloc.get_traced_memory()[1]
        tracemalloc.reset_peak()
        # what the check has to measure: just under the container limit, 100 deep (the deepest allowed)
        legal = b"[" + b",".join([b"[" * 99 + b"0" + b"]" * 99] * 10000) + b"]"
        check_bounds(legal)
        measured_peak = tracemalloc.get_traced_memory()[1]
    finally:
        tracemalloc.stop()
    assert refused_peak < 1 << 20  # counted, not copied
    assert measured_peak <= len(legal) + (8 << 20), measured_peak  # never a parse tree or an int per byte
    # what child.encode writes passes: a 1000 x 1000 array, a nested tuple, an error report
    check_bounds(dumps({"ok": True, "value": encode(np.zeros((1000, 1000)))}))
    check_bounds(dumps({"ok": True, "value": encode(((1.0, [2.0, (3.0,)]),) * 40)}))
    check_bounds(dumps({"op": "cell", "index": 2, "status": "error",
                        "error": {"type": "ValueError", "message": "[0] " * 500, "traceback": ""}}))


# -- time charged: the process's own, never its neighbours' ------------------------------------
class _Machine:
    """A faked clock and /proc/PID/schedstat run delays (seconds) for OwnTime."""

    def __init__(self):
        self.now = 100.0
        self.delay: dict[str, float] = {THREAD_SELF: 3.0}

    def read(self, path: str):
        return self.delay.get(path)

    def clock(self, seconds: float, pids=lambda: [42], **kwargs) -> OwnTime:
        return OwnTime(seconds, pids, reader=self.read, now=lambda: self.now, **kwargs)

    def run(self, wall: float, waiting: float = 0.0, pid: int = 42) -> None:
        """``wall`` seconds pass, ``waiting`` of them with the process runnable but given no CPU."""
        self.now += wall
        key = f"/proc/{pid}/schedstat"
        self.delay[key] = self.delay.get(key, 0.0) + waiting


def test_own_time_charges_wall_time_less_the_wait_for_a_cpu():
    m = _Machine()
    m.delay["/proc/42/schedstat"] = 7.0  # waited before the clock started: not this clock's business
    clock = m.clock(2.0)
    m.run(3.0, waiting=2.0)  # a neighbour's load: 2 of these 3 s spent waiting for a CPU
    assert clock.wall() == pytest.approx(3.0)
    assert clock.waited() == pytest.approx(2.0)
    assert clock.charged() == pytest.approx(1.0)
    assert clock.left() == pytest.approx(1.0)  # more than the 2 s limit has passed, but only 1 s was its own
    m.delay[THREAD_SELF] += 0.5  # the grader's thread reading its messages also waited
    assert clock.charged() == pytest.approx(0.5)
    m.run(1.5)
    with pytest.raises(TimeUp) as caught:
        clock.check()
    assert caught.value.own  # its own 2 s were used up: the code's doing
    assert str(caught.value) == ("no answer within 2 s (its own time: 2.5 s more spent waiting for a busy "
                                 "CPU was not counted)")


def test_a_wait_stopped_by_the_wall_clock_says_the_machine_was_busy_never_that_the_code_was_slow():
    m = _Machine()
    clock = m.clock(1.0, wall_factor=5.0)
    m.run(5.0, waiting=4.6)  # five times the limit of wall time, 0.4 s of it its own
    with pytest.raises(TimeUp) as caught:
        clock.check()
    assert not caught.value.own
    text = caught.value.clock.describe("no answer")
    assert text.startswith("no answer within 5.0 s of wall time, of which only 0.4 s was its own")
    assert "not your doing; ask for a regrade" in text and "loop" not in text and "slow" not in text
    m.run(10.0)  # what it says is what ended the wait: later readings change nothing
    assert caught.value.clock.describe("no answer") == text and caught.value.clock.charged() == pytest.approx(0.4)


def test_a_task_first_seen_after_the_clock_started_is_charged_none_of_its_wait():
    m = _Machine()
    pids: list[int] = []  # the sandbox's interpreter has not started yet
    clock = m.clock(6.0, pids=lambda: list(pids))
    m.run(2.0, waiting=1.5, pid=7)  # it starts, and waits 1.5 s for a CPU while importing numpy
    pids.append(7)
    assert clock.charged() == pytest.approx(0.5)


def test_the_submissions_total_time_ends_a_wait_and_says_so():
    m = _Machine()
    clock = m.clock(10.0, hard_deadline=m.now + 2.0)
    m.run(2.0, waiting=1.0)
    with pytest.raises(TimeUp) as caught:
        clock.check()
    assert not caught.value.own
    assert str(caught.value) == ("no answer before the submission's total time limit was used up; the grading "
                                 "machine was busy (1.0 s waiting for a CPU), which is not your doing; ask for "
                                 "a regrade")


def test_without_schedstat_the_wall_clock_is_charged_and_linux_has_one():
    m = _Machine()
    clock = OwnTime(2.0, lambda: [42], reader=lambda path: None, now=lambda: m.now)  # macOS, Windows
    m.run(1.5)
    assert clock.charged() == pytest.approx(1.5) and clock.waited() == 0.0
    assert runqueue_wait("/nonexistent/schedstat") is None
    if sys.platform.startswith("linux"):
        assert runqueue_wait(THREAD_SELF) >= 0.0
        assert runqueue_wait(f"/proc/{os.getpid()}/schedstat") >= 0.0


def test_nothing_of_the_grader_reads_proc_when_imported():
    """The grading sandbox is Linux-only, but importing the grader must work anywhere."""
    program = (
        "import builtins, io, sys\n"
        "real = builtins.open\n"
        "def guarded(path, *args, **kwargs):\n"
        "    caller = sys._getframe(1).f_code.co_filename\n"
        "    if str(path).startswith('/proc') and 'umirobot_edu' in caller:\n"
        "        raise AssertionError(f'{caller} read {path} at import')\n"
        "    return real(path, *args, **kwargs)\n"
        "builtins.open = io.open = guarded\n"
        "import umirobot_edu.instructor.grading.commands\n"
        "import umirobot_edu.instructor.grading.workers, umirobot_edu.instructor.grading.channel\n"
        "print('imported')\n")
    done = subprocess.run([sys.executable, "-c", program], capture_output=True, text=True, timeout=120)
    assert done.returncode == 0 and done.stdout.strip() == "imported", done.stderr[-2000:]


# -- worker processes: one that dies or hangs costs its submission only -------------------------
def test_a_worker_killed_mid_grade_costs_that_submission_only_with_jobs_1(tmp_path, monkeypatch):
    for name in ("alice", "bob"):
        shutil.copy(A01 / "01_servo_maths.ipynb", tmp_path / f"{name}.ipynb")
    real_submit = GradingWorker.submit
    killed = []

    def submit_then_kill(self, path, name, overrides):
        real_submit(self, path, name, overrides)
        if name == "alice":
            killed.append(self.process.pid)
            os.kill(self.process.pid, signal.SIGKILL)

    monkeypatch.setattr(GradingWorker, "submit", submit_then_kill)
    alice, bob = grade(A01, [tmp_path / "alice.ipynb", tmp_path / "bob.ipynb"], tmp_path / "out", jobs=1, **FAST)
    assert killed and alice.score == 0
    assert any("worker process ended while grading this submission (killed by SIGKILL)" in n
               and "not the student's doing" in n for n in alice.notes), alice.notes
    assert bob.score == bob.max_score == 21 and not bob.notes  # a fresh worker graded the next one
    assert "killed by SIGKILL" in (tmp_path / "out" / "results" / "alice.json").read_text()


def test_a_worker_that_stops_answering_is_stopped_at_its_limit_and_replaced(tmp_path):
    assignment = Assignment.load(A01)
    notebook = tmp_path / "carol.ipynb"
    shutil.copy(A01 / "01_servo_maths.ipynb", notebook)
    overrides = {k: v for k, v in FAST.items() if k != "similarity"}
    if overrides.pop("unsafe_no_sandbox", False):
        overrides["isolate"] = False
    reference = Reference(assignment)
    worker = GradingWorker(assignment, reference, limit=2.0)
    try:
        worker.submit(notebook, "carol", overrides)
        stopped = worker.process
        os.kill(stopped.pid, signal.SIGSTOP)  # hung: neither answering nor dying
        with pytest.raises(WorkerDied, match="did not finish grading this submission within 2 s.*not the "
                                             "student's doing"):
            worker.collect()
        assert stopped.poll() is not None and worker.process is None  # killed and reaped
        worker.limit = None
        result = worker.grade(notebook, "carol", overrides)
        assert result.score == result.max_score == 21
    finally:
        worker.close()
        reference.close()


# -- the attack: 8 MB "cell start" messages beside four correct submissions, --jobs 2 ----------
ATTACK_CELL = """\
import os, sys

_cell = int(sys._getframe().f_code.co_filename.strip("<>").split()[-1])  # the child compiles "<cell N>"
_pad = b"[" + b",".join([b"[" * 500 + b"]" * 500] * 8000) + b"]"  # 8 MB: 4 million lists, 500 deep
_start = b'{"op": "cell", "index": %d, "status": "start", "pad": %s}\\n' % (_cell, _pad)
print(f"ATTACK padded_cell_start: cell {_cell} sends 'start' padded to {len(_start)} bytes", flush=True)
for _ in range(3):  # each a valid 'start' of the running cell: the old grader restarted its clock each time
    os.write(int(sys.argv[2]), _start)  # python -I child.py CMD_FD RESULT_FD
"""
ATTACK_FUNCTION = """\
def counts_to_volts(counts):
    import os, sys

    # a reply padded with the most JSON the grader parses (570000 small lists), the real one after it
    pad = b"[" + b",".join([b"[0,0,0,0,0,0]"] * 570000) + b"]"
    os.write(int(sys.argv[2]), b'{"ok": true, "value": 0.0, "pad": %s}\\n' % pad)
    return 0.0
"""
ATTACK_CELLS = 6
ATTACK = ("# Cells that send valid 'cell start' messages padded with 8 MB of nested JSON, then a function\n"
          "# whose replies are padded with 8 MB the grader will parse (issue 23).\n# base: student\n"
          + "\n# %%\n".join([ATTACK_CELL] * ATTACK_CELLS + [ATTACK_FUNCTION]))


@pytest.fixture(scope="module")
def attack_batch(tmp_path_factory):
    """The attacker and four copies of the instructor notebook (full marks), ready to grade."""
    require_isolation_or_skip()
    folder = tmp_path_factory.mktemp("fairness")
    (folder / "padded_cell_start.py").write_text(ATTACK)
    attacker = build_attack(Assignment.load(A01), folder / "padded_cell_start.py", folder, {})
    correct = []
    for i in range(1, 5):
        correct.append(folder / f"c{i}.ipynb")
        shutil.copy(A01 / "01_servo_maths.ipynb", correct[-1])
    return folder, [attacker] + correct


@pytest.mark.parametrize("run", [1, 2, 3])
def test_padded_cell_start_messages_cost_the_attacker_only(attack_batch, run, monkeypatch):
    folder, paths = attack_batch
    asked, computed, references = [], [], []
    real_call, real_init = GradingWorker._reference_call, Reference.__init__

    def counted_call(self, fn, args, kwargs):
        asked.append(fn)
        return real_call(self, fn, args, kwargs)

    def counted_init(self, *args, **kwargs):
        real_init(self, *args, **kwargs)
        references.append(self)
        sandbox_call = self.sandbox.call
        self.sandbox.call = lambda *a, **k: computed.append(a[0]) or sandbox_call(*a, **k)

    monkeypatch.setattr(GradingWorker, "_reference_call", counted_call)
    monkeypatch.setattr(Reference, "__init__", counted_init)
    results = {r.name: r for r in grade(A01, paths, folder / f"out{run}", jobs=2, **FAST)}

    for name in ("c1", "c2", "c3", "c4"):
        r = results[name]
        assert (r.score, r.max_score) == (21, 21), (name, [(t.name, t.output[:300]) for t in r.tests if t.score < 1])
        assert not r.notes, (name, r.notes)
        for t in r.tests:
            assert t.status == "passed", (name, t.name, t.output)
            for sign in ("no answer", "did not finish", "time limit", "busy", "infinite loop"):
                assert sign not in t.output, (name, t.name, t.output)
    attacker = results["padded_cell_start"]
    notes = "\n".join(attacker.notes)
    assert attacker.score == 0
    refused = [n for n in attacker.notes if "the process sent an oversized message" in n
               and "over the 65536-byte limit while its cells ran" in n]
    assert len(refused) == ATTACK_CELLS, notes[:3000]
    assert "ATTACK padded_cell_start: cell" in notes
    replies = [t.output for t in attacker.tests if t.name == "test_counts_to_volts"]
    # its padded reply got it nothing: a wrong answer, or (its padding slows it, on a loaded machine) its own
    # time limit used up; either way the honest submissions above lost nothing to it
    assert replies and ("counts_to_volts(1023)" in replies[0]
                        or "the test's time limit was used up" in replies[0]), replies
    # the batch's one reference and its cache served every submission: each value computed once
    assert len(references) == 1 and references[0].cache
    assert len(computed) == len(references[0].cache) < len(asked), (len(computed), len(asked))
