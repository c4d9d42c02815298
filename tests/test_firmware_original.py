"""The model of the ORIGINAL UMIRobot firmware's parser against its measured behaviour (issue 16 item 3).

The expected values are the measurements on the original 22.4.x firmware in
the emulated UNO, written down in docs/robot-facts.md#original-firmware-quirks
(stall lengths, the float line's result, the 16-bit wrap, the 64-byte buffer,
the stall under a continuous sender), as literals. Time in the model is loop
periods: ``loop()`` is one period of 1/75 s.
"""
from __future__ import annotations

import pytest

from umirobot_edu.arms import connect
from umirobot_edu.arms.firmware.model import (
    FIRMWARES,
    ORIGINAL_FIRMWARE,
    OUR_FIRMWARE,
    FirmwareModel,
    firmware_behaviour,
)

RATE = ORIGINAL_FIRMWARE.rate_hz


def silence_s(data: bytes, seconds: float = 10.0) -> tuple[float, tuple[int, ...], int]:
    """Receive ``data`` once, run ``seconds``: (time without status lines, targets, commands applied)."""
    fw = FirmwareModel(ORIGINAL_FIRMWARE)
    fw.receive(data)
    silent = sum(fw.loop() == 0 for _ in range(int(seconds * RATE)))
    return silent / RATE, fw.targets, fw.accepted_commands


def test_rate_and_names():
    assert ORIGINAL_FIRMWARE.rate_hz == 75.0 and OUR_FIRMWARE.rate_hz == 84.0
    assert firmware_behaviour("original") is ORIGINAL_FIRMWARE and set(FIRMWARES) == {"ours", "original"}
    with pytest.raises(ValueError, match="'ours', 'original'|'original', 'ours'"):
        firmware_behaviour("orignal")


@pytest.mark.parametrize(
    "line, stall_s, applied",
    [
        (b"1 2 3 4 5 6\n", 0.0, (1, 2, 3, 4, 5, 6)),
        (b"1 2 3 4 5\n", 1.0, None),             # the sixth number times out
        (b"10 20\n", 4.0, None),                 # four numbers time out
        (b"1 2 3 4 5 6\r\n", 6.0, None),         # '\r' is not '\n'; the '\n' left over: six timeouts
        (b"1 2 3 4 5 6 \n", 6.0, None),          # a trailing space: the same
        (b"1.5 2.5 3.5 4.5 5.5 6.5\n", 0.0, (4, 5, 5, 5, 6, 5)),  # split at the dots
        (b"40000 -40000 0 0 0 0\n", 0.0, (-90, 90, 0, 0, 0, 0)),  # 16-bit wrap, then the clamp
        (b"-95 95 0 0 0 200\n", 0.0, (-90, 90, 0, 0, 0, 90)),     # clamped to +/-90
    ],
)
def test_the_measured_stalls_and_misreadings(line, stall_s, applied):
    silent, targets, accepted = silence_s(line)
    assert silent == pytest.approx(stall_s, abs=1.5 / RATE)
    if applied is None:
        assert accepted == 0 and targets == (0,) * 6
    else:
        assert accepted == 1 and targets == applied


def test_the_64_byte_buffer_loses_a_burst():
    fw = FirmwareModel(ORIGINAL_FIRMWARE)
    burst = b"".join(f"{k} {k} {k} {k} {k} {k}\n".encode() for k in range(10, 20))  # ten lines of 18 bytes
    fw.receive(burst)
    assert fw.pending_bytes == 63 and fw.lost_bytes == len(burst) - 63
    fw.loop(10 * int(RATE))
    assert fw.targets == (12,) * 6  # three whole commands survived; the newest never arrived


def test_out_of_step_under_a_continuous_sender_until_the_host_is_silent():
    fw = FirmwareModel(ORIGINAL_FIRMWARE)
    command = b"30 -30 30 -30 30 -30\n"
    fw.receive(b"10 20\n" + command)  # a stray short line, and the host's command right behind it
    for _ in range(5 * int(RATE)):  # 5 s of a host answering every status line
        if fw.loop():
            fw.receive(command)
    assert fw.accepted_commands == 0 and fw.angles == (0,) * 6  # stalled for good, status lines coming
    silent_loops = 0
    while fw.stalled or fw.pending_bytes:  # the host stops sending: the parse runs out of bytes and times out
        silent_loops += fw.loop() == 0
    assert silent_loops / RATE <= 6.0 + 1 / RATE
    fw.receive(command)  # now in step: the next command is applied
    fw.loop(3)
    assert fw.targets == (30, -30, 30, -30, 30, -30)


def test_one_command_per_status_line_never_stalls_it():
    fw = FirmwareModel(ORIGINAL_FIRMWARE)
    for k in range(300):
        if fw.loop():
            fw.receive(f"{k % 90} 0 0 0 0 -{k % 90}\n".encode())
    assert fw.loops == fw.ticks == 300 and fw.lost_bytes == 0 and fw.accepted_commands == 299


def test_connect_sim_with_the_original_firmware():
    with connect("sim", realtime=False, firmware="original") as arm:
        assert arm.rate_hz == 75.0 and "original" in arm.description
        assert arm.stepping.loop_period_s == pytest.approx(1 / 75)
        arm.set_targets([0.5, -0.5, 0, 0, 0], gripper=0.2)  # 29, -29, 0, 0, 0, 11 degrees
        arm.step(40)
        assert arm.read().servo_degrees.tolist() == [29, -29, 0, 0, 0, 11]
        assert arm.read().time == pytest.approx(40 / 75)
