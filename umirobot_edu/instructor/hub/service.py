"""``umirobot-quiz``: the hub service that takes quiz attempts and assignment uploads under the hub's identity.

JupyterHub runs it as a managed service on loopback (registered by
:func:`.config.configure`); the proxy routes ``/services/umirobot-quiz/`` to it.
Every request carries a hub token (``Authorization: token ...``: the user's own,
or ``$JUPYTERHUB_API_TOKEN`` of their server), which :class:`HubAuth` checks with
the hub. So the student of an attempt or an upload is the token's hub user,
never a name in the body, and its time is this server's clock.

API (below ``/services/umirobot-quiz``):

``POST /api/attempts``
    ``{"quiz": "02_servo_motors", "question": "q1", "choices": ["b"]}`` -> right
    or wrong (the service holds the answer key), the explanation once right.
``POST /api/assignments/ASSIGNMENT``
    the notebook as the body -> its log entry (server time, late, file name);
    larger than ``--max-upload-bytes``: 413.
``GET /api/responses``  (hub admins only, else 403)
    every response file, signed by the server (``quiz grade --server-key``).
``GET /api/assignments/ASSIGNMENT``  (hub admins only)
    each student's last upload with its time and late mark.
``/api/challenge...``, ``/api/survey...``
    the challenge's peer ballots, contribution statements and hand-ins, and the anonymous survey:
    :mod:`.service_challenge`.
``POST /api/feedback/ASSIGNMENT/USER`` (hub admins only), ``GET /api/feedback`` (the caller's own)
    feedback returned to students: :mod:`.service_feedback`.

Storage is :class:`.service_store.Store`.

**Fair to every student.** Each user has quotas (:mod:`.quotas`: attempts per
minute, uploads and upload bytes per hour, bytes kept, requests at once); a
request over one gets **429** with a message naming the limit and a
``Retry-After``, before its body is looked at. The store's work (disk, the
notebook check of an upload) runs in a pool of threads, never on the event
loop, so one student's slow request or flood never holds another's; the
per-user limit of requests at once keeps a flood from taking every thread.
An attempt's body is at most :data:`MAX_ATTEMPT_BODY` bytes (else 413).
"""
from __future__ import annotations

import argparse
import json
import logging
import os
import sys
from concurrent.futures import ThreadPoolExecutor
from dataclasses import dataclass, field
from pathlib import Path

from jupyterhub.services.auth import HubAuth, HubAuthenticated, UserNotAllowed
from tornado import ioloop, web

from umirobot_edu.instructor.hub import service_feedback
from umirobot_edu.instructor.hub.service_challenge import challenge_routes
from umirobot_edu.instructor.hub.quotas import InFlight, QuotaExceeded, Quotas, SlidingWindow
from umirobot_edu.instructor.hub.service_store import (DEFAULT_MAX_UPLOAD_BYTES, SERVICE_NAME, RequestError, Store,
                                                       prepare_notebook_check)

log = logging.getLogger(SERVICE_NAME)

#: an attempt is a quiz name, a question id and a few letters: anything larger is not one
MAX_ATTEMPT_BODY = 16_384
#: threads doing the store's work (each user holds at most ``Quotas.in_flight`` of them)
DEFAULT_WORKERS = 8


@dataclass
class Limits:
    """The service's per-user counters, made from :class:`.quotas.Quotas`."""

    quotas: Quotas = field(default_factory=Quotas)

    def __post_init__(self):
        q = self.quotas
        self.attempts = SlidingWindow(q.attempts_per_minute, 60, "quiz attempts", "attempts_per_minute")
        self.uploads = SlidingWindow(q.uploads_per_hour, 3600, "uploads", "uploads_per_hour")
        self.upload_bytes = SlidingWindow(q.upload_bytes_per_hour, 3600, "bytes uploaded", "upload_bytes_per_hour")
        self.in_flight = InFlight(q.in_flight)


