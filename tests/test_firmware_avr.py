"""The real AVR build of firmware/UMIRobot with Debian's gcc-avr and arduino-core-avr."""
from __future__ import annotations

import os
import select
import shutil
import subprocess
import threading
import time
from pathlib import Path

import pytest
from conftest import require_tool

from umirobot_edu import cli
from umirobot_edu.arms.firmware import build as firmware

APT = "apt-get install -y gcc-avr avr-libc arduino-core-avr"


def _require_toolchain() -> None:
    require_tool(shutil.which("avr-g++") is not None and (firmware.ARDUINO_AVR / "cores" / "arduino").is_dir(),
                 "the AVR toolchain and Arduino core", APT)


@pytest.fixture(scope="module")
def built(tmp_path_factory) -> firmware.BuildResult:
    _require_toolchain()
    return firmware.build(out_dir=tmp_path_factory.mktemp("avr_build"))


def _intel_hex_bytes(path: Path) -> dict[int, int]:
    """Parse an Intel HEX file (checking every record's checksum) into address -> byte."""
    memory: dict[int, int] = {}
    base = 0
    for number, line in enumerate(path.read_text().splitlines(), 1):
        assert line.startswith(":"), f"line {number}: {line!r}"
        record = bytes.fromhex(line[1:])
        assert sum(record) % 256 == 0, f"bad checksum on line {number}"
        count, address, kind, data = record[0], int.from_bytes(record[1:3], "big"), record[3], record[4:-1]
        assert len(data) == count
        if kind == 0:
            for k, b in enumerate(data):
                memory[base + address + k] = b
        elif kind == 2:
            base = int.from_bytes(data, "big") << 4
        elif kind == 1:
            break
    return memory


def test_build_fits_the_atmega328p(built):
    assert built.elf.is_file() and built.hex.is_file()
    assert 1000 < built.flash_bytes <= 32 * 1024 - 512  # the bootloader keeps 0.5 KiB
    assert 0 < built.ram_bytes <= 2048
    # Room for the stack: static RAM well under half of the 2 KiB.
    assert built.ram_bytes < 1024
    print(built.summary())


def test_hex_image_holds_exactly_the_flash_bytes(built):
    memory = _intel_hex_bytes(built.hex)
    assert min(memory) == 0  # the reset vector
    assert len(memory) == built.flash_bytes
    assert max(memory) < firmware.FLASH_LIMIT_BYTES


def test_elf_is_an_avr_program_with_our_servo_interrupt(built):
    head = built.elf.read_bytes()[:20]
    assert head[:4] == b"\x7fELF" and int.from_bytes(head[18:20], "little") == 83  # EM_AVR
    symbols = subprocess.run([shutil.which("avr-nm"), "-C", str(built.elf)], capture_output=True, text=True,
                             check=True).stdout
    defined = {line.split()[-1] for line in symbols.splitlines() if " T " in line}
    assert "__vector_11" in defined  # TIMER1_COMPA: the servo pulse generator
    assert "__vector_18" in defined  # USART_RX: HardwareSerial
    assert "Servo::" not in symbols and "ServoCount" not in symbols  # no Servo library anywhere


def test_cli_build_reports_flash_and_ram(tmp_path, capsys):
    _require_toolchain()
    assert cli.main(["firmware", "build", "--out", str(tmp_path)]) == 0
    out = capsys.readouterr().out
    assert "flash:" in out and "RAM:" in out and "of 32256" in out and "of 2048" in out
    assert (tmp_path / "UMIRobot.hex").is_file()


def test_rebuild_reuses_the_compiled_core(tmp_path):
    _require_toolchain()
    first = firmware.build(out_dir=tmp_path)
    stamp = (tmp_path / "core" / "stamp").stat().st_mtime_ns
    objects = {p: p.stat().st_mtime_ns for p in (tmp_path / "core").glob("*.o")}
    second = firmware.build(out_dir=tmp_path)
    assert (tmp_path / "core" / "stamp").stat().st_mtime_ns == stamp
    assert {p: p.stat().st_mtime_ns for p in (tmp_path / "core").glob("*.o")} == objects
    assert second.flash_bytes == first.flash_bytes
    again = firmware.build_if_needed(out_dir=tmp_path)
    assert again.elf.stat().st_mtime_ns == second.elf.stat().st_mtime_ns


def test_a_compile_error_names_the_students_ino_line(tmp_path):
    _require_toolchain()
    sketch = tmp_path / "Broken"
    shutil.copytree(firmware.SKETCH_DIR, sketch)
    (sketch / "UMIRobot.ino").rename(sketch / "Broken.ino")
    text = (sketch / "Broken.ino").read_text().splitlines()
    line = next(i for i, t in enumerate(text, 1) if t.startswith("void loop()"))
    text[line - 1] += " this_is_not_cpp"
    (sketch / "Broken.ino").write_text("\n".join(text) + "\n")
    with pytest.raises(firmware.FirmwareError, match=rf"Broken\.ino:{line}"):
        firmware.build(sketch, tmp_path / "out")


def test_missing_sketch_is_a_clear_error(tmp_path):
    with pytest.raises(firmware.FirmwareError, match="no sketch folder"):
        firmware.build(tmp_path / "nothing", tmp_path / "out")
    (tmp_path / "Empty").mkdir()
    with pytest.raises(firmware.FirmwareError, match="Empty.ino"):
        firmware.build(tmp_path / "Empty", tmp_path / "out")


