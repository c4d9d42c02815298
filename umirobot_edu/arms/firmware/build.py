"""Build the UNO firmware with the Debian AVR toolchain, and flash it to a kit.

No Arduino IDE, no Java, no arduino-mk: the sketch in ``firmware/UMIRobot``
and the Arduino core sources shipped by Debian's ``arduino-core-avr``
(``/usr/share/arduino/hardware/arduino/avr``) are compiled by hand with
``avr-gcc``/``avr-g++`` using the flags of the Arduino IDE's ``platform.txt``
for the UNO, then linked into an ELF (for the emulator) and an Intel HEX
(for ``avrdude``).

Command line::

    umirobot-edu firmware build [--sketch DIR] [--out DIR]
    umirobot-edu firmware flash --port /dev/ttyACM0 [--hex FILE]

Debian packages: ``gcc-avr avr-libc arduino-core-avr`` (build) and
``avrdude`` (flash).
"""
from __future__ import annotations

import argparse
import contextlib
import hashlib
import re
import shutil
import subprocess
import sys
from concurrent.futures import ThreadPoolExecutor
from dataclasses import dataclass
from pathlib import Path

from umirobot_edu.course.course_files import packaged_course, source_tree, user_cache_dir



def _firmware_home() -> tuple[Path, Path]:
    """(the firmware's sources, where its builds go): a clone's ``firmware/`` and ``firmware/build``
    (git-ignored), or, from a wheel's install, the course's copy in the package and this user's
    cache folder (an installed package is no place for build output)."""
    tree = source_tree()
    if tree is not None:
        return tree / "firmware", tree / "firmware" / "build"
    return packaged_course() / "firmware", user_cache_dir() / "firmware-build"


FIRMWARE_DIR, BUILD_DIR = _firmware_home()
SKETCH_DIR = FIRMWARE_DIR / "UMIRobot"

ARDUINO_AVR = Path("/usr/share/arduino/hardware/arduino/avr")
MCU = "atmega328p"
F_CPU = 16_000_000
#: ATmega328P: 32 KiB flash of which the UNO's Optiboot bootloader keeps 0.5 KiB.
FLASH_LIMIT_BYTES = 32 * 1024 - 512
RAM_LIMIT_BYTES = 2 * 1024
#: Optiboot's upload speed: the bootloader's, not the sketch's ``board.BAUDRATE`` (both 115200 on an UNO).
UPLOAD_BAUD = 115200

APT_HINT = "install the AVR toolchain: sudo apt-get install -y gcc-avr avr-libc arduino-core-avr"


def toolchain_hint(platform: str | None = None) -> str:
    """How to get the firmware onto a kit on this system (``sys.platform`` by default).

    The build uses Debian's AVR toolchain and Arduino core (:data:`APT_HINT`);
    macOS and Windows have neither, but the Arduino IDE builds and uploads the
    same sketch folder.
    """
    platform = sys.platform if platform is None else platform
    if platform in ("darwin", "win32"):
        system = "macOS" if platform == "darwin" else "Windows"
        return (f"this build uses Debian's AVR toolchain, which {system} does not have: open "
                f"{SKETCH_DIR / 'UMIRobot.ino'} in the Arduino IDE (board: Arduino Uno) and upload it with "
                "Sketch > Upload, or build here in WSL or a Linux virtual machine")
    return APT_HINT

_COMMON_DEFINES = [
    f"-mmcu={MCU}",
    f"-DF_CPU={F_CPU}L",
    "-DARDUINO=10807",
    "-DARDUINO_AVR_UNO",
    "-DARDUINO_ARCH_AVR",
]
# platform.txt of arduino-core-avr 1.8, plus the fix Debian's avr-gcc 5.4
# needs for WString.cpp ('DECIMAL_DIG' was not declared).
_C_FLAGS = ["-c", "-g", "-Os", "-w", "-std=gnu11", "-ffunction-sections", "-fdata-sections",
            "-flto", "-fno-fat-lto-objects"]
_CPP_FLAGS = ["-c", "-g", "-Os", "-w", "-std=gnu++11", "-fpermissive", "-fno-exceptions",
              "-ffunction-sections", "-fdata-sections", "-fno-threadsafe-statics",
              "-Wno-error=narrowing", "-flto", "-DDECIMAL_DIG=__DECIMAL_DIG__"]
