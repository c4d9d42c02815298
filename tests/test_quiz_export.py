"""Moodle XML and GIFT exports follow the formats' rules and round-trip."""
from __future__ import annotations

import re
import xml.etree.ElementTree as ET
from pathlib import Path

import pytest

from umirobot_edu.course.quiz import format as qz
from umirobot_edu.instructor.quiz import cli as quiz_cli
from umirobot_edu.instructor.quiz import export as qe

REPO = Path(__file__).resolve().parents[1]
QUIZ_DIR = REPO / "quizzes"
#: Grades Moodle's importer accepts (percent), from its list of fraction options.
MOODLE_GRADES = {100, 90, 83.33333, 80, 75, 70, 66.66667, 60, 50, 40, 33.33333, 30, 25, 20,
                 16.66667, 14.28571, 12.5, 11.11111, 10, 5, 0}

TRICKY = r"""# Special characters
lecture: 02 Servo motors

## specials
Escape ~ = # { } : and a backslash \ too; `a:b {c}` and 5 < 6 & "q".

```
6 q0 {x} ~y =z #w: \r\n
line two
```

- [x] 1 ~ 2 = 3 {four} #five: six \ seven
- [ ] plain

> Because {braces} and ~tildes~ = #trouble: yes \n (a literal backslash-n).

## second [multiple]
Two of these.

- [x] a:b
- [x] c=d
- [ ] e#f
- [ ] g~h

> Really.

## third
Third?

- [x] yes
- [ ] no

> x

## fourth
Fourth?

- [x] yes
- [ ] %10% of it

> x

## fifth
Fifth?

- [x] yes
- [ ] no

> x
"""


@pytest.fixture(scope="module")
def shipped():
    return qz.load_quizzes([QUIZ_DIR])


@pytest.fixture(scope="module")
def tricky():
    return qz.parse_quiz_text(TRICKY, path="02_specials.md")


# ------------------------------------------------------------- Moodle XML
def test_moodle_xml_is_well_formed_with_required_elements(shipped):
    text = qe.to_moodle_xml(shipped)
    assert text.startswith('<?xml version="1.0" encoding="UTF-8"?>')
    root = ET.fromstring(text.encode("utf-8"))
    assert root.tag == "quiz"
    questions = root.findall("question[@type='multichoice']")
    assert len(questions) == sum(len(q.questions) for q in shipped)
    assert len(root.findall("question[@type='category']")) == 15  # 13 weekly + 2 on-demand
    source = [(quiz, q) for quiz in shipped for q in quiz.questions]
    for el, (quiz, q) in zip(questions, source):
        assert el.findtext("name/text") == f"{quiz.lecture[:2]} {q.id}"
        assert el.find("questiontext").get("format") == "html"
        assert el.findtext("questiontext/text") == qe.markdown_to_html(q.text)
        assert el.findtext("generalfeedback/text") == qe.markdown_to_html(q.explanation)
        assert el.findtext("single") == ("false" if q.multiple else "true")
        answers = el.findall("answer")
        assert len(answers) == len(q.choices)
        fractions = [float(a.get("fraction")) for a in answers]
        assert all(round(abs(f), 5) in MOODLE_GRADES for f in fractions), fractions
        assert sum(f for f in fractions if f > 0) == pytest.approx(100, abs=1e-3)
        for a, c, f in zip(answers, q.choices, fractions):
            assert a.findtext("text") == qe.inline_html(c.text)
            assert (f > 0) == c.correct
            assert a.find("feedback/text") is not None


def test_moodle_xml_escapes_markup(tricky):
    root = ET.fromstring(qe.to_moodle_xml([tricky]))
    stem = root.find("question[@type='multichoice']/questiontext/text").text
    assert "5 &lt; 6 &amp; \"q\"" in stem and "<code>a:b {c}</code>" in stem
    assert "<pre><code>6 q0 {x} ~y =z #w: \\r\\n\nline two</code></pre>" in stem


# -------------------------------------------------------------------- GIFT
def gift_unescape(s: str) -> str:
    out, i = [], 0
    while i < len(s):
        if s[i] == "\\" and i + 1 < len(s):
            nxt = s[i + 1]
            out.append("\n" if nxt == "n" else nxt)
            i += 2
        else:
            out.append(s[i])
            i += 1
    return "".join(out)


def split_unescaped(s: str, stops: str) -> list[tuple[str, str]]:
    """Split at unescaped characters in ``stops``; returns (separator, piece) pairs."""
    parts, cur, sep, i = [], [], "", 0
    while i < len(s):
        if s[i] == "\\" and i + 1 < len(s):
            cur.append(s[i:i + 2])
            i += 2
            continue
        if s[i] in stops:
            parts.append((sep, "".join(cur)))
            cur, sep = [], s[i]
        else:
            cur.append(s[i])
        i += 1
    parts.append((sep, "".join(cur)))
    return parts


def find_unescaped(s: str, ch: str, start: int = 0) -> int:
    i = start
    while i < len(s):
        if s[i] == "\\":
            i += 2
            continue
        if s.startswith(ch, i):
            return i
        i += 1
    return -1


