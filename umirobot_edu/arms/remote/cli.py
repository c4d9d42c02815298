"""Share an arm over the network: ``umirobot-edu share PORT`` serves it over RFC 2217.

The computer wired to the arm runs::

    umirobot-edu share /dev/ttyACM0            # or COM3, or "emulated"

and a notebook that reaches that computer's loopback (through an SSH tunnel,
step by step in ``docs/remote-teleoperation.md``) opens it like a local arm,
with the token the command printed::

    arm = connect("rfc2217://127.0.0.1:2217", token="...")

RFC 2217 is telnet carrying a serial port. pyserial opens the arm's port
(``serial.serial_for_url``) and speaks the protocol on both ends; the server
side is pyserial's public :class:`serial.rfc2217.PortManager`, fed only bytes
that :class:`~umirobot_edu.arms.remote.rfc2217_filter.TelnetFilter` checked.

What the server guarantees
--------------------------
* **Loopback only.** It listens on 127.0.0.1 (or ``::1``) and refuses any
  other address: RFC 2217 has no password, SSH brings the far side in.
* **Its owner only.** A loopback is shared by every user of a machine (a lab
  PC, a hub, an SSH relay), so a client must first present the token the
  command prints (:mod:`~umirobot_edu.arms.remote.token`); without it, it gets
  one ``DENIED: ...`` line and is disconnected, and the next client is served.
* **One client at a time.** A second client is refused: it receives a line
  ``BUSY: ...`` instead of status lines (``connect`` reports it) and is
  disconnected.
* **Any client is dropped alone.** A malformed or unknown telnet/RFC 2217
  packet is dropped; a flood of telnet commands, or anything going wrong in a
  client's session, disconnects that client only, and the next one is served
  at once. Only losing the arm's serial port stops the server.
* **Only complete, valid commands reach the arm.** Commands from the client
  are forwarded only when they are whole lines of six integers within -90..90
  (:class:`~umirobot_edu.arms.remote.guard.CommandFilter`); a client that
  vanishes mid-line cannot leave half a command that would corrupt the next one.
* **Never a burst.** The arm gets the latest of them, at most one per status
  line (:class:`~umirobot_edu.arms.remote.guard.LatestCommand`, the driver's
  pacing rule), whatever the client sends: a backlog cannot overflow the
  original firmware's 64-byte receive buffer.
* **A vanished client leaves the arm at its last safe target.** The firmware
  keeps its last command; the server sends nothing on a disconnect. A silent
  network (no FIN) is noticed by TCP keep-alive and the send timeout within ~15 s.
* **The client cannot reconfigure or reset the board.** Baud rate, framing,
  DTR/RTS (DTR resets an UNO) and purges are the server's
  (:class:`~umirobot_edu.arms.remote.guard.GuardedPort`).
* **Round trips are answered at once** on a separate small connection
  (:mod:`umirobot_edu.arms.remote.round_trip`), which never takes the client's place.
"""
from __future__ import annotations

import argparse
import os
import signal
import sys

from umirobot_edu.arms.remote.round_trip import RoundTripProbe, round_trip_probe
from umirobot_edu.arms.remote.server import BUSY_MESSAGE, DEFAULT_TCP_PORT, GUIDE, ShareServer, is_loopback
from umirobot_edu.arms.remote.token import check_token_text, new_token

__all__ = ["ShareServer", "cli", "is_loopback", "DEFAULT_TCP_PORT", "BUSY_MESSAGE", "GUIDE",
           "RoundTripProbe", "round_trip_probe", "TOKEN_ENV"]


#: Environment variable with a fixed token (never on the command line: other users see command lines).
TOKEN_ENV = "UMIROBOT_SHARE_TOKEN"


class _Terminate(Exception):
    """SIGTERM, raised in the main thread so the server stops like on Ctrl-C."""


def _raise_terminate(signum, frame) -> None:
    raise _Terminate()


# -- the command ------------------------------------------------------------------------
def cli(command: str, argv: list[str]) -> int:
    """``umirobot-edu share PORT [--tcp-port N] [--bind LOOPBACK]``."""
    parser = argparse.ArgumentParser(
        prog=f"umirobot-edu {command}",
        description="Serve an arm's serial port to one client over RFC 2217, on this computer's loopback. "
                    f"Reach it from afar through an SSH tunnel (step by step: {GUIDE}); the client opens "
                    "connect('rfc2217://127.0.0.1:PORT', token=TOKEN) with the token it prints "
                    f"(a fixed one: set {TOKEN_ENV}).")
    parser.add_argument("port", help="the arm's serial port (/dev/ttyACM0, /dev/cu.usbmodem1101, COM3), "
                                     "a pyserial URL, or 'emulated' for the emulated UNO")
    parser.add_argument("--tcp-port", type=int, default=DEFAULT_TCP_PORT,
                        help=f"TCP port to listen on (default {DEFAULT_TCP_PORT}; 0 = any free port)")
    parser.add_argument("--bind", default="127.0.0.1",
                        help="loopback address to listen on: 127.0.0.1 (default), ::1 or localhost. Other "
                             "addresses are refused (RFC 2217 has no password): use an SSH tunnel.")
    args = parser.parse_args(argv)
    if not 0 <= args.tcp_port < 65536:
        parser.error(f"--tcp-port must be 0..65535, got {args.tcp_port}")
    try:
        token = check_token_text(os.environ[TOKEN_ENV]) if os.environ.get(TOKEN_ENV) else new_token()
    except ValueError as exc:
        parser.error(f"{TOKEN_ENV}: {exc}")
    if not is_loopback(args.bind):
        parser.error(f"--bind must be a loopback address (127.0.0.1, ::1, localhost), got {args.bind!r}: "
                     f"anyone reaching another address could move the arm. Use an SSH tunnel ({GUIDE}).")

    board = None
    port = args.port
    if port == "emulated":
        from umirobot_edu.arms.firmware.emulator import EmulatedBoard

        try:
            board = EmulatedBoard()
        except Exception as exc:
            print(f"umirobot-edu {command}: cannot start the emulated UNO: {exc}", file=sys.stderr)
            return 1
        port = board.port
    # before the server exists: a SIGTERM right after "serving" must stop it cleanly
    previous = signal.signal(signal.SIGTERM, _raise_terminate)
    server = None
    try:
        server = ShareServer(port, tcp_port=args.tcp_port, bind=args.bind, token=token)
        print(f"serving {args.port} on {server.url} (one client at a time, with the token); "
              f"connect with connect('{server.bare_url}', token='{server.token}'); keep the token to yourself; "
              f"from another computer: an SSH tunnel, see {GUIDE}; Ctrl-C to stop", flush=True)
        server.start()
        while not server.wait(0.5):
            pass
    except OSError as exc:
        print(f"umirobot-edu {command}: {exc}", file=sys.stderr)
        return 1
    except (KeyboardInterrupt, _Terminate):
        pass
    finally:
        signal.signal(signal.SIGTERM, previous)
        if server is not None:
            server.stop()
        if board is not None:
            board.close()
    if server is not None and server.error is not None:
        return 1  # already logged: "share server stopped: ..."
    return 0
