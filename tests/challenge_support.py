"""The challenge's and the survey's test class, shared by tests/test_challenge.py and the demo hub's test.

Nine students in three teams; each scores the two teams they are not in (18 ballots). The scores are
chosen so that each dimension's result is known by hand (EXPECTED_MEANS, written out, not computed):
red wins "best gripper", green and blue tie on "best master device", blue wins "smoothest
teleoperation", green wins "best presentation". Thirteen survey responses: the nine of this semester
and four of another, with the segments of the paper's chart worked out by hand (EXPECTED_SEGMENTS).
"""
from __future__ import annotations

from datetime import datetime, timedelta, timezone
from fractions import Fraction as F
from pathlib import Path

import numpy as np
import pytest

TEAMS = {"red": ["s01", "s02", "s03"], "green": ["s04", "s05", "s06"], "blue": ["s07", "s08", "s09"]}
STUDENTS = [s for members in TEAMS.values() for s in members]


def team_of(student: str) -> str:
    return next(t for t, m in TEAMS.items() if student in m)

OTHER_SEMESTER = ["p01", "p02", "p03", "p04"]
SEMESTER, PREVIOUS = "2027-spring", "2026-fall"
DIMS = ("gripper", "master", "smoothness", "presentation")

#: team -> dimension -> the six scores it receives, from its voters in STUDENTS order
RECEIVED = {
    "red": {"gripper": [5, 5, 4, 5, 4, 5], "master": [3, 3, 3, 3, 3, 3],
            "smoothness": [2, 3, 2, 3, 2, 3], "presentation": [4, 4, 4, 4, 4, 4]},
    "green": {"gripper": [3, 4, 3, 3, 4, 3], "master": [4, 4, 4, 5, 4, 3],
              "smoothness": [3, 3, 3, 3, 3, 3], "presentation": [5, 4, 5, 4, 5, 4]},
    "blue": {"gripper": [4, 3, 4, 4, 3, 4], "master": [4, 4, 4, 4, 4, 4],
             "smoothness": [5, 5, 4, 5, 5, 4], "presentation": [3, 3, 3, 3, 3, 3]},
}
#: by hand: red gripper 28/6, ...; the master tie is 24/6 = 24/6
EXPECTED_MEANS = {
    "red": {"gripper": F(28, 6), "master": F(3), "smoothness": F(15, 6), "presentation": F(4)},
    "green": {"gripper": F(20, 6), "master": F(24, 6), "smoothness": F(3), "presentation": F(27, 6)},
    "blue": {"gripper": F(22, 6), "master": F(4), "smoothness": F(28, 6), "presentation": F(3)},
}
EXPECTED_WINNERS = {"gripper": (["red"], False), "master": (["green", "blue"], True),
                    "smoothness": (["blue"], False), "presentation": (["green"], False)}


def ballots() -> list[tuple[str, str, dict]]:
    """``(voter, team, scores)``: every voter scores each team they are not in, with RECEIVED's scores."""
    out = []
    for team, members in TEAMS.items():
        voters = [s for s in STUDENTS if s not in members]
        for i, voter in enumerate(voters):
            out.append((voter, team, {d: RECEIVED[team][d][i] for d in DIMS}))
    return out


#: the survey: this semester's nine, the other semester's four (groupwork .. slack)
SURVEY_NOW = [dict(groupwork=g, lectures=l, umirobot=u, challenge=c, slack=s) for g, l, u, c, s in (
    (5, 4, 5, 5, 3), (4, 4, 5, 4, 3), (4, 5, 4, 5, 2), (5, 4, 5, 4, 3), (3, 4, 4, 5, 3),
    (4, 3, 5, 4, 2), (5, 4, 4, 5, 4), (4, 4, 5, 4, 3), (4, 4, 5, 5, 4))]
SURVEY_BEFORE = [dict(groupwork=g, lectures=l, umirobot=u, challenge=c, slack=s) for g, l, u, c, s in (
    (3, 5, 4, 4, 2), (4, 4, 4, 3, 1), (3, 5, 5, 4, 2), (2, 4, 3, 5, 3))]
#: by hand, N = 13: groupwork this semester sums 38 (mean 38/9), before 12 (mean 3): segments 38/13, 12/13
EXPECTED_SEGMENTS = {
    "groupwork": {SEMESTER: F(38, 13), PREVIOUS: F(12, 13)},
    "lectures": {SEMESTER: F(36, 13), PREVIOUS: F(18, 13)},
    "umirobot": {SEMESTER: F(42, 13), PREVIOUS: F(16, 13)},
    "challenge": {SEMESTER: F(41, 13), PREVIOUS: F(16, 13)},
    "slack": {SEMESTER: F(27, 13), PREVIOUS: F(8, 13)},
}
EXPECTED_SEMESTER_MEANS = {"groupwork": {SEMESTER: F(38, 9), PREVIOUS: F(3)}}


