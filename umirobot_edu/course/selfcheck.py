"""Self-checks that teach: the exercises of the lectures, checked by id.

A lecture's exercise cell holds only ``answer = None`` lines and a call such as
``check("07.1", answer)``; the reference and the likely mistakes live in a
catalogue (``lectures/lecture_checks/lecture_07.py``), so the expected value is
not in plain sight.

- ``answer is None`` (or ``...``): "not attempted yet", returns ``False``, so
  every lecture runs top to bottom as shipped.
- A correct answer (relative tolerance 1e-3 by default, shapes must match,
  optionally up to sign): "correct", returns ``True``.
- An exercise worked by hand (``by_hand=True``; its text says "by hand: 2
  significant figures are enough") also accepts the exact value rounded to the
  significant figures the student gave, when that is at least two: 0.165 for
  0.16519, 50 for 49.7. The digits are read from what the student typed: an
  ``int`` as written (``50``: two figures, its trailing zero counts), a ``float``
  by its ``repr``, the shortest text that gives the float back (``0.165`` -> '0.165',
  three figures; ``0.360`` reprs as '0.36', two), a string such as ``"0.360"``
  exactly as written (three figures). A computed float has all its digits, so
  only the relative tolerance applies to it.
- A wrong answer raises ``AssertionError`` with the hint of the first likely
  mistake whose value matches the answer; else, when the exercise declares its
  kind of quantity (``quantity="length_m"``, see `QUANTITIES`) and the answer is
  the reference in another unit of that kind (times 10, 100 or 1000 for lengths
  and speeds, 180/pi for angles), a hint naming the unit; else the exercise's
  general hint.
  Before the value is revealed no number in the hint is close to the
  reference: such numbers are withheld. The value is shown after three wrong
  tries of that exercise (in this kernel) or with ``reveal=True``.

Exercises that depend on notebook variables receive them as keyword inputs,
``check("12.2", u_max, q=q_ex, t_d=t_d)``; the catalogue computes the reference
from them. Give those inputs defaults (the notebook's values) or list them in
the catalogue's ``EXAMPLE_INPUTS = {"12.2": {...}}`` so the tests can call the
reference without the notebook.

This module is in the course layer: numpy only, no robot package.
"""
from __future__ import annotations

import inspect
import math
import re
from dataclasses import dataclass
from decimal import Decimal, InvalidOperation
from typing import Callable, Iterable

import numpy as np

__all__ = ["Mistake", "Exercise", "Checker", "GENERIC_HINT", "TRIES_BEFORE_REVEAL", "MIN_SIGNIFICANT_FIGURES",
           "QUANTITIES", "withhold_numbers", "rounding_allowance"]

GENERIC_HINT = "not yet: check units, signs and the order of products."
TRIES_BEFORE_REVEAL = 3
_WORDS = {1: "one", 2: "two", 3: "three", 4: "four", 5: "five"}
#: a hand answer is accepted as a rounding of the exact value from this many significant figures on
MIN_SIGNIFICANT_FIGURES = 2

#: kinds of quantity: the unit the answer is asked in, and other units of that kind with the factor
#: that turns the answer in the asked unit into the answer in that unit (metres -> millimetres: 1000)
QUANTITIES: dict[str, tuple[str, dict[str, float]]] = {
    "length_m": ("metres", {"decimetres": 10.0, "centimetres": 100.0, "millimetres": 1000.0}),
    "length_mm": ("millimetres", {"centimetres": 0.1, "metres": 1e-3}),
    "speed_m_s": ("m/s", {"dm/s": 10.0, "cm/s": 100.0, "mm/s": 1000.0}),
    "angle_rad": ("radians", {"degrees": 180.0 / math.pi}),
    "angle_deg": ("degrees", {"radians": math.pi / 180.0}),
    "angular_speed_rad_s": ("rad/s", {"deg/s": 180.0 / math.pi}),
    "time_s": ("seconds", {"tenths of a second": 10.0, "hundredths of a second": 100.0, "milliseconds": 1000.0}),
    "time_ms": ("milliseconds", {"seconds": 1e-3, "microseconds": 1000.0}),
}

# A number as a reader sees one: not the digits of a name such as q4 or y_3.
_NUMBER = re.compile(r"(?<![A-Za-z_\d.])[-+]?(?:\d+\.?\d*|\.\d+)(?:[eE][-+]?\d+)?")
_WITHHELD = "\u2026"   # what replaces a number that would give the answer away


