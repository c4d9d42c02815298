"""The firmware's portable core (parse, clamp, slew, status line), tested on the host.

The core (firmware/UMIRobot/umirobot_core.cpp) is compiled with g++ and the
sanitizers together with three small programs from firmware/host_tests/:
C++ unit checks, a bounded seeded fuzzer, and a driver that runs the
firmware loop on a byte stream so its status lines can be compared, loop by
loop, with an independent Python model of the protocol written here and with
the library's one firmware model (``umirobot_edu.arms.firmware.model``, which
the simulated arm and the tests' fake boards run).
"""
from __future__ import annotations

import dataclasses
import os
import re
import shutil
import subprocess
from pathlib import Path

import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from umirobot_edu.arms.firmware.model import OUR_FIRMWARE, FirmwareModel

REPO = Path(__file__).resolve().parent.parent
SKETCH = REPO / "firmware" / "UMIRobot"
HOST_TESTS = REPO / "firmware" / "host_tests"
SANITIZE = ["-fsanitize=address,undefined", "-fno-sanitize-recover=all"]


def _require(tool: str) -> str:
    path = shutil.which(tool)
    if path is None:
        if os.environ.get("CI") == "true":
            pytest.fail(f"{tool} is required in CI (apt-get install -y g++)")
        pytest.skip(f"{tool} not found; install it (Debian: apt-get install -y g++)")
    return path


def _compile(out: Path, program: str, extra: list[str] | None = None) -> Path:
    exe = out / program
    cmd = [_require("g++"), "-std=c++11", "-O1", "-g", "-Wall", "-Wextra", "-Werror", *SANITIZE,
           *(extra or []), f"-I{SKETCH}", str(HOST_TESTS / f"{program}.cpp"), str(SKETCH / "umirobot_core.cpp"),
           "-o", str(exe)]
    proc = subprocess.run(cmd, capture_output=True, text=True)
    assert proc.returncode == 0, f"compiling {program} failed:\n{proc.stderr}"
    return exe


@pytest.fixture(scope="module")
def programs(tmp_path_factory) -> dict[str, Path]:
    out = tmp_path_factory.mktemp("firmware_core")
    return {name: _compile(out, name) for name in ("core_test", "core_fuzz", "core_driver")}


def test_core_compiles_pedantic_cxx98(tmp_path):
    """The core stays plain portable C++ (no Arduino or AVR headers, no C++11 needed)."""
    proc = subprocess.run([_require("g++"), "-std=c++98", "-pedantic", "-Wall", "-Wextra", "-Werror", "-c",
                           str(SKETCH / "umirobot_core.cpp"), "-o", str(tmp_path / "core.o")],
                          capture_output=True, text=True)
    assert proc.returncode == 0, proc.stderr


def test_cpp_unit_checks(programs):
    proc = subprocess.run([str(programs["core_test"])], capture_output=True, text=True, timeout=60)
    assert proc.returncode == 0, proc.stderr + proc.stdout
    m = re.search(r"(\d+) checks, 0 failures", proc.stdout)
    assert m and int(m.group(1)) > 200, proc.stdout


@pytest.mark.parametrize("seed", [1, 2])
def test_fuzz_never_crashes_nor_commands_outside_limits(programs, seed):
    """Seeded random streams; the program checks +/-90, the 1-degree slew and the framing."""
    proc = subprocess.run([str(programs["core_fuzz"]), str(seed), "300000", "2.0"],
                          capture_output=True, text=True, timeout=120)
    assert proc.returncode == 0, proc.stderr + proc.stdout
    m = re.search(r"iterations (\d+) bytes (\d+) accepted (\d+)", proc.stdout)
    assert m, proc.stdout
    iterations, n_bytes, accepted = map(int, m.groups())
    # The run really exercised both paths: many bytes, and valid commands among them.
    assert iterations > 100 and n_bytes > 10_000 and accepted > 100, proc.stdout


