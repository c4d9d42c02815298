"""Batch statistics per test: ``OUT/statistics.csv`` and a score histogram ``OUT/histogram.png``.

The statistics say which tests the class found hard (pass rate, mean score
per test); the histogram shows the spread of percentages. matplotlib draws
it with the Agg backend (no display needed); without matplotlib only the CSV
is written.
"""
from __future__ import annotations

import io
from pathlib import Path

from umirobot_edu.course.safe_files import write_atomic
from umirobot_edu.instructor.grading.csv_safe import csv_text
from umirobot_edu.instructor.grading.rows import Row

__all__ = ["statistics_rows", "histogram_png", "write_statistics"]


def statistics_rows(rows: list[Row]) -> list[list]:
    """Header and one row per test: submissions, passed, pass rate (%), mean score, max score."""
    graded = [r for r in rows if r.score is not None]
    order: dict[str, None] = {}
    for r in graded:
        order.update((t.get("name", "?"), None) for t in r.tests)
    table = [["test", "submissions", "passed", "pass_rate_percent", "mean_score", "max_score"]]
    for name in order:
        entries = [t for r in graded for t in r.tests if t.get("name") == name]
        passed = sum(1 for t in entries if t.get("status") == "passed")
        mean = sum(float(t.get("score", 0)) for t in entries) / len(entries) if entries else 0.0
        top = max((float(t.get("max_score", 0)) for t in entries), default=0.0)
        rate = 100.0 * passed / len(entries) if entries else 0.0
        table.append([name, len(entries), passed, f"{rate:.1f}", f"{mean:.3g}", f"{top:g}"])
    return table


def histogram_png(rows: list[Row], bins: int = 10) -> bytes | None:
    """The histogram of percentages (0-100 %, ``bins`` bins) as PNG bytes; None without matplotlib."""
    try:
        from matplotlib.figure import Figure
    except ImportError:
        return None
    # Figure() with no pyplot uses the Agg canvas: no display, no global state
    percents = [r.percent for r in rows if r.percent is not None]
    fig = Figure(figsize=(6, 3.5), dpi=100)
    ax = fig.add_subplot()
    ax.hist(percents, bins=bins, range=(0, 100), color="#3b6ea8", edgecolor="white")
    ax.set_xlabel("score (%)")
    ax.set_ylabel("submissions")
    ax.set_title(f"{len(percents)} submission(s)")
    buf = io.BytesIO()
    fig.savefig(buf, format="png")
    return buf.getvalue()


def write_statistics(out: Path, rows: list[Row]) -> dict[str, Path]:
    """Write ``statistics.csv`` and (with matplotlib) ``histogram.png`` into ``out``, 0600."""
    written = {"statistics": out / "statistics.csv"}
    write_atomic(written["statistics"], csv_text(statistics_rows(rows)))
    png = histogram_png(rows)
    if png is not None:
        written["histogram"] = out / "histogram.png"
        write_atomic(written["histogram"], png)
    return written
