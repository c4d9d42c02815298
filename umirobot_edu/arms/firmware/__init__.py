"""The UNO and its firmware: the board's constants, a model of the firmware, its builds and its emulator.

:mod:`.board` holds the one definition of each board constant; :mod:`.model`
and :mod:`.parsers` are a Python model of the firmware's loop and of its
command parsers (ours and the original's); :mod:`.build` compiles the sketch
with the Debian AVR toolchain and flashes it; :mod:`.emulator` runs the built
firmware in simavr on a pty.

Nothing is imported here (``arms.base`` reads :mod:`.board`, and the emulator
needs the serial driver, which needs ``arms.base``).
"""