# ---------------------------------------------------------------------------
# An independent Python model of the firmware loop.
MAX_LINE = 48
NUMBER = re.compile(rb"[+-]?[0-9]{1,5}")
POTS = [100 * i + 3 for i in range(6)]
DIGITAL = [i % 2 for i in range(5)]


def model_parse(raw: bytes) -> list[int] | None | str:
    """One received line without its LF -> six clamped targets, None (dropped) or "empty"."""
    if len(raw) > MAX_LINE:
        return None
    if raw in (b"", b"\r"):
        return "empty"
    body = raw[:-1] if raw.endswith(b"\r") else raw
    tokens = [t for t in re.split(rb"[ \t]+", body) if t]
    if len(tokens) != 6 or not all(NUMBER.fullmatch(t) for t in tokens):
        return None
    return [max(-90, min(90, int(t))) for t in tokens]


def model_status(angles: list[int]) -> bytes:
    parts = ["6"] + [str(a) for a in angles] + ["6"] + [str(p) for p in POTS] + ["5"] + [str(d) for d in DIGITAL]
    return ("".join(p + " " for p in parts) + "UMI\r\n").encode()


def model_run(stream: bytes, per_loop: int, extra: int) -> tuple[bytes, int]:
    angles, targets = [0] * 6, [0] * 6
    pending = b""
    out, dropped, pos = [], 0, 0
    ended = False
    while not ended or extra > 0:
        if ended:
            extra -= 1
        angles = [a + (t > a) - (t < a) for a, t in zip(angles, targets)]
        chunk = stream[pos:pos + per_loop]
        pos += len(chunk)
        if len(chunk) < per_loop:
            ended = True
        for byte in chunk:
            if byte != 0x0A:
                pending += bytes([byte])
                continue
            result = model_parse(pending)
            pending = b""
            if result is None:
                dropped += 1
            elif result != "empty":
                targets = result
        out.append(model_status(angles))
    return b"".join(out), dropped


def run_driver(programs, stream: bytes, per_loop: int, extra: int) -> tuple[bytes, int]:
    proc = subprocess.run([str(programs["core_driver"]), str(per_loop), str(extra)], input=stream,
                          capture_output=True, timeout=60)
    assert proc.returncode == 0, proc.stderr
    m = re.search(rb"dropped (\d+)", proc.stderr)
    assert m, proc.stderr
    return proc.stdout, int(m.group(1))


def test_driver_matches_model_on_a_scripted_session(programs):
    stream = (b"10 20 30 40 50 60\n"          # valid
              b"1.5 0 0 0 0 0\n"              # float: dropped
              b"5 5 5\n"                      # short: dropped, no stall
              b"-95 95 0 0 0 7\r\n"           # CRLF, clamped
              + b"9" * 100 + b"\n"            # over-long: dropped
              + b"0 0 0 0 0 0")               # no LF yet: not applied
    got, dropped = run_driver(programs, stream, 8, 150)
    want, want_dropped = model_run(stream, 8, 150)
    assert got == want
    assert dropped == want_dropped == 3
    last = got.split(b"\r\n")[-2]
    assert last.startswith(b"6 -90 90 0 0 0 7 6 3 103 203 303 403 503 5 0 1 0 1 0 UMI")


_pieces = st.one_of(
    st.lists(st.integers(-200, 200), min_size=6, max_size=6).map(lambda v: " ".join(map(str, v)).encode() + b"\n"),
    st.lists(st.integers(-99999, 99999), min_size=4, max_size=8).map(lambda v: " ".join(map(str, v)).encode()
                                                                    + b"\r\n"),
    st.floats(allow_nan=True, allow_infinity=True).map(lambda f: f"{f} 0 0 0 0 0\n".encode()),
    st.sampled_from([b"\n", b"\r\n", b" ", b"\t", b"-", b"+", b"\r", b"None", b"\x00", b"\xff"]),
    st.binary(max_size=20),
    st.integers(40, 80).map(lambda n: b"1 " * n + b"\n"),
)


