"""``umirobot-edu challenge ...`` and ``umirobot-edu survey ...``: the instructor's commands (students' and more).

``challenge``: the students' ``ballot``, ``statement``, ``handin``, ``show``
(:mod:`umirobot_edu.course.challenge`), and

* ``teams``: the public ``teams.json`` students' local ballots check against;
* ``collect --hub URL``: every ballot, statement and hand-in from the hub's
  service, into a folder of the instructor's own (0700);
* ``results``: the page to post (``results.png``, ``.md``, ``.html``) and, in
  the private folder, ``results.json`` and ``report.md`` (each team's members
  with their contribution statements, ballot counts and hand-in figures).

``survey``: the students' ``show`` and ``answer`` (:mod:`umirobot_edu.course.survey`), and
``collect --hub URL`` (this semester's anonymous responses) and ``report FILE...``
(the paper's chart over the semesters, :mod:`.survey`).
"""
from __future__ import annotations

import argparse
import base64
import json
import os
import sys
from pathlib import Path

from umirobot_edu.course import challenge as student_challenge
from umirobot_edu.course import survey as student_survey
from umirobot_edu.course.challenge import ChallengeError, recording_figures, teams_text
from umirobot_edu.course.hub_client import HubServiceError, request
from umirobot_edu.course.quiz.keys import file_stem, normalise_id
from umirobot_edu.course.safe_files import write_atomic
from umirobot_edu.instructor.challenge.results import (read_collection, read_local_files, team_scores,
                                                       teams_of_course, write_results)
from umirobot_edu.instructor.challenge.survey import SurveyError, load_collection, write_report
from umirobot_edu.instructor.course_file import COURSE_FILE, CourseFileError, parse_course

__all__ = ["cli", "collect_challenge", "report_markdown"]

COLLECTION = "collection.json"


def _course(path: str):
    p = Path(path)
    if not p.is_file():
        raise CourseFileError(f"{p}: no course file (give --course course.toml)")
    return parse_course(p.read_text(encoding="utf-8"), p)


def _private(folder: Path) -> Path:
    folder.mkdir(parents=True, exist_ok=True)
    folder.chmod(0o700)  # ballots and statements: the instructor's eyes only
    return folder


def collect_challenge(out: str | Path, **kwargs) -> Path:
    """Fetch everything from the hub (admins only) into ``out`` (0700): ``collection.json`` and the hand-ins' files.

    The hand-ins' files are written under ``handins/TEAM/NNNN/KIND/NAME`` and left out of the JSON.
    """
    data = request("GET", "api/challenge/collect", **kwargs)
    folder = _private(Path(out))
    for team, handins in data.get("handins", {}).items():
        for h in handins:
            for f in h["files"]:
                name, kind = Path(str(f["name"])).name, str(f["kind"])
                if name != f["name"] or kind not in ("design", "recording") or Path(team).name != team:
                    raise HubServiceError(0, f"the service sent a bad file name {f['name']!r}")  # never a path
                write_atomic(folder / "handins" / team / f"{int(h['number']):04d}" / kind / name,
                             base64.b64decode(f.pop("data")))
    write_atomic(folder / COLLECTION, json.dumps(data, indent=1, ensure_ascii=False) + "\n")
    return folder / COLLECTION


def _figures_of(collection_dir: Path, team: str, handin: dict | None) -> dict | None:
    if not handin:
        return None
    rec = next((f for f in handin["files"] if f["kind"] == "recording"), None)
    if rec is None:
        return None
    path = collection_dir / "handins" / team / f"{int(handin['number']):04d}" / "recording" / rec["name"]
    if not path.is_file():
        return None
    try:
        return recording_figures(path)
    except ChallengeError as exc:
        return {"error": str(exc)}


