"""Self-checks that teach: hints name the likely mistake, never the value, until it is revealed."""
import importlib
import re
import sys
from pathlib import Path

import numpy as np
import pytest

from umirobot_edu.course import launcher
from umirobot_edu.course.selfcheck import GENERIC_HINT, Checker, Exercise, Mistake, withhold_numbers

ROOT = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(ROOT / "lectures"))
lecture_checks = importlib.import_module("lecture_checks")

CASES = [(module, ex) for module in lecture_checks.CATALOGUES for ex in module.EXERCISES]
MISTAKES = [(module, ex, m) for module, ex in CASES for m in ex.mistakes]


def case_id(case):
    return "-".join(part.id if isinstance(part, Exercise) else part.name for part in case[1:])


def inputs_for(module, ex):
    # a reference's inputs default to the notebook's values, or the catalogue lists them
    return dict(getattr(module, "EXAMPLE_INPUTS", {}).get(ex.id, {}))


def numbers_in(text):
    """Every number a reader sees in ``text`` (not the digits of names such as q4)."""
    return [float(s) for s in re.findall(r"(?<![A-Za-z_\d.])[-+]?(?:\d+\.?\d*|\.\d+)(?:[eE][-+]?\d+)?", text)]


def gives_away(text, reference):
    """Numbers in ``text`` within 1 % of an entry of ``reference`` (sign ignored; 0 and 1 of arrays excepted)."""
    ref = np.abs(np.asarray(reference, dtype=float).ravel())
    if ref.size > 1:
        ref = ref[(ref > 1e-9) & (np.abs(ref - 1) > 1e-9)]
    return [x for x in numbers_in(text) if any(abs(abs(x) - r) <= 1e-2 * r + 1e-12 for r in ref)]


def wrong_message(checker, ex_id, answer, **inputs):
    with pytest.raises(AssertionError) as info:
        checker.check(ex_id, answer, **inputs)
    return str(info.value)


# -- the mechanism, on a small exercise --------------------------------------------
HALF = Exercise(
    id="99.1", title="quaternion of 60 degrees about z",
    reference=lambda angle_deg=60.0: [np.cos(np.radians(angle_deg) / 2), 0, 0, np.sin(np.radians(angle_deg) / 2)],
    mistakes=(
        Mistake("forgot the half angle", lambda ref, angle_deg=60.0: [np.cos(np.radians(angle_deg)), 0, 0,
                                                                       np.sin(np.radians(angle_deg))],
                "Use half the angle: cos(theta/2), sin(theta/2) n."),
        Mistake("degrees for radians", lambda ref, angle_deg=60.0: [np.cos(angle_deg / 2), 0, 0, np.sin(angle_deg / 2)],
                "The angle went in as degrees; numpy's cos and sin take radians."),
        Mistake("leaks", lambda ref, **_: [0, 0, 0, 1], "a hint that leaks 0.866 and 0.5"),
    ),
    up_to_sign=True,
)


def test_not_attempted_runs_and_returns_false(capsys):
    checker = Checker([HALF])
    assert checker.check("99.1", None) is False
    assert checker.check("99.1", ...) is False
    out = capsys.readouterr().out
    assert "not attempted yet" in out and "0.866" not in out


def test_correct_answers_within_a_relative_tolerance_and_up_to_sign(capsys):
    checker = Checker([HALF])
    assert checker.check("99.1", [0.866, 0, 0, 0.5])             # a hand answer to three digits
    assert checker.check("99.1", [-0.86603, 0, 0, -0.5])         # the same rotation
    assert "[x] quaternion of 60 degrees about z: correct" in capsys.readouterr().out
    with pytest.raises(AssertionError):
        checker.check("99.1", [0.86, 0, 0, 0.5])                 # 0.7 % off is not a rounding


def test_each_mistake_gets_its_hint_and_anything_else_the_general_one():
    checker = Checker([HALF])
    assert "half the angle" in wrong_message(checker, "99.1", [0.5, 0, 0, 0.866])
    assert "radians" in wrong_message(checker, "99.1", [np.cos(30), 0, 0, np.sin(30)])
    checker = Checker([HALF])
    assert GENERIC_HINT in wrong_message(checker, "99.1", [0.1, 0.2, 0.3, 0.4])


def test_numbers_close_to_the_reference_are_withheld_from_hints():
    checker = Checker([HALF])
    message = wrong_message(checker, "99.1", [0, 0, 0, 1])
    assert "leaks" in message and "0.866" not in message and "0.5" not in message
    assert gives_away(message, HALF.reference()) == []
    assert withhold_numbers("q4 is 3.14, not 3", np.pi) == "q4 is \u2026, not 3"
    assert withhold_numbers("every entry is -1, 0 or 1", np.eye(3)) == "every entry is -1, 0 or 1"


