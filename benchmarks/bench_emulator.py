"""Status-line rate and command-to-pulse latency through the emulated UNO.

    .venv/bin/python benchmarks/bench_emulator.py [--elf PATH] [--trials 30]

Prints each figure next to the limit it cannot beat:

* the 115200-baud line: 10 bits per character (8N1), so at most
  ``11520 / line_length`` status lines per second;
* the firmware loop: ``delay(10)`` plus the loop's work, so at most 100 lines
  per second, and the measured loop period in simulated time;
* the latency of a command: at least its bytes on the wire; at most that plus
  waiting for the next loop to parse it and the one after to step the slew,
  plus that servo's next pulse (20 ms frame) and the pulse itself.

Needs the Debian packages gcc-avr avr-libc arduino-core-avr simavr libsimavr-dev.
"""
from __future__ import annotations

import argparse
import statistics
import time

import serial

from umirobot_edu.arms.firmware.board import (
    BAUDRATE,
    FIRMWARE_LOOP_DELAY_S,
    FIRMWARE_RATE_HZ,
    ORIGINAL_FIRMWARE_RATE_HZ,
)
from umirobot_edu.arms.firmware.emulator import EmulatedBoard

BAUD = BAUDRATE
BITS_PER_CHAR = 10  # start + 8 data + stop
LOOP_DELAY_S = FIRMWARE_LOOP_DELAY_S
FRAME_S = 0.020  # the servo pulses' 50 Hz frame


def _status_lines(ser: serial.Serial, n: int) -> list[bytes]:
    lines = []
    while len(lines) < n:
        line = ser.readline()
        if line.endswith(b"UMI\r\n") and line.startswith(b"6 "):
            lines.append(line)
    return lines


def bench_line_rate(board: EmulatedBoard, ser: serial.Serial, n: int = 300) -> dict[str, float]:
    ser.reset_input_buffer()
    ser.readline()
    sim0, _ = board.times()
    t0 = time.perf_counter()
    lines = _status_lines(ser, n)
    wall = time.perf_counter() - t0
    sim1, _ = board.times()
    length = statistics.mean(len(line) for line in lines)
    return {
        "lines": n,
        "line_bytes": length,
        "wall_rate": n / wall,
        "sim_rate": n / (sim1 - sim0),
        "baud_limit": BAUD / BITS_PER_CHAR / length,
        "loop_limit": 1.0 / LOOP_DELAY_S,
        "sim_loop_ms": 1000 * (sim1 - sim0) / n,
        "sim_per_wall": (sim1 - sim0) / wall,
    }


def bench_latency(board: EmulatedBoard, ser: serial.Serial, trials: int) -> dict[str, float]:
    """Send a one-degree step on servo 0; time until its pulse width changes."""
    wall, sim = [], []
    target = 0
    ser.reset_input_buffer()
    for k in range(trials):
        # Settle at the current target first (the slew must have arrived).
        _status_lines(ser, 3)
        before = board.pulse_widths_us()[0]
        target = 1 - target  # alternate 0 <-> 1 degree
        command = f"{target} 0 0 0 0 0\n".encode()
        sim0, _ = board.times()
        t0 = time.perf_counter()
        ser.write(command)
        while True:
            w = board.pulse_widths_us()[0]
            if abs(w - before) > 5.0:  # one degree is 10.3 us
                break
        wall.append(time.perf_counter() - t0)
        sim.append(board.times()[0] - sim0)
        ser.reset_input_buffer()
    wire = len(command) * BITS_PER_CHAR / BAUD
    return {
        "trials": trials,
        "wall_ms_median": 1000 * statistics.median(wall),
        "wall_ms_max": 1000 * max(wall),
        "sim_ms_median": 1000 * statistics.median(sim),
        "sim_ms_min": 1000 * min(sim),
        "wire_ms": 1000 * wire,
    }


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--elf", default=None, help="firmware ELF (default: build firmware/UMIRobot)")
    parser.add_argument("--trials", type=int, default=30)
    args = parser.parse_args()

    t0 = time.perf_counter()
    with EmulatedBoard(args.elf) as board:
        start_s = time.perf_counter() - t0
        with serial.Serial(board.port, BAUD, timeout=2.0) as ser:
            time.sleep(0.3)  # past the firmware's start-up
            rate = bench_line_rate(board, ser)
            lat = bench_latency(board, ser, args.trials)
        loop_s = rate["sim_loop_ms"] / 1000

    print(f"emulated UNO started in {1000 * start_s:.0f} ms (build skipped when up to date)")
    print(f"simulated / wall-clock time while streaming: {rate['sim_per_wall']:.3f} (1 = real time)")
    print()
    print("status lines per second")
    print(f"  measured (wall clock)      {rate['wall_rate']:7.1f}")
    print(f"  measured (simulated time)  {rate['sim_rate']:7.1f}   loop period {rate['sim_loop_ms']:.2f} ms")
    print(f"  limit: firmware delay(10)  {rate['loop_limit']:7.1f}   ratio {rate['sim_rate'] / rate['loop_limit']:.3f}")
    print(f"  limit: 115200 baud         {rate['baud_limit']:7.1f}   ({rate['line_bytes']:.1f}-byte lines x 10 bits;"
          f" ratio {rate['sim_rate'] / rate['baud_limit']:.3f})")
    print(f"  library FIRMWARE_RATE_HZ   {FIRMWARE_RATE_HZ:7.1f}   ratio {rate['sim_rate'] / FIRMWARE_RATE_HZ:.3f}")
    print(f"  original firmware, emulated ~{ORIGINAL_FIRMWARE_RATE_HZ:.0f} (a kit: 75-85, not measured; docs/robot-facts.md)")
    print()
    floor = lat["wire_ms"]
    worst = lat["wire_ms"] + 2 * 1000 * loop_s + 1000 * FRAME_S + 2.4  # + the pulse itself
    print(f"command-to-pulse latency, one-degree step on pin 3 ({lat['trials']} trials)")
    print(f"  measured (wall clock)      median {lat['wall_ms_median']:6.1f} ms   max {lat['wall_ms_max']:6.1f} ms")
    print(f"  measured (simulated time)  median {lat['sim_ms_median']:6.1f} ms   min {lat['sim_ms_min']:6.1f} ms")
    print(f"  floor: bytes on the wire   {floor:6.2f} ms")
    print(f"  bound: wire + 2 loops + 1 frame + pulse = {worst:5.1f} ms"
          f"  (median / bound = {lat['sim_ms_median'] / worst:.2f})")


if __name__ == "__main__":
    main()
