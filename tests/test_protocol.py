"""The wire protocol's pure functions, checked against literal byte strings of docs/robot-facts.md#serial-protocol."""
from __future__ import annotations

import math
import re

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from umirobot_edu.arms.protocol import (
    MAX_LINE_BYTES,
    LineSplitter,
    ProtocolError,
    Status,
    decode_command,
    decode_status,
    encode_command,
    encode_status,
)

# The exact shape the original firmware accepts: six signed integers, single spaces, LF.
COMMAND_RE = re.compile(rb"-?[0-9]+( -?[0-9]+){5}\n")

degrees = st.integers(min_value=-90, max_value=90)
counts = st.integers(min_value=0, max_value=1023)
bits = st.integers(min_value=0, max_value=1)
six_degrees = st.tuples(*[degrees] * 6)
statuses_22 = st.builds(
    Status, six_degrees, st.tuples(*[counts] * 6), st.tuples(*[bits] * 5), st.just("22.4")
)
statuses_21 = st.builds(Status, six_degrees, st.tuples(*[counts] * 6), st.just((1,) * 5), st.just("21.4"))


# -- host -> board ----------------------------------------------------------------
def test_encode_command_exact_bytes():
    assert encode_command([0, 0, 0, 0, 0, 0]) == b"0 0 0 0 0 0\n"
    assert encode_command([10, -20, 30, 0, 45, -90]) == b"10 -20 30 0 45 -90\n"
    assert encode_command(np.array([90, -90, 1, -1, 0, 7])) == b"90 -90 1 -1 0 7\n"
    assert encode_command((1.0, 2.0, -3.0, 0.0, 0.0, 90.0)) == b"1 2 -3 0 0 90\n"  # integral floats


@given(six_degrees)
def test_command_round_trip_and_shape(values):
    line = encode_command(values)
    assert COMMAND_RE.fullmatch(line), line
    assert not line.endswith(b" \n") and b"\r" not in line and b"  " not in line
    assert decode_command(line) == values
    # independent reference: the plain textual form
    assert line == (" ".join(map(str, values)) + "\n").encode()


@pytest.mark.parametrize(
    "bad, why",
    [
        ([0, 0, 0, 0, 0], "exactly 6"),
        ([0, 0, 0, 0, 0, 0, 0], "exactly 6"),
        ([0, 0, 0, 0, 0, 91], "outside -90..90"),
        ([-91, 0, 0, 0, 0, 0], "outside -90..90"),
        ([0, 0, 0, 0, 0, math.nan], "finite"),
        ([0, 0, 0, 0, 0, math.inf], "finite"),
        ([0, 0, 0, 0.5, 0, 0], "integer"),
        ([0, 0, 0, 0, 0, None], "integer"),
        ([0, 0, 0, 0, 0, "5"], "integer"),
        ([0, 0, 0, 0, 0, True], "integer"),
        (None, "six servo degrees"),
    ],
)
def test_encode_command_refuses(bad, why):
    with pytest.raises(ValueError, match=why):
        encode_command(bad)


@given(st.lists(st.one_of(st.floats(allow_nan=True), st.integers(-1000, 1000), st.none()), max_size=8))
def test_encode_command_never_emits_a_bad_line(values):
    try:
        line = encode_command(values)
    except ValueError:
        return
    assert COMMAND_RE.fullmatch(line)
    assert all(-90 <= v <= 90 for v in decode_command(line))


@pytest.mark.parametrize(
    "line", [b"1 2 3 4 5\n", b"1 2 3 4 5 6 \n", b"1 2 3 4 5 6.0\n", b"1  2 3 4 5 6\n", b"a b c d e f\n", b""]
)
def test_decode_command_refuses(line):
    with pytest.raises(ProtocolError, match="not a command"):
        decode_command(line)


# -- board -> host ------------------------------------------------------------------
NEW_LINE = b"6 1 -2 3 -4 5 -90 6 0 1 512 1023 7 8 5 1 0 1 1 0 UMI\r\n"
OLD_LINE = b"1 -2 3 -4 5 -90 0 1 512 1023 7 8 UMI\r\n"


def test_decode_current_format():
    s = decode_status(NEW_LINE)
    assert s == Status((1, -2, 3, -4, 5, -90), (0, 1, 512, 1023, 7, 8), (1, 0, 1, 1, 0), "22.4")
    assert np.asarray(s.servo_degrees).shape == (6,)
    assert decode_status(NEW_LINE.decode()) == s  # str too
    assert decode_status(NEW_LINE.rstrip()) == s  # without terminator
    assert encode_status(s) == NEW_LINE


