"""The quizzes' small Markdown subset as HTML: paragraphs, fenced code, inline code, bold, italics.

One renderer for what students see in the quiz widget and what the LMS exports
carry (:mod:`umirobot_edu.instructor.quiz.export`), so a question reads the same in both.

>>> markdown_to_html("Is `q0` the **base**?")
'<p>Is <code>q0</code> the <strong>base</strong>?</p>'
>>> inline_html("*x* < 1")
'<em>x</em> &lt; 1'
"""
from __future__ import annotations

import html
import re

_INLINE_CODE = re.compile(r"`([^`]+)`")
_BOLD = re.compile(r"\*\*(.+?)\*\*")
_ITALIC = re.compile(r"(?<![\w*])\*(?!\s)(.+?)(?<!\s)\*(?![\w*])")


def _inline(text: str) -> str:
    parts = _INLINE_CODE.split(text)  # odd indices are code spans
    out = []
    for i, part in enumerate(parts):
        if i % 2:
            out.append(f"<code>{html.escape(part, quote=False)}</code>")
        else:
            part = html.escape(part, quote=False)
            part = _BOLD.sub(r"<strong>\1</strong>", part)
            out.append(_ITALIC.sub(r"<em>\1</em>", part))
    return "".join(out)


def markdown_to_html(text: str) -> str:
    """Render the quiz Markdown subset to HTML (paragraphs, ``` blocks, `code`, **b**, *i*)."""
    blocks: list[str] = []
    para: list[str] = []
    code: list[str] | None = None

    def flush() -> None:
        if para:
            blocks.append("<p>" + _inline(" ".join(s.strip() for s in para)) + "</p>")
            para.clear()

    for line in text.splitlines():
        if code is not None:
            if line.strip().startswith("```"):
                blocks.append("<pre><code>" + html.escape("\n".join(code), quote=False) + "</code></pre>")
                code = None
            else:
                code.append(line)
        elif line.strip().startswith("```"):
            flush()
            code = []
        elif not line.strip():
            flush()
        else:
            para.append(line)
    if code is not None:
        blocks.append("<pre><code>" + html.escape("\n".join(code), quote=False) + "</code></pre>")
    flush()
    return "".join(blocks)


def inline_html(text: str) -> str:
    """One line of quiz Markdown (a choice) as inline HTML, without a paragraph."""
    return _inline(" ".join(text.split()))