def test_the_value_only_after_three_wrong_tries_or_on_request():
    checker = Checker([HALF])
    for _ in range(2):
        message = wrong_message(checker, "99.1", [0.1, 0.2, 0.3, 0.4])
        assert "expected value" not in message and "0.866" not in message
    assert "expected value is [0.866025, 0, 0, 0.5]" in wrong_message(checker, "99.1", [0.1, 0.2, 0.3, 0.4])
    fresh = Checker([HALF])
    assert "0.866025" in wrong_message(fresh, "99.1", [0.1, 0.2, 0.3, 0.4], reveal=True)


def test_wrong_shape_says_the_expected_shape_only():
    checker = Checker([HALF])
    message = wrong_message(checker, "99.1", [1.0, 0, 0])
    assert "shape (4,)" in message and "0.866" not in message
    assert "NaN" in wrong_message(checker, "99.1", [np.nan, 0, 0, 1])
    assert "expected numbers" in wrong_message(checker, "99.1", "a string")


def test_inputs_reach_the_reference_and_bad_inputs_or_ids_are_named():
    checker = Checker([HALF])
    assert checker.check("99.1", [np.cos(np.pi / 4), 0, 0, np.sin(np.pi / 4)], angle_deg=90)
    with pytest.raises(TypeError, match=r"takes the inputs \(angle_deg\); got \(angle\)"):
        checker.check("99.1", None, angle=90)
    with pytest.raises(ValueError, match="no exercise '99.7'; expected one of 99.1"):
        checker.check("99.7", None)
    with pytest.raises(ValueError, match="defined twice"):
        Checker([HALF, HALF])
    with pytest.raises(ValueError, match="'NN.k'"):
        Exercise(id="1", title="x", reference=lambda: 0)


# -- every catalogue ----------------------------------------------------------------
def test_catalogues_are_found_and_every_id_belongs_to_its_lecture():
    assert {m.__name__.rsplit("_", 1)[1] for m in lecture_checks.CATALOGUES} >= {"02", "04", "06", "10"}
    for module, ex in CASES:
        assert ex.id[:2] == module.__name__.rsplit("_", 1)[1], f"{ex.id} is in {module.__name__}"
        assert ex.rtol <= 1e-2 and ex.title


@pytest.mark.parametrize("case", CASES, ids=case_id)
def test_the_reference_passes(case, capsys):
    module, ex = case
    checker = Checker([ex])
    reference = ex.expected(**inputs_for(module, ex))
    assert np.all(np.isfinite(reference))
    assert checker.check(ex.id, reference, **inputs_for(module, ex)) is True
    assert checker.check(ex.id, None, **inputs_for(module, ex)) is False
    assert gives_away(capsys.readouterr().out, reference) == []


@pytest.mark.parametrize("case", MISTAKES, ids=case_id)
def test_each_mistake_gets_exactly_its_hint_without_the_value(case):
    module, ex, mistake = case
    inputs = inputs_for(module, ex)
    reference = ex.expected(**inputs)
    value = np.asarray(mistake.value(reference, **inputs), dtype=float)
    assert not ex.matches(value, reference), f"mistake {mistake.name!r} gives the right answer"
    message = wrong_message(Checker([ex]), ex.id, value, **inputs)
    # the first matching mistake wins: each mistake's value must not match an earlier one's
    first = next(m for m in ex.mistakes if ex.matches(value, np.asarray(m.value(reference, **inputs), dtype=float)))
    assert first is mistake, f"{mistake.name!r} is shadowed by {first.name!r}"
    assert mistake.hint in message
    assert message.startswith(f"{ex.title}: ") and "expected value" not in message
    assert gives_away(message, reference) == [], f"the hint of {mistake.name!r} gives the value away"
    assert gives_away(mistake.hint, reference) == [], f"write the hint of {mistake.name!r} without the value"


@pytest.mark.parametrize("case", CASES, ids=case_id)
def test_a_random_wrong_answer_gets_the_general_hint_then_the_value(case):
    module, ex = case
    inputs = inputs_for(module, ex)
    reference = ex.expected(**inputs)
    rng = np.random.default_rng(sum(map(ord, ex.id)))
    wrong = reference * rng.uniform(1.3, 1.7, reference.shape) + rng.uniform(0.31, 0.47, reference.shape)
    checker = Checker([ex])
    first = wrong_message(checker, ex.id, wrong, **inputs)
    assert withhold_numbers(ex.hint or GENERIC_HINT, reference, ex.rtol) in first
    assert gives_away(first, reference) == []
    wrong_message(checker, ex.id, wrong, **inputs)
    assert "expected value" in wrong_message(checker, ex.id, wrong, **inputs)


def test_the_workspace_receives_the_catalogues(tmp_path):
    launcher.sync_workspace(tmp_path / "ws")
    copied = {p.name for p in (tmp_path / "ws" / "lectures" / "lecture_checks").glob("*.py")}
    assert {"__init__.py", "lecture_02.py", "lecture_10.py"} <= copied
