"""The thirteen lectures keep the course's shape (nbmake runs them; this checks their structure)."""
import ast
import importlib
import re
import sys
from pathlib import Path

import nbformat
import numpy as np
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


# -- hand answers (issue 28): the catalogue's by_hand and the exercise's text agree ---------------------
HAND_NOTE = "2 significant figures are enough"


def exercise_texts(nb):
    """{k: the text of "**Exercise k.**" up to the next exercise or the end of its cell}."""
    texts = {}
    for c in nb.cells:
        if c.cell_type == "markdown":
            parts = re.split(r"(?=\*\*Exercise \d+)", c.source)
            for part in parts:
                m = re.match(r"\*\*Exercise (\d+)", part)
                if m:
                    texts[int(m.group(1))] = part
    return texts


@pytest.mark.parametrize("stem", LECTURES)
def test_an_exercise_is_by_hand_exactly_when_its_text_says_so(stem):
    nb = nbformat.read(ROOT / "lectures" / f"{stem}.ipynb", as_version=4)
    number = stem[:2]
    sys.path.insert(0, str(ROOT / "lectures"))
    try:
        catalogue = importlib.import_module(f"lecture_checks.lecture_{number}")
    finally:
        sys.path.remove(str(ROOT / "lectures"))
    for k, text in exercise_texts(nb).items():
        parts = [ex for ex in catalogue.EXERCISES if re.fullmatch(rf"{number}\.{k}[a-z]?", ex.id)]
        by_hand = {ex.by_hand for ex in parts}
        assert len(by_hand) <= 1, f"exercise {k}: its parts disagree on by_hand"
        if by_hand == {True}:
            assert HAND_NOTE in text, f"exercise {number}.{k} accepts hand roundings: its text must say '{HAND_NOTE}'"
        else:
            assert HAND_NOTE not in text, f"exercise {number}.{k} says '{HAND_NOTE}' but is not by_hand"
            if re.search(r"(?i)by hand", text):  # worked by hand, yet exact: only whole-number answers
                inputs = getattr(catalogue, "EXAMPLE_INPUTS", {})
                for ex in parts:
                    value = ex.expected(**inputs.get(ex.id, {}))
                    assert np.allclose(value, np.rint(value), rtol=0, atol=1e-9), \
                        f"exercise {ex.id} is asked by hand but not by_hand: {value} needs rounding"


def test_lecture_13_exercise_4_checks_the_catalogues_recording():
    nb = nbformat.read(ROOT / "lectures" / "13_teleoperation_challenge.ipynb", as_version=4)
    cell = next(c.source for c in nb.cells if c.cell_type == "code" and 'check("13.4"' in c.source)
    line = re.search(r"(?m)^q_rec = np\.array\((.*)\)$", cell).group(1)
    sys.path.insert(0, str(ROOT / "lectures"))
    try:
        catalogue = importlib.import_module("lecture_checks.lecture_13")
    finally:
        sys.path.remove(str(ROOT / "lectures"))
    assert np.array_equal(np.array(ast.literal_eval(line)), catalogue.EXAMPLE_INPUTS["13.4"]["q"])


# -- readable figures (issue 28): nbmake runs every lecture with the auditing backend (tests/conftest.py) --
sys.path.insert(0, str(ROOT / "tests" / "figure_audit"))
import umirobot_figure_audit as audit  # noqa: E402 - the folder is the kernels' PYTHONPATH, not a package

sys.path.remove(str(ROOT / "tests" / "figure_audit"))


@pytest.mark.parametrize("stem", LECTURES)
def test_every_figure_cell_shows_its_figure(stem):
    """The audit runs in ``plt.show()``: a cell that draws a figure must call it (else it goes unchecked)."""
    nb = nbformat.read(ROOT / "lectures" / f"{stem}.ipynb", as_version=4)
    for i, c in enumerate(nb.cells):
        if c.cell_type == "code" and re.search(r"plt\.(subplots|figure)\(|\.plot\(|figures\.\w+\(", c.source):
            assert "plt.show()" in c.source, f"cell {i} draws a figure without plt.show(): the audit never sees it"


def _figure(three_d: bool = False):
    from matplotlib.figure import Figure

    fig = Figure(figsize=(5, 4))
    return fig, fig.add_subplot(projection="3d" if three_d else None)


def test_the_audit_passes_a_readable_figure():
    fig, ax = _figure()
    ax.plot([0, 1], [0, 1], label="a line")
    ax.text(0.1, 0.8, "one label", fontsize=9)
    ax.text(0.7, 0.2, "another", fontsize=10)
    ax.legend(fontsize=9, loc="center right")
    ax.set(title="fine", xlabel="x [m]")
    assert audit.figure_problems(fig) == []


def test_the_audit_names_a_small_legend_entry():
    fig, ax = _figure()
    ax.plot([0, 1], [0, 1], label="tiny entry")
    ax.legend(fontsize=7, loc="center right")
    assert audit.figure_problems(fig) == ["text 'tiny entry' is 7 pt (at least 9 pt)"]