def parse_gift(text: str) -> list[dict]:
    """A small GIFT reader for multiple-choice questions (names, formats, weights, ####)."""
    questions = []
    for block in re.split(r"\n\s*\n", text):
        lines = [ln for ln in block.splitlines() if not ln.strip().startswith("//")]
        body = "\n".join(lines).strip()
        if not body or body.startswith("$CATEGORY:"):
            continue
        assert body.startswith("::")
        end = find_unescaped(body, "::", 2)
        name, rest = gift_unescape(body[2:end]), body[end + 2:]
        fmt = re.match(r"\[(\w+)\]", rest)
        rest = rest[fmt.end():] if fmt else rest
        open_, close = find_unescaped(rest, "{"), None
        assert open_ >= 0, "no unescaped { in " + body
        close = find_unescaped(rest, "}", open_)
        assert close >= 0 and rest[close + 1:].strip() == "", "stray text after } in " + body
        answers_text = rest[open_ + 1:close]
        feedback = ""
        fb = find_unescaped(answers_text, "####")
        if fb >= 0:
            feedback, answers_text = gift_unescape(answers_text[fb + 4:].strip()), answers_text[:fb]
        answers = []
        for sep, piece in split_unescaped(answers_text, "=~"):
            piece = piece.strip()
            if not sep:
                assert piece == "", f"text before first answer: {piece!r}"
                continue
            weight = 100.0 if sep == "=" else 0.0
            m = re.match(r"%(-?[0-9.]+)%", piece)
            if m:
                weight, piece = float(m.group(1)), piece[m.end():]
            assert find_unescaped(piece, "#") < 0, "unescaped # (answer feedback) in " + piece
            answers.append((weight, gift_unescape(piece)))
        questions.append({"name": name, "format": fmt.group(1) if fmt else None,
                          "text": gift_unescape(rest[:open_].strip()), "answers": answers,
                          "feedback": feedback})
    return questions


def test_gift_escape_rules():
    assert qe.gift_escape("a~b=c#d{e}f:g\\h") == "a\\~b\\=c\\#d\\{e\\}f\\:g\\\\h"
    assert qe.gift_escape("one\ntwo") == "one\\ntwo"
    for s in ["~=#{}:", "\\n literal", "x\\", "multi\nline\\n"]:
        assert gift_unescape(qe.gift_escape(s)) == s


def test_gift_round_trips_special_characters(tricky):
    parsed = parse_gift(qe.to_gift([tricky]))
    assert len(parsed) == len(tricky.questions)
    for got, q in zip(parsed, tricky.questions):
        assert got["name"] == f"02 {q.id}"
        assert got["format"] == "html"
        assert got["text"] == qe.markdown_to_html(q.text)
        assert got["feedback"] == qe.markdown_to_html(q.explanation)
        assert [t for _, t in got["answers"]] == [qe.inline_html(c.text) for c in q.choices]
        assert [w for w, _ in got["answers"]] == pytest.approx(qe.choice_fractions(q))
    first = parsed[0]
    assert "~ = # { } :" in first["text"] and "\\r\\n\nline two" in first["text"]
    assert first["answers"][0][1] == "1 ~ 2 = 3 {four} #five: six \\ seven"
    assert parsed[3]["answers"][1] == (0.0, "%10% of it")
    # Multiple-answer questions use weights only (no '=' answer), so Moodle makes them multi-select.
    assert all(w != 100.0 for w, _ in parsed[1]["answers"])


def test_gift_of_shipped_quizzes_parses(shipped):
    text = qe.to_gift(shipped)
    parsed = parse_gift(text)
    source = [(quiz, q) for quiz in shipped for q in quiz.questions]
    assert len(parsed) == len(source)
    for got, (quiz, q) in zip(parsed, source):
        assert got["text"] == qe.markdown_to_html(q.text)
        assert sum(w for w, _ in got["answers"] if w > 0) == pytest.approx(100, abs=1e-3)
    assert text.count("$CATEGORY:") == 15  # 13 weekly + 2 on-demand


def test_markdown_subset():
    html = qe.markdown_to_html("A **bold** and *it* `x<y`\n\nsecond para\n\n```\n<b>\n```")
    assert html == ("<p>A <strong>bold</strong> and <em>it</em> <code>x&lt;y</code></p>"
                    "<p>second para</p><pre><code>&lt;b&gt;</code></pre>")
    assert qe.inline_html("q_dot = J^+ v") == "q_dot = J^+ v"


def test_cli_export(tmp_path, capsys):
    out = tmp_path / "quizzes.xml"
    assert quiz_cli.cli("quiz", ["export", "--format", "moodle-xml", str(QUIZ_DIR), "-o", str(out)]) == 0
    ET.parse(out)
    assert quiz_cli.cli("quiz", ["export", "--format", "gift", str(QUIZ_DIR / "07_quaternions.md")]) == 0
    assert "::07 ij::" in capsys.readouterr().out
    bad = tmp_path / "02_bad.md"
    bad.write_text("# x\n", encoding="utf-8")
    assert quiz_cli.cli("quiz", ["export", "--format", "gift", str(bad)]) == 1


def test_the_quiz_markdown_renderers_worked_examples_hold():
    import doctest

    from umirobot_edu.course.quiz import markdown

    result = doctest.testmod(markdown)
    assert result.attempted >= 2 and result.failed == 0
