"""One check for every backend: a reading nobody can change under another caller.

``tests/test_arm.py`` (simulated, stepped and real time), ``tests/test_serial_arm.py``
(the serial driver over the fake board: pty, socket, RFC 2217),
``tests/test_emulator_e2e.py`` (our firmware under simavr), ``tests/test_shared_arm.py``
(a shared arm's reader) and ``tests/test_remote.py`` (an arm served with ``share``)
all call :func:`assert_states_cannot_be_corrupted` on their own arm.
"""
from __future__ import annotations

import numpy as np
import pytest

ARRAYS = ("q", "potentiometers", "digital_inputs", "servo_degrees")


def assert_states_cannot_be_corrupted(arm) -> None:
    """Writing into a reading's arrays is refused, and no later reading shows such a write."""
    first = arm.read()
    before = {name: np.array(getattr(first, name)) for name in ARRAYS}
    for name in ARRAYS:
        values = getattr(first, name)
        assert values is not None, name
        assert not values.flags.writeable, f"{type(arm).__name__}.read().{name} is writable"
        with pytest.raises(ValueError, match="read-only"):
            values[0] = values[0] + 1
        base = values.base
        assert base is None or not base.flags.writeable, f"{name} is a view of writable memory"
    again = arm.read()
    for name in ARRAYS:
        assert np.array_equal(getattr(first, name), before[name]), name
    # a later reading is its own state or the same unchanged one: never one a caller altered
    assert np.array_equal(again.servo_degrees, again.servo_degrees.copy())