@dataclass(frozen=True)
class Mistake:
    """A likely mistake, recognised by the value it produces.

    Parameters
    ----------
    name : str
        Short name, e.g. ``"negated"``, ``"degrees for radians"``.
    value : callable
        ``value(reference, **inputs)``: what a student making this mistake answers.
    hint : str
        Names the mistake; never the reference value (numbers close to it are withheld).
    """

    name: str
    value: Callable[..., object]
    hint: str


@dataclass(frozen=True)
class Exercise:
    """One exercise of a lecture: its reference, likely mistakes and tolerances.

    Parameters
    ----------
    id : str
        ``"NN.k"``: the lecture's number and the exercise's (``"**Exercise k**"``);
        a letter may follow for a part (``"04.2b"``). An on-demand lecture has a
        capital letter for its number (``"A.1"``, lecture ``on_demand/A_...``).
    title : str
        What it computes, used in every message.
    reference : callable
        ``reference(**inputs)`` -> the expected value.
    mistakes : tuple of Mistake
        Tried in order; the first whose value matches a wrong answer gives the hint.
    rtol, atol : float
        ``np.allclose`` tolerances: relative (fits hand answers) plus an absolute floor.
    up_to_sign : bool
        Accept the negative too (a quaternion and its negative are one rotation).
    hint : str
        The general hint when no mistake matches (else `GENERIC_HINT`).
    by_hand : bool
        The lecture asks for the answer by hand (and says "by hand: 2 significant figures are
        enough"): the exact value rounded to the significant figures the student gave (at least
        `MIN_SIGNIFICANT_FIGURES`) is accepted too; see `rounding_allowance`.
    quantity : str or None
        The kind of quantity, a key of `QUANTITIES` (``"length_m"``, ``"speed_m_s"``,
        ``"angle_deg"``, ...): an answer that is the reference in another unit of that kind gets
        a hint naming the unit, so no catalogue has to list "millimetres" as a mistake.
    """

    id: str
    title: str
    reference: Callable[..., object]
    mistakes: tuple[Mistake, ...] = ()
    rtol: float = 1e-3
    atol: float = 1e-9
    up_to_sign: bool = False
    hint: str = ""
    by_hand: bool = False
    quantity: str | None = None

    def __post_init__(self) -> None:
        if not re.fullmatch(r"(\d{2}|[A-Z])\.\d+[a-z]?", self.id):
            raise ValueError(f"exercise id {self.id!r}: expected 'NN.k' (lecture . exercise), e.g. '07.1' or '04.2b', "
                             "or 'L.k' for an on-demand lecture, e.g. 'A.1'")
        if self.rtol < 0 or self.atol < 0:
            raise ValueError(f"exercise {self.id}: tolerances must be >= 0, got rtol={self.rtol}, atol={self.atol}")
        if not callable(self.reference):
            raise TypeError(f"exercise {self.id}: reference must be callable, got {type(self.reference).__name__}")
        for m in self.mistakes:
            if not isinstance(m, Mistake):
                raise TypeError(f"exercise {self.id}: mistakes must be Mistake objects, got {type(m).__name__}")
        if self.quantity is not None and self.quantity not in QUANTITIES:
            raise ValueError(f"exercise {self.id}: unknown quantity {self.quantity!r}; expected one of "
                             f"{', '.join(QUANTITIES)}")

    def expected(self, **inputs) -> np.ndarray:
        """The reference value for these inputs, as a float array."""
        try:
            inspect.signature(self.reference).bind(**inputs)
        except TypeError as err:
            wanted = ", ".join(inspect.signature(self.reference).parameters) or "none"
            given = ", ".join(inputs) or "none"
            raise TypeError(f"check({self.id!r}): this exercise takes the inputs ({wanted}); got ({given}): {err}") from None
        return np.asarray(self.reference(**inputs), dtype=float)

    def matches(self, answer: np.ndarray, value: np.ndarray, allowance: np.ndarray | float = 0.0) -> bool:
        """Whether ``answer`` equals ``value`` within the tolerances (and up to sign if allowed).

        ``allowance`` (per entry, see `rounding_allowance`) also accepts an entry that is ``value``'s
        entry rounded to the student's last digit; it is used only for a ``by_hand`` exercise.
        """
        if answer.shape != value.shape or not np.all(np.isfinite(value)):
            return False
        allowance = np.asarray(allowance, dtype=float) if self.by_hand else 0.0

        def close(target: np.ndarray) -> bool:
            near = np.isclose(answer, target, rtol=self.rtol, atol=self.atol)
            # (1 + 1e-9): an exact tie, 0.125 typed as 0.13, is a rounding whatever the float error
            rounded = np.abs(answer - target) <= allowance * (1 + 1e-9)
            return bool(np.all(near | rounded))

        return close(value) or (self.up_to_sign and close(-value))

    def unit_slip(self, answer: np.ndarray, expected: np.ndarray, allowance: np.ndarray | float = 0.0) -> str | None:
        """The unit ``answer`` looks given in (``"millimetres"``), if it is ``expected`` in another unit of its kind."""
        if self.quantity is None or not np.any(np.abs(expected) > self.atol):
            return None
        for unit, factor in QUANTITIES[self.quantity][1].items():
            if self.matches(answer, expected * factor, allowance):
                return unit
        return None


