"""The end-of-course survey's report: each component's mean, as the paper's chart of bars stacked by semester.

The paper's students rate the course's components (groupwork, lectures,
UMIRobot, the teleoperation challenge, the Slack workspace) from 1 to 5, and
its figure "course rating" shows, for each component, the average over every
semester as one bar made of each semester's contribution. With ``n_s``
responses to a component in semester ``s`` with mean ``m_s`` and ``N = sum n_s``
in all, the overall mean is ``M = sum n_s m_s / N``, so the bar's segment of
semester ``s`` is

    ``segment_s = n_s * m_s / N``,   and   ``sum_s segment_s = M``.

A semester with more students contributes a longer segment; each segment is
that semester's share of the overall mean, not its own mean (the table gives
those).

Each semester's responses are one collection (``umirobot-edu survey collect
--hub URL``), anonymous: answers without a user or a time (the hub's service
keeps them so, :mod:`umirobot_edu.instructor.hub.service.challenge`). No report
is made from fewer than :data:`MIN_SURVEY_RESPONSES` responses in all. A semester
with few responses still shows its mean through its segment (``n_s`` and ``N``
are printed): the anonymity is that of the group, as in any survey.
"""
from __future__ import annotations

import json
from dataclasses import dataclass
from pathlib import Path

from umirobot_edu.course.safe_files import write_atomic
from umirobot_edu.instructor.challenge.results import save_chart
from umirobot_edu.instructor.hub.service.challenge import MIN_SURVEY_RESPONSES, SURVEY_FORMAT

__all__ = ["SurveyError", "ComponentStats", "load_collection", "survey_stats", "survey_table", "survey_chart",
           "write_report"]

#: the paper's names of its five components, for the chart (a question id not here is shown as it is)
COMPONENT_LABELS = {"groupwork": "Groupwork", "lectures": "Lectures", "umirobot": "UMIRobot",
                    "challenge": "Teleoperation\nchallenge", "slack": "Slack\nworkspace"}


class SurveyError(ValueError):
    """A survey collection cannot be reported; ``str()`` says why and what is expected."""


@dataclass(frozen=True)
class ComponentStats:
    """One component over the semesters: per semester ``(n_s, mean_s)``, the overall ``N``, mean, segments."""

    question: str
    per_semester: dict[str, tuple[int, float | None]]
    n: int
    mean: float | None
    #: semester -> n_s * mean_s / N, summing to ``mean``
    segments: dict[str, float]


def load_collection(path: str | Path) -> dict:
    """One semester's collection (``survey collect``'s file); :class:`SurveyError` if unreadable or too small."""
    p = Path(path)
    try:
        data = json.loads(p.read_text(encoding="utf-8"))
    except (OSError, ValueError) as exc:
        raise SurveyError(f"{p}: cannot read the survey collection ({exc})") from None
    if not isinstance(data, dict) or data.get("format") != SURVEY_FORMAT or not isinstance(data.get("responses"), list):
        raise SurveyError(f"{p}: not a survey collection (expected format {SURVEY_FORMAT!r}, from "
                          "'umirobot-edu survey collect --hub URL')")
    return data


def survey_stats(collections: list[dict]) -> tuple[list[str], list[ComponentStats]]:
    """``(semesters in order, stats per component)`` of one or more semesters' collections.

    Components are the questions of the first collection, in its order; a semester named
    twice is refused (its responses would count twice).

    Examples
    --------
    >>> a = {"semester": "A", "questions": [{"id": "q"}], "responses": [{"q": 5}, {"q": 3}, {"q": 4}, {"q": 4}]}
    >>> b = {"semester": "B", "questions": [{"id": "q"}], "responses": [{"q": 2}]}
    >>> _, (q,) = survey_stats([a, b])
    >>> q.mean, q.segments        # (5 + 3 + 4 + 4 + 2) / 5; A: 4 * 4 / 5, B: 1 * 2 / 5
    (3.6, {'A': 3.2, 'B': 0.4})
    """
    total = sum(len(c.get("responses", [])) for c in collections)
    if total < MIN_SURVEY_RESPONSES:
        raise SurveyError(f"{total} response(s) in all; no report is made from fewer than {MIN_SURVEY_RESPONSES} "
                          "(a small group's answers are recognisable)")
    semesters = [str(c.get("semester")) for c in collections]
    twice = sorted({s for s in semesters if semesters.count(s) > 1})
    if twice:
        raise SurveyError(f"semester(s) {twice} given twice; give each semester's collection once")
    questions = [q["id"] for q in collections[0].get("questions", [])] if collections else []
    stats = []
    for qid in questions:
        per: dict[str, tuple[int, float | None]] = {}
        sums: dict[str, int] = {}
        for s, c in zip(semesters, collections):
            values = [r[qid] for r in c["responses"] if isinstance(r.get(qid), int) and not isinstance(r[qid], bool)]
            sums[s] = sum(values)
            per[s] = (len(values), sum(values) / len(values) if values else None)
        n = sum(k for k, _ in per.values())
        mean = sum(sums.values()) / n if n else None
        segments = {s: (per[s][0] * per[s][1] / n if n and per[s][1] is not None else 0.0) for s in semesters}
        stats.append(ComponentStats(qid, per, n, mean, segments))
    return semesters, stats


