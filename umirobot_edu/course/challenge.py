"""The teleoperation challenge as students take part in it: peer ballots, the contribution statement, the hand-in.

As the paper runs it, the challenge is judged by the students themselves:
each student scores, **confidentially**, every team they are not in, in four
dimensions (:data:`DIMENSIONS`), each an integer from 1 to 5; the team with
the highest average wins each dimension; the results are posted and change no
one's grade. Each student also writes a confidential **contribution
statement** about their own team (what they did, any problem with teammates),
which only the instructor reads. Any member hands in the team's work (a video
link, the design files, and the recording of a run, from which
:func:`umirobot_edu.teleop.figures.smoothness` computes the smoothness figures);
the whole team sees it.

Two ways, one set of rules (:func:`check_scores`, :func:`check_ballot_team`):

* **On the hub** (the graded path): ``umirobot-edu challenge ballot ...`` posts
  to the hub's ``umirobot-quiz`` service, which knows who you are from the hub
  and the deadline from the course file; a ballot can be changed until the
  deadline, and only the instructor's files hold it.
* **On a laptop**: the same command writes ``challenge/challenge__STUDENT.json``,
  signed with your quiz key (``umirobot-edu quiz install-key``) as the quiz
  responses are (:mod:`umirobot_edu.course.quiz.keys`). The teams and the
  deadline come from the ``teams.json`` your instructor publishes
  (``umirobot-edu challenge teams``). Your own clock stamps it, so a local
  ballot shows who wrote it, not when: hand the file in before the deadline.

The service's and the instructor's side are :mod:`umirobot_edu.instructor.hub.service.challenge`
and :mod:`umirobot_edu.instructor.challenge`.
"""
from __future__ import annotations

import argparse
import base64
import hashlib
import hmac
import json
import subprocess
import sys
from dataclasses import dataclass
from datetime import datetime, timezone
from pathlib import Path

from umirobot_edu.course.hub_client import HubServiceError, on_hub, request
from umirobot_edu.course.quiz.keys import file_stem, find_key, normalise_id
from umirobot_edu.course.safe_files import write_atomic

__all__ = ["DIMENSIONS", "DIMENSION_TITLES", "SCORE_MIN", "SCORE_MAX", "ChallengeError", "TeamInfo", "Teams",
           "check_scores", "check_ballot_team", "check_statement", "load_teams", "teams_text", "local_path",
           "read_local", "local_mac", "save_local_ballot", "save_local_statement", "recording_figures", "cli"]

#: the paper's four dimensions, in its order: the ballot's keys
DIMENSIONS = ("gripper", "master", "smoothness", "presentation")
DIMENSION_TITLES = {"gripper": "best gripper", "master": "best master device",
                    "smoothness": "smoothest teleoperation", "presentation": "best presentation"}
SCORE_MIN, SCORE_MAX = 1, 5
#: a contribution statement is a few paragraphs, not a file
MAX_STATEMENT_CHARS = 20_000
TEAMS_FORMAT = "umirobot-edu-challenge-teams"
LOCAL_FORMAT = "umirobot-edu-challenge-ballots"
FORMAT_VERSION = 1
#: the local files' folder, in the workspace (or where ``--out`` says)
LOCAL_FOLDER = "challenge"


class ChallengeError(ValueError):
    """A ballot, statement or hand-in refused; ``str()`` says what was wrong and what is expected."""


@dataclass(frozen=True)
class TeamInfo:
    """A team as everyone may know it: id, name, members (not confidential)."""

    id: str
    members: tuple[str, ...]
    name: str = ""

    @property
    def title(self) -> str:
        return self.name or self.id

    def has(self, student: str) -> bool:
        return normalise_id(student) in {normalise_id(m) for m in self.members}


@dataclass(frozen=True)
class Teams:
    """The challenge's teams and the ballots' window (``opens`` and ``closes``, UTC; None: not given)."""

    teams: tuple[TeamInfo, ...]
    opens: datetime | None = None
    closes: datetime | None = None

    def get(self, team_id: str) -> TeamInfo | None:
        return next((t for t in self.teams if t.id == team_id), None)

    def of(self, student: str) -> TeamInfo | None:
        return next((t for t in self.teams if t.has(student)), None)