def _typed_text(entry: object) -> str | None:
    """The digits a student typed for one entry: an int as written, a float's repr, a string as is."""
    if isinstance(entry, (bool, np.bool_)):
        return None
    if isinstance(entry, (int, np.integer)):
        return str(int(entry))
    if isinstance(entry, (float, np.floating)):
        return repr(float(entry))
    if isinstance(entry, str):
        return entry.strip()
    return None


def rounding_allowance(answer) -> np.ndarray:
    """Per entry of ``answer``, half a unit in the last significant digit the student typed.

    An entry with fewer than `MIN_SIGNIFICANT_FIGURES` significant figures (or none, a zero)
    gets 0: no allowance. Digits are read from an ``int`` as written (trailing zeros count:
    ``50`` has two figures), a ``float``'s ``repr`` (``0.165`` -> '0.165', three figures) or a
    string as written (``"0.360"``, three figures).

    Examples
    --------
    >>> rounding_allowance(0.165).item(), rounding_allowance(50).item(), rounding_allowance(0.5).item()
    (0.0005, 0.5, 0.0)
    """
    entries = np.asarray(answer, dtype=object)
    out = np.zeros(entries.shape)
    for index, entry in np.ndenumerate(entries):
        text = _typed_text(entry)
        try:
            number = Decimal(text) if text else None
        except InvalidOperation:
            continue
        if number is None or not number.is_finite():
            continue
        digits, exponent = number.as_tuple().digits, int(number.as_tuple().exponent)
        figures = len(digits) - next((i for i, d in enumerate(digits) if d != 0), len(digits))
        if figures >= MIN_SIGNIFICANT_FIGURES:
            out[index] = 0.5 * 10.0 ** exponent
    return out


def _revealing(x: float, reference: np.ndarray, rtol: float) -> bool:
    """Whether the number ``x`` would give away an entry of ``reference`` (sign ignored)."""
    entries = np.abs(reference.ravel())
    if entries.size > 1:
        # a hint saying "every entry is 0 or 1" gives nothing of a rotation matrix away
        entries = entries[(np.abs(entries) > 1e-9) & (np.abs(entries - 1) > 1e-9)]
    return bool(np.any(np.isclose(abs(x), entries, rtol=max(10 * rtol, 1e-2), atol=1e-12)))


def withhold_numbers(text: str, reference, rtol: float = 1e-3) -> str:
    """``text`` with every number close to an entry of ``reference`` replaced by an ellipsis.

    Close means within ten times ``rtol`` (at least 1 %) in magnitude, sign ignored;
    zeros and ones of an array reference are not withheld.
    """
    ref = np.asarray(reference, dtype=float)

    def replace(m: re.Match) -> str:
        return _WITHHELD if _revealing(float(m.group()), ref, rtol) else m.group()

    return _NUMBER.sub(replace, text)


def _format(value: np.ndarray) -> str:
    value = np.where(np.abs(value) < 1e-12, 0.0, value)   # no "-0" or "1e-17" for a zero
    if value.ndim == 0:
        return f"{float(value):.6g}"
    return np.array2string(value, separator=", ", formatter={"float_kind": lambda x: f"{x:.6g}"})


