"""Hidden tests of assignment 01 (run by the grader, never shipped to students).

Each test gets ``student`` and ``ref`` (the instructor solution), both running
in their own processes, and a seeded ``rng``; see umirobot_edu.instructor.grading.checks.
"""
import numpy as np

from umirobot_edu.instructor.grading.checks import Failure, as_array, expect, expect_close, fmt

P_MIN, P_MAX = 544.0, 2400.0


def test_pulse_endpoints(student, ref, rng):
    for deg, want in [(-90.0, P_MIN), (0.0, (P_MIN + P_MAX) / 2), (90.0, P_MAX)]:
        expect_close(student.degrees_to_pulse_us(deg), want, call=f"degrees_to_pulse_us({deg:g})")
    for pulse, want in [(P_MIN, -90.0), (P_MAX, 90.0), (1472.0, 0.0)]:
        expect_close(student.pulse_us_to_degrees(pulse), want, call=f"pulse_us_to_degrees({pulse:g})")


def test_pulse_matches_reference(student, ref, rng):
    degrees = rng.uniform(-90, 90, size=25)
    for deg in degrees[:10]:
        expect_close(student.degrees_to_pulse_us(float(deg)), ref.degrees_to_pulse_us(float(deg)),
                     call=f"degrees_to_pulse_us({deg:.6g})")
    grid = degrees.reshape(5, 5)
    expect_close(student.degrees_to_pulse_us(grid), ref.degrees_to_pulse_us(grid),
                 call=f"degrees_to_pulse_us(<array of shape {grid.shape}>)")


def test_pulse_round_trips(student, ref, rng):
    degrees = rng.uniform(-90, 90, size=30)
    _first_a_value(student, ref, "degrees_to_pulse_us", float(degrees[0]))  # the identity round-trips too
    pulses = as_array(student.degrees_to_pulse_us(degrees), "degrees_to_pulse_us(<30 angles>)", (30,))
    back = student.pulse_us_to_degrees(pulses)
    expect_close(back, degrees, call="pulse_us_to_degrees(degrees_to_pulse_us(d)) for 30 random d",
                 rtol=0, atol=1e-9)
    widths = rng.uniform(P_MIN, P_MAX, size=30)
    again = student.degrees_to_pulse_us(as_array(student.pulse_us_to_degrees(widths),
                                                 "pulse_us_to_degrees(<30 widths>)", (30,)))
    expect_close(again, widths, call="degrees_to_pulse_us(pulse_us_to_degrees(p)) for 30 random p",
                 rtol=0, atol=1e-7)


def _first_a_value(student, ref, name, *args):
    """A rejection test first asks for the right answer to a valid input: raising (or returning
    nothing useful) everywhere must not earn the marks of "rejects bad input" or of a property."""
    call = f"{name}({', '.join(fmt(a) for a in args)}) (a valid input)"
    return expect_close(getattr(student, name)(*args), getattr(ref, name)(*args), call=call)


def test_pulse_rejects_out_of_range(student, ref, rng):
    _first_a_value(student, ref, "degrees_to_pulse_us", float(rng.uniform(-90, 90)))
    _first_a_value(student, ref, "pulse_us_to_degrees", float(rng.uniform(P_MIN, P_MAX)))
    for bad in (90.5, -91.0, float("nan"), [0.0, 120.0]):
        student.raises("ValueError", "degrees_to_pulse_us", bad)
    for bad in (500.0, 2400.5, [1000.0, 3000.0]):
        student.raises("ValueError", "pulse_us_to_degrees", bad)


def test_counts_to_volts(student, ref, rng):
    expect_close(student.counts_to_volts(0), 0.0, call="counts_to_volts(0)")
    expect_close(student.counts_to_volts(1023), 5.0, call="counts_to_volts(1023)")
    counts = rng.integers(0, 1024, size=(4, 6))
    expect_close(student.counts_to_volts(counts), 5.0 * counts / 1023.0,
                 call=f"counts_to_volts({fmt(counts)})")
    for n in counts.ravel()[:5]:
        expect_close(student.counts_to_volts(int(n)), ref.counts_to_volts(int(n)), call=f"counts_to_volts({n})")


def test_counts_rejects_out_of_range(student, ref, rng):
    _first_a_value(student, ref, "counts_to_volts", int(rng.integers(1, 1023)))
    for bad in (-1, 1024, [0, 2000]):
        student.raises("ValueError", "counts_to_volts", bad)


def test_calibration_from_samples(student, ref, rng):
    for trial in range(3):
        n = int(rng.integers(3, 40))
        lo = rng.uniform(0.0, 2.0, size=6)
        samples = lo + rng.uniform(0.0, 3.0, size=(n, 6))
        call = f"calibration_from_samples(<{n}x6 samples, trial {trial}>)"
        got = student.calibration_from_samples(samples)
        expect(isinstance(got, (tuple, list)) and len(got) == 2,
               f"{call}: expected a pair (v_min, v_max), got {fmt(got)}")
        expect_close(got[0], samples.min(axis=0), call=call + "[0] (v_min)")
        expect_close(got[1], samples.max(axis=0), call=call + "[1] (v_max)")


