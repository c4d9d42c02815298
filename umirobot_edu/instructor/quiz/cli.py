"""``umirobot-edu quiz check|student|grade|term|export|keys|install-key|collect``: the quiz command.

Only argument parsing and printing live here; the work is done by
:mod:`umirobot_edu.course.quiz.format` (check), :mod:`umirobot_edu.course.quiz.student` (student files),
:mod:`.grade` and :mod:`.export`, :mod:`.keys` (keys); ``install-key`` is the students' action
(:mod:`umirobot_edu.course.quiz.cli`). This module imports them all and none of them imports it.
Every command exits 0 when all went well and 1 when it reported a problem
(a broken quiz file, a response file it could not grade).
"""
from __future__ import annotations

import argparse
import sys
from pathlib import Path

from umirobot_edu.course.quiz.cli import add_install_key, install
from umirobot_edu.course.quiz.format import (
    MIN_QUESTIONS,
    Problem,
    QuizFormatError,
    check_quizzes,
    load_quizzes,
    parse_quiz,
    quiz_files,
)
from umirobot_edu.course.quiz.keys import KeyFileError, parse_token
from umirobot_edu.course.quiz.student import write_student_quizzes
from umirobot_edu.course.safe_files import write_atomic
from umirobot_edu.instructor.quiz.export import EXPORTERS, export_quizzes
from umirobot_edu.instructor.grading.roster import load_roster
from umirobot_edu.instructor.quiz import term
from umirobot_edu.instructor.quiz.grade import grade_responses, keep_previous
from umirobot_edu.instructor.quiz.term import MISSING
from umirobot_edu.instructor.quiz.keys import issue_keys, load_keys

__all__ = ["cli", "parser"]


def parser(command: str = "quiz") -> argparse.ArgumentParser:
    """The argument parser of ``umirobot-edu quiz`` (``command`` is only used in messages)."""
    top = argparse.ArgumentParser(prog=f"umirobot-edu {command}",
                                  description="Check, grade or export the weekly quizzes.")
    sub = top.add_subparsers(dest="action", required=True)
    p = sub.add_parser("check", help="validate quiz files; errors name file and line")
    p.add_argument("paths", nargs="*", default=["quizzes"], help="quiz files or directories")
    p.add_argument("--min-questions", type=int, default=MIN_QUESTIONS)
    p = sub.add_parser("grade", help="grade response files into a CSV plus per-question statistics")
    p.add_argument("quiz", help="the instructor's quiz file (NN_name.md)")
    p.add_argument("responses", nargs="+", help="response files or directories of them")
    p.add_argument("-o", "--output", default=None, help="grades CSV (default: NN_name-grades.csv)")
    p.add_argument("--stats", default=None, help="statistics CSV (default: NN_name-stats.csv)")
    p.add_argument("--policy", choices=["first", "last"], default="first",
                   help="which attempt per question counts (default: first)")
    p.add_argument("--keys", default=None, help="keys.csv from 'quiz keys': check every attempt's chain")
    p.add_argument("--server-key", default=None,
                   help="the quiz server's key file: accept its signed attempts as vouched for")
    p.add_argument("--bom", action="store_true", help="write the CSVs as UTF-8 with BOM (Excel)")
    p.add_argument("--roster", default=None,
                   help="roster.csv: one row per roster student (absent ones too), unknown students apart")
    p.add_argument("--missing", choices=MISSING, default="zero",
                   help="with --roster: an absent student's score is 0 (default) or blank")
    term.add_parser(sub)
    p = sub.add_parser("keys", help="issue each roster student a key (keeps keys already issued)")
    p.add_argument("--roster", required=True, help="roster.csv with a student_id column")
    p.add_argument("-o", "--output", default="keys.csv", help="keys file (0600; default keys.csv)")
    add_install_key(sub)
    p = sub.add_parser("export", help="export to Moodle XML or GIFT")
    p.add_argument("paths", nargs="*", default=["quizzes"])
    p.add_argument("--format", required=True, choices=sorted(EXPORTERS))
    p.add_argument("-o", "--output", default="-", help="output file ('-' = stdout)")
    p.add_argument("--category", default="UMIRobot", help="top question-bank category")
    p = sub.add_parser("student", help="write the student versions (salted hashes, no key)")
    p.add_argument("paths", nargs="*", default=["quizzes"])
    p.add_argument("-o", "--output", required=True, help="directory for NN_name.quiz.json")
    p.add_argument("--force", action="store_true",
                   help="replace existing files that differ (default: keep them and report)")
    p = sub.add_parser("collect", help="instructors: fetch every response from the hub's quiz service "
                                       "(admin token in $JUPYTERHUB_API_TOKEN)")
    p.add_argument("--hub", required=True, help="the hub's URL, e.g. https://hub.example.edu")
    p.add_argument("-o", "--output", default="responses", help="folder for the response files (default responses)")
    return top