class Checker:
    """Checks answers against a set of exercises, counting wrong tries per exercise.

    Parameters
    ----------
    exercises : iterable of Exercise
        Their ids must be unique.
    """

    def __init__(self, exercises: Iterable[Exercise]) -> None:
        self.exercises: dict[str, Exercise] = {}
        for ex in exercises:
            if not isinstance(ex, Exercise):
                raise TypeError(f"expected Exercise objects, got {type(ex).__name__}")
            if ex.id in self.exercises:
                raise ValueError(f"exercise id {ex.id!r} is defined twice")
            self.exercises[ex.id] = ex
        self.wrong_tries: dict[str, int] = {}

    def exercise(self, exercise_id: str) -> Exercise:
        """The exercise with this id; a clear error naming the known ids otherwise."""
        try:
            return self.exercises[exercise_id]
        except KeyError:
            lecture = str(exercise_id)[:2]
            known = sorted(i for i in self.exercises if i.startswith(lecture)) or sorted(self.exercises)
            raise ValueError(f"no exercise {exercise_id!r}; expected one of {', '.join(known)}") from None

    def hint(self, exercise_id: str, answer, **inputs) -> str:
        """The hint for a wrong ``answer``: the first matching mistake's, else the general one.

        Numbers close to the reference are withheld.
        """
        ex = self.exercise(exercise_id)
        return self._hint(ex, ex.expected(**inputs), np.asarray(answer, dtype=float), inputs,
                          rounding_allowance(answer))

    @staticmethod
    def _hint(ex: Exercise, expected: np.ndarray, answer: np.ndarray, inputs: dict,
              allowance: np.ndarray | float = 0.0) -> str:
        text = None
        for mistake in ex.mistakes:
            try:
                value = np.asarray(mistake.value(expected, **inputs), dtype=float)
            except Exception:  # a catalogue bug must not hide the student's own result
                continue
            if ex.matches(answer, value, allowance) and not ex.matches(value, expected):
                text = mistake.hint
                break
        if text is None:
            unit = ex.unit_slip(answer, expected, allowance)
            if unit is not None:
                asked = QUANTITIES[ex.quantity][0]
                text = f"That looks like the value in {unit}: the answer is asked in {asked}."
        return withhold_numbers(text or ex.hint or GENERIC_HINT, expected, ex.rtol)

    def check(self, exercise_id: str, answer, *, reveal: bool = False, **inputs) -> bool:
        """Check a student's ``answer`` to the exercise ``exercise_id``.

        Parameters
        ----------
        exercise_id : str
            ``"NN.k"``, as in the lecture's "**Exercise k**".
        answer : array_like or None
            The student's value; ``None`` (or ``...``) means not attempted yet. For a ``by_hand``
            exercise the significant figures are read from it (see `rounding_allowance`), so
            numbers may also be given as strings, ``"0.360"``, to keep a trailing zero.
        reveal : bool
            Show the expected value now (it is shown anyway after three wrong tries).
        **inputs
            Notebook variables the reference is computed from.

        Returns
        -------
        bool
            True when correct, False when not attempted.

        Raises
        ------
        AssertionError
            When the answer is wrong; the message names the likely mistake.
        """
        ex = self.exercise(exercise_id)
        expected = ex.expected(**inputs)
        shown = f" The expected value is {_format(expected)}."
        if answer is None or answer is Ellipsis:
            print(f"[ ] {ex.title}: not attempted yet (replace the None with your answer)" + (shown if reveal else ""))
            return False
        try:
            a = np.asarray(answer, dtype=float)
        except (TypeError, ValueError):
            raise AssertionError(f"{ex.title}: expected numbers, got {type(answer).__name__} {answer!r}") from None
        if a.shape != expected.shape:
            what = "a single number" if expected.ndim == 0 else f"an array of shape {expected.shape}"
            raise AssertionError(f"{ex.title}: expected {what}, got shape {a.shape}")
        if not np.all(np.isfinite(a)):
            raise AssertionError(f"{ex.title}: your answer contains NaN or inf")
        allowance = rounding_allowance(answer) if ex.by_hand else np.zeros(a.shape)
        if ex.matches(a, expected):
            print(f"[x] {ex.title}: correct")
            return True
        if ex.matches(a, expected, allowance):
            print(f"[x] {ex.title}: correct, to the significant figures you gave")
            return True
        tries = self.wrong_tries.get(ex.id, 0) + 1
        self.wrong_tries[ex.id] = tries
        message = f"{ex.title}: {self._hint(ex, expected, a, inputs, allowance)}"
        if reveal or tries >= TRIES_BEFORE_REVEAL:
            message += shown
        else:
            left = TRIES_BEFORE_REVEAL - tries
            message += (f" (wrong tries: {_WORDS.get(tries, str(tries))}; the value is shown after "
                        f"{_WORDS.get(left, str(left))} more, or with reveal=True)")
        raise AssertionError(message)