_S_FLAGS = ["-c", "-g", "-x", "assembler-with-cpp", "-flto"]
_LINK_FLAGS = ["-w", "-Os", "-g", "-flto", "-fuse-linker-plugin", "-Wl,--gc-sections", f"-mmcu={MCU}"]


class FirmwareError(RuntimeError):
    """Building or flashing the firmware failed; the message says why."""


class ToolMissing(FirmwareError):
    """A toolchain program or the Arduino core is not installed."""


@dataclass(frozen=True)
class BuildResult:
    """What :func:`build` produced.

    Attributes
    ----------
    elf, hex : Path
        The linked program (for the emulator) and its Intel HEX image (for avrdude).
    flash_bytes : int
        Program memory used, ``.text + .data`` (the data's initial values live in flash).
    ram_bytes : int
        Static RAM used, ``.data + .bss + .noinit`` (the stack comes on top).
    """

    elf: Path
    hex: Path
    flash_bytes: int
    ram_bytes: int

    def summary(self) -> str:
        return (
            f"flash: {self.flash_bytes} bytes of {FLASH_LIMIT_BYTES} "
            f"({100 * self.flash_bytes / FLASH_LIMIT_BYTES:.1f} %)\n"
            f"RAM:   {self.ram_bytes} bytes of {RAM_LIMIT_BYTES} "
            f"({100 * self.ram_bytes / RAM_LIMIT_BYTES:.1f} %, the stack takes the rest)"
        )


def _tool(name: str) -> str:
    path = shutil.which(name)
    if path is None:
        raise ToolMissing(f"'{name}' was not found on PATH; {toolchain_hint()}")
    return path


def _run(cmd: list[str], what: str) -> str:
    proc = subprocess.run(cmd, capture_output=True, text=True)
    if proc.returncode != 0:
        raise FirmwareError(f"{what} failed (exit {proc.returncode}):\n$ {' '.join(cmd)}\n{proc.stderr}{proc.stdout}")
    return proc.stdout


def _sketch_sources(sketch_dir: Path) -> tuple[Path, list[Path]]:
    if not sketch_dir.is_dir():
        raise FirmwareError(
            f"no sketch folder at {sketch_dir}; expected firmware/UMIRobot from the umirobot-edu "
            "repository (pass sketch_dir=... / --sketch DIR for your own copy)"
        )
    inos = sorted(sketch_dir.glob("*.ino"))
    expected = sketch_dir / f"{sketch_dir.name}.ino"
    if expected not in inos:
        raise FirmwareError(f"{sketch_dir} holds no {expected.name} (the Arduino IDE needs <folder>/<folder>.ino)")
    others = sorted(p for p in sketch_dir.iterdir() if p.suffix in (".c", ".cpp", ".S"))
    return expected, [p for p in inos if p != expected] + others


def _core_dir() -> tuple[Path, Path]:
    core = ARDUINO_AVR / "cores" / "arduino"
    variant = ARDUINO_AVR / "variants" / "standard"
    if not (core / "Arduino.h").is_file() or not (variant / "pins_arduino.h").is_file():
        raise ToolMissing(f"the Arduino AVR core is not at {ARDUINO_AVR}; {toolchain_hint()}")
    return core, variant


def _compile_command(source: Path, obj: Path, includes: list[str]) -> list[str]:
    if source.suffix == ".c":
        return [_tool("avr-gcc"), *_C_FLAGS, *_COMMON_DEFINES, *includes, str(source), "-o", str(obj)]
    if source.suffix == ".S":
        return [_tool("avr-gcc"), *_S_FLAGS, *_COMMON_DEFINES, *includes, str(source), "-o", str(obj)]
    return [_tool("avr-g++"), *_CPP_FLAGS, *_COMMON_DEFINES, *includes, str(source), "-o", str(obj)]


def _compile_all(jobs: list[tuple[Path, Path]], includes: list[str]) -> None:
    commands = [(_compile_command(src, obj, includes), src) for src, obj in jobs]
    with ThreadPoolExecutor(max_workers=2) as pool:  # the machines have 2 cores
        futures = [pool.submit(_run, cmd, f"compiling {src.name}") for cmd, src in commands]
        for f in futures:
            f.result()


