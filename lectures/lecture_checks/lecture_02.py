"""Lecture 02 (servo motors): the exercises' references and likely mistakes.

The pulse-width map and the loop rate are the firmware's (docs/robot-facts.md);
the servo model is the lecture's section 4, repeated here so the reference does
not depend on cells a student may have changed.
"""
from __future__ import annotations

import math

import numpy as np

from umirobot_edu.arms.firmware.board import (
    FIRMWARE_RATE_HZ, ORIGINAL_FIRMWARE_RATE_HZ, PULSE_MAX_US, PULSE_MIN_US, pulse_width_us,
)
from umirobot_edu.course.selfcheck import Exercise, Mistake

__all__ = ["EXERCISES", "EXAMPLE_INPUTS", "mg996r_model", "peak_current_a"]

PERIOD_S = 0.020             # one servo pulse every 20 ms
SPAN_US = PULSE_MAX_US - PULSE_MIN_US


# -- exercise 1: the pulse width of 45 degrees ---------------------------------------------
def _textbook_width(c_deg: float) -> float:
    # the 1000-2000 us range of many servo guides, which the firmware does not use
    return 1000 + 1000 * (c_deg + 90) / 180


# -- exercise 2: the command closest to 1000 us ---------------------------------------------
def _command_closest_to(width_us: float) -> int:
    return min(range(-90, 91), key=lambda c: abs(pulse_width_us(c) - width_us))


# -- exercise 3: the time of a slewed move ----------------------------------------------------
def _slewed_move_time_s(start_deg: int, goal_deg: int) -> float:
    """Seconds of simulated time until joint q2's command reaches ``goal_deg`` (stepped simulated arm)."""
    from umirobot_edu.arms import connect

    with connect("sim", realtime=False) as arm:
        arm.set_targets(np.deg2rad([0, 0, start_deg, 0, 0]))
        arm.stepping.step(2 * abs(start_deg) + 1)
        t0 = arm.read().time
        arm.set_targets(np.deg2rad([0, 0, goal_deg, 0, 0]))
        while arm.read().servo_degrees[2] != goal_deg:
            arm.stepping.step(1)
        return arm.read().time - t0


# -- exercise 4: the servo model of section 4 ------------------------------------------------
def mg996r_model(volts: float = 4.8, tau_m: float = 0.02, full_voltage_error_deg: float = 5.0) -> dict:
    """The lecture's MG996R motor parameters from its datasheet values (9.4 kgf cm, 0.17 s/60 deg, 2.5 A)."""
    torque_nm, s_per_60deg, stall_a = 9.4 * 9.81 / 100, 0.17, 2.5
    r = volts / stall_a
    k_e = volts / math.radians(60 / s_per_60deg)
    k_t = torque_nm / stall_a
    return dict(V=volts, R=r, k_e=k_e, k_t=k_t, J=tau_m * k_t * k_e / r,
                K_p=volts / math.radians(full_voltage_error_deg))


def _slew(start: int, target: int, n_loops: int, per_loop: int) -> np.ndarray:
    s, out = int(start), []
    for _ in range(n_loops):
        s += int(np.clip(target - s, -per_loop, per_loop))
        out.append(s)
    return np.array(out)


def peak_current_a(motor: dict, per_loop: int | None, duration_s: float = 1.3, dt: float = 1e-4) -> float:
    """Largest |i| of a 0 -> 90 degree move: slewed ``per_loop`` degrees a loop, or a jump (``None``)."""
    if per_loop is None:
        def command(t: float) -> float:
            return 90.0
    else:
        times = np.arange(1, 121) / FIRMWARE_RATE_HZ
        degrees = _slew(0, 90, 120, per_loop)

        def command(t: float) -> float:
            # the servo sees the firmware's angle at the start of the latest 20 ms pulse
            k = np.searchsorted(times, PERIOD_S * math.floor(t / PERIOD_S), side="right") - 1
            return float(degrees[k]) if k >= 0 else 0.0
    p = motor
    th = w = peak = 0.0
    for k in range(int(round(duration_s / dt))):
        u = min(max(p["K_p"] * (math.radians(command(k * dt)) - th), -p["V"]), p["V"])
        i = (u - p["k_e"] * w) / p["R"]
        w += dt * p["k_t"] * i / p["J"]
        th += dt * w
        peak = max(peak, abs(i))
    return peak


