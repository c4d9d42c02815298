"""The ``umirobot-quiz`` service's feedback: the instructor publishes it per student, each student reads only their own.

API (below ``/services/umirobot-quiz``), registered by one line of :func:`.app.make_app`:

``POST /api/feedback/ASSIGNMENT/USER``  (hub admins only, else 403)
    the feedback's Markdown as the body (UTF-8, at most :data:`MAX_FEEDBACK_BYTES`)
    -> its entry (``version``, ``time``, ``sha256``), 201. A text equal to the
    last version published for that student and assignment stores nothing and
    answers that version (``"unchanged": true``, 200), so publishing again is harmless.
``GET /api/feedback``
    every version published for the caller, the hub user of the token, in order:
    ``{"student": USER, "feedback": [{"assignment", "version", "time", "text", ...}]}``.
    There is no way to name another user: an admin's call returns the admin's own.

On disk, beside the service's attempts and uploads (:mod:`.store`)::

    feedback/ASSIGNMENT/STUDENT/log.jsonl   one line per version: time, bytes, sha256, file, who published it
    feedback/ASSIGNMENT/STUDENT/NNNN.md     each version, never rewritten

``STUDENT`` is :func:`~umirobot_edu.course.quiz.keys.file_stem` of the hub name,
as for uploads; ``ASSIGNMENT`` must be one of the course's assignments (404 otherwise).

The handler is a :class:`.handlers.ServiceHandler`, like the service's
others: it identifies the caller with the hub and holds one of the caller's
in-flight places (the ``in_flight`` quota) while its disk work runs in the
service's threads.
"""
from __future__ import annotations

import hashlib
import json
import threading
from collections import defaultdict
from datetime import datetime, timezone
from pathlib import Path

from tornado import web

from umirobot_edu.course.quiz.keys import file_stem
from umirobot_edu.course.safe_files import write_atomic
from umirobot_edu.instructor.hub.service.handlers import ServiceHandler
from umirobot_edu.instructor.hub.service.store import RequestError

__all__ = ["MAX_FEEDBACK_BYTES", "ROUTE", "FeedbackStore", "FeedbackHandler"]

#: a feedback file is a page of Markdown (the grader's are a few kB); anything larger is refused with 413
MAX_FEEDBACK_BYTES = 1_000_000
#: the route, below the service's prefix: ``api/feedback`` (GET) and ``api/feedback/ASSIGNMENT/USER`` (POST)
ROUTE = r"api/feedback(?:/([A-Za-z0-9_.-]+)/([^/]+))?"


class FeedbackError(RequestError):
    """A feedback request the store refuses; ``status`` is the HTTP status (answered as the store's others)."""


