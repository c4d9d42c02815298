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

Storage is :class:`.service_store.Store`.
"""
from __future__ import annotations

import argparse
import json
import logging
import os
import sys
from pathlib import Path

from jupyterhub.services.auth import HubAuth, HubAuthenticated, UserNotAllowed
from tornado import ioloop, web

from umirobot_edu.instructor.hub.service_store import DEFAULT_MAX_UPLOAD_BYTES, SERVICE_NAME, RequestError, Store

log = logging.getLogger(SERVICE_NAME)


class _Handler(HubAuthenticated, web.RequestHandler):
    """Identify the caller by their hub token before anything else; answer JSON."""

    def initialize(self, store: Store, hub_auth: HubAuth):
        self.store = store
        self.hub_auth = hub_auth
        self.hub_user: dict | None = None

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
        exc = kwargs.get("exc_info", (None, None))[1]
        message = getattr(exc, "log_message", None) or self._reason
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

    def run(self, action, *args, status: int = 200):
        try:
            self.write_json(action(*args), status)
        except RequestError as exc:
            raise web.HTTPError(exc.status, str(exc)) from None


class AttemptsHandler(_Handler):
    def post(self):
        self.run(self.store.record_attempt, self.user_name, self.body_json(), status=201)


class ResponsesHandler(_Handler):
    def get(self):
        self.require_admin()
        self.write_json({"signer": "server", "responses": self.store.all_responses()})


@web.stream_request_body
class AssignmentHandler(_Handler):
    """Uploads are streamed: past the limit the rest is read and dropped, then 413 is answered."""

    async def prepare(self):
        self._chunks: list[bytes] = []
        self._size = 0
        await super().prepare()

    def data_received(self, chunk: bytes):
        self._size += len(chunk)
        if self._size <= self.store.max_upload_bytes:
            self._chunks.append(chunk)

    def post(self, assignment: str):
        if self._size > self.store.max_upload_bytes:
            raise web.HTTPError(413, f"the upload is {self._size} bytes; at most {self.store.max_upload_bytes} "
                                     "accepted (clear large outputs, then submit again)")
        self.run(self.store.save_upload, self.user_name, assignment, b"".join(self._chunks), status=201)

    def get(self, assignment: str):
        self.require_admin()
        self.run(lambda: {"assignment": assignment, "due": _iso(self.store.due.get(assignment)),
                          "submissions": self.store.latest_uploads(assignment)})


def _iso(when):
    return when.isoformat() if when else None


def make_app(store: Store, prefix: str = f"/services/{SERVICE_NAME}/", hub_auth: HubAuth | None = None):
    """The tornado application of ``store`` under ``prefix`` (the service's proxy prefix)."""
    args = {"store": store, "hub_auth": hub_auth or HubAuth()}
    prefix = "/" + prefix.strip("/") + "/"
    # the hub's limit on uploads (it answers 413) is ours; tornado's own limit only stops the absurd
    return web.Application([
        (rf"{prefix}api/attempts", AttemptsHandler, args),
        (rf"{prefix}api/responses", ResponsesHandler, args),
        (rf"{prefix}api/assignments/([A-Za-z0-9_.-]+)", AssignmentHandler, args),
    ], max_body_size=max(4 * store.max_upload_bytes, 64_000_000))


def main(argv: list[str] | None = None) -> int:
    """Run the service (JupyterHub starts it with the environment of a managed service)."""
    parser = argparse.ArgumentParser(prog="python -m umirobot_edu.instructor.hub.service",
                                     description="The course's quiz and assignment service for JupyterHub.")
    parser.add_argument("--course", type=Path, required=True,
                        help="the instructor's course folder (its quizzes/ hold the answer keys)")
    parser.add_argument("--data", type=Path, required=True, help="where attempts and uploads are kept")
    parser.add_argument("--port", type=int, required=True, help="the loopback port to listen on")
    parser.add_argument("--due", default="", help="ASSIGNMENT=ISO-TIME[,...]: uploads after it are marked late")
    parser.add_argument("--max-upload-bytes", type=int, default=DEFAULT_MAX_UPLOAD_BYTES)
    args = parser.parse_args(argv)
    logging.basicConfig(level=logging.INFO, format="[umirobot-quiz %(asctime)s] %(message)s", force=True)
    store = Store.from_course(args.data, args.course, args.due, args.max_upload_bytes)
    prefix = os.environ.get("JUPYTERHUB_SERVICE_PREFIX", f"/services/{SERVICE_NAME}/")
    make_app(store, prefix).listen(args.port, address="127.0.0.1")
    log.info("serving %d quiz(zes), %d assignment(s) on 127.0.0.1:%d%s", len(store.quizzes),
             len(store.assignments), args.port, prefix)
    ioloop.IOLoop.current().start()
    return 0


if __name__ == "__main__":  # pragma: no cover
    sys.exit(main())
