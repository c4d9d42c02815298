"""The quiz format: the shipped quizzes pass, and every kind of error names file and line."""
from __future__ import annotations

from pathlib import Path

import pytest

from umirobot_edu.course.quiz import format as qz
from umirobot_edu.instructor.quiz import cli as quiz_cli

REPO = Path(__file__).resolve().parents[1]
QUIZ_DIR = REPO / "quizzes"
LECTURES = ["01", "02", "03", "04", "05", "06", "07", "08", "09", "10", "11", "12", "13"]


def base_lines(n_questions: int = 5) -> list[str]:
    """A valid quiz. Question i (0-based) starts on line 4 + 9 i:
    heading, stem, blank, choices a b c, blank, explanation, blank."""
    lines = ["# Test quiz", "lecture: 02 Servo motors", ""]
    for i in range(n_questions):
        lines += [f"## q{i + 1}", f"What is {i} plus one?", "",
                  f"- [ ] {i}", f"- [x] {i + 1}", f"- [ ] {i + 2}", "",
                  "> Because counting.", ""]
    return lines


def head(i: int) -> int:
    """1-based line number of question i's heading (0-based i)."""
    return 4 + 9 * i


def problems_of(tmp_path: Path, lines: list[str], name: str = "02_test_quiz") -> list[qz.Problem]:
    path = tmp_path / f"{name}.md"
    path.write_text("\n".join(lines) + "\n", encoding="utf-8")
    return qz.check_quizzes([path])


def test_base_fixture_is_valid(tmp_path):
    assert problems_of(tmp_path, base_lines()) == []
    quiz = qz.parse_quiz(tmp_path / "02_test_quiz.md")
    assert [q.id for q in quiz.questions] == ["q1", "q2", "q3", "q4", "q5"]
    assert quiz.questions[0].correct_letters == ("b",)
    assert quiz.lecture == "02 Servo motors" and quiz.title == "Test quiz"
    assert quiz.questions[2].choices[1].line == head(2) + 4


def _set(lines, lineno, text):
    lines = list(lines)
    lines[lineno - 1] = text
    return lines


def _insert(lines, lineno, *new):
    lines = list(lines)
    lines[lineno - 1:lineno - 1] = list(new)
    return lines


def _drop(lines, *linenos):
    return [x for i, x in enumerate(lines, start=1) if i not in linenos]


B = base_lines()
CASES = {
    # name: (lines, expected line, words in the message)
    "no title": (_set(B, 1, "Test quiz"), 1, "title"),
    "second title": (_insert(B, 2, "# Again"), 2, "second '# Title'"),
    "unknown field": (_insert(B, 3, "author: me"), 3, "unknown field 'author'"),
    "lecture twice": (_insert(B, 3, "lecture: 02 Again"), 3, "given twice (first on line 2)"),
    "bad lecture": (_set(B, 2, "lecture: Servo motors"), 2, "should be 'NN Lecture title'"),
    "lecture mismatch": (_set(B, 2, "lecture: 03 Electronics"), 2, "does not match the file name"),
    "stray line": (_insert(B, 3, "some words"), 3, "unexpected line before the first question"),
    "bad heading": (_set(B, head(1), "## two words here"), head(1), "bad question heading"),
    "bad id": (_set(B, head(1), "## Q_Two"), head(1), "must match"),
    "unknown flag": (_set(B, head(1), "## q2 [several]"), head(1), "unknown question flag"),
    "duplicate id": (_set(B, head(3), "## q2"), head(3), "duplicate question id 'q2' (first on line 13)"),
    "no stem": (_drop(B, head(1) + 1), head(1), "no text before its choices"),
    "one choice": (_drop(B, head(1) + 3, head(1) + 5), head(1), "needs at least 2"),
    "nine choices": (_insert(B, head(1) + 6, *[f"- [ ] extra {k}" for k in range(6)]),
                     head(1) + 3 + 8, "at most 8"),
    "no correct": (_set(B, head(1) + 4, "- [ ] 2"), head(1), "has 0; mark the right one"),
    "two correct single": (_set(B, head(1) + 3, "- [x] 1"), head(1), "add [multiple]"),
    "multiple one correct": (_set(B, head(1), "## q2 [multiple]"), head(1), "mark at least two"),
    "multiple all correct": (_set(_set(_set(B, head(1), "## q2 [multiple]"), head(1) + 3, "- [x] 1"),
                                  head(1) + 5, "- [x] 3"), head(1), "every choice is marked correct"),
    "repeated choice": (_set(B, head(1) + 5, "- [ ] 1"), head(1) + 5, "repeats line"),
    "no explanation": (_drop(B, head(1) + 7), head(1), "no explanation"),
    "explanation first": (_insert(B, head(1) + 2, "> early"), head(1) + 2, "explanation before any choice"),
    "choice after explanation": (_insert(B, head(1) + 8, "- [ ] late"), head(1) + 8,
                                 "choice after the explanation"),
    "malformed choice": (_set(B, head(1) + 5, "- [y] 3"), head(1) + 5, "malformed choice"),
    "malformed choice no space": (_set(B, head(1) + 5, "-[ ] 3"), head(1) + 5, "malformed choice"),
    "text after choices": (_insert(B, head(1) + 6, "and more stem"), head(1) + 6,
                           "unexpected text after the choices"),
    "unclosed fence": (_insert(B, head(1) + 2, "```", "code"), head(1), "never closed"),
}