class _Handler(HubAuthenticated, web.RequestHandler):
    """Identify the caller by their hub token before anything else; answer JSON."""

    def initialize(self, store: Store, hub_auth: HubAuth, limits: Limits, executor: ThreadPoolExecutor):
        self.store = store
        self.hub_auth = hub_auth
        self.limits = limits
        self.executor = executor
        self.hub_user: dict | None = None
        self.over_quota: QuotaExceeded | None = None
        self._entered: str | None = None  # whose in-flight slot this request holds
        self._working = False  # the store's work is running in a thread
        self._closed = False  # the client went away

    def check_xsrf_cookie(self):
        # token-authenticated API: no cookies are used, so cross-site forms cannot ride on them
        return None

    async def prepare(self):
        model = await self.hub_auth.get_user(self, sync=False)
        if not model:
            raise web.HTTPError(403, "a hub token is required (Authorization: token ...)")
        try:
            self.hub_user = self.check_hub_user(model)
        except UserNotAllowed:
            raise web.HTTPError(403, f"{model.get('name')!r} may not use {SERVICE_NAME}") from None
        if self.hub_user.get("kind", "user") != "user":
            raise web.HTTPError(403, "only hub users submit and collect")
        try:
            self.limits.in_flight.enter(self.user_name)
            self._entered = self.user_name
            self.admit()
        except QuotaExceeded as exc:
            self.over_quota = exc
            if not (self.drains_body and self.request.method == "POST"):
                self.refuse(exc)

    #: streamed uploads read (and drop) the body before a refusal is answered, so the client sees it
    drains_body = False

    def admit(self) -> None:
        """Count this request against the caller's quotas (raise :class:`QuotaExceeded` when over one)."""

    def refuse(self, exc: QuotaExceeded) -> None:
        error = web.HTTPError(429, f"too many requests: {exc}")
        error.retry_after_s = exc.retry_after_s  # write_error sets the header (send_error clears them)
        raise error

    def check_quota(self) -> None:
        """Answer 429 now if this request was over a quota when it arrived."""
        if self.over_quota is not None:
            self.refuse(self.over_quota)

    def _leave(self) -> None:
        if self._entered is not None:
            self.limits.in_flight.leave(self._entered)
            self._entered = None

    def on_finish(self):
        self._leave()

    def on_connection_close(self):
        # a client gone while its body streams in never reaches finish(): free its slot here, but
        # not while its work still holds a thread (closing at once must not start more work)
        self._closed = True
        if not self._working:
            self._leave()
        super().on_connection_close()

    async def work(self, action, *args):
        """``action(*args)`` in the worker threads: disk and parsing never block the event loop."""
        self._working = True
        try:
            return await ioloop.IOLoop.current().run_in_executor(self.executor, action, *args)
        finally:
            self._working = False
            if self._closed:
                self._leave()

    @property
    def user_name(self) -> str:
        return self.hub_user["name"]

    def require_admin(self) -> None:
        # the model comes from the hub for this very token; 'admin' is only in it when the token may read it
        if self.hub_user.get("admin") is not True:
            raise web.HTTPError(403, f"{self.user_name!r} is not a hub admin; collecting needs an admin's "
                                     "token (with its owner's full permissions)")

    def write_json(self, data, status: int = 200) -> None:
        self.set_status(status)
        self.set_header("Content-Type", "application/json")
        self.finish(json.dumps(data))

    def write_error(self, status_code: int, **kwargs):
        exc = kwargs.get("exc_info", (None, None, None))[1]
        message = getattr(exc, "log_message", None) or self._reason
        if getattr(exc, "retry_after_s", None):
            self.set_header("Retry-After", str(exc.retry_after_s))
        self.set_header("Content-Type", "application/json")
        self.finish(json.dumps({"status": status_code, "message": message}))

    def body_json(self) -> dict:
        try:
            data = json.loads(self.request.body or b"{}")
        except ValueError:
            raise web.HTTPError(400, "the body must be JSON") from None
        if not isinstance(data, dict):
            raise web.HTTPError(400, "the body must be a JSON object")
        return data

    async def run(self, action, *args, status: int = 200):
        try:
            self.write_json(await self.work(action, *args), status)
        except RequestError as exc:
            raise web.HTTPError(exc.status, str(exc)) from None


@web.stream_request_body
class _BoundedBody(_Handler):
    """A body read in chunks and kept up to :attr:`limit` bytes; the rest is read and dropped.

    A refusal (429) is answered once the body is read: a client still sending
    would otherwise see its connection closed instead of the reason.
    """

    drains_body = True

    async def prepare(self):
        self._chunks: list[bytes] = []
        self._size = 0
        await super().prepare()

    @property
    def limit(self) -> int:
        return MAX_ATTEMPT_BODY

    def data_received(self, chunk: bytes):
        self._size += len(chunk)
        # a body that will be refused (429, 413) is counted, not kept
        if self._size <= self.limit and self.over_quota is None:
            self._chunks.append(chunk)

    @property
    def body(self) -> bytes:
        return b"".join(self._chunks)


class AttemptsHandler(_BoundedBody):
    def admit(self) -> None:
        self.limits.attempts.take(self.user_name)

    async def post(self):
        self.check_quota()
        if self._size > self.limit:
            raise web.HTTPError(413, f"the attempt is {self._size} bytes; at most {self.limit} expected "
                                     '({"quiz": ..., "question": ..., "choices": [...]})')
        self.request.body = self.body
        await self.run(self.store.record_attempt, self.user_name, self.body_json(), status=201)


class ResponsesHandler(_Handler):
    async def get(self):
        self.require_admin()
        await self.run(lambda: {"signer": "server", "responses": self.store.all_responses()})


