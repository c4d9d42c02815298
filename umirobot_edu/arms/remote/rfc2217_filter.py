"""What a share client may say: a telnet/RFC 2217 stream checked before pyserial sees it.

pyserial's server side (:class:`serial.rfc2217.PortManager`) trusts its
client: a short ``SET-BAUDRATE`` raises ``struct.error``, ``SET-PARITY 9`` a
``KeyError``, an empty ``SET-MODEMSTATE-MASK`` a ``TypeError``. The share
therefore parses the client's bytes itself (RFC 854 telnet, RFC 2217
``COM-PORT-OPTION`` subnegotiations) and hands :meth:`PortManager.filter`
only a re-encoded stream of well-formed pieces:

* data bytes (``IAC IAC`` is a data 0xFF, re-escaped on the way out);
* ``IAC DO/DONT/WILL/WONT option`` (PortManager refuses options it does not know);
* ``IAC SB 44 command value IAC SE`` whose value has the length and range the
  RFC gives that command (table :data:`VALID_VALUES`).

Everything else is dropped: other telnet commands (NOP, AYT, ...),
subnegotiations of other options, unknown COM-PORT-OPTION commands, values of
the wrong length or out of range, an ``IAC`` followed by anything but ``IAC``
or ``SE`` inside a subnegotiation, and a subnegotiation longer than
:data:`MAX_SUBNEGOTIATION_BYTES`. A client that sends more telnet commands
than a real one ever needs (a flood) gets :class:`TelnetFlood`; the share then
drops that client only.
"""
from __future__ import annotations

import time
from typing import Callable

from serial import rfc2217

__all__ = ["TelnetFilter", "TelnetFlood", "VALID_VALUES", "MAX_SUBNEGOTIATION_BYTES", "validate_com_port_option"]

#: COM-PORT-OPTION's longest value is SET-BAUDRATE's 4 bytes; more is garbage.
MAX_SUBNEGOTIATION_BYTES = 16
#: Telnet commands (negotiations + subnegotiations) a client may send in a burst; pyserial's
#: open() sends ~15, and its ``?poll_modem`` mode one per read of a modem line.
FLOOD_BURST = 200
#: ... and per second after the burst.
FLOOD_RATE_HZ = 50.0


def _one_byte(allowed: range) -> Callable[[bytes], bool]:
    return lambda value: len(value) == 1 and value[0] in allowed


def _length(*lengths: int) -> Callable[[bytes], bool]:
    return lambda value: len(value) in lengths


#: COM-PORT-OPTION command (client to server, RFC 2217 section 3) -> check of its value bytes.
VALID_VALUES: dict[int, Callable[[bytes], bool]] = {
    rfc2217.SET_BAUDRATE[0]: _length(4),                    # uint32, network order; 0 = ask
    rfc2217.SET_DATASIZE[0]: lambda v: len(v) == 1 and (v[0] == 0 or 5 <= v[0] <= 8),
    rfc2217.SET_PARITY[0]: _one_byte(range(0, 6)),          # 0 ask, 1 none, 2 odd, 3 even, 4 mark, 5 space
    rfc2217.SET_STOPSIZE[0]: _one_byte(range(0, 4)),        # 0 ask, 1 one, 2 two, 3 one and a half
    rfc2217.SET_CONTROL[0]: _one_byte(range(0, 20)),        # 0..19 in the RFC
    rfc2217.NOTIFY_LINESTATE[0]: _length(0, 1),             # pyserial polls with an empty value
    rfc2217.NOTIFY_MODEMSTATE[0]: _length(0, 1),
    rfc2217.FLOWCONTROL_SUSPEND[0]: _length(0),
    rfc2217.FLOWCONTROL_RESUME[0]: _length(0),
    rfc2217.SET_LINESTATE_MASK[0]: _length(1),
    rfc2217.SET_MODEMSTATE_MASK[0]: _length(1),
    rfc2217.PURGE_DATA[0]: _one_byte(range(1, 4)),          # 1 receive, 2 transmit, 3 both
}

_IAC, _SB, _SE = rfc2217.IAC[0], rfc2217.SB[0], rfc2217.SE[0]
_NEGOTIATIONS = {rfc2217.DO[0], rfc2217.DONT[0], rfc2217.WILL[0], rfc2217.WONT[0]}
_COM_PORT_OPTION = rfc2217.COM_PORT_OPTION[0]