# -- the rules ------------------------------------------------------------------------------------------
def check_scores(scores) -> dict[str, int]:
    """The ballot's scores, one integer 1..5 per dimension, or :class:`ChallengeError` naming what is wrong.

    Examples
    --------
    >>> check_scores({"gripper": 4, "master": 3, "smoothness": 5, "presentation": 2})["smoothness"]
    5
    >>> check_scores({"gripper": 4, "master": 3, "smoothness": 6, "presentation": 2})
    Traceback (most recent call last):
    ...
    umirobot_edu.course.challenge.ChallengeError: smoothness = 6: a score is a whole number from 1 to 5 (5 the best)
    """
    if not isinstance(scores, dict):
        raise ChallengeError(f"the scores must be a table of the four dimensions {list(DIMENSIONS)}, got {scores!r}")
    missing = [d for d in DIMENSIONS if d not in scores]
    extra = sorted(set(scores) - set(DIMENSIONS))
    if missing or extra:
        raise ChallengeError(f"a ballot scores exactly the four dimensions {list(DIMENSIONS)}; "
                             + (f"missing {missing}" if missing else "") + ("; " if missing and extra else "")
                             + (f"unknown {extra}" if extra else ""))
    for d in DIMENSIONS:
        v = scores[d]
        # bool is an int in Python, and 4.0 "looks" whole: neither is a score someone typed as one
        if isinstance(v, bool) or not isinstance(v, int) or not SCORE_MIN <= v <= SCORE_MAX:
            raise ChallengeError(f"{d} = {v!r}: a score is a whole number from {SCORE_MIN} to {SCORE_MAX} "
                                 f"({SCORE_MAX} the best)")
    return {d: int(scores[d]) for d in DIMENSIONS}


def check_ballot_team(voter: str, team_id: str, teams: Teams) -> TeamInfo:
    """The team ``voter`` may score under ``team_id``: known, and not their own (else :class:`ChallengeError`)."""
    team = teams.get(str(team_id))
    if team is None:
        raise ChallengeError(f"no team {team_id!r}; the teams are {[t.id for t in teams.teams]}")
    if team.has(voter):
        others = [t.id for t in teams.teams if not t.has(voter)]
        raise ChallengeError(f"{team_id!r} is your own team: you score the teams you are not in ({others})")
    return team


def check_statement(author: str, team_id: str, text, teams: Teams) -> str:
    """A contribution statement's text, about the author's own team (else :class:`ChallengeError`)."""
    team = teams.get(str(team_id))
    if team is None:
        raise ChallengeError(f"no team {team_id!r}; the teams are {[t.id for t in teams.teams]}")
    if not team.has(author):
        mine = teams.of(author)
        raise ChallengeError(f"you are not in team {team_id!r}: a contribution statement is about your own team"
                             + (f" ({mine.id!r})" if mine else " (you are in no team; ask your instructor)"))
    if not isinstance(text, str) or not text.strip():
        raise ChallengeError("the statement is empty: say what you did for the team (and any problem with "
                             "teammates, if there was one)")
    if len(text) > MAX_STATEMENT_CHARS:
        raise ChallengeError(f"the statement is {len(text)} characters; at most {MAX_STATEMENT_CHARS}")
    return text.strip()


def check_open(teams: Teams, when: datetime) -> None:
    """Refuse a ballot outside the window (:class:`ChallengeError` saying when it opens or closed)."""
    if teams.opens and when < teams.opens:
        raise ChallengeError(f"the ballots open at {teams.opens.isoformat()}")
    if teams.closes and when >= teams.closes:
        raise ChallengeError(f"the ballots closed at {teams.closes.isoformat()}; the ballots you gave before "
                             "stand, unchanged")


# -- the teams file -------------------------------------------------------------------------------------
def _when(text) -> datetime | None:
    if not text:
        return None
    moment = datetime.fromisoformat(str(text))
    return moment if moment.tzinfo else moment.replace(tzinfo=timezone.utc)


def teams_from_json(data: dict) -> Teams:
    """:class:`Teams` from the teams file's or the service's JSON (``teams``, ``opens``, ``closes``)."""
    try:
        teams = tuple(TeamInfo(str(t["id"]), tuple(str(m) for m in t["members"]), str(t.get("name", "")))
                      for t in data["teams"])
        return Teams(teams, _when(data.get("opens")), _when(data.get("closes")))
    except (KeyError, TypeError, ValueError) as exc:
        raise ChallengeError(f"not a teams file ({type(exc).__name__}: {exc}); expected {TEAMS_FORMAT} "
                             "from 'umirobot-edu challenge teams'") from None


