"""The share's token: only whoever started ``umirobot-edu share`` (or was told its token) drives the arm.

RFC 2217 has no password, and through an SSH tunnel the forwarded port sits on
a machine's loopback, where every user of a shared machine (a lab PC, a
JupyterHub, a relay) can open it. So the share prints a random token when it
starts, and a client must present it before anything else reaches the arm:
its first data line (after the telnet negotiation, which only reads the
port's fixed settings) is ``UMIROBOT-TOKEN <token>``. A client without it, or
with a wrong one, receives one ``DENIED: ...`` line and is disconnected; the
next client is served at once.

Clients pass it in the URL, ``rfc2217://127.0.0.1:2217?token=...``, or as
``connect("rfc2217://127.0.0.1:2217", token=...)``. Any other RFC 2217 client
(plain pyserial) writes :func:`token_line` first thing after opening.
"""
from __future__ import annotations

import hmac
import secrets
import urllib.parse

__all__ = ["TOKEN_PREFIX", "DENIED_MESSAGE", "MAX_TOKEN_LINE_BYTES", "new_token", "check_token_text",
           "token_line", "split_token", "with_token", "TokenCheck", "TokenRefused"]

TOKEN_PREFIX = b"UMIROBOT-TOKEN "
DENIED_MESSAGE = (b"\r\nDENIED: this umirobot-edu share needs its token; open "
                  b"'rfc2217://HOST:PORT?token=...' with the token `umirobot-edu share` printed.\r\n")
#: A token line is the prefix, a token of at most 64 characters and "\n".
MAX_TOKEN_LINE_BYTES = len(TOKEN_PREFIX) + 65
_TOKEN_CHARS = frozenset("ABCDEFGHIJKLMNOPQRSTUVWXYZabcdefghijklmnopqrstuvwxyz0123456789-_")


class TokenRefused(Exception):
    """A client's first line was not the share's token (the share drops that client only)."""


def new_token() -> str:
    """A fresh random token (128 bits, URL-safe)."""
    return secrets.token_urlsafe(16)


def check_token_text(token: str) -> str:
    """``token`` if it is 8..64 URL-safe characters (letters, digits, ``-``, ``_``).

    Raises
    ------
    ValueError
        Naming what was wrong and what is expected.
    """
    if not isinstance(token, str):
        raise ValueError(f"a share token is a string, got {type(token).__name__}")
    if not 8 <= len(token) <= 64 or not set(token) <= _TOKEN_CHARS:
        raise ValueError("a share token is 8 to 64 letters, digits, '-' or '_' (as `umirobot-edu share` prints "
                         f"it), got {len(token)} characters{'' if set(token) <= _TOKEN_CHARS else ' with others'}")
    return token


def token_line(token: str, prefix: bytes = TOKEN_PREFIX) -> bytes:
    """The line a client sends first: ``UMIROBOT-TOKEN <token>\\n`` (a probe: ``UMIROBOT-PROBE <token>\\n``)."""
    return prefix + check_token_text(token).encode("ascii") + b"\n"


def split_token(url: str) -> tuple[str, str | None]:
    """``rfc2217://h:p?token=T&x`` -> ``("rfc2217://h:p?x", "T")``; ``(url, None)`` without a token.

    pyserial refuses options it does not know, so the token is taken out
    before the URL reaches it.
    """
    parts = urllib.parse.urlsplit(str(url))
    if not parts.query:
        return str(url), None
    pairs = urllib.parse.parse_qsl(parts.query, keep_blank_values=True)
    tokens = [value for key, value in pairs if key == "token"]
    if not tokens:
        return str(url), None
    if len(tokens) > 1:
        raise ValueError(f"the URL gives the share token {len(tokens)} times; give it once")
    rest = "&".join(key if value == "" else f"{key}={value}" for key, value in pairs if key != "token")
    return urllib.parse.urlunsplit(parts._replace(query=rest)), check_token_text(tokens[0])


def with_token(url: str, token: str) -> str:
    """``url`` with ``?token=...`` (replacing one already there)."""
    bare, _ = split_token(url)
    parts = urllib.parse.urlsplit(bare)
    query = f"token={check_token_text(token)}" + (f"&{parts.query}" if parts.query else "")
    return urllib.parse.urlunsplit(parts._replace(query=query))


class TokenCheck:
    """The server's side: a client's first data bytes -> accepted (with what followed) or refused.

    Parameters
    ----------
    token : str
        The share's token.
    prefix : bytes
        What the line starts with: :data:`TOKEN_PREFIX` for an RFC 2217 client,
        ``UMIROBOT-PROBE `` for a round-trip probe
        (:data:`~umirobot_edu.arms.remote.round_trip.PROBE_PREFIX`).
    """

    def __init__(self, token: str, prefix: bytes = TOKEN_PREFIX) -> None:
        self._prefix = prefix
        self._expected = token_line(token, prefix)
        self._buffer = bytearray()
        self.accepted = False

    def feed(self, data: bytes) -> bytes | None:
        """``None`` while the first line is incomplete; once it is the token, the bytes after it.

        Raises
        ------
        TokenRefused
            If the first line is not the token line (or grows too long to be one).
        """
        self._buffer += data
        end = self._buffer.find(b"\n")
        if end < 0:
            if len(self._buffer) > len(self._prefix) + 65:
                raise TokenRefused("sent no token line")
            return None
        line = bytes(self._buffer[: end + 1]).replace(b"\r\n", b"\n")
        rest = bytes(self._buffer[end + 1:])
        self._buffer.clear()
        # constant time: the comparison does not tell how much of a guess was right
        if not hmac.compare_digest(line, self._expected):
            raise TokenRefused("presented no token" if not line.startswith(self._prefix) else "presented a wrong token")
        self.accepted = True
        return rest