def _build_core(out_dir: Path, includes: list[str]) -> list[Path]:
    """Compile the Arduino core once; reuse it while compiler and flags are unchanged."""
    core, _ = _core_dir()
    sources = sorted(p for p in core.iterdir() if p.suffix in (".c", ".cpp", ".S"))
    version = _run([_tool("avr-gcc"), "--version"], "avr-gcc --version")
    stamp = hashlib.sha256(
        "\n".join([version, *_C_FLAGS, *_CPP_FLAGS, *_S_FLAGS, *_COMMON_DEFINES, *includes,
                   *(f"{p}:{p.stat().st_mtime_ns}" for p in sources)]).encode()
    ).hexdigest()
    core_out = out_dir / "core"
    objects = [core_out / f"{p.name}.o" for p in sources]
    stamp_file = core_out / "stamp"
    if stamp_file.is_file() and stamp_file.read_text() == stamp and all(o.is_file() for o in objects):
        return objects
    core_out.mkdir(parents=True, exist_ok=True)
    stamp_file.unlink(missing_ok=True)
    _compile_all(list(zip(sources, objects)), includes)
    stamp_file.write_text(stamp)
    return objects


@contextlib.contextmanager
def build_lock(out_dir: Path):
    """Serialise builds into one folder (two test workers, a notebook and a shell)."""
    out_dir.mkdir(parents=True, exist_ok=True)
    try:
        import fcntl
    except ImportError:  # Windows: no concurrent builds expected
        yield
        return
    with open(out_dir / ".lock", "w") as handle:
        fcntl.flock(handle, fcntl.LOCK_EX)
        try:
            yield
        finally:
            fcntl.flock(handle, fcntl.LOCK_UN)


def _sizes(elf: Path) -> tuple[int, int]:
    out = _run([_tool("avr-size"), "-A", str(elf)], "avr-size")
    sections = {m.group(1): int(m.group(2)) for m in re.finditer(r"^(\.\w+)\s+(\d+)\s+\d+", out, re.M)}
    flash = sections.get(".text", 0) + sections.get(".data", 0)
    ram = sections.get(".data", 0) + sections.get(".bss", 0) + sections.get(".noinit", 0)
    return flash, ram


def build(sketch_dir: str | Path = SKETCH_DIR, out_dir: str | Path = BUILD_DIR) -> BuildResult:
    """Compile and link the sketch for the Arduino UNO.

    Parameters
    ----------
    sketch_dir : path
        An Arduino sketch folder ``NAME/NAME.ino`` (plus ``.cpp/.c/.h`` files
        next to it), by default the project's ``firmware/UMIRobot``.
    out_dir : path
        Where objects, ``NAME.elf`` and ``NAME.hex`` go (default
        ``firmware/build``, git-ignored).

    Raises
    ------
    ToolMissing
        If avr-gcc or the Arduino core is not installed (the message says what to install).
    FirmwareError
        If compiling or linking fails (the compiler's messages are included), or
        the program does not fit the ATmega328P.
    """
    sketch_dir = Path(sketch_dir).resolve()
    out_dir = Path(out_dir).resolve()
    with build_lock(out_dir):
        return _build_locked(sketch_dir, out_dir)


def _build_locked(sketch_dir: Path, out_dir: Path) -> BuildResult:
    ino, others = _sketch_sources(sketch_dir)
    core, variant = _core_dir()
    includes = [f"-I{core}", f"-I{variant}"]
    out_dir.mkdir(parents=True, exist_ok=True)
    core_objects = _build_core(out_dir, includes)

    # The IDE turns NAME.ino into C++ by adding the Arduino header; #line keeps
    # compiler messages pointing at the student's .ino.
    sketch_out = out_dir / "sketch"
    sketch_out.mkdir(parents=True, exist_ok=True)
    ino_cpp = sketch_out / f"{ino.name}.cpp"
    ino_cpp.write_text(f'#include <Arduino.h>\n#line 1 "{ino}"\n{ino.read_text()}')
    jobs = [(ino_cpp, sketch_out / f"{ino.name}.o")]
    for src in others:
        if src.suffix == ".ino":  # extra tabs are concatenated by the IDE; keep it simple
            raise FirmwareError(f"{src.name}: only one .ino per sketch is supported; rename it to .cpp")
        jobs.append((src, sketch_out / f"{src.name}.o"))
    _compile_all(jobs, [f"-I{sketch_dir}", *includes])

    elf = out_dir / f"{sketch_dir.name}.elf"
    hex_ = out_dir / f"{sketch_dir.name}.hex"
    _run([_tool("avr-gcc"), *_LINK_FLAGS, "-o", str(elf), *(str(o) for _, o in jobs),
          *(str(o) for o in core_objects), "-lm"], "linking")
    _run([_tool("avr-objcopy"), "-O", "ihex", "-R", ".eeprom", str(elf), str(hex_)], "avr-objcopy")
    flash, ram = _sizes(elf)
    result = BuildResult(elf=elf, hex=hex_, flash_bytes=flash, ram_bytes=ram)
    if flash > FLASH_LIMIT_BYTES or ram > RAM_LIMIT_BYTES:
        raise FirmwareError(f"the program does not fit the ATmega328P:\n{result.summary()}")
    return result


