"""What hidden tests use: proxies to the sandboxed notebooks and checks with feedback.

A hidden test is an ordinary function in the grader's process::

    def test_round_trip(student, ref, rng):
        for deg in rng.uniform(-90, 90, 20):
            pulse = student.degrees_to_pulse_us(deg)
            expect_close(student.pulse_us_to_degrees(pulse), deg,
                         call=f"pulse_us_to_degrees(degrees_to_pulse_us({deg:.6g}))")

``student.NAME(...)`` and ``ref.NAME(...)`` send the arguments to the
student's / the reference's process and return what came back (plain data:
numbers, arrays, tuples, lists). The comparison happens here, so the expected
answer never exists in the student's process. ``rng`` is a NumPy generator
seeded from the manifest's seed and the test's name (the seed is reported).
A check that fails raises :class:`Failure` with a message naming the input,
what was expected and what came back.
"""
from __future__ import annotations

import json
import threading
import time

import numpy as np

from umirobot_edu.instructor.grading.child import encode
from umirobot_edu.instructor.grading.sandbox import Sandbox, SandboxFailure, StudentError


class Failure(AssertionError):
    """A check failed; the message is the student's feedback."""


class ReferenceFailure(RuntimeError):
    """The reference solution failed: a bug in the assignment, not the student's fault."""


def fmt(value, limit: int = 300) -> str:
    """A short, readable rendering of a value for feedback."""
    if isinstance(value, np.ndarray):
        text = np.array2string(value, precision=6, suppress_small=True, threshold=30,
                               max_line_width=100)
    elif isinstance(value, float):
        text = f"{value:.8g}"
    elif isinstance(value, tuple):
        text = "(" + ", ".join(fmt(v, limit) for v in value) + ("," if len(value) == 1 else "") + ")"
    elif isinstance(value, list):
        text = "[" + ", ".join(fmt(v, limit) for v in value) + "]"
    else:
        text = repr(value)
    text = " ".join(text.split())
    return text if len(text) <= limit else text[: limit - 4] + " ..."


def fmt_call(name: str, args: tuple, kwargs: dict | None = None) -> str:
    parts = [fmt(a, 120) for a in args] + [f"{k}={fmt(v, 120)}" for k, v in (kwargs or {}).items()]
    return f"{name}({', '.join(parts)})"


class CallFailed(Failure):
    """A student's function raised, hung or crashed; names the call."""

    def __init__(self, call: str, exc: SandboxFailure):
        self.call, self.cause = call, exc
        super().__init__(f"{call} did not return a value: {type(exc).__name__}: {exc}")


class Proxy:
    """Attribute access gives callables that run in a sandbox (see module docstring)."""

    def __init__(self, sandbox: Sandbox, role: str, deadline: float | None = None,
                 cache: dict | None = None, lock: threading.Lock | None = None,
                 timeout: float = 60.0, budget: float | None = None):
        self._sandbox, self._role = sandbox, role
        self._deadline, self._cache = deadline, cache
        self._lock = lock or threading.Lock()
        self._timeout = timeout
        #: the test's time for all its calls, in the sandbox's own time (``Sandbox.last_charged``): what
        #: another submission's load delays is not taken from it
        self._budget, self.used = budget, 0.0
        self.calls = 0

    def _remaining(self) -> float:
        left = self._timeout
        if self._budget is not None:
            left = self._budget - self.used
        if self._deadline is not None:
            left = min(left, self._deadline - time.monotonic())
        if left <= 0:
            raise Failure("the test's time limit was used up before all calls were made")
        return left

    def call(self, name: str, *args, **kwargs):
        """Call ``name(*args, **kwargs)``; raise :class:`CallFailed` if it does not return."""
        key = None
        if self._cache is not None:
            key = json.dumps([name, encode(list(args)), encode(kwargs)], sort_keys=True)
        # one lock around the look-up and the call: two submissions asking for the same value at
        # once (the workers of a batch) have it computed once, the second reading the cache
        with self._lock:
            if key is not None and key in self._cache:
                return _copy(self._cache[key])
            self.calls += 1
            timeout = self._remaining()
            try:
                value = self._sandbox.call(name, args, kwargs, timeout=timeout)
            except SandboxFailure as exc:
                text = fmt_call(name, args, kwargs)
                if self._role == "reference":
                    raise ReferenceFailure(f"the reference solution failed on {text}: {exc}") from None
                raise CallFailed(text, exc) from None
            finally:
                self.used += getattr(self._sandbox, "last_charged", 0.0)
            if key is not None:
                self._cache[key] = _copy(value)
        return value

    def raises(self, exception: str, name: str, *args, **kwargs) -> dict:
        """Check that ``name(*args)`` raises ``exception`` (by class name, or a subclass name listed)."""
        text = fmt_call(name, args, kwargs)
        try:
            value = self.call(name, *args, **kwargs)
        except CallFailed as exc:
            if isinstance(exc.cause, StudentError):
                got = exc.cause.error.get("type")
                if got == exception:
                    return exc.cause.error
                raise Failure(f"{text}: expected {exception} to be raised, but it raised "
                              f"{got}: {exc.cause.error.get('message', '')}") from None
            raise
        raise Failure(f"{text}: expected {exception} to be raised, but it returned {fmt(value)}")

    def __getattr__(self, name: str):
        if name.startswith("_"):
            raise AttributeError(name)
        return lambda *args, **kwargs: self.call(name, *args, **kwargs)


