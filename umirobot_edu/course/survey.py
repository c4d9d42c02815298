"""The end-of-course survey as students answer it: on the hub only, anonymously.

``umirobot-edu survey show`` prints the survey's questions; ``umirobot-edu survey answer
groupwork=4 lectures=5 umirobot=4 challenge=5 slack=3`` sends your answer to the hub's
``umirobot-quiz`` service, once per semester. The service keeps the answers without your
name or the time (only the list of who answered, so nobody answers twice), and the
instructor sees nothing before five students have answered
(:mod:`umirobot_edu.instructor.hub.service.challenge`).

There is no local survey file: a file on your laptop is yours and has your name on it,
so it cannot be anonymous. Off the hub the command says so and writes nothing.
"""
from __future__ import annotations

import argparse
import json
import sys

from umirobot_edu.course.hub_client import HubServiceError, on_hub, request

__all__ = ["parse_answers", "add_student_actions", "run_student_action", "cli"]

NOT_ON_HUB = ("the survey is answered on the course hub only: a local file has your name on it, so it cannot be "
              "anonymous. Run this in your hub server's terminal, or give --hub URL")


class SurveyAnswerError(ValueError):
    """An answer refused before anything is sent; ``str()`` says what is expected."""


def parse_answers(items: list[str]) -> dict:
    """``["groupwork=4", "lectures=b"]`` -> ``{"groupwork": 4, "lectures": "b"}`` (numbers as integers).

    The service checks each value against its question's scale and names what it takes.
    """
    answers: dict = {}
    for item in items:
        qid, sep, value = item.partition("=")
        if not sep or not qid.strip() or not value.strip():
            raise SurveyAnswerError(f"{item!r}: write QUESTION=VALUE, e.g. groupwork=4")
        value = value.strip()
        if qid.strip() in answers:
            raise SurveyAnswerError(f"{qid.strip()!r} answered twice")
        answers[qid.strip()] = int(value) if value.lstrip("-").isdigit() else value
    return answers


def add_student_actions(sub: argparse._SubParsersAction) -> None:
    """The students' actions of ``umirobot-edu survey`` (the instructor's command adds its own)."""
    p = sub.add_parser("show", help="the survey's questions and whether you have answered")
    p.add_argument("--hub", default=None, help="the hub's URL (default: the hub this server runs on)")
    p = sub.add_parser("answer", help="answer the survey (once; anonymous)")
    p.add_argument("answers", nargs="+", metavar="QUESTION=VALUE", help="e.g. groupwork=4 lectures=5")
    p.add_argument("--hub", default=None, help="the hub's URL (default: the hub this server runs on)")


def run_student_action(args: argparse.Namespace) -> int:
    if not (args.hub or on_hub()):
        raise SurveyAnswerError(NOT_ON_HUB)
    hub = {"hub_url": args.hub} if args.hub else {}
    if args.action == "show":
        survey = request("GET", "api/survey", **hub)
        print(f"{survey['title']} ({survey['semester']}): {survey['intro']}")
        for q in survey["questions"]:
            scale = (f"{q['values'][0]}..{q['values'][-1]}" if not q["choices"]
                     else ", ".join(f"{i}={c}" for i, c in enumerate(q["choices"], 1)))
            print(f"  {q['id']:<12} {q['text'].splitlines()[0]}  [{scale}]")
        print("you have answered it: thank you" if survey["answered"] else
              "answer with: umirobot-edu survey answer " + " ".join(f"{q['id']}=N" for q in survey["questions"]))
        return 0
    r = request("POST", "api/survey", body=json.dumps({"answers": parse_answers(args.answers)}).encode(), **hub)
    print(f"your answer to the {r['semester']} survey is recorded, without your name or the time. Thank you.")
    return 0


def cli(command: str, argv: list[str]) -> int:
    """``umirobot-edu survey show|answer``: the students' command; the exit status."""
    top = argparse.ArgumentParser(prog=f"umirobot-edu {command}", description="The end-of-course survey (on the hub).")
    add_student_actions(top.add_subparsers(dest="action", required=True))
    args = top.parse_args(argv)
    try:
        return run_student_action(args)
    except (SurveyAnswerError, HubServiceError) as exc:
        print(f"umirobot-edu {command} {args.action}: {exc}", file=sys.stderr)
        return 1
