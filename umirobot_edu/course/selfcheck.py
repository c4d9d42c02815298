"""Self-checks for the exercises in the lectures.

An exercise leaves ``answer = None`` for the student to replace; ``check``
then says "not attempted yet" instead of failing, so every lecture runs top
to bottom as shipped. A wrong answer raises ``AssertionError`` with a message
that says what was expected and what came back.
"""
from __future__ import annotations

import numpy as np

__all__ = ["check"]


def check(name: str, answer, expected, atol: float = 1e-9, up_to_sign: bool = False) -> bool:
    """Compare a student's ``answer`` with ``expected`` (numbers or arrays).

    Parameters
    ----------
    name : str
        What the exercise computes, used in the messages.
    answer, expected : array_like
        The student's value and the reference.
    atol : float
        Absolute tolerance.
    up_to_sign : bool
        Accept ``-expected`` too (a quaternion and its negative are the same rotation).

    Returns
    -------
    bool
        True when correct, False when not attempted (``answer is None``).

    Raises
    ------
    AssertionError
        When the answer has the wrong shape or value; the message says why.
    """
    if answer is None or answer is Ellipsis:
        print(f"[ ] {name}: not attempted yet (replace the None with your answer)")
        return False
    try:
        a = np.asarray(answer, dtype=float)
    except (TypeError, ValueError):
        raise AssertionError(f"{name}: expected numbers, got {answer!r}") from None
    e = np.asarray(expected, dtype=float)
    if a.shape != e.shape:
        raise AssertionError(f"{name}: expected shape {e.shape}, got shape {a.shape}")
    if not np.all(np.isfinite(a)):
        raise AssertionError(f"{name}: your answer contains NaN or inf: {a}")
    ok = np.allclose(a, e, atol=atol, rtol=0)
    if not ok and up_to_sign:
        ok = np.allclose(a, -e, atol=atol, rtol=0)
    if not ok:
        diff = float(np.max(np.abs(a - e))) if a.size else 0.0
        raise AssertionError(
            f"{name}: expected {np.round(e, 6).tolist()}, got {np.round(a, 6).tolist()} "
            f"(largest difference {diff:.3g}, tolerance {atol:g})"
        )
    print(f"[x] {name}: correct")
    return True