# parser states
_DATA, _IAC_SEEN, _NEGOTIATE, _SUB, _SUB_IAC = range(5)


class TelnetFlood(Exception):
    """The client sent telnet commands faster than any real client does."""


def validate_com_port_option(suboption: bytes) -> bool:
    """Whether the bytes between ``IAC SB`` and ``IAC SE`` (unescaped) are a valid client request.

    Parameters
    ----------
    suboption : bytes
        ``44, command, value...`` as RFC 2217 defines them.
    """
    if len(suboption) < 2 or suboption[0] != _COM_PORT_OPTION:
        return False
    check = VALID_VALUES.get(suboption[1])
    return check is not None and check(bytes(suboption[2:]))


class TelnetFilter:
    """Client bytes in, a well-formed telnet stream out (for ``PortManager.filter``).

    Keeps its state between :meth:`feed` calls, so a packet split across TCP
    segments is handled like a whole one.

    Parameters
    ----------
    clock : callable
        Seconds, monotonic (the flood budget refills with it); for tests.

    Attributes
    ----------
    dropped_packets : int
        Telnet commands and subnegotiations that were not passed on.
    """

    def __init__(self, clock: Callable[[], float] = time.monotonic) -> None:
        self._clock = clock
        self._state = _DATA
        self._command = 0
        self._sub = bytearray()
        self._sub_broken = False
        self._budget = float(FLOOD_BURST)
        self._budget_time = clock()
        self.dropped_packets = 0

    def _spend(self) -> None:
        now = self._clock()
        self._budget = min(float(FLOOD_BURST), self._budget + (now - self._budget_time) * FLOOD_RATE_HZ)
        self._budget_time = now
        self._budget -= 1.0
        if self._budget < 0:
            raise TelnetFlood(f"more than {FLOOD_BURST} telnet commands at once (or over {FLOOD_RATE_HZ:g}/s)")

    def feed(self, data: bytes) -> bytes:
        """The well-formed part of ``data``, re-encoded (data 0xFF doubled again).

        Raises
        ------
        TelnetFlood
            If the client sends telnet commands at a rate no real client needs.
        """
        out = bytearray()
        for byte in data:
            state = self._state
            if state == _DATA:
                if byte == _IAC:
                    self._state = _IAC_SEEN
                else:
                    out.append(byte)
            elif state == _IAC_SEEN:
                if byte == _IAC:  # an escaped data byte 0xFF
                    out += rfc2217.IAC_DOUBLED
                    self._state = _DATA
                elif byte == _SB:
                    self._sub.clear()
                    self._sub_broken = False
                    self._state = _SUB
                elif byte in _NEGOTIATIONS:
                    self._command = byte
                    self._state = _NEGOTIATE
                else:  # NOP, AYT, a stray SE, ...: nothing the share needs
                    self._drop()
                    self._state = _DATA
            elif state == _NEGOTIATE:
                self._spend()
                out += bytes((_IAC, self._command, byte))
                self._state = _DATA
            elif state == _SUB:
                if byte == _IAC:
                    self._state = _SUB_IAC
                else:
                    self._sub_append(byte)
            else:  # _SUB_IAC
                if byte == _IAC:
                    self._sub_append(_IAC)
                    self._state = _SUB
                elif byte == _SE:
                    out += self._finish_subnegotiation()
                    self._state = _DATA
                elif byte == _SB:  # a new subnegotiation: the unfinished one is dropped
                    self._drop()
                    self._sub.clear()
                    self._sub_broken = False
                    self._state = _SUB
                else:
                    # RFC 854: inside SB only IAC IAC and IAC SE are defined; the packet is
                    # broken, and dropped at its IAC SE
                    self._sub_broken = True
                    self._state = _SUB
        return bytes(out)

    def _sub_append(self, byte: int) -> None:
        if len(self._sub) < MAX_SUBNEGOTIATION_BYTES:
            self._sub.append(byte)
        else:
            self._sub_broken = True

    def _finish_subnegotiation(self) -> bytes:
        self._spend()
        suboption = bytes(self._sub)
        self._sub.clear()
        if self._sub_broken or not validate_com_port_option(suboption):
            self._drop()
            return b""
        return rfc2217.IAC + rfc2217.SB + suboption.replace(rfc2217.IAC, rfc2217.IAC_DOUBLED) + rfc2217.IAC + rfc2217.SE

    def _drop(self) -> None:
        self.dropped_packets += 1