def teams_text(teams: Teams) -> str:
    """The teams file students get (public: ids, names, members and the ballots' window)."""
    return json.dumps({"format": TEAMS_FORMAT, "version": FORMAT_VERSION,
                       "opens": teams.opens.isoformat() if teams.opens else None,
                       "closes": teams.closes.isoformat() if teams.closes else None,
                       "teams": [{"id": t.id, "name": t.name, "members": list(t.members)} for t in teams.teams]},
                      indent=1, ensure_ascii=False) + "\n"


def load_teams(path: str | Path) -> Teams:
    """Read ``teams.json``; :class:`ChallengeError` saying what is wrong."""
    p = Path(path)
    try:
        data = json.loads(p.read_text(encoding="utf-8"))
    except (OSError, ValueError) as exc:
        raise ChallengeError(f"{p}: cannot read the teams file ({exc}); your instructor publishes it "
                             "(umirobot-edu challenge teams)") from None
    if not isinstance(data, dict) or data.get("format") != TEAMS_FORMAT:
        raise ChallengeError(f"{p}: not a teams file (expected format {TEAMS_FORMAT!r})")
    return teams_from_json(data)


# -- local, signed files --------------------------------------------------------------------------------
def local_path(folder: str | Path, student: str) -> Path:
    """``FOLDER/challenge__STUDENT.json``: a student's ballots and statement (one file, one signature)."""
    return Path(folder) / f"challenge__{file_stem(student)}.json"


def local_mac(key: bytes, student: str, ballots: dict, statement) -> str:
    """HMAC-SHA256 under the student's quiz key of everything the file says (student, ballots, statement)."""
    message = json.dumps(["challenge", normalise_id(student), ballots, statement], sort_keys=True,
                         separators=(",", ":"), ensure_ascii=True)
    return hmac.new(key, message.encode(), hashlib.sha256).hexdigest()


def read_local(path: str | Path) -> dict:
    """A local challenge file (or a fresh one if it does not exist); :class:`ChallengeError` if unreadable."""
    p = Path(path)
    if not p.exists():
        return {"format": LOCAL_FORMAT, "version": FORMAT_VERSION, "ballots": {}, "statement": None}
    try:
        data = json.loads(p.read_text(encoding="utf-8"))
    except (OSError, ValueError) as exc:
        raise ChallengeError(f"{p}: not readable ({exc}); it is kept as it is: move it aside to start afresh") from None
    if not isinstance(data, dict) or data.get("format") != LOCAL_FORMAT or not isinstance(data.get("ballots"), dict):
        raise ChallengeError(f"{p}: not a challenge file (expected format {LOCAL_FORMAT!r}); it is kept as it is")
    return data


def _save_local(path: Path, student: str, data: dict, key: bytes) -> Path:
    data = dict(data, format=LOCAL_FORMAT, version=FORMAT_VERSION, student=normalise_id(student), signer="student")
    data["mac"] = local_mac(key, student, data["ballots"], data.get("statement"))
    write_atomic(path, json.dumps(data, indent=1, ensure_ascii=False) + "\n")  # mkstemp: 0600, never half a file
    return path


def _key_of(student: str, key: bytes | None, key_dir) -> bytes:
    key = key or find_key(student, key_dir)
    if key is None:
        raise ChallengeError(f"no quiz key installed for {student!r}: run the 'umirobot-edu quiz install-key ...' "
                             "line your instructor sent you (a local ballot is signed with it)")
    return key


def save_local_ballot(folder: str | Path, student: str, team_id: str, scores, teams: Teams,
                      key: bytes | None = None, key_dir=None, when: datetime | None = None) -> Path:
    """Record (or change) ``student``'s ballot for ``team_id`` in their signed local file; its path.

    Everything is checked before the file is touched, so a refused ballot leaves the file as it was.
    """
    when = when or datetime.now(timezone.utc)
    scores = check_scores(scores)
    team = check_ballot_team(student, team_id, teams)
    check_open(teams, when)
    key = _key_of(student, key, key_dir)
    path = local_path(folder, student)
    data = read_local(path)
    data["ballots"][team.id] = {"scores": scores, "time": when.isoformat(timespec="seconds")}
    return _save_local(path, student, data, key)