def test_the_audit_finds_two_frame_labels_drawn_at_one_origin_in_3d():
    """Lecture 08's Fig. 1 before issue 28: frames 2 and 3 share an origin, each labelled there."""
    fig, ax = _figure(three_d=True)
    ax.plot([0, 0.1], [0, 0], [0, 0.1])
    for name in ("2", "3"):
        ax.text(0.05, 0.0, 0.05, name, fontsize=9)
    ax.text(0.0, 0.0, 0.0, "0", fontsize=9)  # apart from both, in the projection
    problems = audit.figure_problems(fig)
    assert problems == ["labels '2' and '3' overlap (100 % of the smaller)"], problems


def test_the_audit_finds_a_legend_over_an_axis_label():
    """Lecture 08's Fig. 3 with its legend at 9 pt inside a narrow axes: it covered the y label."""
    from matplotlib.figure import Figure

    fig = Figure(figsize=(3, 4.2))  # narrow, as that figure's equal-aspect axes were
    ax = fig.add_subplot()
    for k in range(6):
        ax.plot([0, 1], [k, k], label=f"a long legend entry number {k} that reaches across")
    ax.set(ylabel="z in the base frame [m]")
    ax.legend(fontsize=9, loc="upper right")
    assert any("the legend covers 'z in the base frame [m]'" in p for p in audit.figure_problems(fig))


def test_the_audit_fails_the_cell_that_shows_the_figure(monkeypatch):
    import matplotlib.pyplot as plt

    shown = []
    monkeypatch.setattr(audit._inline, "show", lambda close=None, block=None: shown.append(True))
    fig = plt.figure()
    try:
        fig.gca().text(0.5, 0.5, "small", fontsize=6)
        with pytest.raises(audit.FigureAuditError, match="'small' is 6 pt"):
            audit.show()
        assert shown == [True], "the figure is still displayed, then the cell fails"
    finally:
        plt.close(fig)


def test_lecture_12_runs_without_cvxpy_and_says_how_to_add_it():
    """cvxpy is the [cvxpy] extra: without it every quadprog part runs and each cvxpy cell says what it needs."""
    from nbclient import NotebookClient

    nb = nbformat.read(ROOT / "lectures" / "12_constrained_control_qp.ipynb", as_version=4)
    hide = nbformat.v4.new_code_cell("import sys\nsys.modules['cvxpy'] = None  # `import cvxpy` fails, as without it")
    nb.cells.insert(0, hide)
    NotebookClient(nb, timeout=120, kernel_name="python3",
                   resources={"metadata": {"path": str(ROOT / "lectures")}}).execute()  # raises on a failing cell
    needing = [c for c in nb.cells if c.cell_type == "code" and c.source.startswith("%%needs cvxpy")]
    assert len(needing) >= 5
    for cell in needing:
        text = "".join(o.get("text", "") for o in cell.outputs)
        assert "skipped: this cell needs cvxpy" in text and 'pip install "umirobot-edu[cvxpy]"' in text, text
    first = "".join(o.get("text", "") for o in nb.cells[2].outputs)
    assert "cvxpy is not installed" in first, first
    timing = next(c for c in nb.cells if c.cell_type == "code" and "per_step_qp = time_steps" in c.source)
    assert "us per step" in "".join(o.get("text", "") for o in timing.outputs)  # quadprog's part ran


# -- the on-demand lectures (issue 29): lectures/on_demand/L_name.ipynb, as deep as 10-13 ----------------------
ON_DEMAND = [stem for _, stem, _, _ in course.ON_DEMAND]
ON_DEMAND_DIR = ROOT / "lectures" / "on_demand"


def test_the_on_demand_lectures_exist_and_nothing_else():
    assert sorted(p.stem for p in ON_DEMAND_DIR.glob("*.ipynb")) == sorted(ON_DEMAND)
    assert [letter for letter, stem, _, _ in course.ON_DEMAND] == [stem[0] for stem in ON_DEMAND] == ["A", "B"]


def _parts(nb):
    """{k: the code of part k} for the numbered parts '## k. Title' (up to the next '## ' heading)."""
    parts, current = {}, None
    for c in nb.cells:
        if c.cell_type == "markdown":
            for line in c.source.splitlines():
                if line.startswith("## "):
                    m = re.match(r"## (\d+)\. \S", line)
                    current = int(m.group(1)) if m else None
                    if current is not None:
                        parts.setdefault(current, "")
        elif current is not None:
            parts[current] += "\n" + c.source
    return parts


