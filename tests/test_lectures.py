"""The thirteen lectures keep the course's shape (nbmake runs them; this checks their structure)."""
import importlib
import re
import sys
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


# -- the core lectures at full depth (issue 14): 07 quaternions, 08 DH, 09 Jacobians ------------------
DEEP = [stem for stem in LECTURES if stem[:2] in ("07", "08", "09")]
# the named sections every deep lecture has, as headings (## or ###), matched case-insensitively
SECTIONS = {
    "the maths": r"the maths",
    "from-scratch code": r"from scratch",
    "the library": r"the library",
    "a check between them": r"\bcheck",
}


def headings(nb):
    return [line.lstrip("#").strip() for c in nb.cells if c.cell_type == "markdown"
            for line in c.source.splitlines() if re.match(r"#{2,3} ", line)]


def exercise_ids(nb, number):
    """The ids the lecture's check() calls look up, e.g. {"07.1", "07.2"}."""
    source = "\n".join(c.source for c in nb.cells if c.cell_type == "code")
    return set(re.findall(rf'(?m)^\s*(?:_ = )?check\("({number}\.\d+[a-z]?)"', source))


@pytest.mark.parametrize("stem", DEEP)
def test_core_lecture_has_the_full_shape(stem):
    nb = nbformat.read(ROOT / "lectures" / f"{stem}.ipynb", as_version=4)
    number = stem[:2]
    heads = headings(nb)
    for name, pattern in SECTIONS.items():
        assert any(re.search(pattern, h, re.I) for h in heads if not h.startswith("Exercises")), \
            f"no section for {name}: headings are {heads}"
    cells = nb.cells
    code = [c.source for c in cells if c.cell_type == "code"]
    source = "\n".join(code)
    assert "from lecture_checks import check" in code[0], "the first code cell imports the self-check"
    figures = sum(len(re.findall(r"plt\.show\(\)", c)) for c in code)
    assert figures >= 2, f"{figures} figure(s); at least two that render when run"
    assert re.search(r"\bViewer\(", source), "the 3-D viewer shows the lecture's subject"

    # three or four exercises, each "**Exercise k.**" checked by its id in the cell that follows it
    numbers = [int(k) for c in cells if c.cell_type == "markdown" for k in re.findall(r"\*\*Exercise (\d+)", c.source)]
    assert 3 <= len(numbers) <= 4 and numbers == list(range(1, len(numbers) + 1)), f"exercises {numbers}"
    ids = exercise_ids(nb, number)
    assert {i.rstrip("abcdefgh") for i in ids} == {f"{number}.{k}" for k in numbers}, f"checks {sorted(ids)}"
    sys.path.insert(0, str(ROOT / "lectures"))
    try:
        catalogue = importlib.import_module(f"lecture_checks.lecture_{number}")
    finally:
        sys.path.remove(str(ROOT / "lectures"))
    assert ids <= {ex.id for ex in catalogue.EXERCISES}, "every checked id is in the lecture's catalogue"
    for i, c in enumerate(cells):
        if c.cell_type == "code" and re.search(rf'check\("{number}\.', c.source):
            # the exercise cell holds the student's answer and the check, not the reference
            assert re.search(r"= None\b", c.source), f"cell {i}: the answer starts as None"
            assert not re.search(r"check\([^)]*,[^)]*,", c.source.replace("reveal=True", "")), \
                f"cell {i}: check(id, answer) only; the reference lives in the catalogue"

    # the real-arm section on the simulated arm by default, then the summary, then the quiz
    real = next(i for i, c in enumerate(cells) if c.cell_type == "markdown" and "## Try it on the real arm" in c.source)
    assert any(c.cell_type == "code" and re.search(r'^ARM = "sim"', c.source, re.M) for c in cells[real:]), \
        "the real-arm section runs on the simulated arm by default"
    assert re.search(r"show_quiz\(\"" + number, cells[-1].source), "the last cell shows the lecture's quiz"