def report_markdown(results: dict, statements: list[dict], handins: dict, figures: dict) -> str:
    """The instructor's report: per team its members, each with their contribution statement and ballot count."""
    by_student = {str(s.get("student")): s for s in statements}
    lines = ["# Teleoperation challenge: the instructor's report (confidential)", "",
             "Contribution statements are the students' own, confidential: never post this page.", ""]
    voters = results.get("cast", {})
    for t in results["teams"]:
        lines += [f"## {t['name']} ({t['id']})", "",
                  "means: " + ", ".join(f"{results['titles'][d]} {t['means'][d]:.2f}" if t["means"][d] is not None
                                        else f"{results['titles'][d]} -" for d in results["dimensions"])
                  + f"; {t['ballots']} ballots received", ""]
        latest = (handins.get(t["id"]) or [None])[-1]
        if latest:
            f = figures.get(t["id"]) or {}
            smooth = (f"{f['reversals_per_min']:.1f} reversals/min ({f['reversals']} in {f['completion_time_s']:.1f} s)"
                      if "reversals_per_min" in f else f.get("error", "no figures"))
            lines += [f"hand-in {latest['number']} by {latest['by']} at {latest['time']}: video {latest['video']}; "
                      f"files {', '.join(x['name'] for x in latest['files'])}; smoothness {smooth}", ""]
        else:
            lines += ["no hand-in", ""]
        for m in t["members"]:
            s = next((v for k, v in by_student.items() if normalise_id(k) == normalise_id(m)), None)
            ballots = voters.get(normalise_id(m), 0)
            lines.append(f"- **{m}** ({ballots} ballot(s) cast): "
                         + (f"statement of {s.get('time', '?')}:" if s else "no contribution statement"))
            if s:
                lines += ["", *[f"  > {line}" for line in str(s["text"]).splitlines()], ""]
        lines.append("")
    for why in results.get("left_out", []):
        lines.append(f"- left out: {why}")
    return "\n".join(lines) + "\n"


def _results(args) -> int:
    course = _course(args.course)
    teams = teams_of_course(course)
    challenge = course.of_kind("challenge")
    ballots, statements, handins, problems = [], [], {}, []
    collection_dir = None
    if args.collection:
        b, s, data = read_collection(args.collection)
        ballots += b
        statements += s
        handins = data.get("handins", {})
        collection_dir = Path(args.collection).parent
    if args.local:
        if not args.keys:
            raise ChallengeError("local ballot files are checked against the students' keys: give --keys keys.csv")
        from umirobot_edu.instructor.quiz.keys import load_keys

        b, s, problems = read_local_files(args.local, load_keys(args.keys))
        hub_voters = {normalise_id(x.student) for x in ballots}
        ballots += [x for x in b if normalise_id(x.student) not in hub_voters]  # the hub's stand where both exist
        written = {normalise_id(y["student"]) for y in statements}
        statements += [x for x in s if normalise_id(x["student"]) not in written]
    if not args.collection and not args.local:
        raise ChallengeError("no ballots: give --from COLLECTION (challenge collect --hub) and/or --local FOLDER")
    results = team_scores(teams, ballots, graded=bool(challenge and course.graded(challenge[0])),
                          challenge=challenge[0].id if challenge else "challenge")
    results["left_out"] = problems + results["left_out"]
    written = write_results(results, args.output)
    private = _private(Path(args.private))
    cast: dict[str, int] = {}
    for b in {(normalise_id(x.student), x.team) for x in ballots}:
        cast[b[0]] = cast.get(b[0], 0) + 1
    figures = {t: _figures_of(collection_dir, t, (h or [None])[-1]) for t, h in handins.items()} \
        if collection_dir else {}
    write_atomic(private / "results.json", json.dumps(results, indent=1, ensure_ascii=False) + "\n")
    write_atomic(private / "report.md", report_markdown(dict(results, cast=cast), statements, handins, figures))
    os.unlink(written.pop("json"))  # the posted folder holds the page only; the numbers go to the private one
    print(f"results of {results['ballots']} ballots from {results['voters']} students -> "
          + ", ".join(str(p) for p in written.values()) + " (to post)")
    print(f"the instructor's own: {private / 'results.json'}, {private / 'report.md'} (statements; never post)")
    for d in results["dimensions"]:
        w = results["winners"][d]
        print(f"  {results['titles'][d]:<24} " + ("tie: " if w["tie"] else "") + " and ".join(w["teams"] or ["-"]))
    for why in results["left_out"]:
        print(f"left out: {why}", file=sys.stderr)
    print("these results enter the gradebook" if results["graded"] else
          "these results do not enter the gradebook (the course file lists no category for the challenge)")
    return 0