def test_decode_old_format_reports_inputs_open():
    s = decode_status(OLD_LINE)
    assert s == Status((1, -2, 3, -4, 5, -90), (0, 1, 512, 1023, 7, 8), (1, 1, 1, 1, 1), "21.4")
    assert encode_status(s) == OLD_LINE


@given(st.one_of(statuses_22, statuses_21))
def test_status_round_trip(status):
    line = encode_status(status)
    assert line.endswith(b" UMI\r\n")
    assert decode_status(line) == status
    # every value followed by exactly one space, as the firmware prints them
    body = line[: -len(b"UMI\r\n")]
    assert body.endswith(b" ") and b"  " not in body


@pytest.mark.parametrize(
    "line, why",
    [
        (b"", "no final 'UMI'"),
        (b"\x00\xff\xfe", "non-ASCII"),
        (b"6 1 2 3 UMI\r\n", "has 5 fields"),
        (NEW_LINE.replace(b"UMI", b"UMX"), "no final 'UMI'"),
        (NEW_LINE.replace(b"6 1 -2", b"7 1 -2"), "announces 7"),
        (NEW_LINE.replace(b" 5 1 0", b" 4 1 0"), "announces 4"),
        (NEW_LINE.replace(b"-90", b"-91"), "servo angle -91"),
        (NEW_LINE.replace(b"1023", b"1024"), "potentiometer count 1024"),
        (NEW_LINE.replace(b"1 0 1 1 0 UMI", b"1 0 2 1 0 UMI"), "digital input 2"),
        (NEW_LINE.replace(b"512", b"5.2"), "not an integer"),
        (OLD_LINE.replace(b"512", b"x"), "not an integer"),
    ],
)
def test_decode_status_garbage(line, why):
    with pytest.raises(ProtocolError, match=re.escape(why)):
        decode_status(line)
    assert issubclass(ProtocolError, ValueError)


@given(st.binary(max_size=120))
def test_decode_status_random_bytes_raise_only_protocol_error(data):
    try:
        s = decode_status(data)
    except ProtocolError:
        return
    assert all(-90 <= v <= 90 for v in s.servo_degrees)
    assert all(0 <= v <= 1023 for v in s.pot_counts)


def test_truncated_new_line_is_not_split_off_as_old_line():
    """The tail of a 22.4 line can parse as a 21.4 one: the splitter drops the first partial line."""
    low_pots = b"6 1 -2 3 -4 5 -90 6 0 1 52 13 7 8 5 1 0 1 1 0 UMI\r\n"  # pots near 0 V
    tail = low_pots[low_pots.index(b" 0 1 52") + 1 :]  # the line cut at p0
    assert decode_status(tail).version == "21.4"  # the hazard is real...
    lines = LineSplitter().feed(tail + NEW_LINE)
    assert lines == [NEW_LINE.rstrip(b"\r\n")]  # ...and avoided


# -- splitting -----------------------------------------------------------------------
# too_slow: on a loaded shared CI machine one draw of this strategy has taken over a second
@settings(max_examples=60, suppress_health_check=[HealthCheck.too_slow])
@given(
    st.lists(st.one_of(statuses_22, statuses_21), min_size=1, max_size=8),
    st.binary(max_size=40).filter(lambda b: b"\n" not in b),
    st.lists(st.integers(min_value=1, max_value=30), min_size=1, max_size=20),
)
def test_splitter_any_chunking_after_boot_garbage(statuses, garbage, cuts):
    stream = garbage + b"\r\n" + b"".join(encode_status(s) for s in statuses)
    chunks, i, k = [], 0, 0
    while i < len(stream):
        n = cuts[k % len(cuts)]
        chunks.append(stream[i : i + n])
        i, k = i + n, k + 1
    splitter = LineSplitter()
    lines = [line for chunk in chunks for line in splitter.feed(chunk)]
    assert [decode_status(line) for line in lines] == statuses
    assert splitter.dropped_bytes == len(garbage) + 2
    assert splitter.pending == b""


def test_splitter_keeps_partial_line_until_complete():
    splitter = LineSplitter(synced=True)
    assert splitter.feed(NEW_LINE[:10]) == []
    assert splitter.pending == NEW_LINE[:10]
    assert splitter.feed(NEW_LINE[10:]) == [NEW_LINE[:-2]]


def test_splitter_drops_overlong_garbage_and_resynchronises():
    splitter = LineSplitter(synced=True)
    assert splitter.feed(b"x" * (MAX_LINE_BYTES + 1)) == []
    assert splitter.pending == b""
    # the rest of that garbage line is dropped up to its line break, then lines flow again
    assert splitter.feed(b"yyy\r\n" + OLD_LINE) == [OLD_LINE[:-2]]
    assert splitter.dropped_bytes == MAX_LINE_BYTES + 1 + 5