def _copy(value):
    if isinstance(value, np.ndarray):
        return value.copy()
    if isinstance(value, tuple):
        return tuple(_copy(v) for v in value)
    if isinstance(value, list):
        return [_copy(v) for v in value]
    if isinstance(value, dict):
        return {k: _copy(v) for k, v in value.items()}
    return value


# -- checks ------------------------------------------------------------------------
def as_array(got, call: str, shape: tuple | None = None) -> np.ndarray:
    """``got`` as a float array of ``shape``, or a :class:`Failure` saying what came back."""
    try:
        arr = np.asarray(got, dtype=float)
    except (TypeError, ValueError):
        raise Failure(f"{call}: expected numbers{_shape_text(shape)}, got {fmt(got)}") from None
    if shape is not None and arr.shape != tuple(shape):
        raise Failure(f"{call}: expected shape {tuple(shape)}, got shape {arr.shape}: {fmt(arr)}")
    return arr


def _shape_text(shape) -> str:
    return f" of shape {tuple(shape)}" if shape is not None else ""


def expect_close(got, want, call: str, rtol: float = 1e-6, atol: float = 1e-9) -> np.ndarray:
    """Check ``|got - want| <= atol + rtol*|want|`` element-wise (and same shape)."""
    want = np.asarray(want, dtype=float)
    arr = as_array(got, call, want.shape)
    if not np.all(np.isfinite(arr) | ~np.isfinite(want)):
        raise Failure(f"{call}: expected {fmt(want)}, got non-finite values {fmt(arr)}")
    bad = ~np.isclose(arr, want, rtol=rtol, atol=atol, equal_nan=True)
    if np.any(bad):
        diff = np.where(bad, np.abs(arr - want), 0.0)
        where = np.unravel_index(int(np.nanargmax(diff)), diff.shape) if diff.ndim else ()
        at = f" at index {tuple(int(i) for i in where)}" if where else ""
        raise Failure(f"{call}: expected {fmt(want)}, got {fmt(arr)} (largest difference "
                      f"{float(np.max(diff)):.3g}{at}; tolerance {atol:g} + {rtol:g}*|expected|)")
    return arr


def expect_close_up_to_sign(got, want, call: str, atol: float = 1e-7) -> np.ndarray:
    """For unit quaternions: ``got`` equals ``want`` or ``-want`` (both are the same rotation)."""
    want = np.asarray(want, dtype=float)
    arr = as_array(got, call, want.shape)
    if np.allclose(arr, want, atol=atol) or np.allclose(arr, -want, atol=atol):
        return arr
    raise Failure(f"{call}: expected {fmt(want)} (or its negative, the same rotation), got {fmt(arr)}")


def expect(condition: bool, message: str) -> None:
    """Fail with ``message`` unless ``condition`` holds."""
    if not condition:
        raise Failure(message)


def finite_difference(f, x: np.ndarray, h: float = 1e-6) -> np.ndarray:
    """Central-difference Jacobian ``J[:, i] = (f(x + h e_i) - f(x - h e_i)) / 2h``."""
    x = np.asarray(x, dtype=float)
    columns = []
    for i in range(x.size):
        step = np.zeros_like(x)
        step[i] = h
        columns.append((np.asarray(f(x + step), float) - np.asarray(f(x - step), float)) / (2 * h))
    return np.stack(columns, axis=-1)