@pytest.mark.parametrize("stem", ON_DEMAND)
def test_on_demand_lecture_has_the_full_shape(stem):
    nb = nbformat.read(ON_DEMAND_DIR / f"{stem}.ipynb", as_version=4)
    nbformat.validate(nb)
    letter = stem[0]
    cells = nb.cells
    code = [c.source for c in cells if c.cell_type == "code"]
    source = "\n".join(code)
    assert not any(c.outputs or c.execution_count for c in cells if c.cell_type == "code"), "outputs cleared"
    first = cells[0].source
    assert first.startswith(f"# Lecture {letter}: ") and "(on demand)" in first.splitlines()[0] and "Goals" in first
    assert "differs from the paper" in first, "say where the lecture's choices differ from the paper"
    # the catalogues live one folder up: the first code cell reaches them and imports the self-check
    assert 'sys.path.insert(0, "..")' in code[0] and "from lecture_checks import check" in code[0]
    # named parts, each with a derivation checked numerically (an assert in the part's code)
    parts = _parts(nb)
    assert sorted(parts) == list(range(1, len(parts) + 1)) and len(parts) >= 4, f"parts {sorted(parts)}"
    for k, part in parts.items():
        assert re.search(r"(?m)^\s*assert ", part), f"part {k} checks nothing numerically"
    figures = sum(len(re.findall(r"plt\.show\(\)", c)) for c in code)
    assert figures >= 2, f"{figures} figure(s)"
    for i, c in enumerate(cells):
        if c.cell_type == "code" and re.search(r"plt\.(subplots|figure)\(|\.plot\(", c.source):
            assert "plt.show()" in c.source, f"cell {i} draws a figure without plt.show()"
    # four exercises, each checked by its id against the catalogue, the answer starting as None
    numbers = [int(k) for c in cells if c.cell_type == "markdown" for k in re.findall(r"\*\*Exercise (\d+)", c.source)]
    assert numbers == [1, 2, 3, 4], numbers
    ids = set(re.findall(rf'(?m)^\s*(?:_ = )?check\("({letter}\.\d+[a-z]?)"', source))
    assert {i.rstrip("abcdefgh") for i in ids} == {f"{letter}.{k}" for k in numbers}, sorted(ids)
    sys.path.insert(0, str(ROOT / "lectures"))
    try:
        catalogue = importlib.import_module(f"lecture_checks.lecture_{letter}")
    finally:
        sys.path.remove(str(ROOT / "lectures"))
    assert ids <= {ex.id for ex in catalogue.EXERCISES}
    for i, c in enumerate(cells):
        if c.cell_type == "code" and re.search(rf'check\("{letter}\.', c.source):
            assert re.search(r"= None\b", c.source), f"cell {i}: the answer starts as None"
            assert not re.search(r"check\([^)]*,[^)]*,", c.source), f"cell {i}: check(id, answer) only"
    for k, text in exercise_texts(nb).items():
        by_hand = {ex.by_hand for ex in catalogue.EXERCISES if re.fullmatch(rf"{letter}\.{k}[a-z]?", ex.id)}
        assert (HAND_NOTE in text) == (by_hand == {True}), f"exercise {letter}.{k}: by_hand and its text disagree"
    # the real arm on the simulated one by default, then the summary, then the practice quiz
    real = next(i for i, c in enumerate(cells) if c.cell_type == "markdown" and "## Try it on the real arm" in c.source)
    assert any(c.cell_type == "code" and re.search(r'^ARM = "sim"', c.source, re.M) for c in cells[real:])
    quiz = re.search(r'show_quiz\("([^"]+)", quizzes_dir="\.\./\.\./quizzes"\)', cells[-1].source)
    assert quiz and quiz.group(1) == stem and (ROOT / "quizzes" / f"{stem}.md").is_file()
    assert "### BEGIN SOLUTION" not in source


def test_on_demand_quizzes_are_formative_and_not_graded_items():
    from umirobot_edu.course.quiz import format as qz

    tomllib = pytest.importorskip("tomllib")  # Python 3.11+; the course file is read the same way elsewhere
    graded = {a["id"] for a in tomllib.loads((ROOT / "course.toml").read_text()).get("assessment", [])}
    for letter, stem, title, _ in course.ON_DEMAND:
        quiz = qz.parse_quiz(ROOT / "quizzes" / f"{stem}.md")
        assert quiz.number == letter and quiz.lecture == f"{letter} {title}" and len(quiz.questions) == 5
        assert stem not in graded, f"{stem} is an on-demand practice quiz: not a graded item of course.toml"
    assert [p.stem for p in qz.quiz_files([ROOT / "quizzes"])][-2:] == ON_DEMAND


def test_the_index_the_wheel_and_the_workspace_carry_the_on_demand_lectures(tmp_path):
    from umirobot_edu.course import course_files

    index = course.course_index(ROOT).cells[0].source
    for letter, stem, title, _ in course.ON_DEMAND:
        assert f"| {letter} | [{title}](lectures/on_demand/{stem}.ipynb)" in index
    assert "## On demand" in index and "not graded" in index
    staged = set(course_files.stage_course(ROOT, tmp_path / "wheel"))
    assert course_files.missing_course_files(tmp_path / "wheel") == []
    for stem in ON_DEMAND:
        assert f"lectures/on_demand/{stem}.ipynb" in staged and f"quizzes/{stem}.quiz.json" in staged
        assert f"lectures/lecture_checks/lecture_{stem[0]}.py" in staged
    report = course.sync_workspace(tmp_path / "ws", root=ROOT)
    for stem in ON_DEMAND:
        assert f"lectures/on_demand/{stem}.ipynb" in report.added and f"quizzes/{stem}.quiz.json" in report.added
