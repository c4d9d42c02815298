"""Lecture 03 (electronics and Arduino): the exercises' references and likely mistakes.

The ADC mapping is the course's ``counts = round(V / 5 V * 1023)`` (docs/robot-facts.md#joint-limits,
the potentiometers); the status line and the 8N1 framing at 115200 baud are
docs/robot-facts.md#serial-protocol.
"""
from __future__ import annotations

from umirobot_edu.course.selfcheck import Exercise, Mistake

__all__ = ["EXERCISES", "STATUS_EX2", "longest_status_line"]

STATUS_EX2 = "6 -15 30 5 0 90 -90 6 1000 12 512 0 333 1023 5 1 0 1 1 1 UMI"
BAUD = 115200
BITS_PER_BYTE = 10   # 8N1: a start bit, 8 data bits, a stop bit


def _counts(volts: float, scale: float = 1023.0, ref_v: float = 5.0) -> int:
    return int(round(volts / ref_v * scale))


def _parsed(line: str = STATUS_EX2) -> list[int]:
    from umirobot_edu.arms.protocol import decode_status

    s = decode_status(line)
    return [s.servo_degrees[1], s.pot_counts[4], list(s.digital).index(0)]


def longest_status_line() -> bytes:
    """The longest status line: every angle at -90, every count at 1000 or more."""
    from umirobot_edu.arms.protocol import Status, encode_status

    return encode_status(Status((-90,) * 6, (1000,) * 6, (1,) * 5))


def _line_ms(n_bytes: int, bits: int = BITS_PER_BYTE) -> float:
    return 1e3 * n_bytes * bits / BAUD


EXERCISES = (
    Exercise(
        id="03.1", title="ADC counts for 2.0 V",
        reference=lambda: _counts(2.0),
        rtol=0, atol=0,   # a whole count
        mistakes=(
            Mistake("not rounded", lambda ref: 2.0 / 5.0 * 1023,
                    "The ADC returns a whole number of counts: round to the nearest integer."),
            Mistake("scaled by 1024", lambda ref: _counts(2.0, scale=1024),
                    "The course's formula scales by 1023, the largest count, and rounds."),
            Mistake("3.3 V reference", lambda ref: _counts(2.0, ref_v=3.3),
                    "The UNO's ADC reference is its 5 V supply, not 3.3 V."),
        ),
        hint="counts = round(V / 5 V * 1023).",
    ),
    Exercise(
        id="03.2", title="q1, p4 and the pressed input",
        reference=_parsed,
        rtol=0, atol=0,
        mistakes=(
            Mistake("counted from 1", lambda ref: [-15, 0, 2],
                    "Count from 0: q1 is the second angle, p4 the fifth count, and input indices start at 0."),
            Mistake("active high", lambda ref: [ref[0], ref[1], 0],
                    "The inputs are active low: 0 means pressed, 1 open."),
        ),
        hint="Split at the blanks; each group starts with its length; the inputs read 0 when pressed.",
    ),
    Exercise(
        id="03.3", title="time for the longest status line",
        reference=lambda: _line_ms(len(longest_status_line())), quantity="time_ms",
        rtol=1e-3, atol=0.005,   # milliseconds: a hand answer to two decimals
        mistakes=(
            Mistake("8 bits a byte", lambda ref: _line_ms(len(longest_status_line()), bits=8),
                    "8N1 sends 10 bits per byte: a start bit, 8 data bits and a stop bit."),
            Mistake("forgot CR LF", lambda ref: _line_ms(len(longest_status_line()) - 2),
                    "Every status line ends with CR LF: two more bytes."),
            Mistake("bytes", lambda ref: float(len(longest_status_line())),
                    "That is the line's length in bytes; the question asks for its time on the wire."),
        ),
        hint="Count the bytes (every value is followed by a space, then 'UMI' and CR LF), times 10 bits, over 115200 "
             "bits per second.",
    ),
)