@pytest.mark.parametrize("case", sorted(CASES))
def test_each_error_names_file_and_line(tmp_path, case):
    lines, line, words = CASES[case]
    problems = problems_of(tmp_path, lines)
    path = str(tmp_path / "02_test_quiz.md")
    hits = [p for p in problems if words in p.message]
    assert hits, f"{case}: no problem mentioning {words!r} in {[str(p) for p in problems]}"
    assert hits[0].path == path and hits[0].line == line, str(hits[0])
    assert str(hits[0]).startswith(f"{path}:{line}: ")


def test_file_level_errors_name_the_file(tmp_path):
    few = problems_of(tmp_path, base_lines(3))
    assert any("needs at least 5" in p.message for p in few)
    no_lecture = problems_of(tmp_path, _drop(B, 2))
    assert any("missing 'lecture:" in p.message and p.path.endswith("02_test_quiz.md")
               for p in no_lecture)
    bad_name = problems_of(tmp_path, B, name="servo quiz")
    assert any("file name" in p.message for p in bad_name)
    raw = tmp_path / "02_binary.md"
    raw.write_bytes(b"# T\xff\xfe\n")
    assert any("not UTF-8" in p.message for p in qz.check_quizzes([raw]))


def test_all_problems_are_reported_at_once(tmp_path):
    lines = _set(_set(B, head(1), "## q1"), head(3) + 5, "- [y] bad")
    messages = [p.message for p in problems_of(tmp_path, lines)]
    assert any("duplicate question id" in m for m in messages)
    assert any("malformed choice" in m for m in messages)


def test_fenced_code_in_stem_keeps_choice_like_lines(tmp_path):
    lines = _insert(B, head(0) + 2, "```", "- [x] not a choice", "> not an explanation", "```")
    assert problems_of(tmp_path, lines) == []
    q = qz.parse_quiz(tmp_path / "02_test_quiz.md").questions[0]
    assert "- [x] not a choice" in q.text and len(q.choices) == 3


def test_scoring_rule():
    choices = tuple(qz.Choice(letter, letter, letter in "abc", 1) for letter in "abcde")
    q = qz.Question("m", "stem", choices, True, "why", 1)
    assert q.score(["a", "b", "c"]) == 1.0
    assert q.score(["a", "b"]) == pytest.approx(2 / 3)
    assert q.score(["a", "b", "c", "d"]) == pytest.approx(0.5)  # 1 - 1/2
    assert q.score(["a", "d", "e"]) == 0.0  # 1/3 - 1 floored
    assert q.score(["A", "B", "C"]) == 1.0
    single = qz.Question("s", "stem", choices[:3], False, "why", 1)
    assert single.score(["a"]) == 0.0  # three correct in a single would fail check; rule is all-or-nothing


def test_shipped_quizzes_pass_check():
    problems = qz.check_quizzes([QUIZ_DIR])
    assert problems == [], "\n".join(map(str, problems))
    quizzes = qz.load_quizzes([QUIZ_DIR])
    assert [q.lecture.split()[0] for q in quizzes] == LECTURES + ["A", "B"]  # the weekly ones, then on demand
    for quiz in quizzes:
        assert len(quiz.questions) >= 5, quiz.name
        assert quiz.name.startswith(quiz.lecture.split()[0] + "_")
        assert all(q.explanation for q in quiz.questions)
    assert any(q.multiple for quiz in quizzes for q in quiz.questions)


def test_cli_check(tmp_path, capsys):
    assert quiz_cli.cli("quiz", ["check", str(QUIZ_DIR)]) == 0
    assert "16 quiz file(s)" in capsys.readouterr().out  # 13 weekly, the on-demand A and B, the survey
    bad = tmp_path / "02_test_quiz.md"
    bad.write_text("\n".join(_set(B, head(1) + 5, "- [y] 3")) + "\n", encoding="utf-8")
    assert quiz_cli.cli("quiz", ["check", str(tmp_path)]) == 1
    assert f"{bad}:{head(1) + 5}: " in capsys.readouterr().err


def test_umirobot_edu_dispatcher_reaches_quiz(capsys):
    from umirobot_edu import cli
    assert cli.main(["quiz", "check", str(QUIZ_DIR)]) == 0


def test_bom_and_crlf_are_tolerated(tmp_path):
    path = tmp_path / "02_test_quiz.md"
    path.write_bytes(b"\xef\xbb\xbf" + "\r\n".join(B).encode("utf-8") + b"\r\n")
    assert qz.check_quizzes([path]) == []
    assert qz.parse_quiz(path).title == "Test quiz"


def test_the_format_imports_none_of_its_siblings():
    """The format is the bottom of the quiz tools: student, grade, export and cli import it."""
    import ast

    siblings = {"student", "grade", "export", "cli"}
    tree = ast.parse(Path(qz.__file__).read_text(encoding="utf-8"))
    imported = set()
    for node in ast.walk(tree):
        if isinstance(node, ast.ImportFrom):
            module = node.module or ""
            imported |= {module.rpartition(".")[2]} | {alias.name for alias in node.names}
        elif isinstance(node, ast.Import):
            imported |= {alias.name.rpartition(".")[2] for alias in node.names}
    assert not imported & siblings, f"format imports {sorted(imported & siblings)}"
    assert not hasattr(qz, "cli"), "the CLI lives in umirobot_edu.instructor.quiz.cli"