EXERCISES = (
    Exercise(
        id="02.1", title="pulse width for 45 degrees",
        reference=lambda: pulse_width_us(45),
        rtol=0, atol=0.5,   # the firmware rounds to whole microseconds
        mistakes=(
            Mistake("no -90 offset", lambda ref: PULSE_MIN_US + SPAN_US * 45 / 180,
                    "The map starts at -90 degrees: the fraction of the range is (c + 90)/180, not c/180."),
            Mistake("forgot the minimum width", lambda ref: SPAN_US * (45 + 90) / 180,
                    "Add the pulse width of -90 degrees (544 us): the range does not start at 0 us."),
            Mistake("textbook 1000-2000 us range", lambda ref: _textbook_width(45),
                    "That is the 1000-2000 us range of many servo guides; the firmware maps -90..90 degrees "
                    "to 544..2400 us."),
            Mistake("milliseconds", lambda ref: ref / 1000,
                    "The answer is asked in microseconds, not milliseconds."),
        ),
        hint="Use w(c) = 544 + (2400 - 544)(c + 90)/180 and round to a whole microsecond.",
    ),
    Exercise(
        id="02.2", title="command closest to 1000 us",
        reference=lambda: _command_closest_to(1000),
        rtol=0, atol=1e-9,
        mistakes=(
            Mistake("negated", lambda ref: -ref,
                    "Check the sign: 1000 us is shorter than the pulse of 0 degrees (1472 us)."),
            Mistake("forgot the -90", lambda ref: ref + 90,
                    "Invert the whole map: c = 180 (w - 544)/1856 - 90; the - 90 is missing."),
            Mistake("truncated", lambda ref: math.trunc(180 * (1000 - PULSE_MIN_US) / SPAN_US - 90),
                    "That rounds toward zero; take the nearest integer (compare w(c) of both neighbours)."),
            Mistake("textbook 1000-2000 us range", lambda ref: -90,
                    "That is the 1000-2000 us range of many servo guides; the firmware's -90 degrees is 544 us."),
        ),
        hint="Solve w(c) = 1000 for c, then round to the nearest whole degree.",
    ),
    Exercise(
        id="02.3", title="time from -60 to 45 degrees",
        reference=lambda: _slewed_move_time_s(-60, 45), by_hand=True, quantity="time_s",
        mistakes=(
            Mistake("lost the sign of -60", lambda ref: abs(45 - 60) / FIRMWARE_RATE_HZ,
                    "The move from -60 to 45 degrees is their difference with the sign of -60 kept."),
            Mistake("the original firmware's rate", lambda ref: ref * FIRMWARE_RATE_HZ / ORIGINAL_FIRMWARE_RATE_HZ,
                    "That is at the original firmware's 75 loops a second; ours runs FIRMWARE_RATE_HZ loops a second."),
            Mistake("loops, not seconds", lambda ref: ref * FIRMWARE_RATE_HZ,
                    "That is a number of loops (one degree each); divide by the loops per second."),
        ),
        hint="One degree per loop: count the degrees between the two angles, then divide by the loop rate.",
    ),
    Exercise(
        id="02.4", title="peak current at two degrees per loop",
        reference=lambda motor=None: peak_current_a(motor or mg996r_model(), per_loop=2),
        mistakes=(
            Mistake("one degree per loop", lambda ref, motor=None: peak_current_a(motor or mg996r_model(), per_loop=1),
                    "That is the peak at one degree per loop (the lecture's case): slew with per_loop set to two."),
            Mistake("stall current", lambda ref, motor=None: peak_current_a(motor or mg996r_model(), per_loop=None),
                    "That is the stall current V/R, the peak of a jump of the command; slewed at two degrees "
                    "per loop the controller saturates less: simulate the model."),
            Mistake("four servos", lambda ref, motor=None: 4 * ref,
                    "That is four servos together; the question asks for one MG996R's peak."),
        ),
        hint="Simulate the model with the slewed command (firmware_command with the new angles) and take max |i|.",
    ),
)

EXAMPLE_INPUTS = {"02.4": {"motor": mg996r_model()}}
