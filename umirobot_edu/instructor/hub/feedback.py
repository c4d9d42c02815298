"""Publishing a graded batch's feedback to the hub: each student then reads their own in their server.

``umirobot-edu grade`` writes one Markdown file per student into
``OUT/feedback/`` (:mod:`umirobot_edu.instructor.grading.feedback`), named by
the student id with a roster, else by the submission's name (the hub user's
folder that ``collect --hub`` wrote). :func:`publish_feedback` sends each to the
hub's ``umirobot-quiz`` service (``POST api/feedback/ASSIGNMENT/USER``, a hub
admin's token), which keeps every version and gives each student only their own
(:mod:`.service.feedback`); in their server the *My feedback* button of the
assignment notebook, or :func:`umirobot_edu.course.hub_client.fetch_feedback`,
saves it into ``~/umirobot-course/feedback/``.

Who gets which file is checked before anything is sent: every file must name
a user the hub has (asked through the hub's REST API with the same token), and
with a roster a student id, whose ``submission`` column names the hub user.
A file that names no one, or two files that name one user, stop the whole
publication with a message naming them: a student never reads another's
feedback by a guess. Publishing again sends only what changed (the service
stores an unchanged text once).

From a shell: ``python -m umirobot_edu.instructor.hub.feedback OUT ASSIGNMENT --hub URL [--roster roster.csv]``
(``$JUPYTERHUB_API_TOKEN``: an admin's token from ``URL/hub/token``).
"""
from __future__ import annotations

import argparse
import json
import os
import sys
import urllib.error
import urllib.parse
import urllib.request
from pathlib import Path

from umirobot_edu.course.hub_client import ENV_TOKEN, HubServiceError, request
from umirobot_edu.course.quiz.keys import file_stem
from umirobot_edu.instructor.grading.roster import Roster, load_roster, result_name

__all__ = ["FeedbackPublishError", "hub_users", "feedback_targets", "publish_feedback", "main"]


class FeedbackPublishError(ValueError):
    """The feedback cannot be published as it is; ``str()`` names the files and what was expected."""


def hub_users(hub_url: str, token: str, timeout_s: float = 30.0) -> list[str]:
    """The hub's user names (``GET HUB/hub/api/users``, every page; an admin's token)."""
    names, offset = [], 0
    while True:
        url = f"{hub_url.rstrip('/')}/hub/api/users?offset={offset}&limit=200"
        req = urllib.request.Request(url, headers={"Authorization": f"token {token}",
                                                   "Accept": "application/jupyterhub-pagination+json"})
        try:
            with urllib.request.urlopen(req, timeout=timeout_s) as reply:
                data = json.loads(reply.read())
        except urllib.error.HTTPError as exc:
            raise HubServiceError(exc.code, f"GET {url}: {exc.code} {exc.reason} (listing the hub's users needs a "
                                            "hub admin's token)") from None
        except (urllib.error.URLError, OSError) as exc:
            raise HubServiceError(0, f"GET {url}: no answer ({exc})") from None
        items = data["items"] if isinstance(data, dict) else data  # the paginated form, or a plain list
        names += [u["name"] for u in items if u.get("kind", "user") == "user"]
        following = (data.get("_pagination") or {}).get("next") if isinstance(data, dict) else None
        if not following or not items:
            return names
        offset = int(following["offset"])


def _as_roster(roster) -> Roster | None:
    if roster is None or isinstance(roster, Roster):
        return roster
    return load_roster(roster)


