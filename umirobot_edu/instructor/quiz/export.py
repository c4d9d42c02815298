"""Export quizzes to Moodle XML and to GIFT.

Both carry the same content: question name ``NN id``, the stem and choices as
HTML (a small Markdown subset: paragraphs, fenced code, inline code, bold,
italics; choices inline), the explanation as general feedback, one category per lecture, and
the scoring of :meth:`umirobot_edu.course.quiz.format.Question.score`: each correct choice
``100/n_correct`` percent, each wrong one ``-100/n_wrong`` in a multiple-answer
question, 0 in a single-answer one. For ``n`` up to 8 these are values Moodle
accepts on import (100, 50, 33.33333, 25, 20, 16.66667, 14.28571, 12.5).

GIFT needs ``~ = # { } :`` and the backslash escaped with a backslash inside
text; a line break inside a question is written ``\\n`` because a blank line
ends a GIFT question.
"""
from __future__ import annotations

import xml.etree.ElementTree as ET

from umirobot_edu.course.quiz.format import Question, Quiz
from umirobot_edu.course.quiz.markdown import inline_html, markdown_to_html


def choice_fractions(q: Question) -> list[float]:
    """Percent credit per choice, in choice order (see the module docstring)."""
    n_right = len(q.correct_letters)
    n_wrong = len(q.choices) - n_right
    if not q.multiple:
        return [100.0 if c.correct else 0.0 for c in q.choices]
    return [100.0 / n_right if c.correct else -100.0 / n_wrong for c in q.choices]


def _pct(x: float) -> str:
    return f"{x:.5f}".rstrip("0").rstrip(".")


def question_name(quiz: Quiz, q: Question) -> str:
    return f"{quiz.lecture[:2]} {q.id}"


def category_path(quiz: Quiz, top: str = "UMIRobot") -> str:
    return f"$course$/top/{top}/{quiz.lecture}"


# ------------------------------------------------------------- Moodle XML
def _text_el(parent: ET.Element, tag: str, text: str, fmt: str | None = "html") -> ET.Element:
    el = ET.SubElement(parent, tag, {"format": fmt} if fmt else {})
    ET.SubElement(el, "text").text = text
    return el


def to_moodle_xml(quizzes: list[Quiz], top: str = "UMIRobot") -> str:
    """Moodle XML: ``<quiz>`` with a category per lecture and multichoice questions."""
    root = ET.Element("quiz")
    for quiz in quizzes:
        cat = ET.SubElement(root, "question", {"type": "category"})
        _text_el(cat, "category", category_path(quiz, top), fmt=None)
        for q in quiz.questions:
            el = ET.SubElement(root, "question", {"type": "multichoice"})
            _text_el(el, "name", question_name(quiz, q), fmt=None)
            _text_el(el, "questiontext", markdown_to_html(q.text))
            _text_el(el, "generalfeedback", markdown_to_html(q.explanation))
            for tag, value in (("defaultgrade", "1"), ("penalty", "0"), ("hidden", "0"),
                               ("single", "false" if q.multiple else "true"),
                               ("shuffleanswers", "0"), ("answernumbering", "abc")):
                ET.SubElement(el, tag).text = value
            for tag in ("correctfeedback", "partiallycorrectfeedback", "incorrectfeedback"):
                _text_el(el, tag, "")
            for c, frac in zip(q.choices, choice_fractions(q)):
                ans = ET.SubElement(el, "answer", {"fraction": _pct(frac), "format": "html"})
                ET.SubElement(ans, "text").text = inline_html(c.text)
                _text_el(ans, "feedback", "")
    ET.indent(root, space="  ")
    return '<?xml version="1.0" encoding="UTF-8"?>\n' + ET.tostring(root, encoding="unicode") + "\n"


# -------------------------------------------------------------------- GIFT
_GIFT_SPECIAL = "\\~=#{}:"


def gift_escape(text: str) -> str:
    """Backslash-escape GIFT's special characters; newlines become ``\\n``."""
    out = "".join("\\" + ch if ch in _GIFT_SPECIAL else ch for ch in text)
    return out.replace("\r\n", "\n").replace("\n", "\\n")


def to_gift(quizzes: list[Quiz], top: str = "UMIRobot") -> str:
    """GIFT text: ``$CATEGORY:`` per lecture, one ``::name::[html]stem{...}`` per question."""
    lines: list[str] = ["// UMIRobot weekly quizzes, exported by umirobot-edu", ""]
    for quiz in quizzes:
        lines += [f"// {quiz.lecture}: {quiz.title}", f"$CATEGORY: {category_path(quiz, top)}", ""]
        for q in quiz.questions:
            lines.append(f"::{gift_escape(question_name(quiz, q))}::[html]"
                         f"{gift_escape(markdown_to_html(q.text))} {{")
            for c, frac in zip(q.choices, choice_fractions(q)):
                body = gift_escape(inline_html(c.text))
                if not q.multiple:
                    # "~%" would read as a weight: give a leading % an explicit 0 weight.
                    wrong = "~%0%" if body.startswith("%") else "~"
                    lines.append(("=" if c.correct else wrong) + body)
                else:
                    lines.append(f"~%{_pct(frac)}%{body}")
            lines.append("####" + gift_escape(markdown_to_html(q.explanation)))
            lines += ["}", ""]
    return "\n".join(lines)


#: ``--format`` name -> exporter (each takes the quizzes and the top category).
EXPORTERS = {"moodle-xml": to_moodle_xml, "gift": to_gift}


def export_quizzes(quizzes: list[Quiz], fmt: str, top: str = "UMIRobot") -> str:
    """The quizzes in format ``fmt`` (a key of :data:`EXPORTERS`)."""
    try:
        exporter = EXPORTERS[fmt]
    except KeyError:
        raise ValueError(f"unknown export format {fmt!r}; expected one of {sorted(EXPORTERS)}") from None
    # a rating question has no correct answer, and a Moodle or GIFT multichoice needs one (Moodle refuses
    # the import of a question without a 100% choice): refuse here, naming the file, not at the LMS
    rating = [f"{quiz.path or quiz.name}: {q.id}" for quiz in quizzes for q in quiz.questions if q.rating]
    if rating:
        raise ValueError(f"rating questions cannot be exported as LMS quiz questions (they have no correct answer; "
                         f"Moodle's multichoice needs one): {', '.join(rating)}. Run the survey on the hub "
                         "(umirobot-edu survey report), or leave the survey file out of the export")
    return exporter(quizzes, top)