class AssignmentHandler(_BoundedBody):
    """Uploads are streamed: past the limit the rest is read and dropped, then 413 is answered.

    The quotas are counted when the request arrives (its declared length).
    """

    @property
    def limit(self) -> int:
        return self.store.max_upload_bytes

    def admit(self) -> None:
        if self.request.method != "POST":
            return
        # tornado has checked Content-Length; a chunked body (none declared) counts as the largest allowed
        declared = int(self.request.headers.get("Content-Length") or self.store.max_upload_bytes)
        counted = self.limits.uploads.take(self.user_name)
        try:
            self.limits.upload_bytes.take(self.user_name, min(declared, self.store.max_upload_bytes + 1))
        except QuotaExceeded:
            # an upload refused here does not count towards the number either: nothing was read
            self.limits.uploads.give_back(self.user_name, counted)
            raise

    async def post(self, assignment: str):
        self.check_quota()
        if self._size > self.store.max_upload_bytes:
            raise web.HTTPError(413, f"the upload is {self._size} bytes; at most {self.store.max_upload_bytes} "
                                     "accepted (clear large outputs, then submit again)")
        await self.run(self.store.save_upload, self.user_name, assignment, self.body, status=201)

    async def get(self, assignment: str):
        self.require_admin()
        await self.run(lambda: {"assignment": assignment, "due": _iso(self.store.due.get(assignment)),
                                "submissions": self.store.latest_uploads(assignment)})


def _iso(when):
    return when.isoformat() if when else None


def make_app(store: Store, prefix: str = f"/services/{SERVICE_NAME}/", hub_auth: HubAuth | None = None,
             workers: int = DEFAULT_WORKERS):
    """The tornado application of ``store`` under ``prefix`` (the service's proxy prefix).

    The quotas are ``store.quotas``; ``workers`` threads do the store's work.
    """
    executor = ThreadPoolExecutor(max_workers=workers, thread_name_prefix=SERVICE_NAME)
    # now, in the background, rather than during the first upload while others wait (see its docstring)
    executor.submit(prepare_notebook_check).add_done_callback(
        lambda done: done.exception() and log.error("the notebook check cannot load: %s", done.exception()))
    args = {"store": store, "hub_auth": hub_auth or HubAuth(), "limits": Limits(store.quotas), "executor": executor}
    prefix = "/" + prefix.strip("/") + "/"
    # the hub's limit on uploads (it answers 413) is ours; tornado's own limit only stops the absurd
    return web.Application([
        (rf"{prefix}api/attempts", AttemptsHandler, args),
        (rf"{prefix}api/responses", ResponsesHandler, args),
        (rf"{prefix}api/assignments/([A-Za-z0-9_.-]+)", AssignmentHandler, args),
        (rf"{prefix}{service_feedback.ROUTE}", service_feedback.FeedbackHandler, args),  # see that module
        *challenge_routes(prefix, args, _Handler, _BoundedBody),  # the challenge and the survey: see that module
    ], max_body_size=max(4 * store.max_upload_bytes, 64_000_000))


def main(argv: list[str] | None = None) -> int:
    """Run the service (JupyterHub starts it with the environment of a managed service)."""
    parser = argparse.ArgumentParser(prog="python -m umirobot_edu.instructor.hub.service",
                                     description="The course's quiz and assignment service for JupyterHub.")
    parser.add_argument("--course", type=Path, required=True,
                        help="the instructor's course folder (its quizzes/ hold the answer keys)")
    parser.add_argument("--data", type=Path, required=True, help="where attempts and uploads are kept")
    parser.add_argument("--port", type=int, required=True, help="the loopback port to listen on")
    parser.add_argument("--course-file", type=Path, default=None,
                        help="the course file of the challenge's teams and the survey (default COURSE/course.toml)")
    parser.add_argument("--due", default="", help="ASSIGNMENT=ISO-TIME[,...]: uploads after it are marked late")
    parser.add_argument("--max-upload-bytes", type=int, default=DEFAULT_MAX_UPLOAD_BYTES)
    parser.add_argument("--quotas", default="", help="per-user limits, NAME=N[,...] (0: none); names and "
                        f"defaults: {Quotas().describe()}")
    parser.add_argument("--workers", type=int, default=DEFAULT_WORKERS,
                        help=f"threads doing the store's work (default {DEFAULT_WORKERS}; keep it above in_flight)")
    args = parser.parse_args(argv)
    if args.workers < 1:
        parser.error(f"--workers {args.workers}: expected a whole number >= 1")
    try:
        quotas = Quotas.parse(args.quotas)
    except ValueError as exc:
        parser.error(str(exc))
    logging.basicConfig(level=logging.INFO, format="[umirobot-quiz %(asctime)s] %(message)s", force=True)
    store = Store.from_course(args.data, args.course, args.due, args.max_upload_bytes, quotas, args.course_file)
    prefix = os.environ.get("JUPYTERHUB_SERVICE_PREFIX", f"/services/{SERVICE_NAME}/")
    make_app(store, prefix, workers=args.workers).listen(args.port, address="127.0.0.1")
    log.info("serving %d quiz(zes), %d assignment(s) on 127.0.0.1:%d%s; quotas per user: %s", len(store.quizzes),
             len(store.assignments), args.port, prefix, quotas.describe())
    ioloop.IOLoop.current().start()
    return 0


if __name__ == "__main__":  # pragma: no cover
    sys.exit(main())
