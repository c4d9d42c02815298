"""The challenge's results from the peer ballots: each team's mean per dimension, the winners, the page to post.

As the paper runs it, each student scores every team they are not in, in the
four dimensions (integers 1..5), and the team with the highest average wins
each dimension. :func:`team_scores` computes, for each team and dimension,
the mean of the ballots it received and how many ballots that mean stands on,
and names each dimension's winner; two teams with the same mean (compared
exactly, as fractions) are named together as a **tie**.

Ballots come from the hub (``umirobot-edu challenge collect --hub URL``: the
service vouches for who and when) or from students' signed local files
(:func:`read_local_files`: each checked against the student's quiz key in
``keys.csv``). A ballot that should not count (one's own team, an unknown
team, a score not an integer 1..5, after the deadline, a bad signature) is
left out with a message naming the file and the reason; nothing is dropped
silently.

What is posted (:func:`write_results`): ``results.png`` (bars per team in each
dimension), ``results.md`` and ``results.html`` (the means, the ballot counts,
the winners). No individual ballot appears there: only ``results.json``, the
instructor's own file (mode 0600), holds the per-team numbers the gradebook
may read; the ballots themselves stay in the collection.

**The results JSON** (``results.json``, :data:`RESULTS_FORMAT`)::

    {"format": "umirobot-edu-challenge-results", "version": 1,
     "challenge": "challenge", "graded": false,          # the course file lists its category?
     "dimensions": ["gripper", "master", "smoothness", "presentation"],
     "titles": {"gripper": "best gripper", ...},
     "teams": [{"id": "red", "name": "Red", "members": ["s01", ...],
                "means": {"gripper": 4.25, ...},         # None: no ballot for that team
                "ballots": 6,                            # ballots this team received
                "overall": 3.9375}, ...],                # mean of its four means (None if any is None)
     "winners": {"gripper": {"teams": ["red"], "mean": 4.25, "tie": false}, ...},
     "voters": 9, "ballots": 18, "left_out": ["why each ballot was left out", ...]}
"""
from __future__ import annotations

import html
import json
from dataclasses import dataclass
from datetime import datetime
from fractions import Fraction
from pathlib import Path

from umirobot_edu.course.challenge import (DIMENSION_TITLES, DIMENSIONS, ChallengeError, Teams, TeamInfo,
                                           check_ballot_team, check_scores, local_mac, read_local)
from umirobot_edu.course.quiz.keys import normalise_id
from umirobot_edu.course.safe_files import write_atomic

__all__ = ["Ballot", "team_scores", "read_collection", "read_local_files", "write_results", "teams_of_course",
           "RESULTS_FORMAT"]

RESULTS_FORMAT = "umirobot-edu-challenge-results"


@dataclass(frozen=True)
class Ballot:
    """One student's scores for one team, and when they were given (the service's clock on the hub)."""

    student: str
    team: str
    scores: dict
    time: str = ""
    source: str = ""


def teams_of_course(course) -> Teams:
    """The course file's teams and the ballots' window (the ``challenge`` assessment's release and due)."""
    challenge = course.of_kind("challenge")
    if not course.teams:
        raise ChallengeError(f"{course.path} has no [[team]] tables: the challenge needs its teams")
    return Teams(tuple(TeamInfo(t.id, t.members, t.name) for t in course.teams),
                 challenge[0].release if challenge else None, challenge[0].due if challenge else None)


def _admit(b: Ballot, teams: Teams, left_out: list[str]) -> Ballot | None:
    """``b`` if it counts under the rules, else None with the reason in ``left_out``."""
    try:
        scores = check_scores(b.scores)
        check_ballot_team(b.student, b.team, teams)
        if teams.closes and b.time and datetime.fromisoformat(b.time) >= teams.closes:
            raise ChallengeError(f"given at {b.time}, after the deadline {teams.closes.isoformat()}")
    except (ChallengeError, ValueError, TypeError) as exc:
        left_out.append(f"{b.source or 'ballot'}: {b.student} -> {b.team}: left out ({exc})")
        return None
    return Ballot(b.student, b.team, scores, b.time, b.source)