def survey_table(semesters: list[str], stats: list[ComponentStats]) -> str:
    """The table of means and counts, in Markdown: per component each semester's mean (n) and the overall."""
    lines = ["| component | " + " | ".join(f"{s} mean (n)" for s in semesters) + " | overall mean (N) |",
             "|---|" + "---:|" * (len(semesters) + 1)]
    for c in stats:
        cells = [f"{m:.2f} ({k})" if m is not None else f"- ({k})" for k, m in (c.per_semester[s] for s in semesters)]
        overall = f"{c.mean:.2f} ({c.n})" if c.mean is not None else f"- ({c.n})"
        lines.append(f"| {COMPONENT_LABELS.get(c.question, c.question).replace(chr(10), ' ')} | "
                     + " | ".join(cells) + f" | {overall} |")
    return "\n".join(lines) + "\n"


def survey_chart(semesters: list[str], stats: list[ComponentStats], path: str | Path) -> Path:
    """The paper's chart: per component the overall mean, as one stacked segment per semester (PNG)."""
    import matplotlib

    matplotlib.use("Agg")  # a file, never a window
    import matplotlib.pyplot as plt
    import numpy as np

    fig, ax = plt.subplots(figsize=(8.5, 4.8), dpi=150)
    x = np.arange(len(stats))
    bottom = np.zeros(len(stats))
    for i, s in enumerate(semesters):
        heights = np.array([c.segments[s] for c in stats])
        ax.bar(x, heights, 0.6, bottom=bottom, color=f"C{i % 10}", label=s, edgecolor="white", linewidth=0.8)
        bottom += heights
    for xi, c in zip(x, stats):
        if c.mean is not None:
            ax.text(xi, c.mean + 0.06, f"{c.mean:.2f}", ha="center", va="bottom", fontsize=10)
    ax.set_xticks(x, [COMPONENT_LABELS.get(c.question, c.question) for c in stats], fontsize=10)
    ax.set_ylim(0, 5.5)
    ax.set_yticks(range(0, 6))
    ax.tick_params(axis="y", labelsize=10)
    ax.set_ylabel("mean rating (1 to 5)", fontsize=10)
    ax.set_title("Course rating: each semester's share of the overall mean", fontsize=11)
    ax.legend(title="semester", fontsize=9, title_fontsize=9, loc="upper left", bbox_to_anchor=(1.01, 1.0),
              frameon=False)
    return save_chart(fig, ax, path)


def write_report(collections: list[dict], out_dir: str | Path) -> dict[str, Path]:
    """``survey.png`` (the chart), ``survey.md`` (the table) and ``survey.json`` (the numbers) in ``out_dir``."""
    semesters, stats = survey_stats(collections)
    out = Path(out_dir)
    written = {"png": survey_chart(semesters, stats, out / "survey.png")}
    total = sum(len(c["responses"]) for c in collections)
    md = ("# Course rating\n\nStudents rated each component of the course from 1 (lowest) to 5 (highest), "
          f"anonymously: {total} responses over {len(semesters)} semester(s). Each bar is the overall mean; "
          "its segments are each semester's share of it (n_s x mean_s / N).\n\n![Course rating](survey.png)\n\n"
          + survey_table(semesters, stats))
    numbers = {"semesters": semesters, "components": [
        {"id": c.question, "n": c.n, "mean": c.mean, "segments": c.segments,
         "per_semester": {s: {"n": k, "mean": m} for s, (k, m) in c.per_semester.items()}} for c in stats]}
    for name, text in (("md", md), ("json", json.dumps(numbers, indent=1) + "\n")):
        write_atomic(out / f"survey.{name}", text)
        written[name] = out / f"survey.{name}"
    written["md"].chmod(0o644)  # anonymous means and counts, to post or to show
    return written