@settings(max_examples=120, deadline=None)
@given(pieces=st.lists(_pieces, max_size=25), per_loop=st.integers(1, 70))
def test_driver_matches_independent_model(programs, pieces, per_loop):
    stream = b"".join(pieces)
    got, dropped = run_driver(programs, stream, per_loop, 200)
    want, want_dropped = model_run(stream, per_loop, 200)
    assert got == want
    assert dropped == want_dropped


# ---------------------------------------------------------------------------
# The library's firmware model against the C++ core, loop by loop.
def library_model_run(stream: bytes, per_loop: int, extra: int, at_once: bool = False) -> tuple[list[bytes], int]:
    """The status lines of ``FirmwareModel`` run as core_driver runs the core.

    ``at_once=False``: ``per_loop`` bytes arrive before each loop (a UART);
    ``at_once=True``: the whole stream is received first and the model's own
    per-loop byte limit (set to ``per_loop``) paces the parser.
    """
    behaviour = OUR_FIRMWARE if not at_once else dataclasses.replace(OUR_FIRMWARE, max_bytes_per_loop=per_loop)
    fw = FirmwareModel(behaviour, pot_counts=POTS, digital=DIGITAL)
    lines, pos, ended = [], 0, False
    if at_once:
        fw.receive(stream)
    while not ended or extra > 0:
        if ended:
            extra -= 1
        if at_once:
            ended = ended or fw.pending_bytes < per_loop  # the driver hits EOF in this loop
        else:
            chunk = stream[pos:pos + per_loop]
            pos += len(chunk)
            ended = ended or len(chunk) < per_loop
            fw.receive(chunk)
        fw.loop()
        lines.append(fw.status_line())
    return lines, fw.dropped_lines


def assert_same_loops(core: bytes, model: list[bytes]) -> None:
    core_lines = core.split(b"\r\n")
    assert core_lines[-1] == b"", core[-80:]
    core_lines = [line + b"\r\n" for line in core_lines[:-1]]
    for k, (a, b) in enumerate(zip(core_lines, model)):
        assert a == b, f"loop {k}: C++ core printed {a!r}, the model {b!r}"
    assert len(core_lines) == len(model)


@pytest.mark.parametrize("at_once", [False, True])
def test_library_model_matches_the_core_on_a_scripted_session(programs, at_once):
    stream = (b"10 20 30 40 50 60\n" b"1.5 0 0 0 0 0\n" b"5 5 5\n" b"-95 95 0 0 0 7\r\n"
              b"\t+3  -00004\t0 0 0 1 \r\n"      # tabs, runs of blanks, signs, leading zeros, CRLF
              b"1 2 3 4 5 123456\n" b"\r\n\n"     # six digits: dropped; empty lines: ignored
              + b"9" * 48 + b"\n" + b"9" * 49 + b"\n"  # 48 bytes are parsed (and dropped), 49 overflow
              + b"0 0 0 0 0 0")                      # no LF yet: not applied
    got, dropped = run_driver(programs, stream, 8, 150)
    want, want_dropped = library_model_run(stream, 8, 150, at_once)
    assert_same_loops(got, want)
    assert dropped == want_dropped == 5
    assert got.split(b"\r\n")[-2].startswith(b"6 3 -4 0 0 0 1 6 ")  # the blanks-and-signs line was applied


@settings(max_examples=80, deadline=None)
@given(pieces=st.lists(_pieces, max_size=25), per_loop=st.integers(1, 70), at_once=st.booleans())
def test_library_model_matches_the_core(programs, pieces, per_loop, at_once):
    stream = b"".join(pieces)
    got, dropped = run_driver(programs, stream, per_loop, 200)
    want, want_dropped = library_model_run(stream, per_loop, 200, at_once)
    assert_same_loops(got, want)
    assert dropped == want_dropped