def team_scores(teams: Teams, ballots: list[Ballot], graded: bool = False, challenge: str = "challenge") -> dict:
    """Each team's mean per dimension, its ballot count and each dimension's winner (the results JSON).

    Parameters
    ----------
    teams : Teams
        The teams (and the deadline: a ballot timed after it is left out).
    ballots : list of Ballot
        Every ballot collected; one per student and team counts (the last given, by time).
    graded : bool
        Whether the course file lists the challenge's category (recorded for the gradebook).

    Returns
    -------
    dict
        The results JSON (shape in the module docstring).

    Examples
    --------
    >>> from umirobot_edu.course.challenge import Teams, TeamInfo
    >>> t = Teams((TeamInfo("a", ("s1",)), TeamInfo("b", ("s2",))))
    >>> r = team_scores(t, [Ballot("s1", "b", dict(gripper=4, master=3, smoothness=5, presentation=2)),
    ...                     Ballot("s2", "a", dict(gripper=4, master=4, smoothness=1, presentation=2))])
    >>> r["winners"]["gripper"], r["winners"]["master"]["teams"]
    ({'teams': ['a', 'b'], 'mean': 4.0, 'tie': True}, ['a'])
    """
    left_out: list[str] = []
    latest: dict[tuple[str, str], Ballot] = {}
    for b in sorted(ballots, key=lambda b: b.time):
        ok = _admit(b, teams, left_out)
        if ok is not None:
            latest[(normalise_id(ok.student), ok.team)] = ok  # a changed ballot replaces the earlier one
    rows, exact = [], {}
    for t in teams.teams:
        mine = [b for (_, team), b in latest.items() if team == t.id]
        means = {d: (Fraction(sum(b.scores[d] for b in mine), len(mine)) if mine else None) for d in DIMENSIONS}
        exact[t.id] = means
        overall = (sum(means.values()) / len(DIMENSIONS)) if mine else None
        rows.append({"id": t.id, "name": t.title, "members": list(t.members),
                     "means": {d: (float(m) if m is not None else None) for d, m in means.items()},
                     "ballots": len(mine), "overall": float(overall) if overall is not None else None})
    winners = {}
    for d in DIMENSIONS:
        scored = {tid: m[d] for tid, m in exact.items() if m[d] is not None}
        if not scored:
            winners[d] = {"teams": [], "mean": None, "tie": False}
            continue
        best = max(scored.values())
        top = [tid for tid, m in scored.items() if m == best]  # exact fractions: 13/3 ties 13/3, never 4.333...
        winners[d] = {"teams": top, "mean": float(best), "tie": len(top) > 1}
    return {"format": RESULTS_FORMAT, "version": 1, "challenge": challenge, "graded": bool(graded),
            "dimensions": list(DIMENSIONS), "titles": dict(DIMENSION_TITLES), "teams": rows, "winners": winners,
            "voters": len({s for s, _ in latest}), "ballots": len(latest), "left_out": left_out}


# -- reading ballots ------------------------------------------------------------------------------------
def read_collection(path: str | Path) -> tuple[list[Ballot], list[dict], dict]:
    """``(ballots, statements, the whole collection)`` of ``challenge collect --hub``'s file."""
    p = Path(path)
    try:
        data = json.loads(p.read_text(encoding="utf-8"))
        ballots = [Ballot(str(b["student"]), str(b["team"]), b["scores"], str(b.get("time", "")), f"{p.name} (hub)")
                   for b in data["ballots"]]
    except (OSError, ValueError, KeyError, TypeError) as exc:
        raise ChallengeError(f"{p}: not a challenge collection ({type(exc).__name__}: {exc}); expected the file "
                             "of 'umirobot-edu challenge collect --hub URL'") from None
    return ballots, list(data.get("statements", [])), data