def save_local_statement(folder: str | Path, student: str, team_id: str, text: str, teams: Teams,
                         key: bytes | None = None, key_dir=None, when: datetime | None = None) -> Path:
    """Write ``student``'s contribution statement about their team into their signed local file; its path."""
    when = when or datetime.now(timezone.utc)
    text = check_statement(student, team_id, text, teams)
    key = _key_of(student, key, key_dir)
    path = local_path(folder, student)
    data = read_local(path)
    data["statement"] = {"team": team_id, "text": text, "time": when.isoformat(timespec="seconds")}
    return _save_local(path, student, data, key)


# -- the hand-in ----------------------------------------------------------------------------------------
def recording_figures(path: str | Path, timeout_s: float = 120.0) -> dict:
    """The smoothness figures of a recording, from ``python -m umirobot_edu.teleop.figures --json``.

    In a process of its own: this layer does not import the robot layers (docs/architecture.md), and a
    file that is not a recording is refused there with the recording loader's message.
    """
    done = subprocess.run([sys.executable, "-m", "umirobot_edu.teleop.figures", "--json", str(path)],
                          capture_output=True, text=True, timeout=timeout_s)
    if done.returncode != 0:
        raise ChallengeError(f"{path}: not a recording the figures can be computed from: "
                             f"{(done.stderr or done.stdout).strip().splitlines()[-1:] or ['no output']}")
    return json.loads(done.stdout)[str(path)]


def handin_body(video: str, design: list[str | Path], recording: str | Path) -> dict:
    """The hand-in as the service takes it: the video link, each file's name and bytes (base64)."""
    if not isinstance(video, str) or not video.startswith(("https://", "http://")):
        raise ChallengeError(f"the video is {video!r}: give its link (https://...)")
    files = []
    for kind, paths in (("design", design), ("recording", [recording])):
        for p in map(Path, paths):
            if not p.is_file():
                raise ChallengeError(f"{p}: no such file ({kind})")
            files.append({"kind": kind, "name": p.name, "data": base64.b64encode(p.read_bytes()).decode()})
    if not design:
        raise ChallengeError("no design file: hand in the gripper's and the master's design files (STL, STEP...)")
    return {"video": video, "files": files}


def handin_local(out: str | Path, team_id: str, body: dict, figures: dict, who: str) -> Path:
    """The hand-in as a folder to upload to the LMS: the files, and ``manifest.json`` (link, hashes, figures)."""
    folder = Path(out) / f"handin__{team_id}"
    manifest = {"team": team_id, "by": who, "video": body["video"], "smoothness": figures,
                "time": datetime.now(timezone.utc).isoformat(timespec="seconds"), "files": []}
    for f in body["files"]:
        data = base64.b64decode(f["data"])
        write_atomic(folder / f["kind"] / f["name"], data)
        manifest["files"].append({"kind": f["kind"], "name": f["name"], "bytes": len(data),
                                  "sha256": hashlib.sha256(data).hexdigest()})
    write_atomic(folder / "manifest.json", json.dumps(manifest, indent=1) + "\n")
    return folder


# -- the command ----------------------------------------------------------------------------------------
def add_student_actions(sub: argparse._SubParsersAction) -> None:
    """The students' actions of ``umirobot-edu challenge`` (the instructor's command adds its own)."""
    common = argparse.ArgumentParser(add_help=False)
    common.add_argument("--hub", default=None, help="the hub's URL (default: the hub this server runs on, if any)")
    common.add_argument("--local", action="store_true", help="write the signed local file even on a hub")
    common.add_argument("--student", default=None, help="your student id (local files; on the hub it is your login)")
    common.add_argument("--teams", default=f"{LOCAL_FOLDER}/teams.json", help="the teams file (local files)")
    common.add_argument("--out", default=LOCAL_FOLDER, help="folder of the local files (default challenge/)")
    p = sub.add_parser("ballot", parents=[common], help="score a team you are not in (1..5 in each dimension)")
    p.add_argument("team", help="the team's id")
    for d in DIMENSIONS:
        p.add_argument(f"--{d}", type=int, required=True, metavar="1-5", help=DIMENSION_TITLES[d])
    p = sub.add_parser("statement", parents=[common], help="your confidential contribution statement (your team)")
    p.add_argument("team", help="your team's id")
    p.add_argument("--text", default=None, help="the statement (or --file)")
    p.add_argument("--file", default=None, help="a text file holding the statement")
    p = sub.add_parser("handin", parents=[common], help="hand in the team's video link, design files and recording")
    p.add_argument("--team", default=None, help="your team's id (local hand-ins)")
    p.add_argument("--video", required=True, help="the video's link")
    p.add_argument("--design", nargs="+", required=True, help="the design files (gripper, master device)")
    p.add_argument("--recording", required=True, help="the recorded run (recording.save(...), .npz or .csv)")
    sub.add_parser("show", parents=[common], help="on the hub: your team, your ballots, the team's hand-in")


