"""Talking to the ``umirobot-quiz`` hub service from a student's server: quiz attempts, the Submit button, feedback.

Standard library only (``urllib``), so the students' environment needs nothing
more. The token is a hub token: in a student's server ``$JUPYTERHUB_API_TOKEN``
(the server's own, it acts only as its owner), for collecting an admin's token
(``/hub/token`` in the browser, then ``export JUPYTERHUB_API_TOKEN=...``).

The service itself and the instructor's collection are the instructor's
(:mod:`umirobot_edu.instructor.hub.service`, :mod:`umirobot_edu.instructor.hub.collect`).
"""
from __future__ import annotations

import json
import os
import urllib.error
import urllib.request
from pathlib import Path

from umirobot_edu.course.safe_files import write_atomic
from umirobot_edu.course.workspace import WORKSPACE

#: the service's name on the hub: its URL is ``HUB_URL/services/umirobot-quiz/``
SERVICE_NAME = "umirobot-quiz"

ENV_SERVICE_URL = "UMIROBOT_QUIZ_SERVICE_URL"
ENV_TOKEN = "JUPYTERHUB_API_TOKEN"
#: where a student's feedback is saved, relative to their home: inside the workspace JupyterLab shows
FEEDBACK_FOLDER = f"{WORKSPACE}/feedback"


class HubServiceError(RuntimeError):
    """The service refused or could not be reached; ``status`` is the HTTP status (0: no answer)."""

    def __init__(self, status: int, message: str):
        super().__init__(message)
        self.status = status


def service_url(hub_url: str | None = None) -> str | None:
    """The service's base URL: ``HUB_URL/services/umirobot-quiz/``, else ``$UMIROBOT_QUIZ_SERVICE_URL``."""
    if hub_url:
        return f"{hub_url.rstrip('/')}/services/{SERVICE_NAME}/"
    return os.environ.get(ENV_SERVICE_URL) or None


def on_hub() -> bool:
    """True in a hub user's server that knows the service (then the widgets submit to it)."""
    return bool(os.environ.get(ENV_TOKEN) and os.environ.get("JUPYTERHUB_SERVICE_PREFIX") and service_url())


def _token(token: str | None) -> str:
    token = token or os.environ.get(ENV_TOKEN)
    if not token:
        raise HubServiceError(0, f"no hub token: set {ENV_TOKEN} (an admin's token from HUB_URL/hub/token "
                                 "for collecting)")
    return token


def request(method: str, path: str, *, hub_url: str | None = None, token: str | None = None,
            body: bytes | None = None, content_type: str = "application/json", timeout_s: float = 30.0) -> dict:
    """One call to the service; its JSON answer, or :class:`HubServiceError` saying why not."""
    base = service_url(hub_url)
    if not base:
        raise HubServiceError(0, f"no quiz service known: pass --hub URL or set {ENV_SERVICE_URL}")
    req = urllib.request.Request(base + path.lstrip("/"), data=body, method=method,
                                 headers={"Authorization": f"token {_token(token)}", "Content-Type": content_type})
    try:
        with urllib.request.urlopen(req, timeout=timeout_s) as reply:
            return json.loads(reply.read() or b"{}")
    except urllib.error.HTTPError as exc:
        try:
            message = json.loads(exc.read()).get("message") or exc.reason
        except ValueError:
            message = exc.reason
        raise HubServiceError(exc.code, f"{method} {base}{path}: {exc.code} {message}") from None
    except (urllib.error.URLError, OSError) as exc:
        raise HubServiceError(0, f"{method} {base}{path}: no answer ({exc})") from None


def post_attempt(quiz: str, question: str, choices, **kwargs) -> dict:
    """Send one quiz attempt; the service records it under the token's user and says if it is right."""
    body = json.dumps({"quiz": quiz, "question": question, "choices": sorted(choices)}).encode()
    return request("POST", "api/attempts", body=body, **kwargs)


def submit_notebook(path: str | Path, assignment: str, **kwargs) -> dict:
    """Upload the notebook at ``path`` as ``assignment``; the service's log entry (time, late, file)."""
    data = Path(path).read_bytes()
    return request("POST", f"api/assignments/{assignment}", body=data,
                   content_type="application/x-ipynb+json", **kwargs)


def feedback_file_name(assignment: str, version: int) -> str:
    """``ASSIGNMENT.md`` for the first feedback published on an assignment, ``ASSIGNMENT.vN.md`` for later ones."""
    if Path(assignment).name != assignment or assignment in ("", ".", ".."):
        raise HubServiceError(0, f"the service sent a bad assignment name {assignment!r}")
    return f"{assignment}.md" if version == 1 else f"{assignment}.v{int(version)}.md"


def fetch_feedback(folder: str | Path | None = None, **kwargs) -> tuple[list[Path], list[dict]]:
    """Fetch the feedback the instructor published for this hub user and save it in ``folder``.

    ``folder`` defaults to ``~/umirobot-course/feedback`` (:data:`FEEDBACK_FOLDER`,
    inside the workspace, so JupyterLab shows it). The service answers with the
    caller's own feedback only (the token's user), every version in order; each is
    saved as :func:`feedback_file_name`. A file already there is never
    overwritten: the same text is left as it is, another text (the student's
    notes in it) is kept and the service's copy is not written (it stays on the hub).

    Returns
    -------
    (written, items)
        The files written now, and every feedback item (``assignment``, ``version``,
        ``time``, ``text``) the service sent.
    """
    data = request("GET", "api/feedback", **kwargs)
    items = data.get("feedback", []) if isinstance(data, dict) else []
    out = Path(folder) if folder is not None else Path.home() / FEEDBACK_FOLDER
    written = []
    for item in items:
        path = out / feedback_file_name(str(item["assignment"]), int(item["version"]))
        if path.exists():
            continue  # the same version, fetched before (or the student's copy): never replaced
        out.mkdir(parents=True, exist_ok=True)
        write_atomic(path, str(item["text"]))
        written.append(path)
    return written, items