def read_local_files(folder: str | Path, keys: dict[str, bytes]) -> tuple[list[Ballot], list[dict], list[str]]:
    """Ballots and statements of the students' signed files in ``folder`` (``challenge__*.json``).

    A file whose signature does not verify under its student's key (``keys.csv``) counts for
    nothing, and is named in the returned problems with why.
    """
    ballots, statements, problems = [], [], []
    for path in sorted(Path(folder).glob("challenge__*.json")):
        try:
            data = read_local(path)
            student = str(data["student"])
        except (ChallengeError, KeyError) as exc:
            problems.append(f"{path.name}: not counted ({exc})")
            continue
        key = keys.get(normalise_id(student))
        if key is None:
            problems.append(f"{path.name}: not counted ({student!r} has no key in keys.csv)")
            continue
        if data.get("mac") != local_mac(key, student, data["ballots"], data.get("statement")):
            problems.append(f"{path.name}: not counted (its signature does not verify under {student!r}'s key: "
                            "edited by hand, or written by someone else)")
            continue
        for team, b in data["ballots"].items():
            ballots.append(Ballot(student, team, b.get("scores"), str(b.get("time", "")), f"{path.name} (local)"))
        if data.get("statement"):
            statements.append(dict(data["statement"], student=student))
    return ballots, statements, problems


# -- what is posted -------------------------------------------------------------------------------------
def _fmt(x) -> str:
    return "-" if x is None else f"{x:.2f}"


def _winner_text(results: dict, d: str) -> str:
    w = results["winners"][d]
    names = {t["id"]: t["name"] for t in results["teams"]}
    if not w["teams"]:
        return "no ballot"
    who = " and ".join(names[t] for t in w["teams"])
    return f"tie: {who} ({_fmt(w['mean'])})" if w["tie"] else f"{who} ({_fmt(w['mean'])})"


def results_markdown(results: dict, title: str = "Teleoperation challenge: results") -> str:
    """The page to post, in Markdown: winners, then each team's means and ballot counts."""
    dims = results["dimensions"]
    lines = [f"# {title}", "",
             "Each student scored, confidentially, every team they are not in, from 1 to 5 in four dimensions; "
             "the team with the highest average wins each dimension. These results do not affect grades.", "",
             "![Mean peer score per team and dimension](results.png)", "", "## Winners", ""]
    lines += [f"- **{results['titles'][d]}**: {_winner_text(results, d)}" for d in dims]
    lines += ["", "## Mean score per team (ballots received)", "",
              "| team | " + " | ".join(results["titles"][d] for d in dims) + " | ballots |",
              "|---|" + "---:|" * (len(dims) + 1)]
    for t in results["teams"]:
        lines.append(f"| {t['name']} | " + " | ".join(_fmt(t["means"][d]) for d in dims) + f" | {t['ballots']} |")
    lines += ["", f"{results['ballots']} ballots from {results['voters']} students."]
    return "\n".join(lines) + "\n"


def results_html(results: dict, title: str = "Teleoperation challenge: results") -> str:
    """The same page as one HTML file (the chart beside it as ``results.png``)."""
    dims, e = results["dimensions"], html.escape
    rows = "".join(f"<tr><td>{e(t['name'])}</td>" + "".join(f"<td>{_fmt(t['means'][d])}</td>" for d in dims)
                   + f"<td>{t['ballots']}</td></tr>" for t in results["teams"])
    winners = "".join(f"<li><b>{e(results['titles'][d])}</b>: {e(_winner_text(results, d))}</li>" for d in dims)
    return ("<!DOCTYPE html>\n<html lang=\"en\"><head><meta charset=\"utf-8\">"
            f"<title>{e(title)}</title><style>body{{font-family:sans-serif;max-width:60em;margin:2em auto}}"
            "td,th{padding:.3em .8em;text-align:right}td:first-child,th:first-child{text-align:left}"
            "table{border-collapse:collapse}tr:nth-child(even){background:#f2f2f2}</style></head><body>"
            f"<h1>{e(title)}</h1><p>Each student scored, confidentially, every team they are not in, from 1 to 5 "
            "in four dimensions; the team with the highest average wins each dimension. These results do not "
            "affect grades.</p><img src=\"results.png\" alt=\"Mean peer score per team and dimension\" "
            f"style=\"max-width:100%\"><h2>Winners</h2><ul>{winners}</ul>"
            "<h2>Mean score per team (ballots received)</h2><table><tr><th>team</th>"
            + "".join(f"<th>{e(results['titles'][d])}</th>" for d in dims) + "<th>ballots</th></tr>"
            + rows + f"</table><p>{results['ballots']} ballots from {results['voters']} students.</p>"
            "</body></html>\n")


