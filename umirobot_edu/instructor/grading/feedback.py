"""Per-student feedback files (Markdown) for local grading: ``OUT/feedback/<name>.md``.

What Gradescope would show the student, as a file the instructor hands out
(an LMS feedback file upload, an email). While grades are not published, only
``visible`` tests are named and no total is given, exactly as in
``SubmissionResult.to_gradescope``; ``published=True`` (``gradebook OUT
--published``) shows every test and the total.
"""
from __future__ import annotations

from pathlib import Path

from umirobot_edu.course.safe_files import write_atomic
from umirobot_edu.instructor.grading.roster import result_name
from umirobot_edu.instructor.grading.rows import Row

__all__ = ["feedback_markdown", "write_feedback"]


def _md(text: str) -> str:
    """Student text inside a fenced block, so Markdown in it is shown, not rendered."""
    fence = "```"
    while fence in text:
        fence += "`"
    return f"{fence}text\n{text.rstrip()}\n{fence}"


def feedback_markdown(row: Row, title: str, published: bool = False) -> str:
    """The feedback of one row as Markdown (see the module docstring)."""
    who = row.student.name or row.student.student_id if row.student else row.submission
    lines = [f"# {title}: feedback for {who}", ""]
    if row.score is None:
        return "\n".join(lines + ["No submission was received.", ""])
    hidden = [t for t in row.tests if t.get("visibility", "visible") != "visible"]
    if published or not hidden:
        lines += [f"**Score: {row.score:g} / {row.max_score:g}**", ""]
    else:
        lines += [f"{len(hidden)} more test(s) are hidden until grades are published; your total "
                  "appears then.", ""]
    if row.notes:
        lines += ["## Notes", ""] + [f"- {n}" for n in row.notes if n != "not in the roster"] + [""]
    lines += ["## Tests", "", "| test | score | result |", "|---|---|---|"]
    shown = [t for t in row.tests if published or t.get("visibility", "visible") == "visible"]
    for t in shown:
        status = t.get("status", "")
        lines.append(f"| {t.get('name')} | {t.get('score', 0):g} / {t.get('max_score', 0):g} | {status} |")
    lines.append("")
    for t in shown:
        if t.get("status") != "passed" and t.get("output"):
            lines += [f"### {t.get('name')}", "", _md(str(t["output"])), ""]
    return "\n".join(lines)


def write_feedback(folder: Path, rows: list[Row], title: str, published: bool = False) -> Path:
    """Write ``folder/<name>.md`` for every row (0600: they hold marks); returns ``folder``."""
    folder.mkdir(parents=True, exist_ok=True)
    folder.chmod(0o700)
    used: set[str] = set()
    for row in rows:
        name = result_name(row.student.student_id if row.student else row.submission)
        stem, n = name, 1
        while stem in used:  # two ids that differ only in characters a file name cannot hold
            n += 1
            stem = f"{name}-{n}"
        used.add(stem)
        write_atomic(folder / f"{stem}.md", feedback_markdown(row, title, published))
    return folder