def build_if_needed(sketch_dir: str | Path = SKETCH_DIR, out_dir: str | Path = BUILD_DIR) -> BuildResult:
    """Like :func:`build`, but reuse the ELF when it is newer than every sketch file."""
    sketch_dir = Path(sketch_dir).resolve()
    out_dir = Path(out_dir).resolve()
    elf = out_dir / f"{sketch_dir.name}.elf"
    hex_ = out_dir / f"{sketch_dir.name}.hex"
    with build_lock(out_dir):
        if elf.is_file() and hex_.is_file() and sketch_dir.is_dir():
            newest = max(p.stat().st_mtime_ns for p in sketch_dir.iterdir() if p.is_file())
            if elf.stat().st_mtime_ns > newest and shutil.which("avr-size"):
                flash, ram = _sizes(elf)
                return BuildResult(elf=elf, hex=hex_, flash_bytes=flash, ram_bytes=ram)
        return _build_locked(sketch_dir, out_dir)


def flash(port: str, hex: str | Path | None = None) -> None:  # noqa: A002 - the file kind
    """Upload a HEX image to an UNO through its bootloader with avrdude.

    ``avrdude -p atmega328p -c arduino -P PORT -b 115200 -D -U flash:w:HEX:i``
    (the Arduino IDE's upload for the UNO). ``hex=None`` builds the project's
    firmware first.
    """
    if not port:
        raise FirmwareError("flash() needs the UNO's serial port, e.g. /dev/ttyACM0 (Linux), "
                            "/dev/cu.usbmodem1101 (macOS) or COM3 (Windows)")
    if hex is None:
        hex = build_if_needed().hex
    hex = Path(hex)
    if not hex.is_file():
        raise FirmwareError(f"no HEX file at {hex}; run 'umirobot-edu firmware build' first")
    avrdude = shutil.which("avrdude")
    if avrdude is None:
        raise ToolMissing("'avrdude' was not found on PATH; install it: sudo apt-get install -y avrdude "
                          "(or upload from the Arduino IDE, see firmware/README.md)")
    cmd = [avrdude, "-p", MCU, "-c", "arduino", "-P", port, "-b", str(UPLOAD_BAUD), "-D",
           "-U", f"flash:w:{hex}:i"]
    proc = subprocess.run(cmd)
    if proc.returncode != 0:
        raise FirmwareError(
            f"avrdude failed (exit {proc.returncode}) on {port}: is the UNO plugged in, is {port} its "
            "port (close the Arduino IDE's serial monitor and any notebook connected to the arm)?"
        )


def cli(command: str, argv: list[str]) -> int:
    """``umirobot-edu firmware build|flash``."""
    parser = argparse.ArgumentParser(prog=f"umirobot-edu {command}",
                                     description="Build the UMIRobot UNO firmware or flash it to a kit.")
    sub = parser.add_subparsers(dest="action", required=True)
    b = sub.add_parser("build", help="compile firmware/UMIRobot with avr-gcc; print flash and RAM use")
    b.add_argument("--sketch", default=str(SKETCH_DIR), help="sketch folder (default: %(default)s)")
    b.add_argument("--out", default=str(BUILD_DIR), help="build folder (default: %(default)s)")
    f = sub.add_parser("flash", help="upload the firmware to an UNO with avrdude")
    f.add_argument("--port", required=True,
                   help="the UNO's serial port, e.g. /dev/ttyACM0, /dev/cu.usbmodem1101 or COM3")
    f.add_argument("--hex", default=None, help="HEX file to upload (default: build firmware/UMIRobot)")
    args = parser.parse_args(argv)
    try:
        if args.action == "build":
            result = build(args.sketch, args.out)
            print(f"built {result.elf}\n      {result.hex}")
            print(result.summary())
        else:
            flash(args.port, args.hex)
            print(f"flashed {args.port}")
    except FirmwareError as exc:
        print(f"umirobot-edu {command}: {exc}", file=sys.stderr)
        return 1
    return 0