def _challenge_parser(command: str) -> argparse.ArgumentParser:
    top = argparse.ArgumentParser(prog=f"umirobot-edu {command}", description="The teleoperation challenge.")
    sub = top.add_subparsers(dest="action", required=True)
    student_challenge.add_student_actions(sub)
    p = sub.add_parser("teams", help="instructors: write the public teams.json (local ballots check against it)")
    p.add_argument("--course", default=COURSE_FILE)
    p.add_argument("-o", "--output", default="teams.json")
    p = sub.add_parser("collect", help="instructors: every ballot, statement and hand-in from the hub (admin token)")
    p.add_argument("--hub", required=True, help="the hub's URL")
    p.add_argument("-o", "--output", default="challenge-private", help="a folder of your own (made 0700)")
    p = sub.add_parser("results", help="instructors: the results page and chart to post, and your report")
    p.add_argument("--course", default=COURSE_FILE)
    p.add_argument("--from", dest="collection", default=None, help="collection.json from 'challenge collect'")
    p.add_argument("--local", default=None, help="a folder of students' signed challenge__*.json files")
    p.add_argument("--keys", default=None, help="keys.csv (checks the local files' signatures)")
    p.add_argument("-o", "--output", default="challenge-results", help="the folder to post")
    p.add_argument("--private", default="challenge-private", help="your own folder: results.json, report.md")
    return top


def challenge_cli(command: str, argv: list[str]) -> int:
    args = _challenge_parser(command).parse_args(argv)
    try:
        if args.action == "teams":
            write_atomic(Path(args.output), teams_text(teams_of_course(_course(args.course))))
            os.chmod(args.output, 0o644)  # public: students read it
            print(f"teams -> {args.output}: publish it with the course (students' local ballots check against it)")
            return 0
        if args.action == "collect":
            path = collect_challenge(args.output, hub_url=args.hub)
            data = json.loads(path.read_text(encoding="utf-8"))
            print(f"collected {len(data['ballots'])} ballots, {len(data['statements'])} statements, "
                  f"{sum(len(h) for h in data['handins'].values())} hand-ins -> {path}\n"
                  f"next: umirobot-edu challenge results --from {path}")
            return 0
        if args.action == "results":
            return _results(args)
        return student_challenge.run_student_action(args)
    except (ChallengeError, CourseFileError, HubServiceError, ValueError, OSError) as exc:
        print(f"umirobot-edu {command} {args.action}: {exc}", file=sys.stderr)
        return 1


def survey_cli(command: str, argv: list[str]) -> int:
    top = argparse.ArgumentParser(prog=f"umirobot-edu {command}", description="The end-of-course survey.")
    sub = top.add_subparsers(dest="action", required=True)
    student_survey.add_student_actions(sub)
    p = sub.add_parser("collect", help="instructors: this semester's anonymous responses from the hub (admin token)")
    p.add_argument("--hub", required=True)
    p.add_argument("-o", "--output", default=None, help="a folder for survey-SEMESTER.json (default survey-responses)")
    p = sub.add_parser("report", help="instructors: the paper's chart and the table, over the semesters given")
    p.add_argument("collections", nargs="+", help="one survey-SEMESTER.json per semester")
    p.add_argument("-o", "--output", default="survey-report")
    args = top.parse_args(argv)
    try:
        if args.action == "collect":
            data = request("GET", "api/survey/responses", hub_url=args.hub)
            out = Path(args.output or "survey-responses")
            for semester, kept in sorted(data["semesters"].items()):
                path = out / f"survey-{file_stem(semester)}.json"
                write_atomic(path, json.dumps({"format": data["format"], "survey": data["survey"],
                                               "semester": semester, "questions": data["questions"],
                                               "answered": kept["answered"], "responses": kept["responses"]},
                                              indent=1, ensure_ascii=False) + "\n")
                print(f"{len(kept['responses'])} anonymous responses of {semester} -> {path}")
            return 0
        if args.action == "report":
            written = write_report([load_collection(p) for p in args.collections], args.output)
            print("survey report -> " + ", ".join(str(p) for p in written.values()))
            print(written["md"].read_text(encoding="utf-8").split("\n\n")[-1], end="")
            return 0
        return student_survey.run_student_action(args)
    except (SurveyError, student_survey.SurveyAnswerError, HubServiceError, ValueError, OSError) as exc:
        print(f"umirobot-edu {command} {args.action}: {exc}", file=sys.stderr)
        return 1


def cli(command: str, argv: list[str]) -> int:
    """``umirobot-edu challenge ...`` or ``umirobot-edu survey ...`` (the instructor's supersets)."""
    return survey_cli(command, argv) if command == "survey" else challenge_cli(command, argv)