def save_chart(fig, ax, path: str | Path) -> Path:
    """Finish a posted chart the same way for the challenge and the survey: no top or right spine, tight, PNG."""
    import matplotlib.pyplot as plt

    ax.spines[["top", "right"]].set_visible(False)
    fig.tight_layout()
    out = Path(path)
    out.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(out)
    plt.close(fig)
    return out


def results_chart(results: dict, path: str | Path) -> Path:
    """``results.png``: in each dimension one bar per team (its mean), the winner's bar outlined, 10 pt text."""
    import matplotlib

    matplotlib.use("Agg")  # a file, never a window: this runs in a terminal or on a server
    import matplotlib.pyplot as plt
    import numpy as np

    dims, teams = results["dimensions"], results["teams"]
    width = 0.8 / max(len(teams), 1)
    fig, ax = plt.subplots(figsize=(min(16.0, max(9.0, 0.75 * len(dims) * max(len(teams), 2))), 4.8), dpi=150)
    x = np.arange(len(dims))
    for i, t in enumerate(teams):
        values = [t["means"][d] or 0.0 for d in dims]
        edge = ["black" if t["id"] in results["winners"][d]["teams"] else "none" for d in dims]
        bars = ax.bar(x + (i - (len(teams) - 1) / 2) * width, values, width * 0.92, label=t["name"],
                      color=f"C{i % 10}", edgecolor=edge, linewidth=2)
        for bar, d in zip(bars, dims):
            if t["means"][d] is not None:
                ax.text(bar.get_x() + bar.get_width() / 2, bar.get_height() + 0.06, f"{t['means'][d]:.2f}",
                        ha="center", va="bottom", fontsize=9)
    ax.set_xticks(x, [results["titles"][d] for d in dims], fontsize=10)
    ax.set_ylim(0, 5.6)
    ax.set_yticks(range(0, 6))
    ax.tick_params(axis="y", labelsize=10)
    ax.set_ylabel("mean peer score (1 to 5)", fontsize=10)
    ax.set_title("Teleoperation challenge: mean peer score (winner outlined)", fontsize=11)
    from matplotlib.patches import Patch

    # the legend's own patches: a team's first bar may carry the winner's outline, which would read as the team's
    handles = [Patch(facecolor=f"C{i % 10}", label=t["name"]) for i, t in enumerate(teams)]
    handles.append(Patch(facecolor="white", edgecolor="black", linewidth=2, label="winner (every team of a tie)"))
    ax.legend(handles=handles, fontsize=9, loc="upper center", bbox_to_anchor=(0.5, -0.1),
              ncol=min(len(handles), 7), frameon=False)
    return save_chart(fig, ax, path)


def write_results(results: dict, out_dir: str | Path) -> dict[str, Path]:
    """Write the page to post (``results.png``, ``.md``, ``.html``) and the instructor's ``results.json`` (0600)."""
    out = Path(out_dir)
    written = {"png": results_chart(results, out / "results.png")}
    for name, text in (("md", results_markdown(results)), ("html", results_html(results)),
                       ("json", json.dumps(results, indent=1, ensure_ascii=False) + "\n")):
        write_atomic(out / f"results.{name}", text)
        written[name] = out / f"results.{name}"
    for name in ("md", "html"):
        written[name].chmod(0o644)  # to be posted
    written["json"].chmod(0o600)  # the instructor's: it lists why ballots were left out, naming their students
    return written
