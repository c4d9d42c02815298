"""The ``umirobot-quiz`` service's request handlers' base: who is calling, their quotas, JSON in and out.

Every route of the service (:mod:`.app`, :mod:`.feedback`,
:mod:`.challenge`) is a :class:`ServiceHandler`: before anything else it
identifies the caller by their hub token (``Authorization: token ...``, checked
with the hub), refuses tokens of services and users the service does not
allow, and holds one of the caller's in-flight places (the ``in_flight`` quota)
until the answer is sent or the client goes away. The store's work runs in the
service's threads (:meth:`ServiceHandler.work`), never on the event loop. A
:class:`BoundedBody` also reads its body in chunks and keeps at most its
``limit`` bytes. No cookie is used, so there is no cross-site form to guard
against (no XSRF check).
"""
from __future__ import annotations

import json
from concurrent.futures import ThreadPoolExecutor
from dataclasses import dataclass, field

from jupyterhub.services.auth import HubAuth, HubAuthenticated, UserNotAllowed
from tornado import ioloop, web

from umirobot_edu.instructor.hub.quotas import InFlight, QuotaExceeded, Quotas, SlidingWindow
from umirobot_edu.instructor.hub.service.store import SERVICE_NAME, RequestError, Store

__all__ = ["MAX_ATTEMPT_BODY", "Limits", "ServiceHandler", "BoundedBody"]

#: an attempt is a quiz name, a question id and a few letters: anything larger is not one
MAX_ATTEMPT_BODY = 16_384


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


class ServiceHandler(HubAuthenticated, web.RequestHandler):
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
            raise web.HTTPError(403, f"only hub users use {SERVICE_NAME}, not services")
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
class BoundedBody(ServiceHandler):
    """A body read in chunks and kept up to :attr:`limit` bytes; the rest is read and dropped.

    A refusal (429) is answered once the body is read: a client still sending
    would otherwise see its connection closed instead of the reason. A caller
    refused before the body is read (403) is answered with ``Connection: close``
    (the connection is closed, unread body and all).
    """

    drains_body = True
    #: refused before prepare() ended, so before its body was read (a 405 comes before prepare, same thing)
    _refused_unread = True

    async def prepare(self):
        self._chunks: list[bytes] = []
        self._size = 0
        await super().prepare()
        self._refused_unread = False  # admitted: an error from here on comes after the body was read

    def write_error(self, status_code: int, **kwargs):
        if self._refused_unread:
            # tornado closes a connection whose request body it did not read, but it decided on keep-alive
            # before: say so. A client keeping connections alive (configurable-http-proxy does) would
            # otherwise send its next request down the closed one and fail it, with the proxy's 503
            # "socket hang up": a student's answer lost right after someone's refused request
            self.set_header("Connection", "close")
        super().write_error(status_code, **kwargs)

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