class FeedbackStore:
    """The feedback under ``data_dir/feedback`` for the course's ``assignments`` (see the module docstring)."""

    def __init__(self, data_dir: Path, assignments):
        self.root = Path(data_dir) / "feedback"
        self.assignments = set(assignments)
        self._locks: dict[str, threading.Lock] = defaultdict(threading.Lock)
        self._locks_lock = threading.Lock()

    @classmethod
    def of(cls, store) -> "FeedbackStore":
        """The one feedback store beside the service's ``store`` (its locks are shared by every request)."""
        key = (Path(store.data_dir).resolve(), frozenset(store.assignments))
        with _OPEN_LOCK:
            if key not in _OPEN:
                _OPEN[key] = cls(store.data_dir, store.assignments)
            return _OPEN[key]

    def _lock(self, key: str) -> threading.Lock:
        with self._locks_lock:
            return self._locks[key]

    def _folder(self, assignment: str, user: str) -> Path:
        if assignment not in self.assignments:
            raise FeedbackError(404, f"no assignment {assignment!r} on this hub; known: {sorted(self.assignments)}")
        try:
            stem = file_stem(user)
        except ValueError as exc:
            raise FeedbackError(400, f"user {user!r}: {exc}") from None
        return self.root / assignment / stem

    @staticmethod
    def _entries(log: Path) -> list[dict]:
        return [json.loads(line) for line in log.read_text(encoding="utf-8").splitlines()] if log.is_file() else []

    def publish(self, admin: str, assignment: str, user: str, data: bytes) -> tuple[dict, bool]:
        """Keep ``data`` as the next version of ``user``'s feedback on ``assignment``; ``(entry, stored)``."""
        if len(data) > MAX_FEEDBACK_BYTES:
            raise FeedbackError(413, f"the feedback is {len(data)} bytes; at most {MAX_FEEDBACK_BYTES} accepted")
        try:
            data.decode("utf-8")
        except UnicodeDecodeError:
            raise FeedbackError(400, "the feedback must be UTF-8 text (the grader's Markdown file)") from None
        folder = self._folder(assignment, user)
        digest = hashlib.sha256(data).hexdigest()
        with self._lock(str(folder)):
            log = folder / "log.jsonl"
            entries = self._entries(log)
            if entries and entries[-1]["sha256"] == digest:
                return dict(entries[-1], unchanged=True), False
            version = len(entries) + 1
            entry = {"student": user, "assignment": assignment, "version": version, "file": f"{version:04d}.md",
                     "time": datetime.now(timezone.utc).isoformat(timespec="seconds"), "bytes": len(data),
                     "sha256": digest, "by": admin}
            folder.mkdir(parents=True, exist_ok=True)
            target = folder / entry["file"]
            if target.exists():  # a version the log lost (a crash between the two writes): kept, never replaced
                target.rename(target.with_name(f"{target.name}.orphan-{entry['time'].replace(':', '')}"))
            write_atomic(target, data)
            with open(log, "a", encoding="utf-8") as fh:  # the version counts once its file is whole
                fh.write(json.dumps(entry) + "\n")
        return entry, True

    def own(self, user: str) -> list[dict]:
        """Every version published for ``user``, by assignment then version, each with its ``text``."""
        stem = file_stem(user)
        found = []
        for log in sorted(self.root.glob(f"*/{stem}/log.jsonl")) if self.root.is_dir() else []:
            with self._lock(str(log.parent)):
                for entry in self._entries(log):
                    found.append(dict(entry, text=(log.parent / entry["file"]).read_text(encoding="utf-8")))
        return found


#: the feedback stores of this process, by data folder and assignments (a service has one)
_OPEN: dict[tuple, FeedbackStore] = {}
_OPEN_LOCK = threading.Lock()


class FeedbackHandler(ServiceHandler):
    """``api/feedback``: POST by hub admins for one student, GET by anyone for themselves only."""

    def initialize(self, store, **shared):  # the routes' shared arguments
        super().initialize(store, **shared)
        self.feedback = FeedbackStore.of(store)

    async def get(self, assignment: str | None = None, user: str | None = None):
        if assignment is not None:
            raise web.HTTPError(405, "GET api/feedback (your own feedback); api/feedback/ASSIGNMENT/USER is "
                                     "for publishing (POST, hub admins)")
        name = self.user_name
        await self.run(lambda: {"student": name, "feedback": self.feedback.own(name)})

    async def post(self, assignment: str | None = None, user: str | None = None):
        if assignment is None:
            raise web.HTTPError(405, "POST api/feedback/ASSIGNMENT/USER publishes one student's feedback")
        if self.hub_user.get("admin") is not True:
            raise web.HTTPError(403, f"{self.user_name!r} is not a hub admin; publishing feedback needs an "
                                     "admin's token")
        try:
            entry, stored = await self.work(self.feedback.publish, self.user_name, assignment, user,
                                            self.request.body)
        except RequestError as exc:
            raise web.HTTPError(exc.status, str(exc)) from None
        self.write_json(entry, 201 if stored else 200)  # 200: the same text again, nothing stored
