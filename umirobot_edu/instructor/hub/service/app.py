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
    :mod:`.challenge`.
``POST /api/feedback/ASSIGNMENT/USER`` (hub admins only), ``GET /api/feedback`` (the caller's own)
    feedback returned to students: :mod:`.feedback`.

Storage is :class:`.store.Store`.

**Fair to every student.** Each user has quotas (:mod:`.quotas`: attempts per
minute, uploads and upload bytes per hour, bytes kept, requests at once); a
request over one gets **429** with a message naming the limit and a
``Retry-After``, before its body is looked at. The store's work (disk, the
notebook check of an upload) runs in a pool of threads, never on the event
loop, so one student's slow request or flood never holds another's; the
per-user limit of requests at once keeps a flood from taking every thread.
An attempt's body is at most :data:`.handlers.MAX_ATTEMPT_BODY` bytes (else 413).
The handlers' base (the caller, the quotas, JSON) is :mod:`.handlers`.
"""
from __future__ import annotations

import argparse
import logging
import os
import sys
from concurrent.futures import ThreadPoolExecutor
from pathlib import Path

from jupyterhub.services.auth import HubAuth
from tornado import ioloop, web

from umirobot_edu.instructor.hub.service import feedback
from umirobot_edu.instructor.hub.quotas import QuotaExceeded, Quotas
from umirobot_edu.instructor.hub.service.challenge import challenge_routes
from umirobot_edu.instructor.hub.service.handlers import BoundedBody, Limits, ServiceHandler
from umirobot_edu.instructor.hub.service.store import DEFAULT_MAX_UPLOAD_BYTES, SERVICE_NAME, Store, prepare_notebook_check

log = logging.getLogger(SERVICE_NAME)

#: threads doing the store's work (each user holds at most ``Quotas.in_flight`` of them)
DEFAULT_WORKERS = 8


class AttemptsHandler(BoundedBody):
    def admit(self) -> None:
        self.limits.attempts.take(self.user_name)

    async def post(self):
        self.check_quota()
        if self._size > self.limit:
            raise web.HTTPError(413, f"the attempt is {self._size} bytes; at most {self.limit} expected "
                                     '({"quiz": ..., "question": ..., "choices": [...]})')
        self.request.body = self.body
        await self.run(self.store.record_attempt, self.user_name, self.body_json(), status=201)


class ResponsesHandler(ServiceHandler):
    async def get(self):
        self.require_admin()
        await self.run(lambda: {"signer": "server", "responses": self.store.all_responses()})


class AssignmentHandler(BoundedBody):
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
        (rf"{prefix}{feedback.ROUTE}", feedback.FeedbackHandler, args),  # see that module
        *challenge_routes(prefix, args),  # the challenge and the survey: see that module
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
