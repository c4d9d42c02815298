"""Processes read from Linux ``/proc``: the demo hub leaves none behind; a saved pid is checked before use."""
from __future__ import annotations

import os
import signal
import time
from pathlib import Path


def _stat(pid: int) -> tuple[int, int] | None:
    """(parent pid, start time in clock ticks) of ``pid``, or ``None`` if it is gone."""
    try:
        text = Path(f"/proc/{pid}/stat").read_text()
    except OSError:
        return None
    fields = text[text.rindex(")") + 2:].split()  # the name may hold spaces and parentheses
    return int(fields[1]), int(fields[19])


def start_time(pid: int) -> int | None:
    """When ``pid`` started (clock ticks after boot), or ``None`` if there is no such process.

    A pid and its start time name one process: a pid alone may be another's by now.
    """
    info = _stat(pid)
    return info[1] if info else None


def descendants(root: int) -> dict[int, int]:
    """Every descendant of ``root`` now, as pid -> start time (to tell a reused pid apart)."""
    parents: dict[int, list[int]] = {}
    starts: dict[int, int] = {}
    for entry in os.listdir("/proc"):
        if entry.isdigit():
            info = _stat(int(entry))
            if info:
                parents.setdefault(info[0], []).append(int(entry))
                starts[int(entry)] = info[1]
    found, todo = {}, [root]
    while todo:
        for child in parents.get(todo.pop(), []):
            if child not in found:
                found[child] = starts[child]
                todo.append(child)
    return found


def alive(processes: dict[int, int]) -> list[int]:
    """Those of ``processes`` (pid -> start time) still running (zombies count as gone)."""
    left = []
    for pid, start in processes.items():
        info = _stat(pid)
        if info and info[1] == start:
            try:
                state = Path(f"/proc/{pid}/stat").read_text().rsplit(")", 1)[1].split()[0]
            except OSError:
                continue
            if state != "Z":
                left.append(pid)
    return left


def kill_all(processes: dict[int, int], wait_s: float = 5.0) -> list[int]:
    """SIGKILL what is left of ``processes``; return the pids that were still running."""
    left = alive(processes)
    for pid in left:
        try:
            os.kill(pid, signal.SIGKILL)
        except (ProcessLookupError, PermissionError):
            pass
    deadline = time.monotonic() + wait_s
    while alive(processes) and time.monotonic() < deadline:
        time.sleep(0.05)
    return left
