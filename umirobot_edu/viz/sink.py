"""Where the viewer's drawing goes: the command-sink interface.

A :class:`~umirobot_edu.viz.viewer.Viewer` builds meshcat's own command
objects (``meshcat.commands.SetObject``, ``SetTransform``, ``SetProperty``,
``Delete``, ``SetAnimation``) and hands each frame's list to a
:class:`CommandSink`. The sink is the transport: the meshcat server process
(:class:`~umirobot_edu.viz.server.MeshcatServer`) is one; a notebook
widget channel or a log kept in memory (:class:`CommandLog`) are others. The
interface knows nothing of zmq or sockets, so a new transport only has to
implement :meth:`CommandSink.send` and :meth:`CommandSink.close`.

What crosses is meshcat's own vocabulary: every command has ``.lower()``,
returning the plain dict (``type``, ``path``, ...) that meshcat's browser
viewer decodes after msgpack.
"""
from __future__ import annotations

import threading
from abc import ABC, abstractmethod
from typing import Any, Protocol, Sequence


class ViewerError(RuntimeError):
    """The viewer or its command sink cannot do what was asked (closed, stopped, timed out)."""


class MeshcatCommand(Protocol):
    """What a sink receives: a meshcat command object (``meshcat.commands.*``)."""

    def lower(self) -> dict[str, Any]:
        """The plain dict meshcat's browser viewer decodes (``type``, ``path``, ...)."""


class CommandSink(ABC):
    """A transport for meshcat commands.

    Subclasses implement :meth:`send` and :meth:`close`. A sink that keeps a
    copy of the scene may also implement :meth:`scene_html` (the static
    export); the default says it cannot.
    """

    @abstractmethod
    def send(self, commands: Sequence[MeshcatCommand]) -> None:
        """Deliver ``commands`` (one frame's worth) together and in order.

        Raises
        ------
        ViewerError
            If the sink is closed or the transport failed.
        """

    @abstractmethod
    def close(self) -> None:
        """Release the transport; sending afterwards raises :class:`ViewerError`. Safe to call twice."""

    def send_frame(self, transforms: Sequence[tuple[str, Any]], commands: Sequence[MeshcatCommand] = ()) -> None:
        """Deliver one frame: ``transforms`` ((path, 4x4) of the nodes that moved), then ``commands``, as one message.

        The default sends them as ``set_transform`` commands in one :meth:`send`.
        """
        from .drawing import set_transform

        self.send([set_transform(path, T) for path, T in transforms] + list(commands))

    def check(self) -> None:
        """Raise :class:`ViewerError` if this sink can no longer deliver (closed, its process gone); cheap."""

    def scene_html(self) -> str:
        """A self-contained HTML page of the scene drawn so far, if this sink keeps one."""
        raise ViewerError(f"{type(self).__name__} keeps no copy of the scene, so it cannot export a static page")


class CommandLog(CommandSink):
    """A sink that keeps every lowered command in memory (``log.commands``), for tests and scripts.

    Parameters
    ----------
    max_commands : int, optional
        Keep only the newest ``max_commands`` (all by default).
    """

    def __init__(self, max_commands: int | None = None):
        if max_commands is not None and int(max_commands) < 1:
            raise ValueError(f"max_commands must be a positive number of commands or None, got {max_commands}")
        self.max_commands = None if max_commands is None else int(max_commands)
        self.commands: list[dict[str, Any]] = []
        self.sends = 0
        self._closed = False
        self._lock = threading.Lock()

    def send(self, commands: Sequence[MeshcatCommand]) -> None:
        lowered = [c.lower() for c in commands]
        with self._lock:
            if self._closed:
                raise ViewerError("this CommandLog is closed")
            self.sends += 1
            self.commands += lowered
            if self.max_commands is not None and len(self.commands) > self.max_commands:
                del self.commands[: len(self.commands) - self.max_commands]

    def check(self) -> None:
        if self._closed:
            raise ViewerError("this CommandLog is closed")

    def close(self) -> None:
        self._closed = True

    @property
    def closed(self) -> bool:
        return self._closed