def test_calibration_rejects_unmoved(student, ref, rng):
    samples = rng.uniform(0.5, 4.5, size=(10, 3))
    got = student.calibration_from_samples(samples)  # first a value: every potentiometer moved
    call = "calibration_from_samples(<10x3 samples, all moved>)"
    expect(isinstance(got, (tuple, list)) and len(got) == 2, f"{call}: expected a pair (v_min, v_max), got {fmt(got)}")
    expect_close(got[0], samples.min(axis=0), call=call + "[0] (v_min)")
    expect_close(got[1], samples.max(axis=0), call=call + "[1] (v_max)")
    samples[:, 1] = 2.0  # potentiometer 1 never moved
    student.raises("ValueError", "calibration_from_samples", samples)


def test_pot_target_endpoints_subtract_min(student, ref, rng):
    for v_min, v_max in [(1.0, 4.0), (0.4, 3.3), (2.0, 2.5)]:
        mid = 0.5 * (v_min + v_max)
        for v, want in [(v_min, -np.pi / 2), (mid, 0.0), (v_max, np.pi / 2)]:
            expect_close(student.pot_to_joint_target(v, v_min, v_max), want, atol=1e-9,
                         call=f"pot_to_joint_target({v:g}, v_min={v_min:g}, v_max={v_max:g})")


def test_pot_target_matches_reference(student, ref, rng):
    v_min = rng.uniform(0.2, 1.5, size=5)
    v_max = v_min + rng.uniform(1.0, 3.0, size=5)
    q_min = -rng.uniform(0.5, np.pi / 2, size=5)
    q_max = rng.uniform(0.5, np.pi / 2, size=5)
    for trial in range(4):
        volts = rng.uniform(v_min, v_max)
        call = f"pot_to_joint_target({fmt(volts)}, v_min={fmt(v_min)}, v_max={fmt(v_max)}, q_min=..., q_max=...)"
        expect_close(student.pot_to_joint_target(volts, v_min, v_max, q_min, q_max),
                     ref.pot_to_joint_target(volts, v_min, v_max, q_min, q_max), call=call)


def test_pot_target_never_crosses_limits(student, ref, rng):
    v_min, v_max = 1.2, 3.7
    q_min, q_max = -1.0, 1.3
    volts = np.concatenate([rng.uniform(-1.0, 6.0, size=40), [0.0, 5.0, v_min - 1e-3, v_max + 1e-3]])
    got = as_array(student.pot_to_joint_target(volts, v_min, v_max, q_min, q_max),
                   "pot_to_joint_target(<44 readings>, 1.2, 3.7, -1.0, 1.3)", volts.shape)
    outside = np.flatnonzero((got < q_min - 1e-12) | (got > q_max + 1e-12))
    if outside.size:
        i = int(outside[0])
        raise Failure(f"pot_to_joint_target({volts[i]:.6g}, v_min={v_min}, v_max={v_max}, q_min={q_min}, "
                      f"q_max={q_max}) = {got[i]:.6g} lies outside [{q_min}, {q_max}]: clamp the target")
    want = np.clip(q_min + (volts - v_min) / (v_max - v_min) * (q_max - q_min), q_min, q_max)
    expect_close(got, want, call="pot_to_joint_target(<44 readings inside and outside the calibration>)")


def test_pot_target_is_monotone(student, ref, rng):
    volts = np.sort(rng.uniform(0.0, 5.0, size=50))
    got = as_array(student.pot_to_joint_target(volts, 0.8, 4.1), "pot_to_joint_target(<50 sorted readings>)",
                   volts.shape)
    # first the values inside the calibration: a constant (or the input itself) is monotone too
    inside = (volts > 0.8) & (volts < 4.1)
    expect_close(got[inside], ref.pot_to_joint_target(volts[inside], 0.8, 4.1),
                 call="pot_to_joint_target(<sorted readings inside 0.8..4.1 V>, v_min=0.8, v_max=4.1)")
    drops = np.flatnonzero(np.diff(got) < -1e-12)
    expect(drops.size == 0, "pot_to_joint_target must not decrease when the voltage increases: "
           + (f"{volts[drops[0]]:.6g} V -> {got[drops[0]]:.6g} rad but {volts[drops[0] + 1]:.6g} V -> "
              f"{got[drops[0] + 1]:.6g} rad" if drops.size else ""))


def test_pot_target_rejects_bad_calibration(student, ref, rng):
    _first_a_value(student, ref, "pot_to_joint_target", float(rng.uniform(1.0, 3.0)), 1.0, 3.0)
    student.raises("ValueError", "pot_to_joint_target", 1.0, 3.0, 3.0)
    student.raises("ValueError", "pot_to_joint_target", 1.0, 3.0, 2.0)
    student.raises("ValueError", "pot_to_joint_target", 1.0, 0.0, 2.0, 1.0, -1.0)
