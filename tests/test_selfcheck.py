"""Self-checks that teach: hints name the likely mistake, never the value, until it is revealed."""
import importlib
import math
import re
import sys
from pathlib import Path

import numpy as np
import pytest

from umirobot_edu.course import launcher, selfcheck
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
        assert ex.id.split(".")[0] == module.__name__.rsplit("_", 1)[1], f"{ex.id} is in {module.__name__}"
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


# -- hand answers, units and the exercises that were too weak (issue 28) -------------------------------
CATALOGUE = {ex.id: ex for ex in lecture_checks.EXERCISES}
MODULES = {ex.id: module for module, ex in CASES}


def catalogue_checker():
    return Checker(lecture_checks.EXERCISES)


@pytest.mark.parametrize("ex_id, answer", [
    ("09.1", [0, 0.165, 0]),          # 0.16519 m/s
    ("13.2", 0.36),                   # 0.357 s
    ("11.1", [0.13, 0, 0, -0.5]),     # 0.134
    ("08.4", 50),                     # 49.7 degrees: the whole number 50 has two figures
    ("11.1", ["0.13", "0", "0", "-0.50"]),   # strings keep what was typed
    ("07.1", [0.5, 0.29, 0.58, 0.58]),
])
def test_a_by_hand_exercise_accepts_the_value_rounded_to_the_figures_typed(ex_id, answer, capsys):
    assert CATALOGUE[ex_id].by_hand
    assert catalogue_checker().check(ex_id, answer) is True
    assert "to the significant figures you gave" in capsys.readouterr().out


@pytest.mark.parametrize("ex_id, answer", [
    ("13.2", 0.4),                    # one figure is a guess, not a rounding
    ("13.2", 0.35),                   # 0.357 rounds to 0.36
    ("13.2", "0.360"),                # three figures typed: 0.357 to three figures is not 0.360
    ("08.4", 50.0),                   # the float 50.0 reprs as '50.0': three figures
    ("09.1", [0, 0.2, 0]),
])
def test_a_by_hand_exercise_refuses_a_wrong_rounding(ex_id, answer):
    wrong_message(catalogue_checker(), ex_id, answer)


def test_rounding_allowance_reads_the_typed_figures():
    rounding_allowance = selfcheck.rounding_allowance
    assert rounding_allowance(0.165).item() == pytest.approx(0.0005)
    assert rounding_allowance(50).item() == pytest.approx(0.5)
    assert rounding_allowance("0.360").item() == pytest.approx(0.0005)
    assert rounding_allowance(1.5e-05).item() == pytest.approx(5e-07)
    assert rounding_allowance([0.5, 0, True]).tolist() == [0.0, 0.0, 0.0]     # one figure, a zero, not a number
    assert rounding_allowance(np.array([[0.25, 1.0]])).shape == (1, 2)


def test_a_computed_answer_keeps_the_relative_tolerance():
    assert not CATALOGUE["09.2"].by_hand and not CATALOGUE["09.3"].by_hand
    reference = CATALOGUE["09.2"].expected()
    wrong_message(catalogue_checker(), "09.2", [float(f"{x:.2g}") for x in reference])
    assert catalogue_checker().check("09.2", reference * (1 + 5e-4))


def test_an_answer_in_another_unit_gets_a_hint_naming_it():
    assert "centimetres" in wrong_message(catalogue_checker(), "08.1", 8.375)
    assert "centimetres" in wrong_message(catalogue_checker(), "08.1", 8.4)        # by hand, two figures
    assert "mm/s" in wrong_message(catalogue_checker(), "09.2", [22.08, 0, -31.74])
    assert "degrees" in wrong_message(catalogue_checker(), "13.4", math.degrees(CATALOGUE["13.4"].expected()))
    with pytest.raises(ValueError, match="unknown quantity 'length_furlong'"):
        Exercise(id="99.2", title="x", reference=lambda: 1.0, quantity="length_furlong")


# every exercise that declares its kind, with each other unit of that kind
UNIT_CASES = [(module, ex, unit, factor) for module, ex in CASES if getattr(ex, "quantity", None)
              for unit, factor in selfcheck.QUANTITIES[ex.quantity][1].items()]


@pytest.mark.parametrize("case", UNIT_CASES, ids=lambda c: f"{c[1].id}-{c[2]}")
def test_every_exercise_of_a_kind_names_the_unit_of_a_unit_slip(case):
    module, ex, unit, factor = case
    inputs = inputs_for(module, ex)
    reference = ex.expected(**inputs)
    message = wrong_message(Checker([ex]), ex.id, reference * factor, **inputs)
    assert unit.lower() in message.lower(), message
    assert gives_away(message, reference) == []


def test_lengths_speeds_and_angles_declare_their_kind():
    kinds = {ex_id: ex.quantity for ex_id, ex in CATALOGUE.items()}
    for ex_id in ("08.1", "08.3", "13.1"):
        assert kinds[ex_id] == "length_m"
    assert kinds["09.1"] == kinds["09.2"] == "speed_m_s"
    assert kinds["08.4"] == kinds["07.2"] == kinds["11.2"] == "angle_deg" and kinds["13.4"] == "angle_rad"
    assert kinds["01.3"] == "angle_deg" and kinds["01.1"] == "angle_rad"
    assert kinds["10.2"] == kinds["12.1"] == "angular_speed_rad_s" and kinds["12.3"] == "speed_m_s"
    assert kinds["03.3"] == "time_ms" and kinds["02.3"] == kinds["13.2"] == "time_s"


def test_13_4_the_smallest_margin_is_to_a_lower_limit():
    module = MODULES["13.4"]
    q = module.EXAMPLE_INPUTS["13.4"]["q"]
    upper_only = float(np.min(math.pi / 2 - q))
    lower_only = float(np.min(q + math.pi / 2))
    assert lower_only < upper_only                       # the data tells the one-sided answer apart
    assert catalogue_checker().check("13.4", lower_only, q=q)
    assert "lower limit" in wrong_message(catalogue_checker(), "13.4", upper_only, q=q)


def test_07_1_tells_w_first_from_w_last():
    reference = CATALOGUE["07.1"].expected()
    w_last = np.roll(reference, -1)
    assert not CATALOGUE["07.1"].matches(w_last, reference)
    assert "[x, y, z, w]" in wrong_message(catalogue_checker(), "07.1", w_last)
    assert "[x, y, z, w]" in wrong_message(catalogue_checker(), "07.1", [0.29, 0.58, 0.58, 0.5])   # by hand too


def test_11_3_explains_the_sign_of_r_d():
    from umirobot_edu.maths import quaternion as Q
    from umirobot_edu.maths.umirobot import UMIRobot

    r_d = Q.from_axis_angle([1, 0, 0], math.pi / 2)
    J_r = UMIRobot().rotation_jacobian(np.array([0.1, 0.2, -0.3, 0.4, 0.5]))
    with_minus_r_d = Q.hamilton_minus(-r_d) @ Q.C4 @ J_r
    message = wrong_message(catalogue_checker(), "11.3", with_minus_r_d)
    assert "-r_d" in message and "same orientation" in message