def _use_hub(args) -> bool:
    return not args.local and bool(args.hub or on_hub())


def _local_teams(args) -> tuple[str, Teams]:
    if not args.student:
        raise ChallengeError("off the hub, say who you are: --student YOUR_ID (the id your quiz key is for)")
    return args.student, load_teams(args.teams)


def run_student_action(args: argparse.Namespace) -> int:
    """Run one of the students' actions (``ballot``, ``statement``, ``handin``, ``show``)."""
    hub = {"hub_url": args.hub} if args.hub else {}
    if args.action == "ballot":
        scores = {d: getattr(args, d) for d in DIMENSIONS}
        if _use_hub(args):
            body = json.dumps({"team": args.team, "scores": scores}).encode()
            r = request("POST", "api/challenge/ballots", body=body, **hub)
            print(f"ballot for team {r['team']} recorded on the hub for {r['student']} at {r['time']}"
                  + (" (it replaces your earlier one)" if r.get("replaced") else "")
                  + f"; you may change it until {r['closes']}")
        else:
            student, teams = _local_teams(args)
            path = save_local_ballot(args.out, student, args.team, scores, teams)
            print(f"ballot for team {args.team} written to {path} (signed with your quiz key); hand the file in")
        return 0
    if args.action == "statement":
        if (args.text is None) == (args.file is None):
            raise ChallengeError("give the statement with --text TEXT or --file FILE (one of them)")
        text = args.text if args.text is not None else Path(args.file).read_text(encoding="utf-8")
        if _use_hub(args):
            r = request("POST", "api/challenge/statement", body=json.dumps({"team": args.team, "text": text}).encode(),
                        **hub)
            print(f"statement recorded on the hub for {r['student']} at {r['time']}; only the instructor reads it")
        else:
            student, teams = _local_teams(args)
            path = save_local_statement(args.out, student, args.team, text, teams)
            print(f"statement written to {path} (signed); hand it to your instructor only")
        return 0
    if args.action == "handin":
        body = handin_body(args.video, args.design, args.recording)
        figures = recording_figures(args.recording)  # refuses what is not a recording, before any upload
        if _use_hub(args):
            r = request("POST", "api/challenge/handin", body=json.dumps(body).encode(), **hub)
            print(f"hand-in {r['number']} of team {r['team']} recorded at {r['time']} ({len(r['files'])} files); "
                  f"your team sees it with 'umirobot-edu challenge show'")
        else:
            student, teams = _local_teams(args)
            team = teams.get(args.team or "") or teams.of(student)
            if team is None or not team.has(student):
                raise ChallengeError(f"{student!r} is not in team {args.team!r}: hand in for your own team")
            folder = handin_local(args.out, team.id, body, figures, normalise_id(student))
            print(f"hand-in of team {team.id} written to {folder}: upload that folder to the LMS")
        print(f"smoothness of the recording: {figures['reversals_per_min']:.1f} reversals per minute "
              f"({figures['reversals']} in {figures['completion_time_s']:.1f} s)")
        return 0
    if not _use_hub(args):
        raise ChallengeError("'show' asks the hub: run it in your hub server, or with --hub URL")
    r = request("GET", "api/challenge", **hub)
    print(json.dumps(r, indent=1))
    return 0


def cli(command: str, argv: list[str]) -> int:
    """``umirobot-edu challenge ballot|statement|handin|show``: the students' command; the exit status."""
    top = argparse.ArgumentParser(prog=f"umirobot-edu {command}",
                                  description="The teleoperation challenge: peer ballots, your contribution "
                                              "statement, the team's hand-in.")
    add_student_actions(top.add_subparsers(dest="action", required=True))
    args = top.parse_args(argv)
    try:
        return run_student_action(args)
    except (ChallengeError, HubServiceError, OSError) as exc:
        print(f"umirobot-edu {command} {args.action}: {exc}", file=sys.stderr)
        return 1


if __name__ == "__main__":  # pragma: no cover
    sys.exit(cli("challenge", sys.argv[1:]))