def feedback_targets(feedback_dir: Path, users: list[str], roster=None) -> dict[str, Path]:
    """``{hub user: feedback file}`` for every ``feedback_dir/*.md``; :class:`FeedbackPublishError` if any is unclear.

    A file's name is the grader's (:func:`~umirobot_edu.instructor.grading.roster.result_name`
    of the student id with a roster, else of the submission's folder, which
    ``collect --hub`` names :func:`~umirobot_edu.course.quiz.keys.file_stem` of the
    hub user). With a roster its row's ``submission`` names the hub user.
    """
    files = sorted(p for p in Path(feedback_dir).glob("*.md") if p.is_file())
    if not files:
        raise FeedbackPublishError(f"{feedback_dir} holds no feedback file (*.md): grade first "
                                   "(umirobot-edu grade ... --out OUT writes OUT/feedback/)")
    by_folder: dict[str, str] = {}
    for user in users:  # a user's folder name as collect writes it, and as the grader names it
        for key in {result_name(file_stem(user)).casefold(), result_name(user).casefold()}:
            by_folder.setdefault(key, user)
    rows = _as_roster(roster)
    by_id = {result_name(e.student_id).casefold(): e for e in rows.entries} if rows else {}
    targets: dict[str, Path] = {}
    problems = []
    for path in files:
        stem = path.stem.casefold()
        if rows is not None:
            entry = by_id.get(stem)
            if entry is None:
                problems.append(f"{path.name}: no student of the roster has this id")
                continue
            folder = entry.submission or entry.student_id
            user = by_folder.get(result_name(folder).casefold())
            if user is None:
                problems.append(f"{path.name}: the roster's submission {folder!r} of {entry.student_id!r} is no "
                                "user of the hub")
                continue
        else:
            user = by_folder.get(stem)
            if user is None:
                problems.append(f"{path.name}: no hub user of this name (give a roster whose 'submission' column "
                                "names each student's hub user)")
                continue
        if user in targets:
            problems.append(f"{path.name} and {targets[user].name} both name the hub user {user!r}")
            continue
        targets[user] = path
    if problems:
        raise FeedbackPublishError("nothing was published; each feedback file must name one hub user:\n  "
                                   + "\n  ".join(problems))
    return targets


def publish_feedback(out_dir: str | Path, assignment: str, hub_url: str, token: str | None = None,
                     roster=None) -> list[str]:
    """Send each student's feedback file of ``out_dir/feedback`` to the hub; the hub users it was published for.

    Parameters
    ----------
    out_dir : path
        A graded batch (``umirobot-edu grade ... --out OUT``): its ``feedback/*.md``.
    assignment : str
        The assignment's name on the hub, e.g. ``01_servo_maths``.
    hub_url : str
        The hub, e.g. ``https://hub.example.edu``.
    token : str, optional
        A hub admin's token (default ``$JUPYTERHUB_API_TOKEN``).
    roster : path or Roster, optional
        The roster the batch was graded with (feedback files then bear student ids).

    Returns
    -------
    list of str
        The hub users whose feedback was sent, sorted (an unchanged text is sent, and stored once).

    Raises
    ------
    FeedbackPublishError
        A file names no hub user, or two name one (before anything is sent).
    HubServiceError
        The hub or its service refused (a student's token: 403) or did not answer.
    """
    token = token or os.environ.get(ENV_TOKEN)
    if not token:
        raise HubServiceError(0, f"no hub token: set {ENV_TOKEN} to a hub admin's token (HUB_URL/hub/token)")
    targets = feedback_targets(Path(out_dir) / "feedback", hub_users(hub_url, token), roster)
    for user, path in sorted(targets.items()):
        request("POST", f"api/feedback/{urllib.parse.quote(assignment, safe='')}/{urllib.parse.quote(user, safe='')}",
                hub_url=hub_url, token=token, body=path.read_bytes(), content_type="text/markdown; charset=utf-8")
    return sorted(targets)


def main(argv: list[str] | None = None) -> int:
    """``python -m umirobot_edu.instructor.hub.feedback OUT ASSIGNMENT --hub URL [--roster CSV]``."""
    parser = argparse.ArgumentParser(prog="python -m umirobot_edu.instructor.hub.feedback",
                                     description="instructors: publish a graded batch's feedback to the hub")
    parser.add_argument("out", type=Path, help="the graded batch (grade --out OUT): its feedback/*.md")
    parser.add_argument("assignment", help="the assignment's name, e.g. 01_servo_maths")
    parser.add_argument("--hub", required=True, help="the hub's URL, e.g. https://hub.example.edu")
    parser.add_argument("--roster", type=Path, default=None, help="the roster the batch was graded with")
    args = parser.parse_args(argv)
    try:
        users = publish_feedback(args.out, args.assignment, args.hub, roster=args.roster)
    except (FeedbackPublishError, HubServiceError, ValueError) as exc:
        print(f"feedback: {exc}", file=sys.stderr)
        return 1
    print(f"published the feedback on {args.assignment} for {len(users)} student(s): {', '.join(users)}")
    return 0


if __name__ == "__main__":  # pragma: no cover
    sys.exit(main())