def course_toml(folder: Path, semester: str = SEMESTER, closes: datetime | None = None,
                graded: bool = False) -> Path:
    """A course file with the three teams, a challenge open now (until ``closes``) and the survey open now."""
    now = datetime.now(timezone.utc)
    opens = (now - timedelta(days=2)).strftime("%Y-%m-%dT%H:%M:%SZ")
    closes = (closes or now + timedelta(days=30)).strftime("%Y-%m-%dT%H:%M:%SZ")
    teams = "".join(f'\n[[team]]\nid = "{t}"\nname = "{t.title()}"\nmembers = {members!r}\n'.replace("'", '"')
                    for t, members in TEAMS.items())
    text = (f'quiz_mode = "hub"\nsemester = "{semester}"\n'
            + ('[categories]\nquizzes = 80\nchallenge = 20\n' if graded else "")
            + teams
            + f'\n[[assessment]]\nid = "challenge"\nkind = "challenge"\nrelease = {opens}\ndue = {closes}\n'
            + f'\n[[assessment]]\nid = "survey"\nkind = "survey"\nrelease = {opens}\n'
              f'due = {(now + timedelta(days=30)).strftime("%Y-%m-%dT%H:%M:%SZ")}\n')
    path = Path(folder) / "course.toml"
    path.parent.mkdir(parents=True, exist_ok=True)
    path.write_text(text)
    return path


def recording(path: Path, hasty: bool = False) -> Path:
    """A short recording saved at ``path``: a calm reach, or a hasty one that corrects back and forth."""
    from umirobot_edu.teleop.recording import Recording

    t = np.arange(0, 6.0, 0.02)
    ramp = np.clip(t / 4.0, 0, 1)
    target = np.zeros((len(t), 5))
    target[:, 0] = 0.6 * ramp + (0.05 * np.sin(2 * np.pi * 1.5 * t) * (t < 4) if hasty else 0)
    target[:, 1] = 0.3 * ramp
    q = np.round(np.degrees(target)) * np.pi / 180
    Recording(t, q, np.zeros(len(t)), np.full((len(t), 6), 2.5), target, np.zeros(len(t))).save(path)
    return path


def check_results(results: dict) -> None:
    by = {t["id"]: t for t in results["teams"]}
    for team, means in EXPECTED_MEANS.items():
        assert by[team]["ballots"] == 6
        for d, m in means.items():
            assert F(by[team]["means"][d]).limit_denominator(100) == m, (team, d)
    for d, (teams, tie) in EXPECTED_WINNERS.items():
        assert sorted(results["winners"][d]["teams"]) == sorted(teams) and results["winners"][d]["tie"] is tie, d
    assert results["voters"] == 9 and results["ballots"] == 18


def check_page(out: Path, private: Path) -> None:
    """The posted folder holds the page and chart only, with the means and winners and no ballot."""
    assert sorted(p.name for p in out.iterdir()) == ["results.html", "results.md", "results.png"]
    md = (out / "results.md").read_text()
    assert "**best master device**: tie: Green and Blue (4.00)" in md and "**best gripper**: Red (4.67)" in md
    assert "| Red | 4.67 | 3.00 | 2.50 | 4.00 | 6 |" in md
    for s in STUDENTS:
        assert s not in md and s not in (out / "results.html").read_text()  # no student, no ballot
    report = (private / "report.md").read_text()
    assert "**s01** (2 ballot(s) cast)" in report and "> s01 wired the master." in report
    assert (private.stat().st_mode & 0o777) == 0o700 and ((private / "report.md").stat().st_mode & 0o777) == 0o600


def check_segments(semesters, stats) -> None:
    assert semesters == [PREVIOUS, SEMESTER]
    for c in stats:
        for s, expected in EXPECTED_SEGMENTS[c.question].items():
            assert c.segments[s] == pytest.approx(float(expected), abs=1e-12), (c.question, s)
        assert sum(c.segments.values()) == pytest.approx(c.mean, abs=1e-12) and c.n == 13
    g = stats[0]
    assert g.per_semester[SEMESTER] == (9, pytest.approx(38 / 9)) and g.per_semester[PREVIOUS] == (4, 3.0)