def test_flash_errors_say_what_is_wrong(tmp_path, built):
    with pytest.raises(firmware.FirmwareError, match="no HEX file"):
        firmware.flash("/dev/ttyACM0", tmp_path / "missing.hex")
    require_tool(shutil.which("avrdude") is not None, "avrdude", "apt-get install -y avrdude")
    with pytest.raises(firmware.FirmwareError, match="avrdude failed .* /dev/ttyNO_SUCH_UNO"):
        firmware.flash("/dev/ttyNO_SUCH_UNO", built.hex)
    assert cli.main(["firmware", "flash", "--port", "/dev/ttyNO_SUCH_UNO", "--hex", str(built.hex)]) == 1


class FakeOptiboot(threading.Thread):
    """The UNO's bootloader side of STK500v1 on a pty: enough for avrdude's 'arduino' programmer.

    Written from the STK500 protocol (AVR061): every command ends with
    Sync_CRC_EOP (0x20) and is answered INSYNC (0x14) ... OK (0x10). Pages
    written with PROG_PAGE land in ``self.flash`` (address -> byte), so a test
    can compare them with the HEX image.
    """

    SIGNATURE = bytes([0x1E, 0x95, 0x0F])  # ATmega328P

    def __init__(self):
        super().__init__(daemon=True)
        self.master, slave = os.openpty()
        self.port = os.ttyname(slave)
        os.close(slave)  # avrdude opens it by name
        self.flash: dict[int, int] = {}
        self.commands: list[int] = []
        self.address = 0
        self.stopped = threading.Event()

    def _read(self, n: int) -> bytes:
        data = b""
        while len(data) < n:
            if self.stopped.is_set():
                raise EOFError
            ready, _, _ = select.select([self.master], [], [], 0.1)
            if not ready:
                continue
            try:
                chunk = os.read(self.master, n - len(data))
            except OSError:  # EIO: avrdude closed the port
                chunk = b""
            if not chunk:
                time.sleep(0.01)  # nobody has the slave open (yet, or any more)
                continue
            data += chunk
        return data

    def _reply(self, payload: bytes = b"") -> None:
        if self._read(1) != b"\x20":  # out of sync: say so, like the real bootloader
            os.write(self.master, b"\x15")
            return
        os.write(self.master, b"\x14" + payload + b"\x10")

    def run(self) -> None:
        try:
            while True:
                cmd = self._read(1)[0]
                self.commands.append(cmd)
                if cmd in (0x30, 0x50, 0x51):  # GET_SYNC, ENTER/LEAVE_PROGMODE
                    self._reply()
                elif cmd == 0x41:  # GET_PARAMETER
                    self._read(1)
                    self._reply(b"\x03")
                elif cmd == 0x42:  # SET_DEVICE: 20 parameter bytes
                    self._read(20)
                    self._reply()
                elif cmd == 0x45:  # SET_DEVICE_EXT: a count, then count - 1 bytes
                    self._read(self._read(1)[0] - 1)
                    self._reply()
                elif cmd == 0x75:  # READ_SIGN
                    self._reply(self.SIGNATURE)
                elif cmd == 0x56:  # UNIVERSAL (SPI passthrough)
                    self._read(4)
                    self._reply(b"\x00")
                elif cmd == 0x55:  # LOAD_ADDRESS, little-endian word address
                    lo, hi = self._read(2)
                    self.address = 2 * (lo | hi << 8)
                    self._reply()
                elif cmd == 0x64:  # PROG_PAGE: size (big-endian), memory type, data
                    hi, lo, memtype = self._read(3)
                    data = self._read(hi << 8 | lo)
                    if memtype == ord("F"):
                        for k, b in enumerate(data):
                            self.flash[self.address + k] = b
                    self._reply()
                elif cmd == 0x74:  # READ_PAGE (avrdude verifies what it wrote)
                    hi, lo, memtype = self._read(3)
                    size = hi << 8 | lo
                    self._reply(bytes(self.flash.get(self.address + k, 0xFF) for k in range(size)))
                else:
                    os.write(self.master, b"\x15")  # NOSYNC: unknown command
        except EOFError:
            pass

    def stop(self) -> None:
        self.stopped.set()
        self.join(timeout=5)
        os.close(self.master)


def test_flash_uploads_the_hex_through_the_uno_bootloader_protocol(built):
    """avrdude with our command line writes (and verifies) every byte of the HEX over the 'port'."""
    require_tool(shutil.which("avrdude") is not None, "avrdude", "apt-get install -y avrdude")
    bootloader = FakeOptiboot()
    bootloader.start()
    try:
        firmware.flash(bootloader.port, built.hex)
    finally:
        bootloader.stop()
    expected = _intel_hex_bytes(built.hex)
    assert {a: bootloader.flash[a] for a in expected} == expected
    assert 0x64 in bootloader.commands and 0x74 in bootloader.commands  # written, then read back


@pytest.mark.parametrize("platform, says", [
    ("darwin", ("macOS does not have", "Arduino IDE", "UMIRobot.ino", "Sketch > Upload")),
    ("win32", ("Windows does not have", "Arduino IDE", "WSL")),
    ("linux", ("sudo apt-get install -y gcc-avr avr-libc arduino-core-avr",)),
])
def test_a_missing_toolchain_says_what_to_do_on_each_system(platform, says, monkeypatch):
    assert all(s in firmware.toolchain_hint(platform) for s in says), firmware.toolchain_hint(platform)
    monkeypatch.setattr(firmware.sys, "platform", platform)
    monkeypatch.setattr(firmware.shutil, "which", lambda name: None)
    with pytest.raises(firmware.ToolMissing, match="'avr-gcc' was not found on PATH") as err:
        firmware._tool("avr-gcc")
    assert says[0] in str(err.value)
