"""The thirteen lectures keep the course's shape (nbmake runs them; this checks their structure)."""
import re
from pathlib import Path

import nbformat
import pytest

from umirobot_edu.course import launcher as course

ROOT = Path(__file__).resolve().parent.parent
LECTURES = [stem for _, stem, _, _ in course.LECTURES]


def test_all_thirteen_lectures_exist_and_nothing_else():
    found = sorted(p.stem for p in (ROOT / "lectures").glob("*.ipynb"))
    assert found == sorted(LECTURES)


@pytest.mark.parametrize("stem", LECTURES)
def test_lecture_shape(stem):
    nb = nbformat.read(ROOT / "lectures" / f"{stem}.ipynb", as_version=4)
    nbformat.validate(nb)
    code = [c for c in nb.cells if c.cell_type == "code"]
    markdown = "\n".join(c.source for c in nb.cells if c.cell_type == "markdown")
    source = "\n".join(c.source for c in code)
    assert not any(c.outputs or c.execution_count for c in code), "commit lectures with outputs cleared"
    assert nb.cells[0].source.startswith(f"# Lecture {stem[:2]}"), "first cell: '# Lecture NN: title'"
    assert "Goals" in nb.cells[0].source
    assert "Try it on the real arm" in markdown
    assert re.search(r'ARM = "sim"', source), "the real-arm section runs on the simulated arm by default"
    exercises = len(re.findall(r"\*\*Exercise \d", markdown))
    assert 2 <= exercises <= 4, f"{exercises} exercises (the course has two to four)"
    checks = len(re.findall(r"(?m)^\s*(_ = )?check\(", source))
    assert checks >= exercises, f"{exercises} exercises but only {checks} self-checks"
    assert re.search(r"plt\.|matplotlib", source), "at least one figure"
    last = code[-1].source
    quiz = re.search(r'show_quiz\("([^"]+)"\)', last)
    assert quiz, "the last cell shows the lecture's quiz"
    assert quiz.group(1)[:2] == stem[:2] and (ROOT / "quizzes" / f"{quiz.group(1)}.md").exists()
    assert "### BEGIN SOLUTION" not in source