def cli(command: str, argv: list[str]) -> int:
    """Run ``umirobot-edu quiz ACTION ...``; returns the exit status."""
    args = parser(command).parse_args(argv)
    try:
        return ACTIONS[args.action](args)
    except (QuizFormatError, KeyFileError, ValueError, OSError) as exc:
        print(f"umirobot-edu {command} {args.action}: {exc}", file=sys.stderr)
        return 1


def check(args: argparse.Namespace) -> int:
    problems = check_quizzes(args.paths, args.min_questions, surveys=True)
    for prob in problems:
        print(prob, file=sys.stderr)
    if problems:
        print(f"{len(problems)} problem(s)", file=sys.stderr)
        return 1
    print(f"ok: {len(quiz_files(args.paths, surveys=True))} quiz file(s)")
    return 0


def student(args: argparse.Namespace) -> int:
    report = write_student_quizzes(args.paths, args.output, overwrite=args.force)
    print(report.summary())
    return 0


def grade(args: argparse.Namespace) -> int:
    # one question is enough here: an instructor may grade a short quiz
    quiz = parse_quiz(args.quiz, min_questions=1)
    if quiz.is_survey:  # its rating questions have no correct answer, and its answers are anonymous
        raise ValueError(f"{args.quiz} is a survey: nothing to grade (its answers are anonymous, on the hub: "
                         "umirobot-edu survey report)")
    keys = load_keys(args.keys) if args.keys else None
    server = parse_token(Path(args.server_key).read_text(encoding="utf-8"))[1] if args.server_key else None
    report = grade_responses(quiz, args.responses, policy=args.policy, keys=keys, server_key=server)
    if keys is None:
        print("signatures not checked (pass --keys keys.csv to detect forged or edited files)")
    out = Path(args.output or f"{quiz.name}-grades.csv")
    stats = Path(args.stats or out.with_name(out.stem.removesuffix("-grades") + "-stats.csv"))
    texts = {out: report.grades_csv(args.bom), stats: report.stats_csv(args.bom)}
    if args.roster:  # one row per roster student (absent ones too); who is on no row is a problem, not a row
        rows, stray = term.roster_rows(report, load_roster(args.roster), args.missing)
        texts[out] = term.quiz_csv(term.QuizResult(quiz.name, report, rows, stray), args.bom)
        for g in stray:
            report.problems.append(Problem(";".join(g.files), None, f"student {g.student!r} is not on the roster "
                                           "(left out of the grades; add a roster row or fix the id)"))
    for path, text in texts.items():
        backup = keep_previous(path, text)
        write_atomic(path, text)
        if backup:
            print(f"previous {path.name} differed; kept as {backup}")
    print(f"graded {len(report.grades)} student(s) -> {out}; statistics -> {stats}")
    for s in report.stats:
        print(f"  {s.question:<24} {s.correct}/{len(report.grades)} correct")
    for prob in report.problems:
        print(f"problem: {prob}", file=sys.stderr)
    if report.problems:
        print(f"{len(report.problems)} problem(s) reported above; nothing was dropped silently",
              file=sys.stderr)
        return 1
    return 0


def export(args: argparse.Namespace) -> int:
    quizzes = load_quizzes(args.paths)
    text = export_quizzes(quizzes, args.format, args.category)
    if args.output == "-":
        sys.stdout.write(text)
        return 0
    write_atomic(Path(args.output), text)
    print(f"exported {sum(len(q.questions) for q in quizzes)} question(s) from "
          f"{len(quizzes)} quiz(zes) to {args.output} ({args.format})")
    return 0


def keys(args: argparse.Namespace) -> int:
    new, kept = issue_keys(args.roster, args.output)
    print(f"{new} new key(s), {kept} kept -> {args.output} (0600). Send each student their "
          "install_command through the LMS; keep the file private.")
    return 0


def collect(args: argparse.Namespace) -> int:
    # the hub client is loaded only here: the other actions work without a hub
    from umirobot_edu.course.hub_client import HubServiceError
    from umirobot_edu.instructor.hub.collect import collect_responses

    try:
        files = collect_responses(args.output, hub_url=args.hub)
    except HubServiceError as exc:
        print(f"umirobot-edu quiz collect: {exc}", file=sys.stderr)
        return 1
    print(f"collected {len(files)} response file(s), signed by the hub's quiz server -> {args.output}\n"
          f"next: umirobot-edu quiz grade quizzes/NN_name.md {args.output} --server-key SERVER_KEY_FILE")
    return 0


#: ``quiz ACTION`` -> the function that runs it
ACTIONS = {"check": check, "student": student, "grade": grade, "export": export, "keys": keys,
           "install-key": install, "collect": collect, "term": lambda args: term.run(args, sys.stderr)}
